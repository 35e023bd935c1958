"""The figure of the 2-D shapes: acceleration against velocity modulation (:mod:`dsmod.apps.figures`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.demos import Demonstration
from ..core.model import Model
from ..core.reproduce import reproduce
from ..core.shape import generalised_path, shape_error
from .fig_common import LIGHT, FigureResult, _plt, _save

# ---- acceleration vs velocity modulation on 2-D shapes --------------------------------------------------
SHAPE_OFFSETS: tuple[tuple[float, float], ...] = ((0.2, 0.0), (0.0, 0.2), (-0.15, 0.15), (0.3, -0.1))


def fig_shapes(path: str | Path, models: dict[str, Model], demos: Mapping[str, Sequence[Demonstration]] | None = None,
               offsets: Sequence[tuple[float, float]] = SHAPE_OFFSETS, engine: str = "python") -> FigureResult:
    """For each 2-D shape model (rows) and modulation mode (columns, velocity = the paper's, acceleration =
    beyond it), the generalised demonstration and reproductions to the demonstrated goal from starts moved
    by ``offsets``, over ticks 0..T; the legend gives each :func:`dsmod.shape_error`. Data: ``errors``
    {shape: {mode: [..]}}, ``paths`` {shape: {mode: [(T+1, 2)]}}."""
    plt = _plt()
    modes = ("velocity", "acceleration")
    fig, axes = plt.subplots(len(models), 2, figsize=(7.6, 3.8 * len(models)), squeeze=False)
    errors: dict[str, dict[str, list[float]]] = {}
    paths: dict[str, dict[str, list[NDArray[np.float64]]]] = {}
    for r, (name, model) in enumerate(models.items()):
        if model.d != 2:
            raise ValueError(f"shape comparison needs 2-D models, {name!r} has d={model.d}")
        T = model.n_steps
        ref = generalised_path(model)
        errors[name], paths[name] = {}, {}
        for c, mode in enumerate(modes):
            ax = axes[r, c]
            for j, d in enumerate((demos or {}).get(name, [])):
                ax.plot(d.theta[:, 0], d.theta[:, 1], color=LIGHT, lw=0.8, label="demonstrations" if j == 0 else None)
            ax.plot(ref[:, 0], ref[:, 1], "k", lw=2.2, label="generalised")
            errs, ps = [], []
            for off in offsets:
                tr = reproduce(model, start_theta=model.start + np.asarray(off), modulation=mode, engine=engine)
                p = tr.theta[: T + 1]
                ax.plot(tr.theta[T:, 0], tr.theta[T:, 1], ":", lw=0.8, color="0.35")
                e = shape_error(ref, p, ref_goal=model.end, rep_goal=model.end)
                errs.append(e)
                ps.append(p)
                ax.plot(p[:, 0], p[:, 1], "--", lw=1.3, label=f"start {off[0]:+.2f},{off[1]:+.2f}: e={e:.3f}")
                ax.plot(p[0, 0], p[0, 1], "o", ms=3, color=ax.lines[-1].get_color())
            ax.plot(model.end[0], model.end[1], "k*", ms=9)
            errors[name][mode], paths[name][mode] = errs, ps
            ax.set(aspect="equal", title=f"{name!r}, {mode} modulation — mean e = {np.mean(errs):.3f}\n"
                   "(dashed: ticks 0..T, scored; dotted: after T, to rest)")
            ax.title.set_fontsize(9)
            ax.set_xlabel("x₁")
            ax.set_ylabel("x₂")
            ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    fig.suptitle("Shape kept from moved starts (shape error e: 0 = the demonstrated shape)", fontsize=10)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"errors": errors, "paths": paths})


