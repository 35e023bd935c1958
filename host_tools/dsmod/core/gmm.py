"""Gaussian mixture models by MAP-EM, exactly as docs/numerics.md §2.

The covariance floor enters as a prior on each covariance: ``Σ_k = (scatter_k + Ψ) / N_k`` with
``Ψ = reg · diag(var(data))``. EM then maximises the objective

    L = Σ_n log Σ_k π_k N(v_n; μ_k, Σ_k) − ½ Σ_k tr(Ψ Σ_k⁻¹)

which never decreases from one iteration to the next (``GmmFit.objective`` holds it per iteration, the
first entry being the initialisation). The E-step is in the log domain (log-sum-exp shifted by each row's
largest term), the log-density comes from a Cholesky factor (LAPACK potrf/trtri through
scipy.linalg.lapack: scipy's solve_triangular wrapper costs ~0.3 ms per call, more than the whole E-step).

Cost and memory: both steps walk the rows in blocks (at most ``_BLOCK`` rows, at least two blocks) through
buffers allocated once per step, so that beyond the data and the N × K responsibilities the memory is
O(block · K · D), whatever N. The E-step computes every component's Mahalanobis terms of a block with one
GEMM and turns the log-densities into responsibilities in place (one exp per entry: the log-sum-exp and
the responsibilities share it); the M-step gets all K scatter
matrices of a block from one GEMM of the responsibility-weighted, mean-centred rows, as raw second moments
about the data mean x̄ minus N_k (μ_k − x̄)(μ_k − x̄)ᵀ (the same Σ_k as the centred sum; the rounding of the
subtraction, ≲ ε·N_k·|μ_k − x̄|², is far below the prior Ψ that every Σ_k carries).

Degenerate data: a dimension whose variance is (numerically) zero — a joint that never moves — would make
Ψ singular there, so each entry of ``diag(var)`` is floored at ``min_var`` (default 1e-12 in data units,
i.e. a velocity spread of 1e-6 per tick) before it is scaled by ``reg``. A component that loses its data
(``N_k < 1e-8 N``) or a K larger than the data supports ends in :class:`GmmError` naming K, never in a NaN
model.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dpotrf, dtrtri

__all__ = ["GmmFit", "GmmError", "fit_gmm", "select_k", "log_densities", "n_parameters", "MIN_VAR", "CRITERIA",
           "KSelection", "choose_k", "bic_elbow", "edge_warning"]

MIN_VAR = 1e-12
_EMPTY = 1e-8  # N_k below _EMPTY · N: the component cannot be estimated
_BLOCK = 2048  # rows per block of the E- and M-step (bounds the temporaries to O(_BLOCK · K · D))
_MIN_BLOCKS = 3  # from 64 rows on


def _block_rows(n: int) -> int:
    """Rows per block: at most _BLOCK, and at least _MIN_BLOCKS blocks from 64 rows on (the temporaries of
    one block, 8·K·D bytes a row, then stay below 1/_MIN_BLOCKS of N·K·D)."""
    blocks = max(_MIN_BLOCKS if n >= 64 else 1, -(-n // _BLOCK))
    return -(-n // blocks)
_LOG2PI = float(np.log(2.0 * np.pi))

Init = Literal["slices", "kmeans++"]
Progress = Callable[[str], None]


class GmmError(ValueError):
    """EM cannot fit this K to this data (empty component, too few distinct rows, singular covariance)."""

    def __init__(self, k: int, message: str) -> None:
        super().__init__(f"K={k}: {message}")
        self.k = k


@dataclass
class GmmFit:
    """Result of :func:`fit_gmm`. ``log_likelihood`` is the bare total log-likelihood of the data at the
    returned parameters; ``objective`` the MAP objective after initialisation and after every EM
    iteration (``objective[-1]`` belongs to the returned parameters)."""

    priors: NDArray[np.float64]  # (K,)
    means: NDArray[np.float64]  # (K, D)
    covs: NDArray[np.float64]  # (K, D, D)
    objective: NDArray[np.float64]  # (n_iter + 1,)
    log_likelihood: float
    bic: float
    n_iter: int
    converged: bool
    psi: NDArray[np.float64]  # (D,) diagonal of the prior Ψ
    n_samples: int
    info: dict = field(default_factory=dict)

    @property
    def n_components(self) -> int:
        return int(self.priors.shape[0])

    def __repr__(self) -> str:
        return (f"GmmFit(K={self.n_components}, D={self.means.shape[1]}, N={self.n_samples}, {self.n_iter} EM "
                f"iterations{'' if self.converged else ' (not converged)'}, log-likelihood "
                f"{self.log_likelihood:.6g}, BIC {self.bic:.6g})")


def n_parameters(k: int, dim: int) -> int:
    """Free parameters of a full-covariance GMM: (K − 1) + K·D + K·D(D+1)/2."""
    return (k - 1) + k * dim + k * dim * (dim + 1) // 2


def _factor(covs: NDArray[np.float64], k_total: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lower Cholesky factors L_k of Σ_k (one batched potrf), their inverses (trtri) and log det Σ_k."""
    kk, dim, _ = covs.shape
    if not np.all(np.isfinite(covs)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(covs.reshape(kk, -1)), axis=1))[0])
        raise GmmError(k_total, f"covariance of component {bad} is not finite")
    try:
        low = np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        low = np.empty_like(covs)
        for k in range(kk):  # name the component
            lk, info = dpotrf(covs[k], lower=1, clean=1)
            if info != 0:
                raise GmmError(k_total, f"covariance of component {k} is not positive definite") from None
            low[k] = lk
    linv = np.empty_like(covs)
    for k in range(kk):
        li, info = dtrtri(low[k], lower=1)
        if info != 0:
            raise GmmError(k_total, f"covariance of component {k} is singular")
        linv[k] = li
    logdet = 2.0 * np.sum(np.log(np.diagonal(low, axis1=1, axis2=2)), axis=1)
    return linv, logdet


