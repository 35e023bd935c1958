"""The paper's figures 2-5 and 7 and the weights over time (:mod:`dsmod.apps.figures`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core.controller import DEFAULT_ALPHA, DEFAULT_BETA, DEFAULT_GAMMA0, ds_update
from ..core.demos import Demonstration
from ..core.model import Model
from ..core.plot import ellipse
from ..core.reproduce import reproduce
from ..core.shape import generalised_path
from ..core.train import training_data
from .fig_common import LIGHT, FigureResult, _plt, _save, velocity_peaks

# ---- Fig. 2: the DS of Eq. 8 -------------------------------------------------------------------------
DS_PARAMS: tuple[tuple[float, float], ...] = (
    (DEFAULT_ALPHA, DEFAULT_BETA),  # the paper's, critically damped (α = 4β)
    (DEFAULT_ALPHA, 0.005),
    (DEFAULT_ALPHA, 0.08),
    (0.04, 0.01),
    (0.16, 0.04),
)


def fig_ds(path: str | Path, params: Sequence[tuple[float, float]] = DS_PARAMS, n_ticks: int = 300,
           start: float = 0.0, goal: float = 1.0) -> FigureResult:
    """Fig. 2: positions over ticks of the DS of Eq. 8, ``v ← ds_update(v, x, g, α, β); x ← x + v`` from
    rest at ``start`` toward ``goal``, for each (α, β) (per-tick gains; ζ = ½√(α/β), α = 4β critical).
    Data: ``x`` (len(params), n_ticks + 1)."""
    plt = _plt()
    xs = np.empty((len(params), n_ticks + 1))
    for i, (a, b) in enumerate(params):
        x, v = np.array([start]), np.zeros(1)
        xs[i, 0] = start
        for k in range(n_ticks):
            v = ds_update(v, x, [goal], a, b)
            x = x + v
            xs[i, k + 1] = x[0]
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ticks = np.arange(n_ticks + 1)
    for i, (a, b) in enumerate(params):
        zeta = 0.5 * np.sqrt(a / b)
        kind = "critical" if np.isclose(zeta, 1.0) else ("under-damped" if zeta < 1 else "over-damped")
        style = dict(lw=2.4, color="k") if i == 0 else dict(lw=1.2)
        ax.plot(ticks, xs[i], label=f"α={a:g}, β={b:g} (ζ={zeta:.2g}, {kind})", **style)
    ax.axhline(goal, color="0.5", ls=":", lw=0.8)
    ax.set(xlabel="tick", ylabel="position", title="Fig. 2 — the dynamical system of Eq. 8 (start 0, goal 1)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"x": xs, "params": list(params)})


# ---- Fig. 3: γ ----------------------------------------------------------------------------------------
def fig_gamma(path: str | Path, model: Model, engine: str = "python") -> FigureResult:
    """Fig. 3: γ_k as the controller computes it in every tick of a reproduction of ``model`` (its tick
    records), over 1.5 T ticks. Data: ``k``, ``gamma`` (the controller's), ``T``, ``gamma0``."""
    plt = _plt()
    T = model.n_steps
    traj = reproduce(model, n_ticks=int(1.5 * T), engine=engine)
    k = traj.ticks[:-1]
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.plot(k, traj.gamma, "k", lw=2)
    ax.axvline(T, color="0.5", ls=":", lw=0.8)
    ax.text(T, DEFAULT_GAMMA0 * 0.9, " T", color="0.4")
    ax.set(xlabel="tick k", ylabel="γ", ylim=(-0.05, DEFAULT_GAMMA0 * 1.05))
    ax.set_title(f"Fig. 3 — modulation factor γ = {DEFAULT_GAMMA0:g}·(max(T−k, 0)/T)²\n"
                 f"T = {T} ticks ({engine} controller)", fontsize=10)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"k": k, "gamma": traj.gamma.copy(), "T": T,
                                           "gamma0": DEFAULT_GAMMA0})


