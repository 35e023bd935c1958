"""Whole closed-loop reproductions of the C runtime against the Python reference (ideal plant), both
modulation modes: double build max |θ_C − θ_py| ≤ 1e-9 rad over every tick, float build ≤ 1e-4 of the
movement's range. Hoap2 reach with a new goal, the paper's 1-D example, a joint-only 2-D model, a target
switch, a perturbation, and seeded random models; plus the error contract (hold the last command)."""

from __future__ import annotations

import numpy as np
import pytest
from dsmod import load_robot
from dsmod.core.controller import Controller, ControllerError
from dsmod.core.export import to_blob
from dsmod.core.reproduce import reproduce
from dsmod.cruntime import CController, reproduce_c
from firmware_util import F32_REL, random_model, runtime

MODES = ["velocity", "acceleration"]


def _compare(model, real: str, **kw) -> float:
    """Run both engines for a fixed number of ticks; assert the bound; return the max deviation."""
    runtime(real)
    kw.setdefault("n_ticks", 2 * model.n_steps)
    ref = reproduce(model, engine="python", **kw)
    got = reproduce_c(model, real=real, **kw)
    assert got.theta.shape == ref.theta.shape
    err = float(np.max(np.abs(got.theta - ref.theta)))
    span = float(np.max(np.ptp(ref.theta, axis=0)))
    assert span > 1e-3, "the scenario must move"
    if real == "f64":
        assert err <= 1e-9, f"max |θ_C − θ_py| = {err:.3g} rad"
        # the intermediates agree too
        for name in ("gamma", "W", "mean", "e", "xi_dot_d", "goal", "dtheta"):
            a, b = getattr(got, name), getattr(ref, name)
            scale = np.max(np.abs(b)) + 1e-300
            assert np.max(np.abs(a - b)) <= 1e-8 * scale + 1e-12, name
    else:
        assert err <= F32_REL * span, f"max |θ_C − θ_py| = {err:.3g} rad for a range of {span:.3g} rad"
    return err


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_hoap2_reach_new_goal(model_hoap2, real: str, mod: str) -> None:
    goal = model_hoap2.end[:3] + np.array([0.02, -0.015, 0.01])
    _compare(model_hoap2, real, goal_x=goal, modulation=mod)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_hoap2_default_goal_new_start(model_hoap2, real: str, mod: str) -> None:
    start = model_hoap2.start[3:] + np.array([0.05, -0.1, 0.05, 0.05, -0.05])
    _compare(model_hoap2, real, start_theta=start, modulation=mod)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_paper1d(model_paper1d, real: str, mod: str) -> None:
    n = model_paper1d.n
    span = np.ptp([model_paper1d.start, model_paper1d.end])
    goal = model_paper1d.end[model_paper1d.m :] + 0.3 * span * np.ones(n)
    _compare(model_paper1d, real, goal_theta=goal, modulation=mod)
    _compare(model_paper1d, real, modulation=mod)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_joint_only_2d(model_shape_s, real: str, mod: str) -> None:
    start = model_shape_s.start + np.array([0.1, -0.05]) * np.ptp(model_shape_s.end - model_shape_s.start)
    goal = model_shape_s.end + np.array([-0.2, 0.1]) * np.ptp(model_shape_s.end - model_shape_s.start)
    _compare(model_shape_s, real, start_theta=start, goal_theta=goal, modulation=mod)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_target_switch(model_hoap2, real: str, mod: str) -> None:
    T = model_hoap2.n_steps
    g0 = model_hoap2.end[:3]
    _compare(model_hoap2, real, modulation=mod, goal_x=g0 + [0.01, 0.0, 0.01],
             goal_switch=[(T // 3, {"x": g0 + np.array([-0.015, 0.02, 0.0])})])


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", MODES)
def test_perturbation(model_hoap2, real: str, mod: str) -> None:
    T = model_hoap2.n_steps
    _compare(model_hoap2, real, modulation=mod, perturb=[(T // 2, np.array([0.0, 0.15, -0.1, 0.05, 0.1]))])


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_models(real: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    robot = load_robot("hoap2_bimanual" if seed == 2 else "hoap2")
    for mod in MODES:
        model = random_model(rng, robot, K=int(rng.integers(2, 7)), T=int(rng.integers(60, 200)),
                             modulation=mod, variance=["paper", "moment"][seed % 2])
        goal = model.end[: model.m] + rng.normal(0, 0.01, model.m)
        _compare(model, real, goal_x=goal)
    jm = random_model(rng, None, n=3, K=3, T=100, modulation="acceleration")
    _compare(jm, real, goal_theta=jm.end + rng.normal(0, 0.1, 3))


def test_engine_registration(model_hoap2) -> None:
    runtime("f64")
    a = reproduce(model_hoap2, engine="c", n_ticks=50)
    b = reproduce(model_hoap2, engine="python", n_ticks=50)
    assert np.max(np.abs(a.theta - b.theta)) <= 1e-9
    # with the stop rule (n_ticks=None) both stop at the same tick
    a = reproduce(model_hoap2, engine="c")
    b = reproduce(model_hoap2, engine="python")
    assert a.n_ticks == b.n_ticks


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_error_contract_matches_reference(model_hoap2, real: str) -> None:
    """Non-finite measurement: both hold the last valid command with zero velocity and keep their state."""
    runtime(real)
    blob = to_blob(model_hoap2, real=real)
    cc, pc = CController(blob, real=real), Controller(model_hoap2)
    th = model_hoap2.start[3:].copy()
    for _ in range(10):
        th, _ = cc.step(th)
        pc.step(th)
    k = cc.k
    held = cc.last_command
    bad = th.copy()
    bad[1] = np.nan
    cmd, dth = cc.step(bad, hold_on_error=True)
    pcmd, pdth = pc.step(bad, hold_on_error=True)
    assert cc.last is not None and cc.last.status == 9 and pc.last is not None and pc.last.status == 9
    np.testing.assert_array_equal(cmd, held)
    np.testing.assert_array_equal(dth, np.zeros(5))
    assert cc.k == k and cc.error_count == 1
    with pytest.raises(ControllerError) as err:
        cc.step(np.full(5, np.inf))
    assert err.value.status == 9
    # the next valid tick continues where it left off
    cmd2, _ = cc.step(th)
    assert cc.k == k + 1 and np.all(np.isfinite(cmd2))
    # an unreachable goal: applied and reported, commands stay within the limits
    st = cc.set_goal(x=[1.0, 1.0, 1.0])
    assert st == 14 and cc.ik_residual > 0.5
    robot = model_hoap2.robot
    for _ in range(200):
        th, _ = cc.step(th)
        assert np.all(th >= robot.lower + robot.limit_margin - 1e-6)
        assert np.all(th <= robot.upper - robot.limit_margin + 1e-6)


@pytest.mark.parametrize("name", ["controller_factory", "engine"])
def test_reproduce_c_rejects_another_engine(model_paper1d, name: str) -> None:
    """reproduce_c runs the C runtime: an engine or controller factory given with it is an error naming the
    argument (not a clash inside the call, not silently dropped); no library is needed to say so."""
    other = {"controller_factory": lambda *a, **k: Controller(model_paper1d), "engine": "python"}[name]
    with pytest.raises(TypeError, match=f"takes no '{name}' argument"):
        reproduce_c(model_paper1d, **{name: other})