def _log_densities(data: NDArray[np.float64], means: NDArray[np.float64], linv: NDArray[np.float64],
                   logdet: NDArray[np.float64]) -> NDArray[np.float64]:
    n, dim = data.shape
    kk = means.shape[0]
    # z_k = L_k⁻¹(v − μ_k) for all k in one GEMM: [v] @ [L_1⁻ᵀ … L_K⁻ᵀ] − [μ_k L_k⁻ᵀ]
    lt = np.ascontiguousarray(np.transpose(linv, (2, 0, 1)).reshape(dim, kk * dim))  # block k = L_k⁻ᵀ
    offs = np.einsum("kd,ked->ke", means, linv).reshape(kk * dim)
    z = data @ lt
    z -= offs
    z = z.reshape(n, kk, dim)
    maha = np.einsum("nkd,nkd->nk", z, z)
    return -0.5 * (dim * _LOG2PI + logdet[None, :] + maha)


def log_densities(data: ArrayLike, means: ArrayLike, covs: ArrayLike) -> NDArray[np.float64]:
    """log N(v_n; μ_k, Σ_k) for every row n and component k → (N, K), from Cholesky factors."""
    c = np.asarray(covs, dtype=float)
    linv, logdet = _factor(c, c.shape[0])
    return _log_densities(np.asarray(data, dtype=float), np.asarray(means, dtype=float), linv, logdet)


def _prior_term(psi: NDArray[np.float64], linv: NDArray[np.float64]) -> float:
    """−½ Σ_k tr(Ψ Σ_k⁻¹) with Ψ diagonal: Σ⁻¹ = L⁻ᵀL⁻¹, so diag(Σ⁻¹)_j = Σ_i (L⁻¹)_ij²."""
    return -0.5 * float(np.sum(psi[None, :] * np.sum(linv**2, axis=1)))


