"""Property tests (hypothesis, derandomized, bounded) of the numerics, in the Python reference and in the
C runtime through cffi (double and float builds):

- Cholesky and Eq. 21 on random SPD and near-singular systems: backward-error bounds that hold whatever the
  condition number (Higham's bounds for Cholesky: |A − LLᵀ| ≤ γ_{n+1}|L||Lᵀ|, (A + δA)x̂ = b with
  |δA| ≤ γ_{3n+1}|L||Lᵀ|), a forward-error bound relative to κ(A) where κ·u is small, and an independent
  oracle (weighted least squares by QR, ``numpy.linalg.lstsq``) for Eq. 21; a failure (not SPD) is only
  allowed where the matrix is numerically singular.
- GMR on random mixtures: h ≥ 0 and sums to 1 (also far outside the data, where the log domain matters),
  variances ≥ 0, W finite in (0, 1] with max exactly 1.
- The controller on random goals within the workspace (postures sampled within the limits, goal
  x = FK(posture)): every command within the joint limits with margin, every step within vmax·tick, and
  convergence to the goal.

The residuals are computed in ``numpy.longdouble`` (80-bit on x86), so that the oracle's own round-off is
far below the bounds checked. Settings: ``derandomize=True`` (the same examples on every run), no
example database, bounded example counts.
"""

from __future__ import annotations

import numpy as np
import pytest
from dsmod.core.controller import Controller, solve_eq21
from dsmod.core.export import to_blob
from dsmod.core.gmr import gmr, gmr_tables, weights
from dsmod.core.model import Model
from dsmod.core.reproduce import reproduce
from firmware_util import runtime
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

