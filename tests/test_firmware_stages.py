"""Every stage of the C tick against the Python reference (cffi, API mode): GMR mean and variance (both
forms), W, the DS update, γ, FK and Jacobian (Hoap2 5 and 9 DOF), Cholesky, Eq. 21, IK — on random and
trained models, in the double build (round-off) and the float build (float round-off)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from dsmod import load_robot
from dsmod.core.controller import ds_update, gamma, ik, solve_eq21
from dsmod.core.export import to_blob
from dsmod.core.gmr import gmr, weights
from firmware_util import random_model, runtime

REALS = ["f64", "f32"]


def close(a: np.ndarray, b: np.ndarray, atol: np.ndarray | float) -> None:
    """|a − b| <= atol elementwise (atol may be a vector: a tolerance per output)."""
    err = np.abs(np.asarray(a) - np.asarray(b))
    assert np.all(err <= atol), f"max excess {np.max(err - atol):.3g}; |a-b| = {err}"
# per precision: absolute tolerance on O(1) quantities, relative tolerance on GMR outputs
TOL = {"f64": 1e-12, "f32": 2e-5}
RTOL = {"f64": 1e-9, "f32": 2e-4}


def _models(request: pytest.FixtureRequest) -> list:
    rng = np.random.default_rng(20240601)
    hoap2, bi = load_robot("hoap2"), load_robot("hoap2_bimanual")
    models = [
        random_model(rng, hoap2, K=4, T=150),
        random_model(rng, bi, K=6, T=90, variance="moment"),
        random_model(rng, None, n=2, K=3, T=200),
    ]
    for name in ("model_hoap2", "model_paper1d"):
        models.append(request.getfixturevalue(name))
    return models


@pytest.mark.parametrize("real", REALS)
def test_gmr_mean_variance_weights(real: str, request: pytest.FixtureRequest) -> None:
    rt = runtime(real)
    for model in _models(request):
        for variance in ("paper", "moment"):
            cm = rt.model(to_blob(model, real=real, variance=variance))
            T = model.n_steps
            taus = np.r_[0, 1, np.linspace(0, T, 17).round(), T, 3 * T]
            ref = gmr(model.tables, taus, variance)
            for i, tau in enumerate(taus):
                h, mean, var = cm.gmr(float(tau), variance)
                np.testing.assert_allclose(h, ref.h[i], rtol=RTOL[real], atol=TOL[real])
                tab = model.tables
                scale = np.max(np.abs(tab.mu_out), axis=0) + np.max(np.abs(tab.slope), axis=0) * T
                close(mean, ref.mean[i], RTOL[real] * scale)
                vscale = np.max(model.tables.sighat, axis=0) + (scale**2 if variance == "moment" else 0)
                close(var, ref.var[i], RTOL[real] * vscale + 1e-300)
                w = cm.weights(var)
                np.testing.assert_allclose(w, weights(ref.var[i], model.var_floor), rtol=50 * RTOL[real],
                                           atol=TOL[real])
                assert np.max(w) == 1.0


@pytest.mark.parametrize("real", REALS)
def test_ds_update_and_gamma(real: str) -> None:
    rt = runtime(real)
    rng = np.random.default_rng(7)
    for _ in range(20):
        d = int(rng.integers(1, 20))
        v, xi, g = rng.normal(size=(3, d))
        a, b = float(rng.uniform(0.001, 0.2)), float(rng.uniform(0.001, 0.1))
        np.testing.assert_allclose(rt.ds_update(v, xi, g, a, b), ds_update(v, xi, g, a, b), atol=TOL[real])
    for T in (1, 7, 100, 1000):
        for k in (0, 1, T // 2, T - 1, T, T + 1, 5 * T):
            assert rt.gamma(k, T, 2.0) == pytest.approx(gamma(k, T, 2.0), abs=TOL[real])
    assert rt.gamma(200, 100, 2.0) == 0.0


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("robot_name", ["hoap2", "hoap2_bimanual"])
def test_fk_jacobian(real: str, robot_name: str) -> None:
    rt = runtime(real)
    robot = load_robot(robot_name)
    rng = np.random.default_rng(11)
    cm = rt.model(to_blob(random_model(rng, robot), real=real))
    for _ in range(50):
        th = rng.uniform(robot.lower, robot.upper)
        x, J = cm.fk_jacobian(th)
        np.testing.assert_allclose(x, robot.fk(th), atol=TOL[real] * 10)
        np.testing.assert_allclose(J, robot.jacobian(th), atol=TOL[real] * 10)
    wild = rng.normal(0, 5, robot.n_joints)
    np.testing.assert_allclose(cm.clamp(wild), robot.clamp(wild), atol=TOL[real])


@pytest.mark.parametrize("real", REALS)
def test_cholesky_and_eq21(real: str) -> None:
    rt = runtime(real)
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 9, 16):
        b = rng.normal(size=(n, n))
        a = b @ b.T + n * np.eye(n)
        st, low = rt.chol_factor(a)
        assert st == 0
        np.testing.assert_allclose(low, scipy.linalg.cholesky(a, lower=True), rtol=0, atol=TOL[real] * n * 10)
        rhs = rng.normal(size=n)
        np.testing.assert_allclose(rt.chol_solve(low, rhs), np.linalg.solve(a, rhs), atol=TOL[real] * 100)
    assert rt.chol_factor(np.array([[1.0, 2.0], [2.0, 1.0]]))[0] == 12  # DSM_E_NOT_SPD
    assert rt.chol_factor(np.array([[-1.0]]))[0] == 12
    for m, n in ((3, 5), (6, 9), (0, 4), (6, 16)):
        J = rng.normal(size=(m, n))
        wx, wt = rng.uniform(0.01, 1, m), rng.uniform(0.001, 1, n)
        xd, td = rng.normal(size=m), rng.normal(size=n)
        st, sol = rt.eq21(wt, wx, J, td, xd)
        assert st == 0
        ref = solve_eq21(wt, wx, J, td, xd)
        atol = TOL[real] * 1e3 * (1 + np.abs(ref).max())
        np.testing.assert_allclose(sol, ref, rtol=RTOL[real] * 10, atol=atol)
        # KKT oracle: the weighted least-squares gradient vanishes at the solution
        grad = wt * (ref - td) + J.T @ (wx * (J @ ref - xd))
        assert np.max(np.abs(grad)) < 1e-9
    # a joint the task does not see (zero Jacobian column) and zero joint weights: an exactly zero pivot,
    # not SPD in both implementations
    J = rng.normal(size=(3, 5))
    J[:, 2] = 0.0
    st, _ = rt.eq21(np.zeros(5), np.ones(3), J, np.zeros(5), np.ones(3))
    assert st == 12
    with pytest.raises(np.linalg.LinAlgError):
        solve_eq21(np.zeros(5), np.ones(3), J, np.zeros(5), np.ones(3))


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("robot_name", ["hoap2", "hoap2_bimanual"])
def test_ik(real: str, robot_name: str, request: pytest.FixtureRequest) -> None:
    rt = runtime(real)
    robot = load_robot(robot_name)
    rng = np.random.default_rng(5)
    models = [random_model(rng, robot)]
    if robot_name == "hoap2":
        models.append(request.getfixturevalue("model_hoap2"))
    for model in models:
        mu, damping = 1e-5, 1e-3
        cm = rt.model(to_blob(model, real=real, ik_iters=40, ik_mu=mu, ik_damping=damping))
        seed = model.end[model.m :]
        for _ in range(6):
            target = robot.fk(robot.clamp(seed + rng.normal(0, 0.3, robot.n_joints)))
            th_c, res_c = cm.ik(target)
            th_p = ik(robot, target, seed, 40, mu, damping)
            # float IK: 40 Gauss-Newton steps in float land within a few 1e-5 rad of the double result
            np.testing.assert_allclose(th_c, th_p, atol={"f64": 1e-9, "f32": 5e-4}[real])
            res_p = np.linalg.norm(robot.fk(th_p) - target)
            assert res_c == pytest.approx(res_p, abs={"f64": 1e-9, "f32": 1e-5}[real])
