"""The step bound for every accepted measured posture (docs/numerics.md §5 step 7).

The node accepts joint states up to its ``--state-tolerance`` (0.1 rad) outside the joint limits; the
controller's limit box is the limits shrunk by the margin (0.01 rad). Contract: every command is within
vmax·tick of the posture it answers; it is inside the box whenever the posture is no farther than vmax·tick
outside it, and a joint measured farther outside moves back towards the box by exactly vmax·tick; θ̇* is the
step actually commanded. Checked here, with the contract computed independently, for the Python reference
and the C runtime (cffi, double and float), and the two against each other.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from dsmod.core.controller import Controller
from dsmod.core.export import to_blob
from dsmod.core.model import Model
from firmware_util import runtime
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ENGINES = ["py", "f64", "f32"]
UNIT = {"py": 2.0**-53, "f64": 2.0**-53, "f32": 2.0**-24}
PROFILE: dict[str, Any] = dict(derandomize=True, database=None, deadline=None,
                               suppress_health_check=[HealthCheck.too_slow])
OUTSIDE = 0.15  # rad beyond the raw limits the property samples (past the node's default tolerance, 0.1)


def _controller(model: Model, engine: str) -> Any:
    if engine == "py":
        return Controller(model)
    from dsmod import cruntime

    runtime(engine)  # skip with the reason if that build is missing
    return cruntime.CController(to_blob(model, real=engine), real=engine)


def _box(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = model.robot
    assert r is not None
    return r.lower + r.limit_margin, r.upper - r.limit_margin, r.vmax * model.tick


def _outside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(lo - x, x - hi), 0.0)


def _check_contract(engine: str, model: Model, theta: np.ndarray, cmd: np.ndarray, dth: np.ndarray) -> None:
    lo, hi, v = _box(model)
    slack = 4 * UNIT[engine] * (np.abs(theta) + v)
    step = np.abs(cmd - theta)
    assert np.all(step <= v + slack), f"step {step} above vmax·tick {v} for θ* {theta}"
    np.testing.assert_allclose(dth, cmd - theta, rtol=0, atol=4 * UNIT[engine] * (1 + np.max(np.abs(theta))))
    out_t, out_c = _outside(theta, lo, hi), _outside(cmd, lo, hi)
    allowed = np.where(out_t > 0, np.maximum(out_t - v, 0.0) + slack, 0.0)
    assert np.all(out_c <= allowed), f"command {out_c} outside the box (allowed {allowed}) for θ* {theta}"
    far = out_t > v + slack
    # farther out than one step: back towards the box at exactly vmax·tick
    assert np.all(np.abs(step - v)[far] <= slack[far]), f"a joint outside moved {step} (vmax·tick {v})"
    toward = np.sign(np.where(theta < lo, lo - theta, hi - theta))
    assert np.all(np.sign(cmd - theta)[far] == toward[far]), "a joint outside moved away from the box"


@pytest.mark.parametrize("engine", ENGINES)
def test_regression_posture_just_outside_a_limit_steps_at_most_vmax_tick(model_hoap2: Model, engine: str) -> None:
    """Joint 0 measured at −0.1075 rad (its limit −0.0175, −0.0075 with the margin: 0.1 rad outside the
    box, within the node's tolerance) is commanded back towards the box by vmax·tick = 0.05 rad, not
    straight into it (a 0.1 rad step, a velocity feed-forward of 10 rad/s against vmax 5)."""
    lo, hi, v = _box(model_hoap2)
    theta = model_hoap2.start[model_hoap2.m:].copy()
    theta[0] = -0.1075
    assert lo[0] - theta[0] == pytest.approx(0.1)
    c = _controller(model_hoap2, engine)
    cmd, dth = c.step(theta)
    _check_contract(engine, model_hoap2, theta, cmd, dth)
    tol = 8 * UNIT[engine]
    assert cmd[0] == pytest.approx(theta[0] + v[0], abs=tol)  # moved back at vmax, not into the box
    assert abs(dth[0]) / model_hoap2.tick <= model_hoap2.robot.vmax[0] * (1 + tol)  # type: ignore[union-attr]
    # the plant follows: inside the box the tick after, never a step above vmax·tick
    cmd2, dth2 = c.step(cmd)
    _check_contract(engine, model_hoap2, cmd, cmd2, dth2)
    assert cmd2[0] >= lo[0] - tol


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=25, **PROFILE)
@given(frac=st.lists(st.floats(0, 1), min_size=5, max_size=5),
       goal_frac=st.lists(st.floats(0.05, 0.95), min_size=5, max_size=5), ticks=st.integers(0, 40))
def test_every_accepted_posture_gets_a_bounded_step(model_hoap2: Model, engine: str, frac: list[float],
                                                    goal_frac: list[float], ticks: int) -> None:
    """Postures anywhere from OUTSIDE below the raw limits to OUTSIDE above them (so also every posture the
    node accepts outside the box), after a random number of ideal-plant ticks towards a random joint goal:
    the contract holds, and following the commands the arm is back inside the box as soon as its distance
    allows (⌈distance / vmax·tick⌉ ticks) and stays there."""
    robot = model_hoap2.robot
    assert robot is not None
    lo, hi, v = _box(model_hoap2)
    c = _controller(model_hoap2, engine)
    c.set_goal(theta=lo + (hi - lo) * np.asarray(goal_frac))
    th = model_hoap2.start[model_hoap2.m:].copy()
    for _ in range(ticks):
        th, _d = c.step(th)
    theta = (robot.lower - OUTSIDE) + (robot.upper - robot.lower + 2 * OUTSIDE) * np.asarray(frac)
    n_back = int(np.max(np.ceil(_outside(theta, lo, hi) / v - 1e-9)))
    th = theta
    for k in range(n_back + 3):
        cmd, dth = c.step(th)
        _check_contract(engine, model_hoap2, th, cmd, dth)
        th = cmd
        if k + 1 >= n_back:
            slack = 8 * UNIT[engine] * (1 + np.abs(th))
            assert np.all(th >= lo - slack) and np.all(th <= hi + slack), f"tick {k}: still outside: {th}"


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_c_and_python_agree_outside_the_box(model_hoap2: Model, real: str) -> None:
    """The same postures outside the box (each joint below, near and above its limits) through the C tick
    and the Python reference: the same commands, to round-off."""
    robot = model_hoap2.robot
    assert robot is not None
    rng = np.random.default_rng(11)
    py, cc = _controller(model_hoap2, "py"), _controller(model_hoap2, real)
    tol = 1e-12 if real == "f64" else 2e-5
    for _ in range(30):
        side = rng.integers(0, 3, robot.n_joints)
        off = rng.uniform(0, OUTSIDE, robot.n_joints)
        mid = (robot.lower + robot.upper) / 2
        theta = np.where(side == 0, robot.lower - off, np.where(side == 2, robot.upper + off, mid))
        a, da = py.step(theta)
        b, db = cc.step(theta)
        np.testing.assert_allclose(b, a, rtol=0, atol=tol)
        np.testing.assert_allclose(db, da, rtol=0, atol=tol)