LD = np.longdouble
UNIT = {"py": 2.0**-53, "f64": 2.0**-53, "f32": 2.0**-24}  # unit round-off u of each engine
ENGINES = ["py", "f64", "f32"]
C_ENGINES = ["f64", "f32"]
PROFILE = dict(derandomize=True, database=None, deadline=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def gam(k: int, u: float) -> float:
    """γ_k = k·u / (1 − k·u) (Higham)."""
    return k * u / (1.0 - k * u)


def rnd(x: np.ndarray, engine: str) -> np.ndarray:
    """The inputs as the engine sees them (rounded to float for the float build), as float64."""
    return np.asarray(x, dtype=np.float32).astype(float) if engine == "f32" else np.asarray(x, dtype=float)


def spd(rng: np.random.Generator, n: int, log_kappa: float, log_scale: float) -> np.ndarray:
    """Q diag(s) Qᵀ, s log-spaced from 1 to 10^-log_kappa, times 10^log_scale."""
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    s = np.logspace(0.0, -log_kappa, n) if n > 1 else np.ones(1)
    a = (q * s) @ q.T * 10.0**log_scale
    return (a + a.T) / 2


# ---- Cholesky ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("engine", C_ENGINES)
@settings(max_examples=60, **PROFILE)
@given(n=st.integers(1, 16), log_kappa=st.floats(0, 18), log_scale=st.floats(-6, 6),
       seed=st.integers(0, 2**32 - 1))
def test_cholesky_backward_error(engine: str, n: int, log_kappa: float, log_scale: float, seed: int) -> None:
    """C dsm_chol_factor / dsm_chol_solve: the factor and the solve satisfy Higham's backward bounds for any
    κ; they fail (DSM_E_NOT_SPD) only where κ·u is not small; the forward error is within κ·η."""
    rt = runtime(engine)
    u = UNIT[engine]
    rng = np.random.default_rng(seed)
    a = rnd(spd(rng, n, log_kappa, log_scale), engine)
    a = np.tril(a) + np.tril(a, -1).T  # what the runtime reads (lower triangle), symmetric
    x_true = rng.normal(size=n)
    b = rnd(a @ x_true, engine)
    kappa = np.linalg.cond(a)
    status, low = rt.chol_factor(a)
    if status != 0:
        assert rt.status_name(status) == "DSM_E_NOT_SPD"
        assert kappa * n * u > 1e-3, f"Cholesky failed on a well-conditioned matrix (κ = {kappa:.3g})"
        return
    assert np.all(np.triu(low, 1) == 0) and np.all(np.diag(low) > 0)
    absl = np.abs(low).astype(LD)
    llt_abs = absl @ absl.T
    err = np.abs(low.astype(LD) @ low.T.astype(LD) - a.astype(LD))
    assert np.all(err <= gam(n + 1, u) * llt_abs), "A − LLᵀ above γ_{n+1}|L||Lᵀ|"
    x = rt.chol_solve(low, b)
    assert np.all(np.isfinite(x))
    res = np.abs(b.astype(LD) - a.astype(LD) @ x.astype(LD))
    # (A + δA) x̂ = b, |δA| ≤ γ_{3n+1}|L||Lᵀ|, plus the factor's own δA
    bound = (gam(3 * n + 1, u) + gam(n + 1, u)) * (llt_abs @ np.abs(x).astype(LD))
    assert np.all(res <= bound * 1.0001 + 1e-300), f"residual {np.max(res - bound):.3g} above the bound"
    # forward error relative to κ, where the bound is meaningful (b's own rounding included)
    eta = 2 * n * gam(3 * n + 1, u) + u
    if kappa * eta < 0.5:
        fwd = np.linalg.norm(x - x_true) / np.linalg.norm(x_true)
        assert fwd <= 2 * kappa * eta / (1 - kappa * eta), f"forward error {fwd:.3g}, κ = {kappa:.3g}"


# ---- Eq. 21 ------------------------------------------------------------------------------------------
def eq21_case(rng: np.random.Generator, m: int, n: int, log_wt_min: float, log_j: float
              ) -> tuple[np.ndarray, ...]:
    """J (m, n), W_x (m), W_θ (n) normalised so that the largest weight is 1, desired velocities."""
    j = rng.normal(size=(m, n)) * 10.0**log_j
    if m > 0 and n > 1 and rng.random() < 0.5:
        j[:, -1] = j[:, 0] * (1 + 1e-9 * rng.normal())  # nearly dependent columns
    wx = 10.0 ** rng.uniform(-4, 0, m)
    wt = 10.0 ** rng.uniform(-log_wt_min, 0, n)
    w = np.r_[wx, wt]
    w = w / np.max(w)
    return j, w[:m], w[m:], rng.normal(size=n) * 1e-2, rng.normal(size=m) * 1e-2


def check_eq21(u: float, j: np.ndarray, wx: np.ndarray, wt: np.ndarray, td: np.ndarray, xd: np.ndarray,
               sol: np.ndarray | None) -> None:
    m, n = j.shape
    if m == 0:
        assert sol is not None and np.array_equal(sol, td), "m = 0: θ̇* must be θ̇^d exactly"
        return
    jl, wxl, wtl = j.astype(LD), wx.astype(LD), wt.astype(LD)
    a = np.diag(wtl) + jl.T @ (wxl[:, None] * jl)
    b = wtl * td.astype(LD) + jl.T @ (wxl * xd.astype(LD))
    af = a.astype(float)
    kappa = np.linalg.cond(af)
    if sol is None:
        assert kappa * n * u > 1e-3, f"Eq. 21 failed on a well-conditioned system (κ = {kappa:.3g})"
        return
    assert np.all(np.isfinite(sol))
    # forming A and b costs γ_{m+2} elementwise; the Cholesky solve γ_{3n+1}·n normwise (|| |L||Lᵀ| || ≤ n||A||)
    a_abs = np.diag(wtl) + np.abs(jl).T @ (wxl[:, None] * np.abs(jl))
    b_abs = wtl * np.abs(td).astype(LD) + np.abs(jl).T @ (wxl * np.abs(xd).astype(LD))
    x = sol.astype(LD)
    res = float(np.linalg.norm((b - a @ x).astype(float)))
    nx = float(np.linalg.norm(sol))
    bound = ((2 * n * gam(3 * n + 1, u)) * np.linalg.norm(af, 2) + gam(m + 2, u) * np.linalg.norm(
        a_abs.astype(float), 2)) * nx + gam(m + 2, u) * float(np.linalg.norm(b_abs.astype(float)))
    assert res <= bound, f"Eq. 21 residual {res:.3g} > bound {bound:.3g} (κ = {kappa:.3g})"
    # independent oracle: the weighted least-squares problem Eq. 21 solves, by QR (lstsq)
    sw_t, sw_x = np.sqrt(wt), np.sqrt(wx)
    oracle = np.linalg.lstsq(np.vstack([np.diag(sw_t), sw_x[:, None] * j]), np.r_[sw_t * td, sw_x * xd],
                             rcond=None)[0]
    eta = bound / (np.linalg.norm(af, 2) * max(nx, 1e-300)) + 1e-15
    if kappa * eta < 0.1:
        err = np.linalg.norm(sol - oracle) / max(np.linalg.norm(oracle), 1e-300)
        assert err <= 4 * kappa * eta + 1e-12, f"Eq. 21 vs least squares: {err:.3g} (κ = {kappa:.3g})"


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=60, **PROFILE)
@given(m=st.sampled_from([0, 3, 6]), n=st.integers(1, 16), log_wt_min=st.floats(0, 14), log_j=st.floats(-3, 2),
       seed=st.integers(0, 2**32 - 1))
