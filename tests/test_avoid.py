"""The avoidance stage inside the reference controller and the offline reproduction (docs/numerics.md §8):
the configuration against the C header it mirrors, set_obstacles' refusals, a goal inside an obstacle, the
tick unchanged bit for bit with far obstacles (or avoidance off), the stage's θ̇* as the minimiser of its
weighted least-squares problem, and the Hoap2 bucket scene: a start whose unmodulated path cuts the bucket
body keeps every control point outside the inflated body with avoidance on and still reaches the handle,
through a push and a target switch, with the step bound and the joint limits on every command."""

from __future__ import annotations

import dataclasses
import math
import re
import warnings

import dsmod
import numpy as np
import pytest
from dsmod import load_demos
from dsmod.apps.experiment import start_postures
from dsmod.core.controller import Controller, ControllerConfig, ControllerError
from dsmod.core.obstacles import (
    DEFAULT_AVOID_MARGIN,
    FLAG_GRASP_TARGET,
    Obstacle,
    ObstacleGoalWarning,
    control_points,
    distance,
    modulate_point,
)
from dsmod.core.reproduce import reproduce
from dsmod.core.status import Status
from dsmod.core.train import train
from repo import REPO

HEADERS = REPO / "firmware" / "include" / "dsm"


# ---- the configuration mirrors dsm_controller_config -----------------------------------------------------
def test_config_fields_mirror_the_c_struct() -> None:
    text = (HEADERS / "dsm_controller.h").read_text()
    body = re.search(r"typedef struct dsm_controller_config \{(.*?)\} dsm_controller_config;", text, re.S)
    assert body is not None
    names = []
    for decl in re.sub(r"/\*.*?\*/", "", body.group(1), flags=re.S).split(";"):
        decl = decl.strip()
        if decl:
            names += [v.strip() for v in re.sub(r"^\w+\s+", "", decl).split(",")]
    assert [f.name for f in dataclasses.fields(ControllerConfig)] == names


def test_config_defaults_are_the_c_defaults() -> None:
    text = (HEADERS / "dsm_obstacle.h").read_text()

    def c(name: str) -> float:
        m = re.search(rf"#define {name}\s+(?:DSM_R\()?([-+0-9.eE]+)\)?", text)
        assert m is not None, name
        return float(m.group(1))

    cfg = ControllerConfig()
    assert cfg.avoid == bool(c("DSM_AVOID_ON"))
    assert cfg.avoid_links == c("DSM_AVOID_LINKS")
    assert cfg.avoid_margin == c("DSM_AVOID_MARGIN")
    assert cfg.avoid_influence == c("DSM_AVOID_INFLUENCE")
    assert cfg.avoid_gain == c("DSM_AVOID_GAIN")
    assert cfg.hand_radius == c("DSM_AVOID_HAND_RADIUS")
    assert cfg.link_radius == c("DSM_AVOID_LINK_RADIUS")
    assert cfg.approach_radius == c("DSM_APPROACH_RADIUS")
    assert cfg.approach_angle == c("DSM_APPROACH_ANGLE")
    assert len(control_points(dsmod.load_robot("hoap2"), dsmod.load_robot("hoap2").rest)) == 2 * c(
        "DSM_AVOID_POINTS_PER_LINK")


def test_config_and_keywords(model_hoap2: dsmod.Model) -> None:
    a = Controller(model_hoap2, gamma0=1.5, clock="phase")
    b = Controller(model_hoap2, config=ControllerConfig(gamma0=1.5, clock="phase"))
    assert a.config == b.config and a.config.modulation == model_hoap2.modulation
    assert Controller(model_hoap2, gamma0=1.5, config=ControllerConfig(gamma0=1.5)).gamma0 == 1.5
    with pytest.raises(ControllerError, match="gamma0"):
        Controller(model_hoap2, gamma0=1.5, config=ControllerConfig(gamma0=3.0))
    bad = [dict(avoid_links=17), dict(avoid_links=-1), dict(avoid_influence=0.0), dict(avoid_gain=0.0),
           dict(avoid_gain=2e9), dict(avoid_margin=-0.001), dict(hand_radius=math.nan), dict(link_radius=11.0),
           dict(avoid_influence=math.inf), dict(avoid=1), dict(approach_radius=-0.01), dict(approach_angle=0.0),
           dict(approach_angle=1.4), dict(approach_radius=math.nan)]
    for kw in bad:
        with pytest.raises(ControllerError) as exc:
            Controller(model_hoap2, config=ControllerConfig(**kw))  # type: ignore[arg-type]
        assert exc.value.status == Status.DSM_E_ARG, kw
    assert len(Controller(model_hoap2, config=ControllerConfig(avoid_links=0)).control_points) == 0


