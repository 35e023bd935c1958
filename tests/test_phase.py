"""The phase clock of numerics.md §5: its rate, the unobstructed run equal to the time-anchored one (to the
bit, with the ideal plant), a hold that stops the phase, after which the movement resumes and ends at
the goal, and the standing following error it tolerates (a plant that sags or lags keeps the phase on time,
a hold on it still stops the phase, a push is not taken as lag)."""

from __future__ import annotations

from collections.abc import Callable

import dsmod
import numpy as np
import pytest
from dsmod.core.controller import (
    DEFAULT_RHO_FULL,
    PHASE_MIN_STEP,
    Controller,
    ControllerError,
    phase_lag_update,
    phase_rate,
)
from dsmod.core.reproduce import reproduce

MODES = ("velocity", "acceleration")


# ---- the rate --------------------------------------------------------------------------------------
def test_phase_rate_is_the_clamped_projection() -> None:
    c = np.array([0.0078125, -0.015625, 0.00390625])  # powers of two: the projections are exact
    assert phase_rate(c, c, 0.8) == 1.0  # followed
    assert phase_rate(np.zeros(3), c, 0.8) == 0.0  # held
    assert phase_rate(-c, c, 0.8) == 0.0  # pushed back: never negative
    assert phase_rate(0.4 * c, c, 0.8) == pytest.approx(0.5, abs=1e-15)  # ρ = 0.4 → 0.4 / 0.8
    assert phase_rate(2.0 * c, c, 0.8) == 1.0  # never faster than time
    # a step orthogonal to the command does not count as following
    orth = np.array([0.015625, 0.0078125, 0.0])
    assert float(np.dot(orth, c)) == 0.0 and phase_rate(orth, c, 1.0) == 0.0
    # nothing commanded: the clock runs on time
    tiny = np.full(3, 0.5 * PHASE_MIN_STEP / np.sqrt(3))
    assert phase_rate(np.zeros(3), tiny, 0.8) == 1.0


def test_bad_clock_options_are_refused(model_paper1d: dsmod.Model) -> None:
    with pytest.raises(ControllerError, match="clock"):
        Controller(model_paper1d, clock="wall")
    for rho in (0.0, -0.5, 1.5, float("nan")):
        with pytest.raises(ControllerError, match="rho_full"):
            Controller(model_paper1d, clock="phase", rho_full=rho)


# ---- unobstructed: the time-anchored trajectory -----------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_unobstructed_phase_run_is_the_time_anchored_run(mode: str, model_hoap2: dsmod.Model) -> None:
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    a = reproduce(model_hoap2, goal_x=gx, modulation=mode, clock="time")
    b = reproduce(model_hoap2, goal_x=gx, modulation=mode, clock="phase")
    assert b.clock == "phase" and a.clock == "time"
    assert a.n_ticks == b.n_ticks
    np.testing.assert_array_equal(a.theta, b.theta)  # Δs = 1 exactly: the same arithmetic
    np.testing.assert_array_equal(a.dtheta, b.dtheta)
    np.testing.assert_array_equal(b.phase, np.arange(b.n_ticks, dtype=float))
    np.testing.assert_array_equal(a.phase, np.arange(a.n_ticks, dtype=float))


# ---- held: the phase waits --------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_held_phase_waits_then_the_run_resumes_and_reaches_the_goal(mode: str, model_hoap2: dsmod.Model) -> None:
    T = model_hoap2.n_steps
    h0, count = int(0.3 * T), int(round(0.6 / model_hoap2.tick))
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    free = reproduce(model_hoap2, goal_x=gx, modulation=mode, clock="phase")
    run = {clock: reproduce(model_hoap2, goal_x=gx, modulation=mode, clock=clock, hold=(h0, count))
           for clock in ("time", "phase")}
    held = run["phase"]
    # the plant stood still for count ticks ...
    assert np.all(held.theta[h0 + 1 : h0 + count + 1] == held.theta[h0])
    # ... and the phase stood with it: Δs = 0 on every tick that saw the frozen state after a command
    steps = np.diff(held.phase)
    np.testing.assert_array_equal(steps[:h0], 1.0)
    np.testing.assert_array_equal(held.phase[h0 + 1 : h0 + count + 1], held.phase[h0 + 1])
    assert held.phase[h0 + 1] == h0 + 1
    # the time clock ran on through the hold
    np.testing.assert_array_equal(run["time"].phase, np.arange(run["time"].n_ticks, dtype=float))
    # released, the movement resumes and ends at the goal
    assert np.all(steps[h0 + count + 1 :] >= 0) and np.all(steps <= 1.0)
    assert held.phase[-1] >= T
    for traj in run.values():
        assert traj.final_error < 1e-4, traj.final_error
    # it resumes the demonstrated shape: with the held ticks cut out, the hand path of the phase clock is
    # closer to the unobstructed one than the time-anchored path is (numerics.md §5 gives the numbers)
    dev = {}
    for clock, traj in run.items():
        x = np.delete(traj.x, range(h0 + 1, h0 + count + 1), axis=0)
        nn = min(len(x), len(free.x))
        dev[clock] = float(np.max(np.linalg.norm(x[:nn] - free.x[:nn], axis=1)))
    assert dev["phase"] < 0.6 * dev["time"], dev