# ---- Fig. 4: the 1-D model and four starts --------------------------------------------------------------
def fig_paper1d(path: str | Path, model: Model, fractions: Sequence[float] = (-0.5, -0.25, 0.25, 0.5),
               engine: str = "python") -> FigureResult:
    """Fig. 4: the generalised 1-D trajectory (solid) and reproductions (dashed) from four starts
    ``start + f·amplitude``; position and velocity panels; the legend counts each velocity's peaks.
    Data: ``reference`` (T+1,), ``reproductions`` list of (N+1,) positions, ``velocities`` list of (N,),
    ``peaks`` list of peak counts, ``final_errors``."""
    plt = _plt()
    if model.d != 1:
        raise ValueError(f"Fig. 4 needs a 1-D model, got d={model.d}")
    ref = generalised_path(model)[:, 0]
    ref_v = model.gmr(np.arange(model.n_steps, dtype=float)).mean[:, 0]
    amp = float(abs(model.end[0] - model.start[0]))
    trajs = [reproduce(model, start_theta=model.start + f * amp, engine=engine) for f in fractions]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.6, 6.0), sharex=True)
    a1.plot(ref, "k", lw=2.4, label="model (generalised demonstration)")
    a2.plot(ref_v, "k", lw=2.4, label=f"model ({len(velocity_peaks(ref_v))} peaks)")
    peaks, errs = [], []
    for tr in trajs:
        npk = len(velocity_peaks(tr.dtheta[:, 0]))
        peaks.append(npk)
        errs.append(tr.final_error)
        (ln,) = a1.plot(tr.theta[:, 0], "--", lw=1.3, label=f"start {tr.theta[0, 0]:+.2f}")
        a2.plot(tr.dtheta[:, 0], "--", lw=1.3, color=ln.get_color(),
                label=f"start {tr.theta[0, 0]:+.2f}: {npk} peaks, final error {tr.final_error:.1e}")
    a1.axhline(model.end[0], color="0.5", ls=":", lw=0.8)
    a1.set(ylabel="position", title=f"Fig. 4 — 1-D model and reproductions from four starts ({engine})")
    a2.set(xlabel="tick", ylabel="velocity per tick")
    a1.legend(fontsize=7, loc="lower right")
    a2.legend(fontsize=7, loc="upper right")
    a2.set_xlim(0, min(max(len(tr.dtheta) for tr in trajs), 3 * model.n_steps))
    fig.tight_layout()
    return FigureResult(_save(fig, path), {
        "reference": ref, "reference_velocity": ref_v, "reproductions": [t.theta[:, 0] for t in trajs],
        "velocities": [t.dtheta[:, 0] for t in trajs], "peaks": peaks, "final_errors": errs,
        "starts": [float(t.theta[0, 0]) for t in trajs]})


# ---- Fig. 5: target switch ----------------------------------------------------------------------------
def fig_switch(path: str | Path, model: Model, start_fraction: float = -0.3, new_goal_shift: float = 0.4,
               switch_fraction: float = 0.5, engine: str = "python") -> FigureResult:
    """Fig. 5: from a moved start, the target jumps from ξ̄_T to ξ̄_T + shift·amplitude at tick
    ``switch_fraction·T``; the model (solid), the goal (dotted), the adapted trajectory (dash-dot) and the
    reproduction without the switch (dashed). Data: ``reference``, ``adapted``, ``unswitched``, ``goal``
    (per tick), ``switch_tick``."""
    plt = _plt()
    if model.d != 1:
        raise ValueError(f"Fig. 5 needs a 1-D model, got d={model.d}")
    T = model.n_steps
    amp = float(abs(model.end[0] - model.start[0]))
    start = model.start + start_fraction * amp
    new_goal = model.end + new_goal_shift * amp
    ks = int(round(switch_fraction * T))
    base = reproduce(model, start_theta=start, engine=engine)
    adapted = reproduce(model, start_theta=start, goal_switch=(ks, {"theta": new_goal}), engine=engine)
    ref = generalised_path(model)[:, 0]
    fig, ax = plt.subplots(figsize=(6.6, 3.8))
    ax.plot(ref, "k", lw=2.4, label="model (generalised demonstration)")
    ax.plot(adapted.ticks[:-1], adapted.goal[:, 0], ":", color="C3", lw=1.5, label=f"target (switch at tick {ks})")
    ax.plot(base.theta[:, 0], "--", color="C0", lw=1.2, label="reproduction, target not moved")
    ax.plot(adapted.theta[:, 0], "-.", color="C1", lw=1.8, label="adapted to the new target")
    ax.set(xlabel="tick", ylabel="position", title=f"Fig. 5 — a sudden target displacement ({engine})")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return FigureResult(_save(fig, path), {
        "reference": ref, "adapted": adapted.theta[:, 0], "unswitched": base.theta[:, 0],
        "goal": adapted.goal[:, 0], "switch_tick": ks, "final_error": adapted.final_error})