# ---- set_obstacles -----------------------------------------------------------------------------------------
def test_set_obstacles_refuses_bad_lists(model_hoap2: dsmod.Model, model_paper1d: dsmod.Model) -> None:
    c = Controller(model_hoap2)
    good = [Obstacle.sphere((0.3, 0.0, 0.0), 0.05)]
    c.set_obstacles(good)
    for bad, status in (([Obstacle.sphere((0.0, 0.0, math.nan), 0.05)], Status.DSM_E_NONFINITE),
                        ([Obstacle.sphere((0.0, 0.0, 0.0), 0.0)], Status.DSM_E_ARG),
                        (good * 9, Status.DSM_E_ARG)):
        with pytest.raises(ControllerError) as exc:
            c.set_obstacles(good + bad)
        assert exc.value.status == status
        assert c.obstacles == tuple(good)  # refused as a whole: nothing changed
    c.set_obstacles([])
    assert c.obstacles == ()
    j = Controller(model_paper1d)
    with pytest.raises(ControllerError) as exc:
        j.set_obstacles(good)
    assert exc.value.status == Status.DSM_E_ARG


def test_goal_inside_an_obstacle_is_applied_and_warned(model_hoap2: dsmod.Model) -> None:
    c = Controller(model_hoap2)
    g = model_hoap2.end[:3] + [0.0, 0.0, 0.01]
    c.set_obstacles([Obstacle.sphere(tuple(g + [0.0, 0.0, 0.012]), 0.005),  # hand 7 mm from it, within 10 mm + margin
                     Obstacle.sphere(tuple(g), 0.02, flags=FLAG_GRASP_TARGET)])
    with pytest.warns(ObstacleGoalWarning, match="inside an inflated obstacle"):
        c.set_goal(x=g)
    assert np.array_equal(c.g2[:3], g) and c.goal_obstacles == (0,)
    above = 0.016 + DEFAULT_AVOID_MARGIN + 0.001  # the sphere 1 mm outside the hand's inflated reach
    c.set_obstacles([Obstacle.sphere(tuple(g + [0.0, 0.0, above]), 0.005),
                     Obstacle.sphere(tuple(g), 0.02, flags=FLAG_GRASP_TARGET)])  # the grasp target: excepted
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c.set_goal(x=g)
    assert c.goal_obstacles == ()


# ---- the tick ----------------------------------------------------------------------------------------------
def _arrays(tr: dsmod.Trajectory) -> dict[str, np.ndarray]:
    return {k: getattr(tr, k) for k in ("theta", "x", "dtheta", "gamma", "goal", "e", "W", "mean", "xi_dot_d",
                                        "phase")}