def test_held_acceleration_mode_keeps_the_path_velocity(model_hoap2: dsmod.Model) -> None:
    """Acceleration mode, phase clock, the ideal plant held 0.6 s at 30 % of T: the residual e cancels the
    reaching DS's step with the full α (that DS runs every tick), so v^s2 waits with the phase. The oracle is
    the unheld run: at the end of the hold v^s2 is the unheld v^s2 at the same phase (within 2 %), and with
    the held ticks cut out the hand path is the unheld one (within 1 mm). A residual with Δs·α instead misses
    them by 78 % and 29 mm."""
    T = model_hoap2.n_steps
    h0, count = int(0.3 * T), int(round(0.6 / model_hoap2.tick))
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])

    def run(hold: bool) -> tuple[list[float], list[np.ndarray], np.ndarray]:
        c = Controller(model_hoap2, modulation="acceleration", clock="phase")
        c.set_goal(x=gx)
        th = model_hoap2.start[3:].copy()
        phase, v2, x = [], [], []
        for k in range(3 * T):
            cmd, _ = c.step(th)
            assert c.last is not None
            phase.append(c.last.phase)
            v2.append(c.last.v_s2.copy())
            x.append(c.last.x.copy())
            if not (hold and h0 <= k < h0 + count):
                th = cmd
        return phase, v2, np.asarray(x)

    free_phase, free_v2, free_x = run(False)
    phase, v2, x = run(True)
    end = h0 + count  # the last tick that saw the held posture
    assert phase[end] == phase[h0 + 1] == h0 + 1  # the phase stood through the hold
    ref = free_v2[h0 + 1]  # the unheld run at that phase
    assert np.linalg.norm(v2[end] - ref) <= 0.02 * np.linalg.norm(ref)
    cut = np.delete(x, range(h0 + 1, end + 1), axis=0)[: len(free_x) - count]
    assert float(np.max(np.linalg.norm(cut - free_x[: len(cut)], axis=1))) <= 1e-3


def test_phase_lag_update_learns_while_following_keeps_while_held_and_is_bounded() -> None:
    b = np.array([0.0009765625, 0.0, -0.001953125])  # powers of two: exact arithmetic
    f = np.array([0.001953125, 0.0009765625, -0.001953125])
    c = np.array([0.0078125, -0.015625, 0.00390625])
    np.testing.assert_array_equal(phase_lag_update(b, f, 0.0, c), b)  # held: kept to the bit
    np.testing.assert_array_equal(phase_lag_update(b, f, 1.0, c), f)  # following: the last error
    np.testing.assert_array_equal(phase_lag_update(b, f, 0.5, c), 0.5 * (b + f))
    # a following error of many steps (a push): b moves by one commanded step, towards it
    big = np.array([0.25, -0.125, 0.0])
    got = phase_lag_update(b, big, 1.0, c)
    assert np.linalg.norm(got - b) == pytest.approx(np.linalg.norm(c), rel=1e-15)
    u, v = got - b, big - b
    assert float(np.dot(u, v)) == pytest.approx(np.linalg.norm(u) * np.linalg.norm(v), rel=1e-12)


# ---- a plant with a standing following error: the rate the equations give, the phase on time ------------
#: the standing error of hoap2_sim's PD servo (--servo-gravity off --servo-ki 0) over the bucket reach,
#: rad: θ_cmd,k−1 − θ*_k measured at its default handle (numerics.md §5)
SAG = np.array([3.4e-3, -0.56e-3, 0.28e-3, 0.0, -0.4e-3])
Plant = Callable[[int, np.ndarray, np.ndarray], np.ndarray]