def _statistics(
    data: NDArray[np.float64], resp: NDArray[np.float64], psi: NDArray[np.float64], k_total: int,
    center: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """M-step: π, μ, Σ = (scatter + Ψ)/N_k from responsibilities (N, K); ``center`` = the data mean x̄ (the
    scatter is summed about it, block by block, see the module docstring)."""
    n, dim = data.shape
    kk = resp.shape[1]
    nk = resp.sum(axis=0)
    small = np.flatnonzero(nk < _EMPTY * n)
    if small.size:
        raise GmmError(
            k_total,
            f"component {int(small[0])} has no data (N_k = {nk[small[0]]:.3g} of {n} rows): "
            "K is larger than the data supports",
        )
    xbar = data.mean(axis=0) if center is None else center
    priors = nk / n
    means = (resp.T @ data) / nk[:, None]
    scatter = np.zeros((kk * dim, dim))
    step = _block_rows(n)
    xc_buf = np.empty((step, dim))
    rw_buf = np.empty((step, kk, dim))
    for s in range(0, n, step):
        c = min(step, n - s)
        xc = np.subtract(data[s:s + c], xbar, out=xc_buf[:c])
        rw = np.multiply(resp[s:s + c, :, None], xc[:, None, :], out=rw_buf[:c])  # r_nk (x_n − x̄)
        scatter += rw.reshape(c, kk * dim).T @ xc
    covs = scatter.reshape(kk, dim, dim)
    mc = means - xbar
    covs -= nk[:, None, None] * (mc[:, :, None] * mc[:, None, :])
    covs = 0.5 * (covs + np.transpose(covs, (0, 2, 1)))
    covs[:, np.arange(dim), np.arange(dim)] += psi
    covs /= nk[:, None, None]
    return priors, means, covs


def _estep(data: NDArray[np.float64], priors: NDArray[np.float64], means: NDArray[np.float64],
           linv: NDArray[np.float64], logdet: NDArray[np.float64], resp: NDArray[np.float64]) -> float:
    """Responsibilities into ``resp`` (N, K), block by block; returns the total log-likelihood
    Σ_n log Σ_k π_k N(v_n; μ_k, Σ_k)."""
    n, dim = data.shape
    kk = means.shape[0]
    lt = np.ascontiguousarray(np.transpose(linv, (2, 0, 1)).reshape(dim, kk * dim))  # block k = L_k⁻ᵀ
    offs = np.einsum("kd,ked->ke", means, linv).reshape(kk * dim)
    const = np.log(priors) - 0.5 * (dim * _LOG2PI + logdet)
    ll = 0.0
    step = _block_rows(n)
    z_buf = np.empty((step, kk * dim))
    for s in range(0, n, step):
        c = min(step, n - s)
        z = np.matmul(data[s:s + c], lt, out=z_buf[:c])
        z -= offs
        z *= z
        lp = resp[s:s + c]
        np.sum(z.reshape(c, kk, dim), axis=2, out=lp)  # Mahalanobis terms
        lp *= -0.5
        lp += const  # log π_k + log N(v_n; μ_k, Σ_k)
        top = lp.max(axis=1, keepdims=True)
        lp -= top
        np.exp(lp, out=lp)
        tot = lp.sum(axis=1, keepdims=True)
        ll += float(np.sum(np.log(tot))) + float(np.sum(top))
        lp /= tot
    return ll


def _init_slices(data: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """Hard responsibilities of K equal slices of column 0 (t): [t0 + jΔ, t0 + (j+1)Δ), the last closed."""
    t = data[:, 0]
    t0, t1 = float(t.min()), float(t.max())
    if not t1 > t0:
        raise GmmError(k, "the time column is constant: equal-time-slice initialisation impossible")
    edges = t0 + (t1 - t0) * np.arange(k + 1) / k
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, k - 1)
    counts = np.bincount(idx, minlength=k)
    if np.any(counts == 0):
        raise GmmError(k, f"time slice {int(np.flatnonzero(counts == 0)[0])} is empty: "
                          "K is larger than the data supports")
    resp = np.zeros((data.shape[0], k))
    resp[np.arange(data.shape[0]), idx] = 1.0
    return resp


def _init_kmeanspp(data: NDArray[np.float64], k: int, seed: int, psi: NDArray[np.float64],
                   lloyd_iters: int = 100) -> NDArray[np.float64]:
    """Greedy k-means++ seeds, then Lloyd iterations on unit-spread columns → hard responsibilities."""
    rng = np.random.default_rng(seed)
    scale = np.sqrt(np.maximum(np.var(data, axis=0), psi))
    z = data / scale
    n = z.shape[0]
    centers = np.empty((k, z.shape[1]))
    centers[0] = z[rng.integers(n)]
    d2 = np.sum((z - centers[0]) ** 2, axis=1)
    trials = 2 + int(np.log(k))  # greedy k-means++ (Arthur & Vassilvitskii; as scikit-learn does)
    for j in range(1, k):
        total = d2.sum()
        if not total > 0:
            raise GmmError(k, f"only {j} distinct rows: K is larger than the data supports")
        cand = rng.choice(n, size=trials, p=d2 / total)
        cand_d2 = np.minimum(d2[None, :], np.sum((z[None, :, :] - z[cand][:, None, :]) ** 2, axis=2))
        best = int(np.argmin(cand_d2.sum(axis=1)))
        centers[j] = z[cand[best]]
        d2 = cand_d2[best]
    labels = np.full(n, -1)
    for _ in range(lloyd_iters):
        dist = np.sum(z**2, axis=1)[:, None] - 2.0 * z @ centers.T + np.sum(centers**2, axis=1)[None, :]
        new = np.argmin(dist, axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centers)
        np.add.at(sums, labels, z)
        keep = counts > 0
        centers[keep] = sums[keep] / counts[keep, None]
    counts = np.bincount(labels, minlength=k)
    if np.any(counts == 0):
        raise GmmError(k, "k-means++ left a cluster empty: K is larger than the data supports")
    resp = np.zeros((n, k))
    resp[np.arange(n), labels] = 1.0
    return resp


def prior_psi(data: ArrayLike, reg: float = 1e-3, min_var: float = MIN_VAR) -> NDArray[np.float64]:
    """Ψ = reg · diag(max(var(v_j), min_var)) (population variance over the rows)."""
    return reg * np.maximum(np.var(np.asarray(data, dtype=float), axis=0), min_var)


def fit_gmm(
    data: ArrayLike,
    n_components: int,
    reg: float = 1e-3,
    tol: float = 1e-8,
    max_iter: int = 500,
    init: Init = "slices",
    seed: int = 0,
    progress: Progress | None = None,
    min_var: float = MIN_VAR,
    progress_every: int = 25,
) -> GmmFit:
    """Fit a K-component full-covariance GMM to ``data`` (N, D) by MAP-EM (numerics.md §2).

    ``init="slices"`` (default, deterministic) cuts the first column into K equal slices;
    ``init="kmeans++"`` uses k-means++ seeds (numpy Generator seeded with ``seed``) and Lloyd iterations on
    the standardised columns. ``progress`` receives one-line messages (every ``progress_every`` iterations
    and at the end). Raises :class:`GmmError` (a ValueError) when K cannot be estimated from the data.
    """
    x = np.asarray(data, dtype=float)
    k = int(n_components)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"GMM data must be a non-empty (N, D) matrix, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("GMM data contains NaN or infinite values")
    n, dim = x.shape
    if k < 1:
        raise ValueError(f"K must be at least 1, got {k}")
    if k > n:
        raise GmmError(k, f"more components than the {n} data rows")
    if not reg > 0:
        raise ValueError(f"reg must be positive, got {reg}")
    if init not in ("slices", "kmeans++"):
        raise ValueError(f"init must be 'slices' or 'kmeans++', got {init!r}")
    psi = prior_psi(x, reg, min_var)
    xbar = x.mean(axis=0)
    resp = _init_slices(x, k) if init == "slices" else _init_kmeanspp(x, k, seed, psi)
    priors, means, covs = _statistics(x, resp, psi, k, xbar)

    history: list[float] = []
    converged = False
    n_iter = 0
    while True:
        linv, logdet = _factor(covs, k)
        ll = _estep(x, priors, means, linv, logdet, resp)
        obj = ll + _prior_term(psi, linv)
        if not np.isfinite(obj):
            raise GmmError(k, "EM objective is not finite")
        history.append(obj)
        if len(history) >= 2 and abs(history[-1] - history[-2]) <= tol * abs(history[-1]):
            converged = True
            break
        if n_iter >= max_iter:
            break
        if progress is not None and n_iter > 0 and n_iter % progress_every == 0:
            progress(f"K={k}: EM iteration {n_iter}, objective {obj:.6g}, log-likelihood {ll:.6g}")
        priors, means, covs = _statistics(x, resp, psi, k, xbar)
        n_iter += 1

    bic = -2.0 * ll + n_parameters(k, dim) * np.log(n)
    if progress is not None:
        progress(f"K={k}: {n_iter} EM iterations{'' if converged else ' (max_iter reached)'}, "
                 f"log-likelihood {ll:.6g} ({ll / n:.4f} per row), BIC {bic:.6g}")
    return GmmFit(
        priors=priors, means=means, covs=covs, objective=np.asarray(history), log_likelihood=ll,
        bic=float(bic), n_iter=n_iter, converged=converged, psi=psi, n_samples=n,
        info={"init": init, "seed": int(seed), "reg": float(reg)},
    )


CRITERIA = ("bic", "elbow", "heldout")
Criterion = Literal["bic", "elbow", "heldout"]
_CRITERION_NAMES = {"bic": "BIC", "elbow": "BIC elbow", "heldout": "held-out likelihood"}


@dataclass
class KSelection:
    """What :func:`select_k` measured: per K the BIC of the fit to all rows and, for ``criterion="heldout"``,
    the mean held-out log-likelihood per row (None where K could not be fitted); the chosen K and why."""

    criterion: str
    k: int
    bic: dict[int, float | None]
    heldout: dict[int, float | None] = field(default_factory=dict)
    at_edge: str = ""  # "" or the warning that the chosen K is at an end of the searched range

    def __repr__(self) -> str:
        ks = sorted(self.bic)
        skipped = [k for k in ks if self.bic[k] is None]
        return (f"KSelection(criterion={self.criterion!r}, K={self.k} of {ks[0]}..{ks[-1]}"
                f"{f', skipped {skipped}' if skipped else ''}{f', warning: {self.at_edge}' if self.at_edge else ''})")

    def table(self) -> dict[str, dict[str, float | None]]:
        """JSON-ready ``{"bic": {"2": ..}, "heldout": {..}}`` (the model file's ``info["k_selection"]``)."""
        out: dict[str, dict[str, float | None]] = {"bic": {str(k): v for k, v in self.bic.items()}}
        if self.heldout:
            out["heldout"] = {str(k): v for k, v in self.heldout.items()}
        return out


def bic_elbow(bic: dict[int, float | None]) -> int:
    """The K where the BIC curve bends most (the "kneedle" rule): on the curve's running minimum over the
    fitted K (the lowest BIC of any K up to each one), both axes scaled to [0, 1], the K farthest below the
    chord from the first K to the last. A curve that falls and then flattens gives the K where it flattens;
    one that falls to a minimum and rises again gives that minimum; one that never falls gives its first K."""
    ks = sorted(k for k, v in bic.items() if v is not None)
    if not ks:
        raise ValueError("no K was fitted")
    env = np.minimum.accumulate(np.array([bic[k] for k in ks], dtype=float))
    if len(ks) < 3 or not env[0] > env[-1]:
        return ks[int(np.argmin(env))]
    kk = np.array(ks, dtype=float)
    u = (kk - kk[0]) / (kk[-1] - kk[0])
    v = (env - env[-1]) / (env[0] - env[-1])  # 1 at the first K, 0 at the last
    below = (1.0 - u) - v  # chord minus curve: positive where the curve is below the chord
    return ks[int(np.argmax(below))]


def _mean_loglik(data: NDArray[np.float64], fit: GmmFit) -> float:
    linv, logdet = _factor(fit.covs, fit.n_components)
    resp = np.empty((data.shape[0], fit.n_components))
    return _estep(data, fit.priors, fit.means, linv, logdet, resp) / data.shape[0]


def edge_warning(k: int, ks: list[int], criterion: str, k_max: int) -> str:
    """The warning for a K chosen at an end of the searched range (empty if it is inside it, or at an end
    that no wider range can pass: K = 1, or ``k_max``, the firmware's maximum)."""
    name = _CRITERION_NAMES.get(criterion, criterion)
    lo, hi = min(ks), max(ks)
    if len(ks) > 1 and k == hi and hi < k_max:
        return (f"K={k} is the top of the searched range {lo}:{hi}: {name} may prefer more components; "
                f"widen the range (the firmware takes up to {k_max})")
    if len(ks) > 1 and k == lo and lo > 1:
        return (f"K={k} is the bottom of the searched range {lo}:{hi}: {name} may prefer fewer components; "
                "widen the range")
    return ""


def select_k(
    data: ArrayLike,
    k_range: Iterable[int] | tuple[int, int] = (2, 10),
    progress: Progress | None = None,
    **kwargs: object,
) -> tuple[GmmFit, dict[int, float | None]]:
    """The lowest BIC over ``k_range``: :func:`choose_k` with ``criterion="bic"``; returns the best fit and
    ``{K: BIC}`` (None for a K that could not be fitted)."""
    fit, sel = choose_k(data, k_range, progress=progress, criterion="bic", **kwargs)  # type: ignore[arg-type]
    return fit, sel.bic


def choose_k(
    data: ArrayLike,
    k_range: Iterable[int] | tuple[int, int] = (2, 10),
    progress: Progress | None = None,
    criterion: Criterion = "bic",
    groups: ArrayLike | None = None,
    k_max: int | None = None,
    **kwargs: object,
) -> tuple[GmmFit, KSelection]:
    """Fit every K of ``k_range`` to all rows and keep the one the criterion picks.

    ``criterion``: ``"bic"`` the lowest BIC (ties keep the smaller K); ``"elbow"`` the BIC curve's elbow
    (:func:`bic_elbow`); ``"heldout"`` the highest mean log-likelihood per row of held-out groups — for each
    group g of ``groups`` (one label per row, e.g. the demonstration; at least two groups), a fit to the other
    groups' rows scores g's rows (ties keep the smaller K). ``k_range`` is a pair ``(lo, hi)`` (inclusive) or
    an iterable of K values. A K that cannot be estimated (on all rows, or for held-out on any fold) is
    skipped with a message and is None in the tables. ``k_max`` (default: the top of the range) is the
    largest K any range may reach, for :func:`edge_warning`; a warning is sent to ``progress`` and kept in
    ``KSelection.at_edge``. Raises ValueError if no K could be fitted.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    ks = _k_values(k_range)
    x = np.asarray(data, dtype=float)
    folds = _heldout_folds(x, groups) if criterion == "heldout" else []
    fits, bic, held = _fit_each_k(x, ks, folds, progress, kwargs)
    if criterion == "bic":
        best = min(fits, key=lambda k: (fits[k].bic, k))
    elif criterion == "elbow":
        best = bic_elbow(bic)
    else:
        best = max((k for k in fits if held.get(k) is not None), key=lambda k: (held[k], -k))
    sel = KSelection(criterion=criterion, k=best, bic=bic, heldout=held,
                     at_edge=edge_warning(best, ks, criterion, max(ks) if k_max is None else int(k_max)))
    if progress is not None:
        if sel.at_edge:
            progress(f"warning: {sel.at_edge}")
        progress(f"{_CRITERION_NAMES[criterion]} selects K={best}")
    return fits[best], sel


def _k_values(k_range: Iterable[int] | tuple[int, int]) -> list[int]:
    """The K values of :func:`choose_k`'s ``k_range``, ascending: a pair (lo, hi) inclusive, or the values."""
    if isinstance(k_range, tuple) and len(k_range) == 2:
        lo, hi = int(k_range[0]), int(k_range[1])
        if lo < 1 or hi < lo:
            raise ValueError(f"bad K range {lo}:{hi}")
        ks = list(range(lo, hi + 1))
    else:
        ks = sorted({int(v) for v in k_range})
    if not ks:
        raise ValueError("empty K range")
    return ks


def _heldout_folds(x: NDArray[np.float64], groups: ArrayLike | None) -> list[tuple[NDArray[np.bool_], str]]:
    """One fold per group of ``groups`` (one label per row of ``x``, at least two groups): its rows and name."""
    if groups is None:
        raise ValueError("criterion 'heldout' needs groups (one label per row)")
    g = np.asarray(groups).reshape(-1)
    if g.shape[0] != x.shape[0]:
        raise ValueError(f"groups has {g.shape[0]} labels for {x.shape[0]} rows")
    labels = list(dict.fromkeys(g.tolist()))
    if len(labels) < 2:
        raise ValueError("criterion 'heldout' needs at least two groups (demonstrations)")
    return [(g == lab, str(lab)) for lab in labels]


def _fit_each_k(x: NDArray[np.float64], ks: list[int], folds: list[tuple[NDArray[np.bool_], str]],
                progress: Progress | None, kwargs: dict[str, object],
                ) -> tuple[dict[int, GmmFit], dict[int, float | None], dict[int, float | None]]:
    """Every K of ``ks`` fitted to all rows (and, with ``folds``, scored on each held-out fold): the fits, the
    BIC and the held-out log-likelihood per row by K (None: K could not be fitted). ValueError if none could."""
    fits: dict[int, GmmFit] = {}
    bic: dict[int, float | None] = {}
    held: dict[int, float | None] = {}
    reasons = []
    for k in ks:
        try:
            # kwargs are fit_gmm's keyword options, passed on as given (an unknown one is its TypeError)
            fit = fit_gmm(x, k, progress=progress, **kwargs)  # type: ignore[arg-type]
            if folds:
                scores = []
                for test, _name in folds:
                    part = fit_gmm(x[~test], k, **kwargs)  # type: ignore[arg-type]
                    scores.append(_mean_loglik(x[test], part) * int(test.sum()))
                held[k] = float(np.sum(scores)) / x.shape[0]
                if progress is not None:
                    progress(f"K={k}: held-out log-likelihood {held[k]:.4f} per row ({len(folds)} folds)")
        except GmmError as exc:
            bic[k] = None
            if folds:
                held[k] = None
            reasons.append(str(exc))
            if progress is not None:
                progress(f"skipping {exc}")
            continue
        fits[k] = fit
        bic[k] = fit.bic
    if not fits:
        raise ValueError("no K in the range could be fitted (" + "; ".join(reasons) + ")")
    return fits, bic, held
