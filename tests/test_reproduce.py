"""Reproduction against the ideal plant (numerics.md §6): the paper's qualitative results (Fig. 4, Fig. 5,
perturbations, the Hoap2 reach), acceleration mode's exact replay and shape keeping, safety limits, the
trajectory file, the plot, the CLI and the engine hook."""

from __future__ import annotations

import argparse

import dsmod
import numpy as np
import pytest
from dsmod.cli import reproduce as reproduce_cli
from dsmod.core.reproduce import SETTLE_DTHETA, register_engine, reproduce
from dsmod.core.shape import generalised_path, shape_error
from scipy.signal import find_peaks

MODES = ("velocity", "acceleration")


def velocity_peaks(dtheta: np.ndarray) -> np.ndarray:
    """Local maxima of a 1-D velocity with a prominence of at least 10 % of its largest magnitude."""
    v = dtheta.reshape(-1)
    peaks, _ = find_peaks(v, prominence=0.1 * np.max(np.abs(v)))
    return peaks


# ---- exact replay and shape -------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["model_paper1d", "model_shape_s", "model_shape_loop"])
def test_acceleration_mode_replays_the_generalised_demonstration(
    which: str, request: pytest.FixtureRequest
) -> None:
    model: dsmod.Model = request.getfixturevalue(which)
    T = model.n_steps
    traj = reproduce(model, modulation="acceleration", n_ticks=T + 1)
    ref = generalised_path(model)
    err = float(np.max(np.abs(traj.theta[: T + 1] - ref)))
    assert err < 1e-12, err
    # and velocity mode does not (the paper: "somewhat different from the original")
    vel = reproduce(model, modulation="velocity", n_ticks=T + 1)
    assert np.max(np.abs(vel.theta[: T + 1] - ref)) > 1e-3


def test_generalised_demonstration_has_two_velocity_peaks(model_paper1d: dsmod.Model) -> None:
    ref = generalised_path(model_paper1d)
    assert len(velocity_peaks(np.diff(ref[:, 0]))) == 2


@pytest.mark.parametrize("which", ["model_shape_s", "model_shape_loop"])
def test_acceleration_keeps_2d_shape_better_than_velocity(
    which: str, request: pytest.FixtureRequest, record_property, capsys
) -> None:
    model: dsmod.Model = request.getfixturevalue(which)
    T = model.n_steps
    ref = generalised_path(model)
    errs: dict[str, list[float]] = {mode: [] for mode in MODES}
    for offset in ([0.2, 0.0], [0.0, 0.2], [-0.15, 0.15], [0.3, -0.1]):
        for mode in MODES:
            traj = reproduce(model, start_theta=model.start + offset, modulation=mode, n_ticks=T + 1)
            errs[mode].append(shape_error(ref, traj.theta[: T + 1], ref_goal=model.end, rep_goal=model.end))
    vel, acc = np.array(errs["velocity"]), np.array(errs["acceleration"])
    record_property("shape_error_velocity", vel.round(4).tolist())
    record_property("shape_error_acceleration", acc.round(4).tolist())
    with capsys.disabled():
        print(
            f"\n[{which}] shape error from 4 moved starts: velocity {np.round(vel, 4)}, "
            f"acceleration {np.round(acc, 4)}, ratio {np.round(vel / acc, 1)}"
        )
    assert np.all(vel / acc > 3.0)
    assert np.all(acc < 0.05)


def test_shape_error_measure() -> None:
    s = np.linspace(0, 1, 101)[:, None]
    arc = np.column_stack([s[:, 0], 0.3 * np.sin(np.pi * s[:, 0])])
    moved = arc + [0.5, -0.2] + s * [0.1, 0.3]  # translated and sheared along the chord
    assert shape_error(arc, moved) < 1e-12
    straight = arc[0] + s * (arc[-1] - arc[0])
    # RMS of 0.3 sin(πs) over s is 0.3/√2; the extent of the arc is about 1
    expected = 0.3 / np.sqrt(2) / np.max(np.linalg.norm(arc - arc[0], axis=1))
    assert shape_error(arc, straight) == pytest.approx(expected, rel=5e-3)