def _run(c: Controller, start: np.ndarray, plant: Plant, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ticks of ``c`` against ``plant(k, θ_cmd,k, θ*_k) → θ*_k+1``: phases s_k, Δs_k and the measured θ*_k."""
    th = start.copy()
    ph, ds, ths = [], [], []
    for k in range(n):
        cmd, _ = c.step(th)
        assert c.last is not None
        ph.append(c.last.phase)
        ds.append(c.last.dphase)
        ths.append(th.copy())
        th = plant(k, cmd, th)
    return np.array(ph), np.array(ds), np.array(ths)


def _rates(ths: np.ndarray, cmds: np.ndarray, rho_full: float, tolerate: bool) -> np.ndarray:
    """Δs_k evaluated from the recorded states and commands by the equations of numerics.md §5 written out
    here, with the standing error learned (``tolerate``) or not (the rate of before: b = 0)."""
    out = [1.0]
    b = np.zeros(ths.shape[1])
    for k in range(1, len(ths)):
        c = cmds[k - 1] - ths[k - 1]
        a = ths[k] - ths[k - 1]
        ch = c - b
        cc = float(ch @ ch)
        ds = 1.0 if cc <= PHASE_MIN_STEP**2 else min(max(float(a @ ch) / cc / rho_full, 0.0), 1.0)
        out.append(ds)
        if tolerate:
            db = ds * ((c - a) - b)
            nb, nc = float(db @ db), float(c @ c)
            b = b + (db * np.sqrt(nc / nb) if nb > nc else db)
    return np.array(out)


@pytest.mark.parametrize("mode", MODES)
def test_a_sagging_plant_keeps_the_phase_on_time(mode: str, model_hoap2: dsmod.Model) -> None:
    """A plant that stands SAG short of every command (θ*_k+1 = θ_cmd,k − SAG), unobstructed: the phase runs on
    time — only the first tick, before the error is learned, may run below full rate (k − s < 1 through
    the whole run). The rate of before, evaluated on the same states, falls to 0.2–0.4 during the movement
    and stalls at rest (the servo's hold of the arm looks like a held arm): 11–33 ticks behind by T."""
    T = model_hoap2.n_steps
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    c = Controller(model_hoap2, modulation=mode, clock="phase")
    c.set_goal(x=gx)
    cmds: list[np.ndarray] = []

    def plant(k: int, cmd: np.ndarray, th: np.ndarray) -> np.ndarray:
        cmds.append(cmd.copy())
        return cmd - SAG

    ph, ds, ths = _run(c, model_hoap2.start[3:], plant, 2 * T)
    k = np.arange(len(ph))
    assert np.all(k - ph < 1.0), float(np.max(k - ph))
    np.testing.assert_array_equal(ds[2:], 1.0)
    np.testing.assert_allclose(ds, _rates(ths, np.array(cmds), DEFAULT_RHO_FULL, True), rtol=0, atol=1e-12)
    before = _rates(ths, np.array(cmds), DEFAULT_RHO_FULL, False)
    assert float(np.min(before[1:T])) < 0.5 and float(T - np.sum(before[:T])) > 10.0


@pytest.mark.parametrize("mode", MODES)
def test_a_steady_partial_follower_runs_on_time_after_its_first_ticks(mode: str, model_hoap2: dsmod.Model) -> None:
    """A plant that makes half of every commanded step (a servo without velocity feed-forward): the first
    tick slows the phase by the projection (Δs = 0.5 / ρ_full, the lag not yet learned), the following ones
    learn the lag and run at full rate within 3 ticks; the rate of before trails by 86 ticks at T."""
    T = model_hoap2.n_steps
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    c = Controller(model_hoap2, modulation=mode, clock="phase")
    c.set_goal(x=gx)
    ph, ds, _ = _run(c, model_hoap2.start[3:], lambda k, cmd, th: th + 0.5 * (cmd - th), 2 * T)
    assert ds[1] == pytest.approx(0.5 / DEFAULT_RHO_FULL, rel=1e-12)
    np.testing.assert_array_equal(ds[4:], 1.0)
    assert T - ph[T] < 1.0


@pytest.mark.parametrize("mode", MODES)
def test_a_hold_on_a_sagging_plant_stops_the_phase_for_the_held_ticks(mode: str, model_hoap2: dsmod.Model) -> None:
    """The sagging plant held 0.6 s at 30 % of T: the learned error is kept through the hold (to the bit), the
    phase stands for exactly the held ticks, and after the release it runs at full rate again."""
    T = model_hoap2.n_steps
    h0, count = int(0.3 * T), int(round(0.6 / model_hoap2.tick))
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    c = Controller(model_hoap2, modulation=mode, clock="phase")
    c.set_goal(x=gx)
    lags: list[np.ndarray] = []

    def plant(k: int, cmd: np.ndarray, th: np.ndarray) -> np.ndarray:
        lags.append(np.asarray(c.state()["phase_lag"]).copy())
        return th if h0 <= k < h0 + count else cmd - SAG

    ph, ds, _ = _run(c, model_hoap2.start[3:], plant, 2 * T)
    np.testing.assert_array_equal(ds[h0 + 1 : h0 + count + 1], 0.0)  # every tick that saw the held posture
    assert ph[h0 + count + 1] == ph[h0 + 1]
    for j in range(h0 + 1, h0 + count + 1):
        np.testing.assert_array_equal(lags[j], lags[h0])
    assert np.linalg.norm(lags[h0] - SAG) < 1e-12  # the sag it had learned
    np.testing.assert_array_equal(ds[h0 + count + 4 :], 1.0)
    k = np.arange(len(ph))
    assert count <= (k - ph)[-1] < count + 1.5


@pytest.mark.parametrize("mode", MODES)
def test_a_push_is_not_taken_as_lag(mode: str, model_hoap2: dsmod.Model) -> None:
    """The ideal plant pushed 0.1 rad (20 commanded steps) along its motion at 50 % of T: the learned error
    moves by one commanded step only, so the phase is back at full rate within 4 ticks and loses less than a
    tick (measured 0.48, 2 ticks below full rate); learned whole, without the bound, the push would cost 7–8
    ticks over 10–12 slowed ticks."""
    T = model_hoap2.n_steps
    kp = T // 2
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    c = Controller(model_hoap2, modulation=mode, clock="phase")
    c.set_goal(x=gx)

    def plant(k: int, cmd: np.ndarray, th: np.ndarray) -> np.ndarray:
        if k + 1 != kp:
            return cmd
        step = cmd - th
        return cmd + 0.1 * step / np.linalg.norm(step)

    ph, ds, _ = _run(c, model_hoap2.start[3:], plant, 2 * T)
    np.testing.assert_array_equal(ds[:kp + 1], 1.0)  # ideal plant, and a push along the path is no slowdown
    np.testing.assert_array_equal(ds[kp + 4 :], 1.0)
    assert 0.0 < T - ph[T] < 1.0


def test_reset_restarts_the_phase(model_paper1d: dsmod.Model) -> None:
    c = Controller(model_paper1d, clock="phase")
    th = model_paper1d.start.copy()
    for _ in range(5):
        c.step(th)  # held at the start
    assert 1.0 <= c.phase < 5.0
    c.reset()
    assert c.phase == 0.0
    c.step(th)
    assert c.last is not None and c.last.dphase == 1.0 and c.phase == 1.0


# ---- the C runtime: parity with the reference, the v1 blob ------------------------------------------
@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("hold", [None, (69, 60), [(30, 10), (120, 40)]])
def test_c_phase_clock_matches_the_reference(model_hoap2: dsmod.Model, real: str, mode: str, hold) -> None:
    from dsmod.cruntime import reproduce_c
    from firmware_util import F32_REL, runtime

    runtime(real)
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    kw = dict(goal_x=gx, modulation=mode, clock="phase", hold=hold, n_ticks=3 * model_hoap2.n_steps)
    ref = reproduce(model_hoap2, **kw)
    got = reproduce_c(model_hoap2, real=real, **kw)
    assert got.clock == "phase"
    span = float(np.max(np.ptp(ref.theta, axis=0)))
    err = float(np.max(np.abs(got.theta - ref.theta)))
    if hold is not None:
        assert np.min(np.diff(ref.phase)) == 0.0  # the scenario does stop the phase
    if real == "f64":
        assert err <= 1e-9, err
        assert float(np.max(np.abs(got.phase - ref.phase))) <= 1e-9
        assert float(np.max(np.abs(got.gamma - ref.gamma))) <= 1e-9
    else:
        assert err <= F32_REL * span, (err, span)
        assert float(np.max(np.abs(got.phase - ref.phase))) <= 1e-3 * model_hoap2.n_steps
    if hold is None:  # the C phase run is the C time-anchored run to the bit
        tim = reproduce_c(model_hoap2, real=real, **{**kw, "clock": "time"})
        np.testing.assert_array_equal(tim.theta, got.theta)
        np.testing.assert_array_equal(got.phase, np.arange(got.n_ticks, dtype=float))


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mode", MODES)
def test_c_phase_clock_tolerates_the_same_lag(model_hoap2: dsmod.Model, real: str, mode: str) -> None:
    """Python and C on the sagging plant with a hold and a push (every branch of the learned error: learned,
    kept, bounded): the same phase, Δs and commands (f64 1e-9; f32 within its precision)."""
    from dsmod.core.export import to_blob
    from dsmod.cruntime import CController
    from firmware_util import F32_REL, runtime

    runtime(real)
    T = model_hoap2.n_steps
    h0, count, kp = int(0.3 * T), 40, int(0.6 * T)
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])

    def plant(k: int, cmd: np.ndarray, th: np.ndarray) -> np.ndarray:
        if h0 <= k < h0 + count:
            return th
        nxt = cmd - SAG
        if k + 1 == kp:
            step = cmd - th
            nxt = nxt + 0.1 * step / np.linalg.norm(step)
        return nxt

    ref = Controller(model_hoap2, modulation=mode, clock="phase")
    ref.set_goal(x=gx)
    got = CController(to_blob(model_hoap2, real=real, clock="phase"), real=real, modulation=mode)
    got.set_goal(x=gx)
    p_ref, d_ref, t_ref = _run(ref, model_hoap2.start[3:], plant, 2 * T)
    p_got, d_got, t_got = _run(got, model_hoap2.start[3:], plant, 2 * T)  # type: ignore[arg-type]
    span = float(np.max(np.ptp(t_ref, axis=0)))
    if real == "f64":
        assert float(np.max(np.abs(p_got - p_ref))) <= 1e-9
        assert float(np.max(np.abs(d_got - d_ref))) <= 1e-9
        assert float(np.max(np.abs(t_got - t_ref))) <= 1e-9
    else:
        assert float(np.max(np.abs(p_got - p_ref))) <= 1e-3 * T
        assert float(np.max(np.abs(t_got - t_ref))) <= F32_REL * span
    np.testing.assert_array_equal(d_ref[h0 + 1 : h0 + count + 1], 0.0)
    np.testing.assert_array_equal(d_got[h0 + 1 : h0 + count + 1], 0.0)


