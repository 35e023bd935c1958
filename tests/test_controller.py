"""The reference controller (docs/numerics.md §5): each stage against an independent oracle, the tick
against the contract's text, and the error paths."""

from __future__ import annotations

import dsmod
import numpy as np
import pytest
from dsmod.core.controller import (
    Controller,
    ControllerError,
    ds_update,
    gamma,
    ik,
    solve_eq21,
)
from dsmod.core.gmr import weights
from dsmod.core.status import Status


# ---- Eq. 21 against the equality-constrained problem (Eq. 18-19) -----------------------------------
def kkt_solve(w_theta, w_x, jac, td, xd):
    """min ½(ẋ−ẋd)ᵀW_x(ẋ−ẋd) + ½(θ̇−θ̇d)ᵀW_θ(θ̇−θ̇d) s.t. ẋ − Jθ̇ = 0, as one KKT system in (ẋ, θ̇, λ)."""
    m, n = jac.shape
    kkt = np.zeros((2 * m + n, 2 * m + n))
    kkt[:m, :m] = np.diag(w_x)
    kkt[m : m + n, m : m + n] = np.diag(w_theta)
    kkt[:m, m + n :] = np.eye(m)
    kkt[m : m + n, m + n :] = -jac.T
    kkt[m + n :, :m] = np.eye(m)
    kkt[m + n :, m : m + n] = -jac
    rhs = np.concatenate([w_x * xd, w_theta * td, np.zeros(m)])
    sol = np.linalg.solve(kkt, rhs)
    return sol[:m], sol[m : m + n]