def test_eq21_residual_and_least_squares_oracle(engine: str, m: int, n: int, log_wt_min: float, log_j: float,
                                                seed: int) -> None:
    """Eq. 21 (Python solve_eq21, C dsm_eq21_solve): normal-equation residual within the backward bound for
    any conditioning; equal to the weighted least-squares solution within κ·η; no failure unless singular."""
    u = UNIT[engine]
    j, wx, wt, td, xd = (rnd(v, engine) for v in eq21_case(np.random.default_rng(seed), m, n, log_wt_min,
                                                          log_j))
    if engine == "py":
        try:
            sol: np.ndarray | None = solve_eq21(wt, wx, j, td, xd)
        except np.linalg.LinAlgError:
            sol = None
    else:
        status, out = runtime(engine).eq21(wt, wx, j, td, xd)
        assert status in (0, 12), status
        sol = out if status == 0 else None
    check_eq21(u, j, wx, wt, td, xd, sol)


# ---- GMR ---------------------------------------------------------------------------------------------
def random_gmm(rng: np.random.Generator, K: int, d: int, T: int, log_vt: tuple[float, float],
               degenerate: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K components on [t, d outputs]: Σ_k = A Aᵀ scaled per dimension; ``degenerate``: output 0 is an exact
    linear function of t in every component (σ̂ = 0 up to round-off, a singular Σ_k)."""
    D = 1 + d
    priors = np.maximum(rng.dirichlet(np.full(K, 0.7)), 1e-6)
    priors /= priors.sum()
    means = np.zeros((K, D))
    means[:, 0] = rng.uniform(0, T, K)
    means[:, 1:] = rng.normal(size=(K, d)) * 10.0 ** rng.uniform(-4, 0, d)
    covs = np.zeros((K, D, D))
    for k in range(K):
        a = rng.normal(size=(D, D))
        if degenerate:
            a[1] = a[0] * rng.normal()
        sd = np.r_[10.0 ** (0.5 * rng.uniform(*log_vt)), 10.0 ** rng.uniform(-4, -1, d)]
        c = a @ a.T
        c = c / np.sqrt(np.outer(np.diag(c), np.diag(c)))
        covs[k] = c * np.outer(sd, sd)
    return priors, means, covs


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=40, **PROFILE)
@given(K=st.integers(1, 16), d=st.integers(1, 16), T=st.integers(1, 2000), lo=st.floats(-2, 4),
       width=st.floats(0, 6), degenerate=st.booleans(), variance=st.sampled_from(["paper", "moment"]),
       seed=st.integers(0, 2**32 - 1))
def test_gmr_responsibilities_variances_weights(engine: str, K: int, d: int, T: int, lo: float, width: float,
                                                degenerate: bool, variance: str, seed: int) -> None:
    """On random mixtures, at τ inside, at the edges of and far outside [0, T]: h ≥ 0, Σh = 1, var ≥ 0
    (paper: exactly; moment: up to the round-off of its cancellation), W finite in (0, 1], max W = 1."""
    rng = np.random.default_rng(seed)
    priors, means, covs = random_gmm(rng, K, d, T, (lo, lo + width), degenerate)
    tables = gmr_tables(priors, means, covs)
    var_data = 10.0 ** rng.uniform(-10, -2, d)
    floor = 1e-4 * var_data
    taus = np.r_[0, 1, T // 2, T - 1, T, 2 * T, 10 * T + 7, 1e6]
    u = UNIT[engine]
    if engine == "py":
        res = gmr(tables, taus, variance)  # type: ignore[arg-type]
        rows = [(res.h[i], res.mean[i], res.var[i], weights(res.var[i], floor), res.mh[i]) for i in range(len(taus))]
    else:
        model = Model(priors=priors, means=means, covs=covs, n_steps=T, m=0, n=d, start=np.zeros(d),
                      end=np.ones(d), var_data=var_data, variance=variance)  # type: ignore[arg-type]
        cm = runtime(engine).model(to_blob(model, real=engine))
        ref = gmr(model.tables, taus, variance)  # type: ignore[arg-type]
        rows = []
        for i, tau in enumerate(taus):
            h, mean, var = cm.gmr(float(tau), variance)
            rows.append((h, mean, var, cm.weights(var), ref.mh[i]))
    for (h, mean, var, w, mh), tau in zip(rows, taus, strict=True):
        assert np.all(np.isfinite(h)) and np.all(h >= 0), f"τ={tau}: h = {h}"
        # numerics.md §3 normalises by the sum: Σh = 1 within K·u (the reference does the same:
        # test_regression_py_gmr_h_sums_to_one_as_numerics_md); bounded here by a growth with |logsumexp| too,
        # so that this test checks everything else.
        dt = tau - tables.mu_t
        lw = np.log(tables.prior) - 0.5 * np.log(2 * np.pi * tables.var_t) - 0.5 * dt**2 / tables.var_t
        tol = 4 * K * u + (2 * u * float(np.max(np.abs(lw))) if engine == "py" else 0.0)
        assert abs(np.sum(h) - 1.0) <= tol, f"τ={tau}: Σh − 1 = {np.sum(h) - 1:.3g}"
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(var))
        if variance == "paper":
            assert np.all(var >= 0), f"τ={tau}: paper variance {var.min():.3g} < 0"
        else:
            # Σ h (σ̂ + mh²) − mean²: the subtraction may cancel; never below its round-off
            second = np.einsum("k,kd->d", h, tables.sighat + mh**2)
            assert np.all(var >= -8 * (K + 2) * u * second), f"τ={tau}: moment variance {var.min():.3g}"
        assert np.all(np.isfinite(w)) and np.all(w > 0) and np.all(w <= 1.0), f"τ={tau}: W = {w}"
        assert np.max(w) == 1.0


# The reference's GMR follows numerics.md §3 (h = exp(lw − max) / Σ exp(lw − max)): Σh = 1 within 4·K·u at
# inputs far from every component (exp(lw − logsumexp(lw)) would let Σh − 1 grow with |lw|).
def test_regression_py_gmr_h_sums_to_one_as_numerics_md() -> None:
    K = 2
    tables = gmr_tables(np.array([0.5, 0.5]), np.array([[0.0, 0.0], [1.0, 1.0]]), np.tile(np.eye(2), (K, 1, 1)))
    taus = np.array([17.0, 30.0, 45.5])
    h = gmr(tables, taus).h
    assert np.all(np.abs(h.sum(axis=1) - 1.0) <= 4 * K * UNIT["py"]), h.sum(axis=1) - 1.0


# ---- the controller ----------------------------------------------------------------------------------
def _engine_factory(engine: str):  # noqa: ANN202
    if engine == "py":
        return None
    from dsmod import cruntime

    runtime(engine)  # skip if not built
    real = engine

    def factory(model: Model, robot=None, gamma0: float = 2.0, modulation: str | None = None):  # noqa: ANN001, ANN202
        return cruntime.CController(to_blob(model, real=real, gamma0=gamma0, modulation=modulation), real=real)

    return factory


def _limits(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = model.robot
    assert r is not None
    return r.lower + r.limit_margin, r.upper - r.limit_margin, r.vmax * model.tick


def _check_limits(engine: str, traj, lo: np.ndarray, hi: np.ndarray, vstep: np.ndarray) -> None:  # noqa: ANN001
    u = UNIT[engine]
    cmd = traj.theta[1:]  # the ideal plant: θ*_{k+1} = θ_cmd,k
    slack = 4 * u * np.maximum(1.0, np.abs(hi))
    assert np.all(cmd >= lo - slack) and np.all(cmd <= hi + slack), "command outside the joint limits"
    assert np.all(np.abs(traj.dtheta) <= vstep * (1 + 4 * u)), "θ̇* above vmax·tick"
    steps = np.abs(np.diff(traj.theta, axis=0))
    assert np.all(steps <= vstep * (1 + 4 * u) + 4 * u * np.abs(traj.theta[:-1])), "step above vmax·tick"


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("modulation", ["velocity", "acceleration"])
@settings(max_examples=6, **PROFILE)
@given(frac=st.lists(st.floats(0, 1), min_size=5, max_size=5), start_frac=st.lists(st.floats(0, 1), min_size=5,
       max_size=5), start_random=st.booleans())
def test_controller_random_workspace_goal_converges_within_limits(
        model_hoap2: Model, engine: str, modulation: str, frac: list[float], start_frac: list[float],
        start_random: bool) -> None:
    """Hoap2: a posture p sampled within the limits, goal x = FK(p) with θ = p; from the mean start or a
    random posture: every command within the limits, every step within vmax·tick, converges to p."""
    lo, hi, vstep = _limits(model_hoap2)
    p = lo + (hi - lo) * np.asarray(frac)
    start = lo + (hi - lo) * np.asarray(start_frac) if start_random else None
    robot = model_hoap2.robot
    assert robot is not None
    traj = reproduce(model_hoap2, start_theta=start, goal_x=robot.fk(p), goal_theta=p, modulation=modulation,
                     controller_factory=_engine_factory(engine))
    _check_limits(engine, traj, lo, hi, vstep)
    tol = 1e-4 if engine == "f32" else 1e-5
    assert np.max(np.abs(traj.theta[-1] - p)) < tol, f"did not converge: |θ − p| = {np.abs(traj.theta[-1] - p)}"
    assert np.linalg.norm(traj.x[-1] - robot.fk(p)) < tol


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=6, **PROFILE)
@given(frac=st.lists(st.floats(0.05, 0.95), min_size=5, max_size=5))
def test_controller_random_task_goal_settles_within_limits(model_hoap2: Model, engine: str,
                                                           frac: list[float]) -> None:
    """Hoap2, task goal only (x = FK(p), the joint goal from the goal IK, which is only nearly consistent):
    within the limits at every tick; comes to rest within 20·T ticks, no further from the task goal than
    twice the IK's own residual (Eq. 21 settles between the task goal and the IK posture)."""
    lo, hi, vstep = _limits(model_hoap2)
    robot = model_hoap2.robot
    assert robot is not None
    p = lo + (hi - lo) * np.asarray(frac)
    gx = robot.fk(p)
    ref = Controller(model_hoap2)
    ref.set_goal(x=gx)
    traj = reproduce(model_hoap2, goal_x=gx, controller_factory=_engine_factory(engine))
    _check_limits(engine, traj, lo, hi, vstep)
    u = UNIT[engine]
    # at rest in position (θ̇* itself may stay non-zero on a joint held at its limit: the joint clamp of
    # step 7 comes after the velocity output)
    moved = np.max(np.abs(traj.theta[-1] - traj.theta[-2]))
    assert moved < 1e-6 + 1e3 * u, f"not at rest after {traj.n_ticks} ticks: moved {moved:.3g} rad in the last"
    assert np.linalg.norm(traj.x[-1] - gx) <= 2 * ref.ik_residual + 1e-5 + 1e3 * u


@pytest.mark.parametrize("engine", ENGINES)
@settings(max_examples=8, **PROFILE)
@given(goal=st.floats(-3, 3), start=st.floats(-3, 3), modulation=st.sampled_from(["velocity", "acceleration"]))
def test_controller_joint_only_random_goal_converges(model_paper1d: Model, engine: str, goal: float, start: float,
                                                     modulation: str) -> None:
    """Joint-only model (no robot, no limits): converges to any goal from any start, both modulations."""
    traj = reproduce(model_paper1d, start_theta=[start], goal_theta=[goal], modulation=modulation,
                     controller_factory=_engine_factory(engine))
    assert np.all(np.isfinite(traj.theta))
    tol = 1e-4 if engine == "f32" else 1e-5
    assert abs(traj.theta[-1, 0] - goal) < tol * max(1.0, abs(goal)), traj.summary()