def test_unmodulated_controller_reaches_goal_without_overshoot(model_shape_s: dsmod.Model) -> None:
    """γ0 = 0: the controller is the bare reaching DS on the measured state; each coordinate approaches
    its goal monotonically, for goals on either side."""
    model = model_shape_s
    goal = model.end + [0.4, -0.3]
    traj = reproduce(model, start_theta=model.start + [-0.2, 0.1], goal_theta=goal, gamma0=0.0)
    gap = (goal - traj.theta) * np.sign(goal - traj.theta[0])
    assert np.all(gap >= 0)  # never beyond the goal
    assert np.all(np.diff(gap, axis=0) <= 1e-15)  # monotone
    assert np.max(gap[-1]) < 1e-5


# ---- the paper's qualitative results --------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_fig4_four_starts_reach_goal_and_keep_two_peaks(model_paper1d: dsmod.Model, mode: str) -> None:
    model = model_paper1d
    amp = abs(model.end[0] - model.start[0])
    for frac in (-0.5, -0.25, 0.25, 0.5):
        start = model.start + frac * amp
        traj = reproduce(model, start_theta=start, modulation=mode)
        assert traj.final_error < 1e-3 * amp, (frac, traj.final_error)
        peaks = velocity_peaks(traj.dtheta)
        assert len(peaks) == 2, (frac, peaks)
        assert peaks[1] < model.n_steps  # both within the demonstrated duration


