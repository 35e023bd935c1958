"""The phase clock through the LCM loop (lockstep, private network namespace, hoap2_sim's servo): the node's
controller_status phase. Unobstructed, it trails the tick k by at most the bound of numerics.md §5; held
0.6 s at 30 % of T (the simulator's hold), it stops for exactly the held ticks and the run still ends at
the goal; the same on the physics plant with either servo (the PD one sags under gravity). A blob whose
clock is not the one asked for is refused."""

from __future__ import annotations

from pathlib import Path

import dsmod
import numpy as np
import pytest
from dsmod.core.controller import DEFAULT_RHO_FULL
from dsmod.core.export import to_blob
from dsmod.loop.sim import run_sim

#: numerics.md §5: max (k − s) over an unobstructed lockstep run with the default ρ_full, for hoap2_sim's
#: servos with velocity feed-forward (first order, the default, and second order) [ticks].
PHASE_LAG_BOUND = 2.5
HANDLES = [(0.095, 0.110, -0.029), (0.16, 0.12, -0.03)]
RUNNING = 1  # controller_status_t.STATE_RUNNING


def _running(res) -> tuple[np.ndarray, np.ndarray]:
    k, s, st = (np.asarray(res.trace[key]) for key in ("status_tick", "status_phase", "status_state"))
    keep = st == RUNNING
    return k[keep].astype(float), s[keep].astype(float)


@pytest.mark.usefixtures("loop_binaries")
@pytest.mark.parametrize("servo", [(), ("--servo-order", "2")], ids=["servo1", "servo2"])
@pytest.mark.parametrize("handle", HANDLES)
def test_unobstructed_phase_stays_within_the_bound_of_k(model_hoap2: dsmod.Model, handle, servo) -> None:
    res = run_sim(model=model_hoap2, clock="phase", handle=handle, record=True, sim_args=servo, avoid=False)
    assert res.clock == "phase" and res.rho_full == pytest.approx(DEFAULT_RHO_FULL, abs=1e-6)
    k, s = _running(res)
    assert len(k) > res.T and k[-1] > res.T
    lag = k - s
    assert lag.min() >= 0.0  # never ahead of time
    assert lag.max() <= PHASE_LAG_BOUND, lag.max()
    assert res.final_error < 1e-3


@pytest.mark.usefixtures("loop_binaries")
def test_held_phase_stops_during_the_hold_and_the_run_ends_at_the_goal(model_hoap2: dsmod.Model,
                                                                       tmp_path: Path) -> None:
    T, tick = model_hoap2.n_steps, model_hoap2.tick
    h0, count = int(round(0.3 * T)), int(round(0.6 / tick))
    blob = tmp_path / "phase.bin"
    blob.write_bytes(to_blob(model_hoap2, real="f64", clock="phase"))
    res = run_sim(blob, clock="phase", handle=HANDLES[0], record=True, perturb=[f"{h0}:hold@0.6"], avoid=False,
                  min_ticks=h0 + count + 2)
    k, s = _running(res)
    np.testing.assert_array_equal(np.diff(k), 1.0)  # one status per tick: the steps below are per tick
    ds = np.diff(s)
    stopped = k[1:][ds == 0.0]  # the ticks whose status phase did not advance
    # exactly the held ticks, one block right after the hold began; before it the phase ran on time
    np.testing.assert_array_equal(stopped, np.arange(h0 + 1, h0 + count + 1, dtype=float))
    before = k <= h0
    assert np.max(k[before] - s[before]) <= PHASE_LAG_BOUND
    # released, it resumes: it advances again, never by more than a tick, and the movement's phase
    # passes T — count ticks later than the tick counter
    after = k[1:] > h0 + count
    assert np.all(ds[after] > 0.0) and np.all(ds <= 1.0)
    assert s[-1] >= T
    assert k[-1] - s[-1] == pytest.approx(count, abs=PHASE_LAG_BOUND)
    assert res.final_error < 1e-3 and res.outcome == "converged"


#: hoap2_sim --physics mujoco's servos (hoap2_sim/README.md, "Servo"): the default (gravity feed-forward and
#: integral action) and the PD servo alone, which stands 3–4 mrad short of its command under gravity
PHYSICS_SERVOS = {"default": (), "pd": ("--servo-gravity", "off", "--servo-ki", "0")}
#: numerics.md §5: max (k − s) over an unobstructed physics run, either servo (the first tick's Δs only:
#: the standing error is learned from the second on) [ticks]
PHYSICS_LAG_BOUND = 1.0


@pytest.mark.usefixtures("loop_binaries")
@pytest.mark.parametrize("servo", list(PHYSICS_SERVOS))
def test_the_phase_keeps_time_on_the_physical_plant_and_stops_while_held(model_hoap2: dsmod.Model, servo: str,
                                                                        tmp_path: Path) -> None:
    """The MuJoCo plant, whose servos lag and (the PD servo) sag under gravity: unobstructed the phase trails k
    by less than a tick over the whole run (with the rate of before, ρ on the step commanded alone, this run
    trailed 2.7 ticks on the default servo, and 731 on the PD servo, whose hold of the arm at rest looked like
    a held arm: the phase stalled short of T); held 0.6 s at 30 % of T (a weld of every joint), the phase
    stops for the held ticks and the run resumes."""
    T, tick = model_hoap2.n_steps, model_hoap2.tick
    h0, count = int(round(0.3 * T)), int(round(0.6 / tick))
    blob = tmp_path / "phase.bin"
    blob.write_bytes(to_blob(model_hoap2, real="f64", clock="phase"))
    args = PHYSICS_SERVOS[servo]
    free = run_sim(blob, clock="phase", handle=HANDLES[0], record=True, sim_args=args, avoid=False,
                   physics="mujoco")
    k, s = _running(free)
    assert len(k) > T and k[-1] > T
    assert (k - s).min() >= 0.0 and (k - s).max() < PHYSICS_LAG_BOUND, (k - s).max()
    held = run_sim(blob, clock="phase", handle=HANDLES[0], record=True, sim_args=args, avoid=False,
                   physics="mujoco", perturb=[f"{h0}:hold@0.6"], min_ticks=h0 + count + 2)
    k, s = _running(held)
    ds = np.diff(s)
    during = (k[1:] > h0 + 1) & (k[1:] <= h0 + count)  # the weld's first tick may still give a little
    assert np.all(ds[during] <= 0.05), float(np.max(ds[during]))
    assert count - 2 <= float(np.max(k - s)) <= count + PHYSICS_LAG_BOUND + 1
    assert s[-1] >= T


@pytest.mark.usefixtures("node_bin")
def test_a_blob_of_another_clock_is_refused(model_hoap2: dsmod.Model, tmp_path: Path) -> None:
    blob = tmp_path / "time.bin"
    blob.write_bytes(to_blob(model_hoap2, real="f64"))
    with pytest.raises(ValueError, match="time-clock blob, but --clock phase"):
        run_sim(blob, clock="phase", handle=HANDLES[0])
    blob.write_bytes(to_blob(model_hoap2, real="f64", clock="phase", rho_full=0.5))
    with pytest.raises(ValueError, match="rho_full 0.5, but --rho-full 0.8"):
        run_sim(blob, clock="phase", rho_full=0.8, handle=HANDLES[0])