@pytest.mark.parametrize("modulation", ["velocity", "acceleration"])
def test_far_obstacles_and_avoidance_off_change_no_bit(model_hoap2: dsmod.Model, modulation: str) -> None:
    warnings.simplefilter("ignore", ObstacleGoalWarning)  # acceleration mode: the path's midpoint is by the goal
    goal = model_hoap2.end[:3] + [0.02, -0.02, 0.01]
    start = model_hoap2.start[3:] + 0.1
    ref = reproduce(model_hoap2, start_theta=start, goal_x=goal, modulation=modulation, n_ticks=300)
    far = [Obstacle.sphere((0.5, 0.5, 0.5), 0.1), Obstacle.box((-0.3, -0.3, 0.0), (0.05, 0.05, 0.05), 0.3)]
    tr = reproduce(model_hoap2, start_theta=start, goal_x=goal, modulation=modulation, n_ticks=300, obstacles=far)
    for k, v in _arrays(ref).items():
        assert np.array_equal(v, _arrays(tr)[k]), k
    assert np.all(tr.avoid_active == 0) and np.all(tr.min_clearance > 0.05)
    # an obstacle right on the path, avoidance off: the same commands, the clearance measured
    mid = ref.x[150]
    near = [Obstacle.sphere(tuple(mid + [0.0, 0.0, -0.02]), 0.01)]
    off = reproduce(model_hoap2, start_theta=start, goal_x=goal, modulation=modulation, n_ticks=300, obstacles=near,
                    avoid=False)
    for k, v in _arrays(ref).items():
        assert np.array_equal(v, _arrays(off)[k]), k
    assert np.all(off.avoid_active == 0) and off.clearance < 0.0
    on = reproduce(model_hoap2, start_theta=start, goal_x=goal, modulation=modulation, n_ticks=300, obstacles=near)
    assert np.any(on.avoid_active > 0) and on.clearance > off.clearance
    assert "1 obstacle (avoidance on, min clearance" in repr(on)


def test_tick_solves_the_weighted_least_squares_problem(model_hoap2: dsmod.Model) -> None:
    """θ̇* of a tick with active points minimises (θ̇ − θ̇⁰)ᵀA(θ̇ − θ̇⁰) + κ Σ ‖J_c θ̇ − ũ_c‖²: checked by scipy's
    lstsq of the stacked system built from the tick's record (W, J, ξ̇^d) and the points recomputed here."""
    c = Controller(model_hoap2)
    c.set_goal(x=model_hoap2.end[:3] + [0.02, 0.0, 0.0])
    th = model_hoap2.start[3:].copy()
    for _ in range(120):
        th, _ = c.step(th)
    hand = control_points(model_hoap2.robot, th).p[5]
    c.set_obstacles([Obstacle.sphere(tuple(hand + [0.0, 0.0, -0.03]), 0.01),
                     Obstacle.box(tuple(hand + [0.03, 0.0, 0.0]), (0.005, 0.02, 0.02))])
    checked = 0
    for _ in range(40):
        th, _ = c.step(th)
        rec = c.last
        assert rec is not None and rec.avoid is not None
        wx, wt, J = rec.W_x, rec.W_theta, rec.J
        A = np.diag(wt) + J.T @ np.diag(wx) @ J
        b = wt * rec.xi_dot_d[3:] + J.T @ (wx * rec.xi_dot_d[:3])
        th0 = np.linalg.solve(A, b)
        assert np.allclose(rec.dtheta_eq21, th0, rtol=1e-10, atol=1e-15)
        cp = control_points(model_hoap2.robot, rec.theta)
        mods = [modulate_point(cp.p[i], cp.J[i] @ rec.dtheta_eq21, c.obstacles, 0.01, bool(cp.hand[i]),
                               goal=c.g2[:3])  # the hand's goal (link points ignore it)
                for i in range(len(cp))]
        act = [i for i, m in enumerate(mods) if m.active]
        assert rec.avoid_active == len(act)
        assert rec.min_clearance == pytest.approx(min(m.min_delta for m in mods), abs=1e-15)
        if not act:
            assert np.array_equal(rec.dtheta_raw, rec.dtheta_eq21)
            continue
        checked += 1
        L = np.linalg.cholesky(A)
        rows = [L.T] + [math.sqrt(1e3) * cp.J[i] for i in act]
        rhs = [L.T @ th0] + [math.sqrt(1e3) * mods[i].u_mod for i in act]
        ref, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
        assert np.allclose(rec.dtheta_raw, ref, rtol=1e-8, atol=1e-14)
    assert checked >= 10


