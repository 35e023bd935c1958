"""EM (docs/numerics.md §2) and training (§1): monotone MAP objective, BIC, degenerate data, persistence."""

from __future__ import annotations

import numpy as np
import pytest
from dsmod.core.demos import Demonstration
from dsmod.core.gmm import GmmError, fit_gmm, n_parameters, prior_psi, select_k
from dsmod.core.model import Model
from dsmod.core.train import default_n_steps, train, training_data
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal


def assert_monotone(objective: np.ndarray) -> None:
    """The MAP objective never decreases (beyond float round-off of the sum itself)."""
    steps = np.diff(objective)
    slack = 1e-12 * np.abs(objective[1:]) + 1e-9
    assert np.all(steps >= -slack), f"objective decreased by {-steps.min():.3g}"


def objective_oracle(data, priors, means, covs, psi) -> tuple[float, float]:
    """Bare log-likelihood and MAP objective from scipy.stats, independently of dsmod's Cholesky code."""
    parts = zip(priors, means, covs, strict=True)
    dens = np.stack([p * multivariate_normal(mu, c).pdf(data) for p, mu, c in parts])
    ll = float(np.sum(np.log(dens.sum(axis=0))))
    prior = -0.5 * sum(float(np.sum(psi * np.diag(np.linalg.inv(c)))) for c in covs)
    return ll, ll + prior


def mixture(rng, k=3, dim=3, n_per=300, sep=6.0):
    """Rows from a known mixture, components separated along column 0 (the 'time' column)."""
    rows, labels = [], []
    for j in range(k):
        a = rng.normal(size=(dim, dim))
        cov = a @ a.T / dim + 0.3 * np.eye(dim)
        mean = rng.normal(size=dim)
        mean[0] = sep * j
        rows.append(rng.multivariate_normal(mean, cov, n_per))
        labels += [j] * n_per
    return np.vstack(rows), np.array(labels)


# ---- the objective ---------------------------------------------------------------------------------
@pytest.mark.parametrize("init", ["slices", "kmeans++"])
@pytest.mark.parametrize("k", [1, 2, 4, 7])
def test_objective_non_decreasing_on_mixture(init, k):
    data, _ = mixture(np.random.default_rng(k), k=3)
    fit = fit_gmm(data, k, init=init, seed=3)
    assert fit.objective.shape == (fit.n_iter + 1,)
    assert_monotone(fit.objective)
    ll, obj = objective_oracle(data, fit.priors, fit.means, fit.covs, fit.psi)
    assert fit.log_likelihood == pytest.approx(ll, rel=1e-9)
    assert fit.objective[-1] == pytest.approx(obj, rel=1e-9)


@pytest.mark.parametrize("k", [2, 3, 5, 8])
def test_objective_non_decreasing_on_shipped_sets(k, paper1d_demos, hoap2_demos, shape_loop_demos):
    for demos, robot in ((paper1d_demos, None), (hoap2_demos, "hoap2"), (shape_loop_demos, None)):
        rows = training_data(demos, robot=robot).rows
        fit = fit_gmm(rows, k, max_iter=200)
        assert fit.n_iter > 1
        assert_monotone(fit.objective)