def test_fig5_target_switch_is_reached(model_paper1d: dsmod.Model) -> None:
    model = model_paper1d
    T = model.n_steps
    start = model.start - 0.3
    new_goal = model.end + 0.4
    base = reproduce(model, start_theta=start)
    traj = reproduce(model, start_theta=start, goal_switch=(T // 2, {"theta": new_goal}))
    np.testing.assert_array_equal(traj.theta[: T // 2 + 1], base.theta[: T // 2 + 1])  # same until the switch
    np.testing.assert_array_equal(traj.goal[T // 2], new_goal)
    assert abs(traj.theta[-1, 0] - new_goal[0]) < 1e-3 * abs(new_goal[0] - start[0])
    assert abs(base.theta[-1, 0] - model.end[0]) < 1e-3


@pytest.mark.parametrize("mode", MODES)
def test_perturbation_mid_movement_is_recovered(model_paper1d: dsmod.Model, mode: str) -> None:
    model = model_paper1d
    T = model.n_steps
    k = T // 2
    traj = reproduce(model, modulation=mode, perturb=(k, [0.25]))
    free = reproduce(model, modulation=mode)
    assert traj.theta[k, 0] - free.theta[k, 0] == pytest.approx(0.25, abs=1e-12)
    assert np.max(np.abs(traj.theta[k + 1 : k + 20] - free.theta[k + 1 : k + 20])) > 0.1
    assert traj.final_error < 1e-3


@pytest.mark.parametrize("mode", MODES)
def test_hoap2_reach_new_goal_x(model_hoap2: dsmod.Model, mode: str) -> None:
    model = model_hoap2
    goal = model.end[:3] + [0.02, -0.02, 0.01]
    traj = reproduce(model, goal_x=goal, modulation=mode)
    assert traj.final_error < 1e-3, traj.final_error  # metres; the IK's μ term leaves ≈0.3 mm here
    c = dsmod.Controller(model)
    c.set_goal(x=goal)
    assert traj.final_error <= c.ik_residual * 1.01 + 1e-6  # no worse than the joint goal's own residual
    # the joint goal is only nearly consistent with the task goal: Eq. 21 settles between the two
    np.testing.assert_allclose(traj.theta[-1], c.g2[3:], atol=1e-2)


def test_hoap2_task_goal_with_consistent_joint_goal_is_reached_exactly(model_hoap2: dsmod.Model) -> None:
    th_goal = model_hoap2.end[3:] + [0.05, -0.1, 0.05, 0.05, 0.1]
    traj = reproduce(model_hoap2, start_theta=model_hoap2.start[3:] + 0.05, goal_theta=th_goal)
    assert traj.final_error < 1e-5
    np.testing.assert_allclose(traj.theta[-1], th_goal, atol=1e-5)


def test_joint_and_velocity_limits_never_exceeded(model_hoap2: dsmod.Model) -> None:
    """A joint goal beyond the limits and a large modulation: both clamps are active, never exceeded."""
    robot = model_hoap2.robot
    lo, hi = robot.lower + robot.limit_margin, robot.upper - robot.limit_margin
    vstep = robot.vmax * model_hoap2.tick
    goal = np.array([2.0, -2.0, 1.8, 1.7, -2.3])  # every joint beyond a limit
    traj = reproduce(
        model_hoap2,
        goal_theta=goal,
        gamma0=30.0,
        n_ticks=3 * model_hoap2.n_steps,
        perturb=(40, [0.3, -0.3, 0.3, 0.3, 0.3]),
    )
    cmd = np.delete(traj.theta[1:], 40 - 1, axis=0)  # commands; row 40 is the perturbed measurement
    assert np.all(cmd >= lo) and np.all(cmd <= hi)
    # θ̇* = θ_cmd − θ*: within vmax·tick (to round-off) whenever the measurement is within the limits; the
    # push at tick 40 can throw the measurement beyond them, and the command then returns inside at once
    valid = np.all((traj.theta[:-1] >= lo) & (traj.theta[:-1] <= hi), axis=1)
    assert valid.sum() > 0.9 * valid.size
    assert np.all(np.abs(traj.dtheta[valid]) <= vstep * (1 + 1e-12))
    assert np.any(np.isclose(cmd, lo, atol=1e-12) | np.isclose(cmd, hi, atol=1e-12))  # joint clamp active
    assert np.any(np.isclose(np.abs(traj.dtheta), vstep, rtol=1e-12))  # velocity clamp active
    at_limit = np.isclose(traj.theta[1:], lo, atol=1e-12) | np.isclose(traj.theta[1:], hi, atol=1e-12)
    held = at_limit & (traj.theta[:-1] == traj.theta[1:])
    assert np.any(held) and np.all(traj.dtheta[held] == 0.0)  # no velocity into a limit that holds


def test_stop_rule_settles_at_the_goal(model_paper1d: dsmod.Model) -> None:
    """n_ticks=None: past T, the last velocity is below the threshold, and a velocity crossing zero on its
    way back (acceleration mode: the integrated path ends a little off ξ̄_T) is not taken for rest."""
    T = model_paper1d.n_steps
    for mode in MODES:
        traj = reproduce(model_paper1d, modulation=mode)
        assert T < traj.n_ticks < 20 * T
        assert np.max(np.abs(traj.dtheta[-1])) < SETTLE_DTHETA
        assert traj.final_error < 1e-5
    assert abs(generalised_path(model_paper1d)[-1, 0] - model_paper1d.end[0]) > 1e-4  # the case exists here


# ---- file, plot, CLI, engine hook -----------------------------------------------------------------------
def test_trajectory_csv_round_trip(model_hoap2: dsmod.Model, tmp_path) -> None:
    traj = reproduce(model_hoap2, n_ticks=30, gamma0=1.0)
    path = tmp_path / "traj.csv"
    traj.save(path)
    header = path.read_text().splitlines()[0].split(",")
    assert header == traj.columns()
    assert header[:2] == ["tick", "theta0"] and "gamma" in header and "x2" in header
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (31, len(header))
    col = {name: i for i, name in enumerate(header)}
    np.testing.assert_array_equal(data[:, col["tick"]], np.arange(31))
    np.testing.assert_array_equal(data[:, col["theta0"] : col["theta0"] + 5], traj.theta)
    np.testing.assert_array_equal(data[:-1, col["gamma"]], traj.gamma)
    np.testing.assert_array_equal(data[:-1, col["dtheta0"] : col["dtheta0"] + 5], traj.dtheta)
    assert np.all(np.isnan(data[-1, col["dtheta0"] :]))


def test_plot_writes_png(model_shape_s: dsmod.Model, tmp_path) -> None:
    traj = reproduce(model_shape_s, start_theta=model_shape_s.start + [0.2, 0.0], n_ticks=50)
    out = tmp_path / "traj.png"
    traj.plot(out, reference=generalised_path(model_shape_s))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def _cli(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="dsmod")
    reproduce_cli.add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_cli_reproduce(model_paper1d: dsmod.Model, tmp_path, capsys) -> None:
    mfile, out = tmp_path / "m.npz", tmp_path / "t.csv"
    model_paper1d.save(mfile)
    T = model_paper1d.n_steps
    args = _cli(
        [
            "reproduce",
            str(mfile),
            "--start-theta",
            "-0.3",
            "--switch",
            f"{T // 2}:theta=1.4",
            "--perturb",
            "20:0.1",
            "--modulation",
            "acceleration",
            "-o",
            str(out),
            "--plot",
            str(tmp_path / "t.png"),
        ]
    )
    assert args.func(args) == 0
    line = capsys.readouterr().out.strip()
    assert line.count("\n") == 0 and "ticks" in line and "final error" in line and "max |dtheta|" in line
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    ref = reproduce(
        model_paper1d,
        start_theta=[-0.3],
        modulation="acceleration",
        perturb=(20, [0.1]),
        goal_switch=(T // 2, {"theta": [1.4]}),
    )
    np.testing.assert_array_equal(data[:, 1], ref.theta[:, 0])
    assert (tmp_path / "t.png").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["--start-theta", "a,b"],
        ["--perturb", "x:0.1"],
        ["--switch", "10:q=1"],
        ["--start-theta", "0.1,0.2"],  # wrong joint count
        ["--goal-x", "0.1,0.2,0.3"],  # task goal for a joint-only model
        ["--engine", "nope"],
    ],
)
def test_cli_bad_input_is_one_line_value_error(model_paper1d: dsmod.Model, tmp_path, argv: list[str]) -> None:
    mfile = tmp_path / "m.npz"
    model_paper1d.save(mfile)
    args = _cli(["reproduce", str(mfile), "-o", str(tmp_path / "t.csv"), *argv])
    with pytest.raises(ValueError) as ei:
        args.func(args)
    assert "\n" not in str(ei.value) and str(ei.value)


def test_missing_model_file_is_value_error(tmp_path) -> None:
    args = _cli(["reproduce", str(tmp_path / "none.npz"), "-o", str(tmp_path / "t.csv")])
    with pytest.raises(ValueError):
        args.func(args)


def test_engine_hook(model_hoap2: dsmod.Model) -> None:
    calls = []

    def factory(model, robot=None, gamma0=2.0, modulation=None):
        calls.append((gamma0, modulation))
        return dsmod.Controller(model, robot=robot, gamma0=gamma0, modulation=modulation)

    register_engine("test-twin", factory)
    a = reproduce(model_hoap2, engine="test-twin", gamma0=1.5, n_ticks=40)
    b = reproduce(model_hoap2, gamma0=1.5, n_ticks=40)
    c = reproduce(model_hoap2, controller_factory=factory, gamma0=1.5, n_ticks=40)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(c.theta, b.theta)
    assert calls == [(1.5, None), (1.5, None)] and a.engine == "test-twin"
    with pytest.raises(ValueError):
        reproduce(model_hoap2, engine="no-such-engine")
