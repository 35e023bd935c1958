"""The benchmark's training section (bench/bench.py): dsmod's EM beside scikit-learn, the baseline's and gmr."""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_tools import BUILD, DEMOS, TARGET_TRAIN_RATIO, _baseline_label, log, verdict


# ---- section: training -----------------------------------------------------------------------------------
def _slice_init(x: np.ndarray, k: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dsmod's default initialisation (numerics.md §2): K equal time slices of column 0, the last closed;
    priors equal, μ and (scatter + Ψ)/N_k of each slice."""
    t = x[:, 0]
    T = t.max()
    lab = np.minimum((t * k / T).astype(int), k - 1)
    means = np.stack([x[lab == i].mean(axis=0) for i in range(k)])
    covs = np.stack([((x[lab == i] - means[i]).T @ (x[lab == i] - means[i]) + np.diag(psi)) / np.sum(lab == i)
                     for i in range(k)])
    return np.full(k, 1.0 / k), means, covs


def mean_loglik(x: np.ndarray, priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> float:
    """Bare mean log-likelihood of a full-covariance GMM, by Cholesky (one evaluator for every fit; the
    covariances are far from isotropic, so no eigenvalue-relative singularity test)."""
    from scipy.linalg import cholesky, solve_triangular
    from scipy.special import logsumexp

    dim = x.shape[1]
    cols = []
    for p, mu, c in zip(priors, means, covs, strict=True):
        low = cholesky(c, lower=True)
        z = solve_triangular(low, (x - mu).T, lower=True)
        logdet = 2.0 * np.sum(np.log(np.diag(low)))
        cols.append(np.log(p) - 0.5 * (dim * np.log(2 * np.pi) + logdet + np.sum(z * z, axis=0)))
    return float(np.mean(logsumexp(np.stack(cols, axis=1), axis=1)))


def _timed(fn: Callable[[], Any], runs: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def section_training(work: Path, smoke: bool) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    # one BLAS thread for all: on a 2-core machine shared with other work, threaded BLAS mostly measures
    # contention
    with threadpool_limits(limits=1):
        return _training(smoke)


def _peak_bytes(fn: Callable[[], Any]) -> int:
    """Peak of the memory allocated during ``fn()`` (tracemalloc: numpy's buffers included)."""
    import tracemalloc

    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        fn()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def _interleaved(fns: dict[str, Callable[[], Any]], runs: int) -> tuple[dict[str, list[float]], dict[str, list[float]],
                                                                        dict[str, Any]]:
    """Run every function ``runs`` times, round by round (so that a slow phase of a shared machine hits all
    alike); wall and CPU seconds of each run, and the last result of each."""
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    last: dict[str, Any] = {}
    for _ in range(runs):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            last[name] = fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    return wall, cpu, last


def _training(smoke: bool) -> dict[str, Any]:
    import warnings

    import baseline
    import gmr as gmr_pkg
    from dsmod import load_demos
    from dsmod.core.gmm import fit_gmm, prior_psi
    from dsmod.core.train import training_data
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    old = baseline.gmm_module(baseline.source(BUILD))
    k = 8
    tol = 1e-8
    max_iter = 500
    runs = 1 if smoke else 7
    demos = load_demos(DEMOS)
    rows = training_data(demos, robot="hoap2").rows
    if smoke:
        rows = rows[::4]
    n, dim = rows.shape
    res: dict[str, Any] = {"N": n, "D": dim, "K": k, "tol": tol, "runs": runs, "baseline_rev": baseline.BASELINE_REV}

    # sklearn and gmr fit the standardised rows (their covariance floor is absolute, the columns differ by
    # ~10 orders of magnitude); their models are mapped back to the raw units and scored like dsmod's.
    mu, sd = rows.mean(axis=0), rows.std(axis=0)
    z = (rows - mu) / sd
    psi = prior_psi(rows)
    w0, m0, c0 = _slice_init(rows, k, psi)
    m0z = (m0 - mu) / sd
    c0z = c0 / np.outer(sd, sd)

    def back(priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, ...]:
        return priors, means * sd + mu, covs * np.outer(sd, sd)[None]

    # dsmod stops at |ΔL| ≤ tol·|L| (L summed over rows); sklearn at |Δ mean lower bound| < tol_sk: equal when
    # tol_sk = tol·|L/N| (evaluated at dsmod's optimum, in the standardised units sklearn sees)
    ref = fit_gmm(rows, k, tol=tol, max_iter=max_iter)
    tol_sk = tol * abs(mean_loglik(rows, ref.priors, ref.means, ref.covs) + float(np.sum(np.log(sd))))
    res["tol_sklearn"] = tol_sk
    r_diff = 1e-6

    def sk(data: np.ndarray = z, iters: int = max_iter, t: float = tol_sk,
           init: tuple[np.ndarray, np.ndarray, np.ndarray] = (w0, m0z, c0z)) -> Any:
        g = GaussianMixture(n_components=k, covariance_type="full", tol=t, max_iter=iters, reg_covar=1e-6,
                            random_state=0, weights_init=init[0], means_init=init[1],
                            precisions_init=np.linalg.inv(init[2]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return g.fit(data)

    def gm() -> Any:
        g2 = gmr_pkg.GMM(n_components=k, priors=w0.copy(), means=m0z.copy(), covariances=c0z.copy(),
                         random_state=0)
        return g2.from_samples(z, R_diff=r_diff, n_iter=max_iter)

    fns = {"dsmod": lambda: fit_gmm(rows, k, tol=tol, max_iter=max_iter), "sklearn": sk,
           "baseline": lambda: old.fit_gmm(rows, k, tol=tol, max_iter=max_iter), "gmr": gm}
    log(f"training: {runs} interleaved rounds of dsmod, scikit-learn, the baseline's dsmod, gmr")
    wall, cpu, last = _interleaved(fns, runs)
    log("training: peak memory (tracemalloc)")
    peak = {name: _peak_bytes(fn) for name, fn in fns.items() if name != "gmr"}
    fit, g, bfit, g2 = last["dsmod"], last["sklearn"], last["baseline"], last["gmr"]
    for name, f in (("dsmod", fit), ("baseline", bfit)):
        res[name] = {"mean_ll": mean_loglik(rows, f.priors, f.means, f.covs), "iters": f.n_iter,
                     "converged": bool(f.converged)}
    res["sklearn"] = {"mean_ll": mean_loglik(rows, *back(g.weights_, g.means_, g.covariances_)),
                      "iters": int(g.n_iter_), "converged": bool(g.converged_), "reg_covar": 1e-6}
    try:
        ll_g = mean_loglik(rows, *back(g2.priors, g2.means, g2.covariances))
    except (ValueError, np.linalg.LinAlgError) as exc:
        ll_g = float("nan")
        res["gmr_error"] = str(exc).splitlines()[0]
    res["gmr"] = {"mean_ll": ll_g, "iters": None, "R_diff": r_diff}
    for name in fns:
        res[name].update(time_s=statistics.median(wall[name]), cpu_s=statistics.median(cpu[name]),
                         times_s=wall[name], peak_bytes=peak.get(name))

    # scaling: the same demonstrations resampled finer (N = 6 (T + 1) rows), a fixed number of iterations
    n_steps = (165, 499) if smoke else (165, 499, 1665, 4999, 16665)
    iters = 5 if smoke else 20
    log(f"training: scaling, N = {', '.join(str(6 * (t + 1)) for t in n_steps)} rows, {iters} iterations each")
    scale = []
    for t_steps in n_steps:
        x = training_data(demos, n_steps=t_steps, robot="hoap2").rows
        xm, xs = x.mean(axis=0), x.std(axis=0)
        xz = (x - xm) / xs
        wi, mi, ci = _slice_init(x, k, prior_psi(x))
        ini = (wi, (mi - xm) / xs, ci / np.outer(xs, xs))
        row: dict[str, Any] = {"N": int(x.shape[0])}
        w, c, out = _interleaved({"dsmod": lambda x=x: fit_gmm(x, k, tol=0.0, max_iter=iters),
                                  "sklearn": lambda xz=xz, ini=ini: sk(xz, iters, 0.0, ini)}, 1 if smoke else 3)
        row["dsmod_iter_ms"] = 1e3 * statistics.median(c["dsmod"]) / (out["dsmod"].n_iter + 1)
        row["sklearn_iter_ms"] = 1e3 * statistics.median(c["sklearn"]) / out["sklearn"].n_iter_
        row["dsmod_iter_wall_ms"] = 1e3 * statistics.median(w["dsmod"]) / (out["dsmod"].n_iter + 1)
        row["dsmod_peak"] = _peak_bytes(lambda x=x: fit_gmm(x, k, tol=0.0, max_iter=2))
        row["sklearn_peak"] = _peak_bytes(lambda xz=xz, ini=ini: sk(xz, 2, 0.0, ini))
        scale.append(row)
    ns = np.array([r["N"] for r in scale], dtype=float)
    ts = np.array([r["dsmod_iter_ms"] for r in scale])
    slope, icpt = np.polyfit(ns, ts, 1)
    pred = slope * ns + icpt
    r2 = 1.0 - float(np.sum((ts - pred) ** 2)) / float(np.sum((ts - ts.mean()) ** 2))
    res["scaling"] = {"rows": scale, "iters": iters, "slope_us_per_row": 1e3 * float(slope),
                      "intercept_ms": float(icpt), "r2": r2}
    res["load"] = os.getloadavg()
    return res


def render_training(r: dict[str, Any]) -> list[str]:
    d, s, g, b = r["dsmod"], r["sklearn"], r["gmr"], r["baseline"]
    bl = _baseline_label(r["baseline_rev"])
    n = r["N"]

    def mem(x: dict[str, Any]) -> str:
        return "–" if x.get("peak_bytes") is None else f"{x['peak_bytes'] / n:,.0f}"

    out = [
        f"Rows of data/demos/hoap2_reach via dsmod.core.train.training_data (N = {n}, D = {r['D']}: t and 8 "
        f"velocities), K = {r['K']}, at most 500 iterations, the same initialisation for all (dsmod's "
        f"default: {r['K']} equal time slices). Wall and CPU time = medians of {r['runs']} fits each, the "
        "implementations interleaved round by round; log-likelihood = the bare mean log-likelihood per row of the "
        "final mixture on the raw rows, by one evaluator (scipy); peak memory = tracemalloc's peak during one "
        "fit, per row. BLAS limited to one thread for all (threadpoolctl).",
        "",
        "| implementation | wall time [ms] | CPU time [ms] | wall × dsmod | mean log-likelihood per row | "
        "iterations | peak memory [B / row] | stopping rule |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
        f"| dsmod.core.gmm.fit_gmm (MAP-EM, log-domain) | {d['time_s'] * 1e3:,.1f} | {d['cpu_s'] * 1e3:,.1f} | 1.00 | "
        f"{d['mean_ll']:.4f} | {d['iters']} | {mem(d)} | \\|ΔL\\| ≤ {r['tol']:g}·\\|L\\|"
        f"{'' if d['converged'] else ' (not converged)'} |",
        f"| scikit-learn GaussianMixture (full) | {s['time_s'] * 1e3:,.1f} | {s['cpu_s'] * 1e3:,.1f} | "
        f"{s['time_s'] / d['time_s']:.2f} | {s['mean_ll']:.4f} | {s['iters']} | {mem(s)} | \\|Δ mean bound\\| < "
        f"{r['tol_sklearn']:.2g} (= tol·\\|L/N\\|), reg_covar {s['reg_covar']:g}"
        f"{'' if s['converged'] else ' (not converged)'} |",
        f"| baseline {bl}: dsmod.gmm.fit_gmm | {b['time_s'] * 1e3:,.1f} | {b['cpu_s'] * 1e3:,.1f} | "
        f"{b['time_s'] / d['time_s']:.2f} | {b['mean_ll']:.4f} | {b['iters']} | {mem(b)} | as dsmod |",
        f"| gmr package GMM.from_samples | {g['time_s'] * 1e3:,.1f} | {g['cpu_s'] * 1e3:,.1f} | "
        f"{g['time_s'] / d['time_s']:.2f} | {g['mean_ll']:.4f} | – | – | ‖ΔR‖_F < {g['R_diff']:g} "
        "(responsibilities; gmr has no likelihood rule) |",
        "",
        "sklearn and gmr fit the z-scored rows (their covariance floor is absolute and the columns differ by "
        "about ten orders of magnitude; dsmod's prior Ψ is relative to each column's variance, so it needs no "
        "scaling) and their mixtures are mapped back to the raw units before scoring.",
    ]
    if "gmr_error" in r:
        out.append(f"gmr's final mixture could not be scored: {r['gmr_error']}.")
    ratio = d["time_s"] / s["time_s"]
    out.append(f"- Target wall time ≤ {TARGET_TRAIN_RATIO:g}× scikit-learn's: {d['time_s'] * 1e3:.1f} vs "
               f"{s['time_s'] * 1e3:.1f} ms = {ratio:.2f}× (CPU {d['cpu_s'] / s['cpu_s']:.2f}×; per run: dsmod "
               + ", ".join(f"{t * 1e3:.0f}" for t in d["times_s"]) + " ms, scikit-learn "
               + ", ".join(f"{t * 1e3:.0f}" for t in s["times_s"]) + f" ms) — {verdict(ratio, TARGET_TRAIN_RATIO)}.")
    out.append(f"- Target log-likelihood per row ≥ scikit-learn's: {d['mean_ll']:.4f} vs {s['mean_ll']:.4f} — "
               f"{verdict(d['mean_ll'], s['mean_ll'] - 1e-9, lower_is_better=False)}.")
    if d.get("peak_bytes") is not None and s.get("peak_bytes") is not None:
        out.append(f"- Target peak memory ≤ scikit-learn's: {d['peak_bytes'] / n:,.0f} vs {s['peak_bytes'] / n:,.0f} "
                   f"B / row — {verdict(d['peak_bytes'], s['peak_bytes'])}.")
    sc = r.get("scaling")
    if sc:
        out += ["", f"Scaling: the same demonstrations resampled finer (N = 6·(T + 1) rows), {sc['iters']} EM "
                "iterations each (tol = 0), both from the equal-time-slice initialisation; time per iteration = "
                "median CPU time of the fit (3 interleaved rounds) / iterations (CPU time: on this shared machine "
                "the wall time of one fit mostly measures the other work).", "",
                "| rows N | dsmod ms / iteration | dsmod µs / row / iteration | scikit-learn ms / iteration | "
                "dsmod / sklearn | dsmod peak [B / row] | scikit-learn peak [B / row] |",
                "|---:|---:|---:|---:|---:|---:|---:|"]
        for row in sc["rows"]:
            out.append(f"| {row['N']:,} | {row['dsmod_iter_ms']:,.2f} | {1e3 * row['dsmod_iter_ms'] / row['N']:.2f} | "
                       f"{row['sklearn_iter_ms']:,.2f} | "
                       f"{row['dsmod_iter_ms'] / row['sklearn_iter_ms']:.2f} | {row['dsmod_peak'] / row['N']:,.0f} | "
                       f"{row['sklearn_peak'] / row['N']:,.0f} |")
        out.append(f"Linear in N: dsmod's time per iteration = {sc['slope_us_per_row']:.2f} µs per row "
                   f"{'+' if sc['intercept_ms'] >= 0 else '−'} {abs(sc['intercept_ms']):.2f} ms (least squares), "
                   f"R² = {sc['r2']:.4f}" + (" (linear)." if sc["r2"] >= 0.99 else " — **not linear**."))
    load = r.get("load")
    if load:
        out.append(f"Load average at the end of the section: {', '.join(f'{v:.2f}' for v in load)}.")
    return out