def test_map_m_step_formula():
    """One EM step from slices equals Σ_k = (scatter_k + Ψ)/N_k computed by hand from the responsibilities."""
    data, _ = mixture(np.random.default_rng(5), k=2, dim=2, n_per=50)
    one = fit_gmm(data, 2, max_iter=1)
    psi = prior_psi(data)
    t = data[:, 0]
    edges = t.min() + (t.max() - t.min()) * np.array([0, 0.5, 1.0])
    labels = (t >= edges[1]).astype(int)
    covs0, means0, pri0 = [], [], []
    for j in range(2):
        x = data[labels == j]
        mu = x.mean(axis=0)
        covs0.append(((x - mu).T @ (x - mu) + np.diag(psi)) / len(x))
        means0.append(mu)
        pri0.append(len(x) / len(data))
    dens = np.stack([pri0[j] * multivariate_normal(means0[j], covs0[j]).pdf(data) for j in range(2)], axis=1)
    r = dens / dens.sum(axis=1, keepdims=True)
    nk = r.sum(axis=0)
    for j in range(2):
        mu = r[:, j] @ data / nk[j]
        cov = ((data - mu).T * r[:, j]) @ (data - mu)
        np.testing.assert_allclose(one.means[j], mu, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(one.covs[j], (cov + np.diag(psi)) / nk[j], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(one.priors, nk / len(data), rtol=1e-12)


def test_bic_formula():
    data, _ = mixture(np.random.default_rng(1), k=2, dim=3)
    fit = fit_gmm(data, 2)
    assert n_parameters(2, 3) == 1 + 6 + 12
    assert fit.bic == pytest.approx(-2 * fit.log_likelihood + 19 * np.log(len(data)), rel=1e-12)


@pytest.mark.parametrize("init", ["slices", "kmeans++"])
@pytest.mark.parametrize("k_true", [2, 3, 4])
def test_bic_recovers_k(k_true, init):
    data, _ = mixture(np.random.default_rng(10 + k_true), k=k_true, dim=3, n_per=250)
    best, table = select_k(data, (1, 6), init=init, seed=1)
    assert best.n_components == k_true, table
    assert set(table) == set(range(1, 7))


def test_seeded_kmeanspp_is_deterministic():
    data, _ = mixture(np.random.default_rng(2), k=3)
    a = fit_gmm(data, 3, init="kmeans++", seed=7)
    b = fit_gmm(data, 3, init="kmeans++", seed=7)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.objective, b.objective)


def test_progress_messages():
    data, _ = mixture(np.random.default_rng(2), k=2)
    msgs: list[str] = []
    select_k(data, (2, 3), progress=msgs.append, progress_every=1)
    assert any("K=2: EM iteration 1" in m for m in msgs)
    assert any("K=3:" in m and "log-likelihood" in m and "BIC" in m for m in msgs)
    assert msgs[-1].startswith("BIC selects K=")


# ---- degenerate data -------------------------------------------------------------------------------
def well_conditioned(model: Model) -> None:
    assert np.all(np.isfinite(model.priors)) and np.all(np.isfinite(model.means))
    assert np.all(np.isfinite(model.covs))
    for c in model.covs:
        w = np.linalg.eigvalsh(c)
        assert w.min() > 0
    g = model.gmr(np.arange(model.n_steps + 1))
    assert np.all(np.isfinite(g.mean)) and np.all(np.isfinite(g.var))
    assert np.all(model.var_floor > 0)


def _demos_1d(paper1d_demos, extra):
    return [Demonstration(d.t, np.column_stack([d.theta] + extra(d)), source=d.source) for d in paper1d_demos]


def test_constant_dimension(paper1d_demos):
    demos = _demos_1d(paper1d_demos, lambda d: [np.full(len(d), 0.3)])
    model = train(demos, n_components=4)
    well_conditioned(model)
    g = model.gmr(np.arange(model.n_steps + 1))
    assert np.max(np.abs(g.mean[:, 1])) < 1e-12  # the constant joint is commanded to stay put


def test_duplicated_dimension(paper1d_demos):
    demos = _demos_1d(paper1d_demos, lambda d: [d.theta[:, 0]])
    model = train(demos, n_components=4)
    well_conditioned(model)
    g = model.gmr(np.arange(model.n_steps + 1))
    np.testing.assert_allclose(g.mean[:, 0], g.mean[:, 1], atol=1e-12)


def test_duplicated_demonstrations(paper1d_demos):
    demos = [paper1d_demos[0]] * 5
    model = train(demos, n_components=5)
    well_conditioned(model)
    assert model.info["n_demos"] == 5


def test_k_larger_than_data_is_a_clear_error(paper1d_demos):
    # T = 8: 9 distinct times, so 12 equal time slices leave some empty (K stays within DSM_MAX_COMPONENTS)
    with pytest.raises(GmmError, match=r"K=12: time slice \d+ is empty"):
        train(paper1d_demos, n_components=12, n_steps=8)
    with pytest.raises(GmmError, match="K=6: only 2 distinct rows"):
        fit_gmm(np.repeat([[0.0, 1.0], [1.0, 2.0]], 10, axis=0), 6, init="kmeans++")
    with pytest.raises(GmmError, match="more components than"):
        fit_gmm(np.zeros((3, 2)), 5)


def test_k_search_skips_unsupported_k(paper1d_demos):
    msgs: list[str] = []
    # T = 8: 9 distinct times, so K > 9 equal time slices leave one empty (the search stays within 1..16)
    model = train(paper1d_demos, k_range=(2, 16), n_steps=8, progress=msgs.append)
    skipped = [k for k, v in model.info["k_search"].items() if v is None]
    assert skipped and all(int(k) > 9 for k in skipped)
    assert any(m.startswith("skipping K=") for m in msgs)
    well_conditioned(model)


def test_collapsing_component_never_nan():
    # two tight clusters and K=3 from k-means++ seeds: EM ends in a valid fit or a GmmError, never NaN
    rng = np.random.default_rng(0)
    data = np.vstack([rng.normal(0, 1e-9, (30, 2)), rng.normal(5, 1e-9, (30, 2))])
    try:
        fit = fit_gmm(data, 3, init="kmeans++")
    except GmmError as exc:
        assert "K=3" in str(exc)
    else:
        assert np.all(np.isfinite(fit.covs)) and np.all(np.isfinite(fit.objective))
        assert_monotone(fit.objective)


# ---- training data (§1) ----------------------------------------------------------------------------
def test_training_data_contract(hoap2_demos, hoap2):
    td = training_data(hoap2_demos, n_steps=50, robot=hoap2)
    assert td.positions.shape == (len(hoap2_demos), 51, 8)
    assert td.rows.shape == (len(hoap2_demos) * 51, 9)
    np.testing.assert_array_equal(td.rows[:51, 0], np.arange(51))
    np.testing.assert_array_equal(td.velocities[:, -1], 0.0)
    total = td.positions[:, -1] - td.positions[:, 0]
    np.testing.assert_allclose(td.velocities.sum(axis=1), total, atol=1e-12)
    d0 = hoap2_demos[0]
    grid = np.linspace(d0.t[0], d0.t[-1], 51)
    np.testing.assert_allclose(td.positions[0, :, 3], np.interp(grid, d0.t, d0.theta[:, 0]), rtol=0, atol=0)
    np.testing.assert_allclose(td.positions[0, :, :3], np.stack([np.interp(grid, d0.t, d0.x[:, j])
                                                                 for j in range(3)], 1), atol=0)
    np.testing.assert_allclose(td.var_data, np.var(td.rows[:, 1:], axis=0), rtol=1e-15)


def test_x_from_fk_when_absent(hoap2_demos, hoap2):
    bare = [Demonstration(d.t, d.theta) for d in hoap2_demos]
    td = training_data(bare, n_steps=40, robot="hoap2")
    np.testing.assert_allclose(td.positions[..., :3], hoap2.fk(td.positions[..., 3:]), atol=1e-15)


def test_default_n_steps(paper1d_demos):
    mean = np.mean([d.duration for d in paper1d_demos])
    assert default_n_steps(paper1d_demos) == round(mean / 0.01)
    model = train(paper1d_demos, n_components=3)
    assert model.n_steps == round(mean / 0.01)
    np.testing.assert_allclose(model.start, np.mean([d.theta[0] for d in paper1d_demos], axis=0))
    np.testing.assert_allclose(model.end, np.mean([d.theta[-1] for d in paper1d_demos], axis=0))


def test_train_rejects_inconsistent_sets(paper1d_demos, hoap2_demos):
    with pytest.raises(ValueError, match="joints"):
        train([paper1d_demos[0], hoap2_demos[0]], n_components=2)
    with pytest.raises(ValueError, match="no robot was given"):
        train(hoap2_demos, n_components=2)
    with pytest.raises(ValueError, match="no demonstrations"):
        train([], n_components=2)
    with pytest.raises(ValueError, match="robot 'hoap2' has 5 joints"):
        train(paper1d_demos, n_components=2, robot="hoap2")


def test_every_demonstration_is_used(paper1d_demos):
    model = train(paper1d_demos, n_components=3)
    assert model.info["n_demos"] == len(paper1d_demos)
    assert model.info["n_rows"] == len(paper1d_demos) * (model.n_steps + 1)


# ---- persistence -----------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["model_paper1d", "model_hoap2"])
def test_model_save_load_lossless(which, request, tmp_path):
    model: Model = request.getfixturevalue(which)
    path = tmp_path / "m.npz"
    model.save(path)
    back = Model.load(path)
    for name in ("priors", "means", "covs", "start", "end", "var_data"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    for name in ("n_steps", "m", "n", "tick", "variance", "modulation", "eps_rel", "reg", "log_likelihood",
                 "bic", "info"):
        assert getattr(back, name) == getattr(model, name), name
    assert (back.robot is None) == (model.robot is None)
    if model.robot is not None:
        np.testing.assert_array_equal(back.robot.fk(back.robot.rest), model.robot.fk(model.robot.rest))
    back.save(tmp_path / "again.npz")
    assert (tmp_path / "again.npz").read_bytes() == path.read_bytes()


# ---- property: monotone on arbitrary data ----------------------------------------------------------


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 6), dim=st.integers(1, 5),
       init=st.sampled_from(["slices", "kmeans++"]), reg=st.sampled_from([1e-6, 1e-3, 1e-1]))
def test_objective_monotone_property(seed, k, dim, init, reg):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(k * 8, 200))
    data = rng.standard_t(3, size=(n, dim)) * rng.uniform(1e-4, 1e2, dim)  # heavy tails, mixed scales
    data[:, 0] = np.sort(rng.uniform(0, 100, n))
    if dim > 2 and rng.random() < 0.3:
        data[:, 2] = data[:, 1]  # a duplicated dimension
    try:
        fit = fit_gmm(data, k, init=init, seed=seed, reg=reg, max_iter=150)
    except GmmError as exc:
        assert f"K={k}" in str(exc)
        return
    assert np.all(np.isfinite(fit.objective)) and np.all(np.isfinite(fit.covs))
    assert_monotone(fit.objective)