# ---- the Hoap2 bucket scene --------------------------------------------------------------------------------
HANDLE = (0.10, 0.12, -0.03)


def bucket(h: tuple[float, float, float]) -> list[Obstacle]:
    """The scene's bucket: body = cylinder(base (hx, hy, hz − 0.015 − 0.06), r 0.04, H 0.06), the bar a capsule
    along y through h, length 0.05, radius 0.004, the grasp target."""
    body = Obstacle.cylinder((h[0], h[1], h[2] - 0.015 - 0.06), 0.04, 0.06, name="body")
    bar = Obstacle.capsule((h[0], h[1] - 0.025, h[2]), (h[0], h[1] + 0.025, h[2]), 0.004, flags=FLAG_GRASP_TARGET,
                           name="bar")
    return [body, bar]


@pytest.fixture(scope="module")
def bucket_model() -> dsmod.Model:
    return train(load_demos(REPO / "data" / "bucket" / "demos.lcmlog", robot="hoap2"), n_components=6, robot="hoap2")


@pytest.fixture(scope="module")
def cutting_start(bucket_model: dsmod.Model) -> np.ndarray:
    """Start 11 of the bucket experiment's seed-11 draws (docs/experiment.md: rest + uniform offsets): every
    control point ≥ 8 cm clear of the inflated body, and the unmodulated path's hand cuts 5 mm into the
    bucket's wall on its way to the handle."""
    return start_postures(30, bucket_model.robot, bucket_model.start[3:], seed=11)[11]


def clearances(tr: dsmod.Trajectory, obs: list[Obstacle], robot: dsmod.Robot,
               margin: float = DEFAULT_AVOID_MARGIN) -> np.ndarray:
    """(N + 1, points, obstacles): δ = d − r − margin of every control point at every state, the hand's δ to
    a grasp target +inf (it closes on it)."""
    out = np.empty((tr.theta.shape[0], 6, len(obs)))
    for k, th in enumerate(tr.theta):
        cp = control_points(robot, th)
        for i, p in enumerate(cp.p):
            for j, ob in enumerate(obs):
                out[k, i, j] = math.inf if cp.hand[i] and ob.grasp_target else distance(ob, p) - 0.01 - margin
    return out


def safe_commands(tr: dsmod.Trajectory, robot: dsmod.Robot) -> None:
    """The step bound and the joint limits with margin on every command (θ_cmd = θ* + θ̇*)."""
    vstep = robot.vmax * tr.tick
    assert np.all(np.abs(tr.dtheta) <= vstep + 1e-15)
    cmd = tr.theta[:-1] + tr.dtheta
    assert np.all(cmd >= robot.lower + robot.limit_margin - 1e-15)
    assert np.all(cmd <= robot.upper - robot.limit_margin + 1e-15)


def test_bucket_unmodulated_path_cuts_the_body(bucket_model: dsmod.Model, cutting_start: np.ndarray) -> None:
    obs = bucket(HANDLE)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ObstacleGoalWarning)  # the handle lies outside the inflated body
        tr = reproduce(bucket_model, start_theta=cutting_start, goal_x=HANDLE, obstacles=obs, avoid=False,
                       n_ticks=400)
    d = clearances(tr, obs, bucket_model.robot, margin=0.0)  # the real spheres, no margin
    assert d[0].min() > 0.08
    assert d[:, :, 0].min() < -0.004  # inside the body
    assert tr.clearance == pytest.approx(d.min() - DEFAULT_AVOID_MARGIN, abs=1e-12)  # the stage's measure


def test_bucket_avoided_and_the_handle_reached(bucket_model: dsmod.Model, cutting_start: np.ndarray) -> None:
    obs = bucket(HANDLE)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ObstacleGoalWarning)  # the handle lies 2 mm above the inflated top
        tr = reproduce(bucket_model, start_theta=cutting_start, goal_x=HANDLE, obstacles=obs, n_ticks=1200)
    d = clearances(tr, obs, bucket_model.robot)
    assert d.min() >= -1e-9  # every control point outside the inflated body, links outside the inflated bar
    assert np.count_nonzero(tr.avoid_active) > 100
    assert tr.final_error < 1e-3  # measured 0.27 mm at 1400 ticks, 1 mm first at tick 758
    safe_commands(tr, bucket_model.robot)


