"""The figures of disturbances: a perturbation's recovery, an obstruction under both clocks (dsmod.apps.figures)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.model import Model
from ..core.reproduce import reproduce
from .fig_common import FigureResult, _plt, _save


# ---- perturbation recovery --------------------------------------------------------------------------
def fig_perturbation(path: str | Path, model: Model, tick_fraction: float = 0.35,
                     delta: Sequence[float] | None = None, engine: str = "python") -> FigureResult:
    """A push of the arm mid-movement (Δθ added to the measured joints at tick ``tick_fraction·T``) and
    the recovery, against the unperturbed reproduction: hand x, y, z (or each state) over ticks and the
    distance to the goal. Data: ``base``, ``perturbed`` (N+1, m or n) positions, ``tick``, ``delta``."""
    plt = _plt()
    T = model.n_steps
    kp = int(round(tick_fraction * T))
    dv = np.asarray(delta if delta is not None else ([0.0, -0.3, 0.2, 0.0, 0.2] if model.n == 5
                                                      else [0.25] * model.n), dtype=float)
    base = reproduce(model, engine=engine)
    pert = reproduce(model, perturb=(kp, dv), engine=engine)
    m = model.m
    pos = (lambda tr: tr.x) if m else (lambda tr: tr.theta)
    goal = model.end[:m] if m else model.end
    labels = ["hand x", "hand y", "hand z"][:m] if m else [f"θ{i}" for i in range(model.n)]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.8, 6.0), sharex=True)
    for i, lab in enumerate(labels):
        (ln,) = a1.plot(pos(base)[:, i], "--", lw=1.0)
        a1.plot(pos(pert)[:, i], "-", lw=1.6, color=ln.get_color(), label=lab)
    a1.axvline(kp, color="C3", ls=":", lw=1.0)
    a1.set(ylabel="m" if m else "rad",
           title=f"Push Δθ = {np.round(dv, 2).tolist()} rad at tick {kp}, and recovery ({engine})")
    a1.title.set_fontsize(10)
    a1.legend(fontsize=7, title="solid: pushed; dashed: not pushed", title_fontsize=7)
    for tr, style, lab in ((base, "--", "not pushed"), (pert, "-", "pushed")):
        a2.semilogy(np.linalg.norm(pos(tr) - goal, axis=1), style, label=f"{lab}: final {tr.final_error:.1e}")
    a2.axvline(kp, color="C3", ls=":", lw=1.0)
    a2.set(xlabel="tick", ylabel="distance to goal" + (" [m]" if m else " [rad]"))
    a2.legend(fontsize=7)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"base": pos(base), "perturbed": pos(pert), "tick": kp,
                                           "delta": dv, "final_error": pert.final_error})


# ---- obstruction: time-anchored vs phase clock -------------------------------------------------------------
def held_ticks_cut(pos: NDArray[np.float64], hold: tuple[int, int]) -> NDArray[np.float64]:
    """The positions of a held reproduction with the held ticks (``hold`` = (tick, count): states
    tick + 1 .. tick + count, where the plant stood still) cut out: what it did when it was free to move."""
    h0, count = hold
    return np.delete(pos, range(h0 + 1, h0 + count + 1), axis=0)


def fig_obstruction(path: str | Path, model: Model, hold_fraction: float = 0.3, hold_s: float = 0.6,
                    goal_shift: Sequence[float] | None = None, modulation: str | None = None,
                    engine: str = "python") -> FigureResult:
    """The arm held for ``hold_s`` seconds at ``hold_fraction``·T (the offline plant keeps θ* where it is,
    ``reproduce(..., hold=)``), time-anchored vs phase clock, against the unobstructed reproduction: the
    hand path (x, y, z over ticks), the phase s over ticks and the distance to the unobstructed path with
    the held ticks cut out. The goal is the demonstrated end moved by ``goal_shift`` (default 2, −2, 1 cm;
    joint-only models: the demonstrated goal). Data: ``hold`` (tick, count), ``free``, ``time``, ``phase``
    (N+1, m or n) positions, ``phase_of`` {clock: phase per tick}, ``deviation`` {clock: max distance to the
    unobstructed path, held ticks cut out}, ``final_error`` {clock: ...}."""
    plt = _plt()
    T = model.n_steps
    hold = (int(round(hold_fraction * T)), int(round(hold_s / model.tick)))
    m = model.m
    kw: dict[str, Any] = {"modulation": modulation, "engine": engine}
    if m:
        shift = np.asarray(goal_shift if goal_shift is not None else (0.02, -0.02, 0.01), dtype=float)
        kw["goal_x"] = model.end[:m] + shift
    free = reproduce(model, clock="phase", **kw)
    runs = {c: reproduce(model, clock=c, hold=hold, **kw) for c in ("time", "phase")}
    pos = (lambda tr: tr.x) if m else (lambda tr: tr.theta)
    dev: dict[str, float] = {}
    for c, tr in runs.items():
        cut = held_ticks_cut(pos(tr), hold)
        nn = min(len(cut), len(pos(free)))
        dev[c] = float(np.max(np.linalg.norm(cut[:nn] - pos(free)[:nn], axis=1)))
    unit, scale = ("mm", 1000.0) if m else ("rad", 1.0)
    labels = ["hand x", "hand y", "hand z"][:m] if m else [f"θ{i}" for i in range(model.n)]
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(6.8, 8.0), sharex=True,
                                     gridspec_kw={"height_ratios": [2.0, 1.3, 1.0]})
    span = (hold[0], hold[0] + hold[1])
    for ax in (a1, a2, a3):
        ax.axvspan(*span, color="C3", alpha=0.12, lw=0)
    for i, lab in enumerate(labels):
        (ln,) = a1.plot(pos(free)[:, i], "-", lw=3.0, alpha=0.25)
        a1.plot(pos(runs["time"])[:, i], "--", lw=1.2, color=ln.get_color())
        a1.plot(pos(runs["phase"])[:, i], "-", lw=1.4, color=ln.get_color(), label=lab)
    a1.set(ylabel="m" if m else "rad",
           title=f"Arm held {hold_s:g} s ({hold[1]} ticks) at tick {hold[0]} ({100 * hold_fraction:.0f} % of T), "
                 f"{runs['phase'].modulation} mode ({engine})")
    a1.title.set_fontsize(10)
    a1.legend(fontsize=7, title="solid: phase clock; dashed: time-anchored; wide: not held", title_fontsize=7)
    ink = {"time": ("--", "0.45"), "phase": ("-", "k")}
    for c, (style, col) in ink.items():
        a2.plot(runs[c].phase, style, color=col, lw=1.4, label=f"{c} clock")
    a2.axhline(T, color="0.5", ls=":", lw=1.0)
    a2.set(ylabel="phase s [ticks]", ylim=(0, 2.6 * T))
    a2.legend(fontsize=7, loc="lower right")
    for c, (style, col) in ink.items():
        cut = held_ticks_cut(pos(runs[c]), hold)
        nn = min(len(cut), len(pos(free)))
        d = np.linalg.norm(cut[:nn] - pos(free)[:nn], axis=1)
        ticks = np.arange(nn)
        ticks[hold[0] + 1:] += hold[1]  # drawn at the tick it happened
        a3.plot(ticks, scale * d, style, color=col, lw=1.4, label=f"{c} clock: max {scale * dev[c]:.1f} {unit}")
    a3.set(xlabel="tick", ylabel=f"to the unheld path [{unit}]", xlim=(0, min(2.5 * T, len(pos(free)) + hold[1])))
    a3.legend(fontsize=7)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {
        "hold": hold, "free": pos(free), "time": pos(runs["time"]), "phase": pos(runs["phase"]),
        "phase_of": {c: tr.phase for c, tr in runs.items()}, "deviation": dev,
        "final_error": {c: tr.final_error for c, tr in runs.items()}})