@pytest.mark.parametrize(("m", "n"), [(3, 5), (6, 9), (3, 2), (3, 3)])
def test_eq21_equals_kkt_solution(m: int, n: int) -> None:
    rng = np.random.default_rng(m * 10 + n)
    for _ in range(20):
        jac = rng.normal(0, 0.2, (m, n))
        w_x = 10 ** rng.uniform(-3, 0, m)
        w_t = 10 ** rng.uniform(-3, 0, n)
        xd, td = rng.normal(0, 0.01, m), rng.normal(0, 0.01, n)
        x_kkt, t_kkt = kkt_solve(w_t, w_x, jac, td, xd)
        t21 = solve_eq21(w_t, w_x, jac, td, xd)
        np.testing.assert_allclose(t21, t_kkt, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(jac @ t21, x_kkt, rtol=1e-9, atol=1e-14)  # Eq. 18 holds


def test_eq21_without_task_space_is_joint_wish() -> None:
    td = np.array([0.1, -0.2])
    np.testing.assert_array_equal(solve_eq21(np.ones(2), np.zeros(0), np.zeros((0, 2)), td, np.zeros(0)), td)


def test_controller_eq21_stage_equals_kkt(model_hoap2: dsmod.Model) -> None:
    """Inside a real tick, θ̇* (before the clamp) solves the KKT system of the tick's own W, J, ξ̇^d."""
    c = Controller(model_hoap2)
    c.set_goal(x=model_hoap2.end[:3] + [0.02, -0.01, 0.01])
    theta = model_hoap2.start[3:].copy()
    for _ in range(60):
        cmd, _ = c.step(theta)
        rec = c.last
        _, t_kkt = kkt_solve(rec.W_theta, rec.W_x, rec.J, rec.xi_dot_d[3:], rec.xi_dot_d[:3])
        np.testing.assert_allclose(rec.dtheta_raw, t_kkt, rtol=1e-8, atol=1e-15)
        np.testing.assert_allclose(rec.J, model_hoap2.robot.jacobian(theta), atol=0)
        theta = cmd


# ---- the DS and γ ------------------------------------------------------------------------------------
@pytest.mark.parametrize("T", [100, 300, 1000])
def test_ds_converges_without_overshoot(T: int) -> None:
    """Default α, β (scaled to T): from rest, every coordinate approaches the goal monotonically."""
    a, b = 0.08 * 100 / T, 0.02 * 100 / T
    rng = np.random.default_rng(T)
    xi = rng.normal(0, 1, 6)
    goal = rng.normal(0, 1, 6)
    v = np.zeros(6)
    dist = [np.abs(goal - xi)]
    side = np.sign(goal - xi)
    for _ in range(20 * T):
        v = ds_update(v, xi, goal, a, b)
        xi = xi + v
        dist.append(np.abs(goal - xi))
        assert np.all(np.sign(goal - xi) * side >= 0), "overshoot"
    dist = np.array(dist)
    assert np.all(np.diff(dist, axis=0) <= 1e-15)
    assert np.max(dist[-1]) < 1e-6 * np.max(dist[0])
    # scaled gains: the same continuous-time settling, so the fraction left at k = T is the same
    assert 0.05 < np.max(dist[T] / dist[0]) < 0.4


def test_ds_update_formula() -> None:
    v, xi, g = np.array([0.1, -0.2]), np.array([1.0, 2.0]), np.array([0.0, 3.0])
    np.testing.assert_allclose(
        ds_update(v, xi, g, 0.08, 0.02), v + 0.08 * (-v + 0.02 * (g - xi)), rtol=0, atol=0
    )


@pytest.mark.parametrize("T", [1, 7, 100, 146])
def test_gamma_corrected_formula(T: int) -> None:
    ks = np.arange(0, 3 * T + 2)
    g = np.array([gamma(int(k), T, 2.0) for k in ks])
    np.testing.assert_allclose(g, 2.0 * (np.maximum(T - ks, 0) / T) ** 2, rtol=1e-15, atol=0)
    assert g[0] == 2.0 and g[T] == 0.0 and np.all(g[T:] == 0.0)
    assert np.all(np.diff(g[: T + 1]) < 0)
    assert gamma(T // 2, T, 0.0) == 0.0


def test_gains_scaled_to_model_T(model_paper1d: dsmod.Model) -> None:
    c = Controller(model_paper1d, alpha=0.1, beta=0.03, t_ref=50)
    T = model_paper1d.n_steps
    assert c.alpha_eff == pytest.approx(0.1 * 50 / T, rel=1e-15)
    assert c.beta_eff == pytest.approx(0.03 * 50 / T, rel=1e-15)


# ---- the tick, written out from numerics.md §5 ---------------------------------------------------
def contract_ticks(
    model: dsmod.Model, thetas: list[np.ndarray], g2: np.ndarray, mode: str, gamma0: float = 2.0
):
    """A literal transcription of numerics.md §5 (independent of dsmod.core.controller), run on given θ*_k."""
    T, m = model.n_steps, model.m
    a, b = 0.08 * 100 / T, 0.02 * 100 / T
    g1 = model.end
    xi_s1, v_s1, v_s2 = model.start.copy(), np.zeros(model.d), np.zeros(model.d)
    xi_o, prev = model.start.copy(), np.zeros(model.d)
    out = []
    for k, th in enumerate(thetas):
        tau = min(k, T)
        r = dsmod.gmr(model.tables, tau, model.variance)
        mean = r.mean[0]
        w = 1.0 / np.maximum(r.var[0], model.eps_rel * model.var_data)
        w = w / w.max()
        xi = np.concatenate([model.robot.fk(th) if m else np.zeros(0), th])
        if mode == "velocity":
            e = mean - v_s1
            v_s1 = v_s1 + a * (-v_s1 + b * (g1 - xi_s1))
            xi_s1 = xi_s1 + v_s1
            v_s2 = v_s2 + a * (-v_s2 + b * (g2 - xi))
            gam = gamma0 * (max(T - k, 0) / T) ** 2
            xi_dot_d = v_s2 + gam * e
        else:
            if k < T:
                e = (mean - prev) - a * (-prev + b * (g1 - xi_o))
                xi_o = xi_o + mean
                prev = mean
            else:
                e = np.zeros(model.d)
            v_s2 = v_s2 + a * (-v_s2 + b * (g2 - xi)) + e
            gam = 0.0
            xi_dot_d = v_s2
        if m:
            jac = model.robot.jacobian(th)
            A = np.diag(w[m:]) + jac.T @ np.diag(w[:m]) @ jac
            dth = np.linalg.solve(A, w[m:] * xi_dot_d[m:] + jac.T @ (w[:m] * xi_dot_d[:m]))
        else:
            dth = xi_dot_d
        out.append(
            dict(tau=tau, mean=mean, w=w, e=e, v_s1=v_s1, xi_s1=xi_s1, v_s2=v_s2, gamma=gam, xi_dot_d=xi_dot_d,
                 dth=dth)
        )
    return out


@pytest.mark.parametrize("mode", ["velocity", "acceleration"])
@pytest.mark.parametrize("which", ["model_paper1d", "model_hoap2"])
def test_tick_follows_the_contract_text(which: str, mode: str, request: pytest.FixtureRequest) -> None:
    """Measured states off the ideal path (noise) and past T, so that every term matters, τ is clamped."""
    model: dsmod.Model = request.getfixturevalue(which)
    T, m, n = model.n_steps, model.m, model.n
    rng = np.random.default_rng(5)
    c = Controller(model, modulation=mode)
    th = model.start[m:].copy()
    thetas = []
    for _ in range(T + 20):
        thetas.append(th)
        cmd, _ = c.step(th)
        rec = c.last
        assert rec.status == 0
        th = cmd + rng.normal(0, 1e-3, n)
    c2 = Controller(model, modulation=mode)
    recs = []
    for t in thetas:
        c2.step(t)
        recs.append(c2.last)
    ref = contract_ticks(model, thetas, model.end, mode)
    for k, (rec, r) in enumerate(zip(recs, ref, strict=True)):
        assert rec.k == k and rec.tau == r["tau"]
        np.testing.assert_allclose(rec.mean, r["mean"], rtol=1e-12, atol=1e-17)
        np.testing.assert_allclose(np.r_[rec.W_x, rec.W_theta], r["w"], rtol=1e-12)
        np.testing.assert_allclose(rec.e, r["e"], rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(rec.v_s2, r["v_s2"], rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(rec.xi_dot_d, r["xi_dot_d"], rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(rec.dtheta_raw, r["dth"], rtol=1e-8, atol=1e-15)
        assert rec.gamma == pytest.approx(r["gamma"], rel=1e-15, abs=0)
        if mode == "velocity":
            np.testing.assert_allclose(rec.v_s1, r["v_s1"], rtol=1e-12, atol=1e-17)
            np.testing.assert_allclose(rec.xi_s1, r["xi_s1"], rtol=1e-12)
    assert recs[-1].tau == T  # τ = min(k, T)
    np.testing.assert_array_equal(recs[-1].mean, recs[-2].mean)


def test_reset_initial_values_and_first_tick(model_hoap2: dsmod.Model) -> None:
    model = model_hoap2
    c = Controller(model, gamma0=2.0)
    s = c.state()
    assert s["k"] == 0
    np.testing.assert_array_equal(s["xi_s1"], model.start)
    np.testing.assert_array_equal(s["xi_o"], model.start)
    for key in ("v_s1", "v_s2", "xdot_o_prev"):
        np.testing.assert_array_equal(s[key], np.zeros(model.d))
    np.testing.assert_array_equal(s["last_cmd"], model.robot.clamp(model.start[3:]))
    np.testing.assert_array_equal(c.g1, model.end)
    np.testing.assert_array_equal(c.g2, model.end)  # no goal: g2 = g1
    c.step(model.start[3:])
    rec = c.last
    a, b = c.alpha_eff, c.beta_eff
    np.testing.assert_allclose(rec.e, model.gmr(0.0).mean[0], rtol=1e-15)  # e = ξ̇^o − 0
    np.testing.assert_allclose(rec.v_s1, a * b * (model.end - model.start), rtol=1e-14)
    assert rec.gamma == 2.0
    c.reset()
    assert c.k == 0 and c.last is None


def test_acceleration_mode_after_T_has_no_modulation(model_paper1d: dsmod.Model) -> None:
    c = Controller(model_paper1d, modulation="acceleration")
    th = model_paper1d.start.copy()
    T = model_paper1d.n_steps
    for k in range(T + 5):
        th, _ = c.step(th)
        assert c.last.gamma == 0.0
        if k >= T:
            np.testing.assert_array_equal(c.last.e, 0.0)
        elif k == 1:
            assert np.max(np.abs(c.last.e)) > 0


# ---- goals and IK ------------------------------------------------------------------------------------
def test_set_goal_variants(model_hoap2: dsmod.Model) -> None:
    model, robot = model_hoap2, model_hoap2.robot
    c = Controller(model)
    gt = model.end[3:] + 0.05
    c.set_goal(theta=gt)
    np.testing.assert_allclose(c.g2, np.r_[robot.fk(gt), gt], atol=0)
    gx = model.end[:3] + [0.01, 0.02, -0.01]
    c.set_goal(x=gx, theta=gt)
    np.testing.assert_array_equal(c.g2, np.r_[gx, gt])
    c.set_goal(x=gx)
    np.testing.assert_array_equal(c.g2[:3], gx)
    np.testing.assert_allclose(c.g2[3:], ik(robot, gx, model.end[3:]), atol=0)
    assert np.linalg.norm(robot.fk(c.g2[3:]) - gx) == pytest.approx(c.ik_residual) and c.ik_residual < 1e-3
    c.set_goal()
    np.testing.assert_array_equal(c.g2, model.end)
    with pytest.raises(ControllerError) as ei:
        c.set_goal(x=[np.nan, 0, 0])
    assert ei.value.status == Status.DSM_E_NONFINITE
    with pytest.raises(ControllerError):
        c.set_goal(theta=[0.0, 1.0])
    far = Controller(model, ik_tol=1e-2)
    with pytest.raises(ControllerError) as ei:
        far.set_goal(x=[1.0, 1.0, 1.0])  # 1.7 m away: out of reach
    assert ei.value.status == Status.DSM_E_WORKSPACE
    # as in the C runtime, the goal is applied all the same (the closest posture found), residual kept
    np.testing.assert_array_equal(far.g2[:3], [1.0, 1.0, 1.0])
    assert far.ik_residual > 1.0


def test_ik_follows_the_contract(hoap2: dsmod.Robot) -> None:
    seed = np.array([0.05, 1.2, 0.1, -0.1, -1.0])
    gx = hoap2.fk(seed) + [0.02, -0.01, 0.015]
    # one step by hand
    mu, lam = 1e-6, 1e-3
    r = gx - hoap2.fk(seed)
    jac = hoap2.jacobian(seed)
    step = np.linalg.solve(jac.T @ jac + (mu + lam) * np.eye(5), jac.T @ r - mu * (seed - seed))
    np.testing.assert_allclose(ik(hoap2, gx, seed, iters=1), hoap2.clamp(seed + step), rtol=1e-12)
    th = ik(hoap2, gx, seed)
    assert np.linalg.norm(hoap2.fk(th) - gx) < 1e-3
    assert np.all(th >= hoap2.lower + hoap2.limit_margin) and np.all(th <= hoap2.upper - hoap2.limit_margin)
    np.testing.assert_array_equal(th, ik(hoap2, gx, seed))  # deterministic
    far = ik(hoap2, np.array([0.0, 0.6, 0.0]), seed)  # out of reach: stays inside the (margined) limits
    assert np.all(far >= hoap2.lower + hoap2.limit_margin) and np.all(far <= hoap2.upper - hoap2.limit_margin)


def test_joint_only_goal_x_is_an_error(model_paper1d: dsmod.Model) -> None:
    with pytest.raises(ControllerError):
        Controller(model_paper1d).set_goal(x=[0.1, 0.2, 0.3])


# ---- errors ------------------------------------------------------------------------------------------
def test_nan_measurement_raises_and_does_not_advance(model_hoap2: dsmod.Model) -> None:
    model = model_hoap2
    c = Controller(model)
    th = model.start[3:].copy()
    for _ in range(10):
        th, _ = c.step(th)
    before = c.state()
    bad = th.copy()
    bad[2] = np.nan
    with pytest.raises(ControllerError) as ei:
        c.step(bad)
    assert ei.value.status == Status.DSM_E_NONFINITE
    after = c.state()
    for key, val in before.items():
        np.testing.assert_array_equal(after[key], val)
    with pytest.raises(ControllerError) as ei:
        c.step(th[:3])
    assert ei.value.status == Status.DSM_E_ARG
    # hold: last valid command, zero velocity, status recorded
    cmd, dth = c.step(bad, hold_on_error=True)
    np.testing.assert_array_equal(cmd, th)
    np.testing.assert_array_equal(dth, np.zeros(5))
    assert c.last.status == Status.DSM_E_NONFINITE and c.k == 10
    # the next valid tick is the one an undisturbed controller would have computed
    ref = Controller(model)
    t2 = model.start[3:].copy()
    for _ in range(10):
        t2, _ = ref.step(t2)
    np.testing.assert_array_equal(c.step(th)[0], ref.step(t2)[0])


def test_hold_before_any_valid_tick_gives_clamped_mean_start(model_hoap2: dsmod.Model) -> None:
    c = Controller(model_hoap2)
    cmd, _ = c.step(np.full(5, np.inf), hold_on_error=True)
    np.testing.assert_array_equal(cmd, model_hoap2.robot.clamp(model_hoap2.start[3:]))


def test_task_model_needs_a_robot(model_hoap2: dsmod.Model) -> None:
    bare = dsmod.Model(
        priors=model_hoap2.priors,
        means=model_hoap2.means,
        covs=model_hoap2.covs,
        n_steps=model_hoap2.n_steps,
        m=3,
        n=5,
        start=model_hoap2.start,
        end=model_hoap2.end,
        var_data=model_hoap2.var_data,
    )
    with pytest.raises(ControllerError):
        Controller(bare)
    Controller(bare, robot=dsmod.load_robot("hoap2"))  # given explicitly: fine
    with pytest.raises(ControllerError):
        Controller(bare, robot=dsmod.load_robot("hoap2_bimanual"))
    with pytest.raises(ControllerError):
        Controller(model_hoap2, modulation="jerk")


def test_joint_only_without_robot_has_no_clamps(model_paper1d: dsmod.Model) -> None:
    """m = 0, no robot: θ̇* = θ̇^d exactly, even for huge wishes (no velocity or joint limit)."""
    c = Controller(model_paper1d, gamma0=0.0)
    c.set_goal(theta=[1e6])
    cmd, dth = c.step(model_paper1d.start)
    np.testing.assert_array_equal(dth, c.last.xi_dot_d)
    np.testing.assert_array_equal(cmd, model_paper1d.start + dth)
    assert dth[0] > 100.0 and np.all(np.isfinite(cmd))


def test_weights_stage_matches_gmr_module(model_hoap2: dsmod.Model) -> None:
    c = Controller(model_hoap2)
    c.step(model_hoap2.start[3:])
    r = model_hoap2.gmr(0.0)
    np.testing.assert_array_equal(np.r_[c.last.W_x, c.last.W_theta], weights(r.var[0], model_hoap2.var_floor))
    assert max(c.last.W_x.max(), c.last.W_theta.max()) == 1.0