def test_a_version_1_blob_loads_and_means_the_time_clock(model_hoap2: dsmod.Model) -> None:
    from dsmod.core.export import RHO_FULL_SCALE, parse_blob, to_blob
    from dsmod.cruntime import CController
    from firmware_util import runtime

    runtime("f64")
    v1 = to_blob(model_hoap2, version=1)
    v2 = to_blob(model_hoap2, clock="phase", rho_full=0.7)
    assert v1[4] == 1 and v2[4] == 2 and len(v1) == len(v2)
    b1, b2 = parse_blob(v1), parse_blob(v2)
    assert (b1.clock, b2.clock) == ("time", "phase") and b2.rho_full == 0.7
    assert b1.rho_full == DEFAULT_RHO_FULL
    c1, c2 = CController(v1), CController(v2)
    assert (c1.clock, c2.clock) == ("time", "phase")
    assert float(c2.ptr.cfg.rho_full) == 0.7 and float(c1.ptr.cfg.rho_full) == DEFAULT_RHO_FULL
    # the header mirrors: the C default and scale are the Python ones
    assert int(c1.cmodel.ptr.rho_full * RHO_FULL_SCALE + 0.5) == round(DEFAULT_RHO_FULL * RHO_FULL_SCALE)
    with pytest.raises(ValueError, match="version-1"):
        to_blob(model_hoap2, version=1, clock="phase")
    # a v1 blob with a bit-2 flag, or a v2 blob with ρ_full 0, is refused by both loaders
    import struct

    from dsmod.core.export import HEADER_FIELDS, BlobError, reseal
    from dsmod.cruntime import CModel

    def patched(blob: bytes, field: str, value: int) -> bytes:
        body = bytearray(blob)
        struct.pack_into("<I", body, HEADER_FIELDS[field], value)
        return reseal(body)

    for bad in (patched(v1, "flags", 0x4), patched(v2, "rho_full", 0), patched(v2, "rho_full", RHO_FULL_SCALE + 1),
                patched(v1, "rho_full", 800000), patched(v2, "version", 3)):
        with pytest.raises(BlobError) as exc:
            parse_blob(bad)
        with pytest.raises(ValueError) as cexc:
            CModel(runtime("f64"), bad)
        assert exc.value.code in str(cexc.value), (exc.value.code, str(cexc.value))