def test_bucket_push_and_target_switch_recovered(bucket_model: dsmod.Model, cutting_start: np.ndarray) -> None:
    """A push of 0.1 rad on the shoulder pitch at 50 % of T, and a target switch (the bucket moved 2 cm in y at
    tick 100, its obstacles with it): both end within 1 mm of their handle, outside the inflated body."""
    T = bucket_model.n_steps
    obs = bucket(HANDLE)
    warnings.simplefilter("ignore", ObstacleGoalWarning)
    push = reproduce(bucket_model, start_theta=cutting_start, goal_x=HANDLE, obstacles=obs, n_ticks=1400,
                     perturb=(T // 2, [0.0, 0.1, 0.0, 0.0, 0.0]))
    d = clearances(push, obs, bucket_model.robot)
    assert d[T // 2 + 1:].min() >= -1e-9 and d[: T // 2 + 1].min() >= -1e-9
    assert push.final_error < 1e-3
    safe_commands(push, bucket_model.robot)
    moved = (HANDLE[0], HANDLE[1] + 0.02, HANDLE[2])
    sw = reproduce(bucket_model, start_theta=cutting_start, goal_x=HANDLE, obstacles=obs, n_ticks=1400,
                   goal_switch=(100, {"x": moved, "obstacles": bucket(moved)}))
    before = clearances(dataclasses.replace(sw, theta=sw.theta[:101]), obs, bucket_model.robot)
    after = clearances(dataclasses.replace(sw, theta=sw.theta[100:]), bucket(moved), bucket_model.robot)
    assert before.min() >= -1e-9 and after.min() >= -1e-9
    assert np.linalg.norm(sw.x[-1] - moved) < 1e-3
    assert sw.final_error < 1e-3
    safe_commands(sw, bucket_model.robot)


# ---- dsmod reproduce --obstacle ----------------------------------------------------------------------------
def test_cli_reproduce_with_obstacles(model_hoap2: dsmod.Model, tmp_path, capsys) -> None:
    from dsmod.cli import main

    model = tmp_path / "m.npz"
    model_hoap2.save(model)
    ref = reproduce(model_hoap2, n_ticks=150)
    centre = ref.x[75] + [0.0, 0.0, -0.02]
    spec = Obstacle.sphere(tuple(centre), 0.01).spec()
    runs = {}
    for avoid in ("on", "off"):
        out = tmp_path / f"{avoid}.csv"
        assert main(["reproduce", str(model), "--ticks", "150", "--obstacle", spec,
                     "--obstacle", "box:1,1,1,0.1,0.1,0.1,0.5:grasp", "--avoid", avoid, "-o", str(out)]) == 0
        text = capsys.readouterr().out
        assert f"2 obstacles (avoidance {avoid}, min clearance" in text
        head = out.read_text().splitlines()[0].split(",")
        assert head[-2:] == ["min_clearance", "avoid_active"]
        runs[avoid] = np.genfromtxt(out, delimiter=",", skip_header=1)
    plain = tmp_path / "plain.csv"
    assert main(["reproduce", str(model), "--ticks", "150", "-o", str(plain)]) == 0
    assert "obstacle" not in capsys.readouterr().out
    base = np.genfromtxt(plain, delimiter=",", skip_header=1)
    assert np.array_equal(runs["off"][:, : base.shape[1]], base, equal_nan=True)  # off: the same numbers
    assert not np.array_equal(runs["on"][:, : base.shape[1]], base, equal_nan=True)
    assert np.nanmin(runs["on"][:, -2]) > np.nanmin(runs["off"][:, -2])
    assert main(["reproduce", str(model), "--obstacle", "sphere:0,0,0", "-o", str(plain)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dsmod: error: ") and "sphere:X,Y,Z,R" in err[0]