# ---- Fig. 7: bucket velocities, GMR and components -------------------------------------------------------
def fig_bucket_velocity(path: str | Path, model: Model, demos: Sequence[Demonstration],
                        source: str = "") -> FigureResult:
    """Fig. 7: end-effector velocities (x, y, z against t) of every demonstration resampled onto the
    model's grid (light), the GMR mean (thick) and each mixture component's (t, ẋ_i) marginal as a 2σ
    ellipse; velocities in m/s (per tick / tick). Data: ``demo_velocity`` (M, T+1, 3), ``gmr`` (T+1, 3),
    ``ellipses`` list per axis of (K, n_points, 2), all in plotted units."""
    plt = _plt()
    if model.m < 3:
        raise ValueError("Fig. 7 needs a model with an end-effector (m >= 3)")
    data = training_data(demos, n_steps=model.n_steps, robot=model.robot, tick=model.tick)
    scale = 1.0 / model.tick
    vel = data.velocities[:, :, :3] * scale
    t = np.arange(model.n_steps + 1, dtype=float)
    mean = model.gmr(t).mean[:, :3] * scale
    fig, axes = plt.subplots(3, 1, figsize=(6.6, 7.2), sharex=True)
    ell_all = []
    for i, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        for j in range(vel.shape[0]):
            ax.plot(t, vel[j, :, i], color=LIGHT, lw=1.0, label="demonstrations" if j == 0 else None)
        ells = []
        for k in range(model.n_components):
            idx = [0, 1 + i]
            mu = model.means[k, idx] * np.array([1.0, scale])
            cov = model.covs[k][np.ix_(idx, idx)] * np.outer([1.0, scale], [1.0, scale])
            e = ellipse(mu, cov)
            ells.append(e)
            ax.fill(e[:, 0], e[:, 1], color="C0", alpha=0.12, lw=0)
            ax.plot(e[:, 0], e[:, 1], color="C0", lw=0.8, label="mixture components (2σ)" if k == 0 else None)
        ell_all.append(np.array(ells))
        ax.plot(t, mean[:, i], "k", lw=2.4, label="GMR (generalised velocity)" if i == 0 else None)
        ax.set_ylabel(f"ẋ_{name} [m/s]")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"Fig. 7 — hand velocity of {len(demos)} bucket demonstrations, GMR, "
                      f"K = {model.n_components}" + (f"\n{source}" if source else ""), fontsize=10)
    axes[-1].set_xlabel("t [ticks of 10 ms]" if np.isclose(model.tick, 0.01) else "t [ticks]")
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"demo_velocity": vel, "gmr": mean, "ellipses": ell_all})


# ---- W over time -------------------------------------------------------------------------------------
def fig_weights(path: str | Path, model: Model, engine: str = "python") -> FigureResult:
    """The variance-derived weights of Eq. 20/21 as the controller uses them in each tick of a
    reproduction (its tick records): W_x (hand x, y, z) and W_θ (each joint), log scale, with the GMR
    standard deviation below. Data: ``W`` (N, d) from the trajectory, ``k``."""
    plt = _plt()
    T = model.n_steps
    traj = reproduce(model, n_ticks=T + 1, engine=engine)
    k = traj.ticks[:-1]
    m = model.m
    names = [f"x{i}" for i in range(m)]
    if model.robot is not None:
        names = ["hand x", "hand y", "hand z"][:m] + list(model.robot.joint_names)
    else:
        names += [f"θ{i}" for i in range(model.n)]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.8, 6.0), sharex=True)
    for i in range(model.d):
        style = "-" if i < m else "--"
        a1.semilogy(k, traj.W[:, i], style, lw=1.8 if i < m else 1.1,
                    label=("W_x " if i < m else "W_θ ") + names[i])
    a1.set(ylabel="weight (normalised, max = 1)",
           title="Variance-derived weights W_x, W_θ per tick (controller tick records)")
    a1.legend(fontsize=7, ncol=2, loc="lower left")
    g = model.gmr(k.astype(float))
    sd = np.sqrt(np.maximum(g.var, 0.0))
    for i in range(model.d):
        a2.semilogy(k, sd[:, i] / np.sqrt(model.var_data[i]), "-" if i < m else "--", lw=1.0,
                    label=("σ " if i < m else "σ ") + names[i])
    a2.set(xlabel="tick", ylabel="GMR σ / data σ",
           title="what the demonstrations agree on (low) and where they differ (high)")
    a2.legend(fontsize=7, ncol=2, loc="lower left")
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"W": traj.W.copy(), "k": k, "names": names})


