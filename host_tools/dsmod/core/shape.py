"""How well a reproduction keeps the demonstrated shape when start or goal moved.

The reference is the generalised demonstration: the path ξ^o integrated from the GMR mean,
ξ^o_0 = ξ̄_0, ξ^o_{t+1} = ξ^o_t + ξ̇^o(t) for t = 0..T−1 (:func:`generalised_path`).

:func:`shape_error` removes from each path the affine start→goal map, i.e. the straight line
``start + s·(goal − start)`` over normalised time s ∈ [0, 1], and returns the RMS (over s) of the
Euclidean distance between the two remaining deviations, divided by the reference's extent (its largest
distance from its own start). A reproduction that is the reference moved by a translation, or sheared
along the chord so that it joins the new start to the new goal, scores 0; one that runs straight to the
goal scores the demonstrated deviation from a straight line (≈ 0.3 for a semicircle).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .model import Model

__all__ = ["generalised_path", "shape_error", "resample_path"]


def generalised_path(model: Model) -> NDArray[np.float64]:
    """The generalised demonstration ξ^o_t, t = 0..T, (T+1, d): ξ̄_0 plus the cumulated GMR mean."""
    v = model.gmr(np.arange(model.n_steps, dtype=float)).mean
    out = np.empty((model.n_steps + 1, model.d))
    out[0] = model.start
    acc = model.start.copy()
    for t in range(model.n_steps):  # sequential sum: the same order as the controller's integration
        acc = acc + v[t]
        out[t + 1] = acc
    return out


def resample_path(path: ArrayLike, n_points: int) -> NDArray[np.float64]:
    """Linear resampling of a (L, d) path onto ``n_points`` equally spaced values of normalised time."""
    p = np.asarray(path, dtype=float)
    if p.ndim == 1:
        p = p[:, None]
    if p.shape[0] < 2:
        raise ValueError("a path needs at least 2 samples")
    s_old = np.linspace(0.0, 1.0, p.shape[0])
    s_new = np.linspace(0.0, 1.0, n_points)
    return np.stack([np.interp(s_new, s_old, p[:, j]) for j in range(p.shape[1])], axis=1)


def shape_error(
    reference: ArrayLike,
    reproduced: ArrayLike,
    ref_goal: ArrayLike | None = None,
    rep_goal: ArrayLike | None = None,
    n_points: int = 201,
    normalise: bool = True,
) -> float:
    """Shape error of ``reproduced`` against ``reference`` (both (L, d), sampled over the movement's
    duration, e.g. ticks 0..T). Each path loses its chord ``start + s·(goal − start)`` (goal = the given
    goal, else the path's last sample); the result is ``sqrt(mean_s ‖dev_rep(s) − dev_ref(s)‖²)``,
    divided by the reference's extent ``max_s ‖ref(s) − ref(0)‖`` when ``normalise``."""
    ref = resample_path(reference, n_points)
    rep = resample_path(reproduced, n_points)
    if ref.shape[1] != rep.shape[1]:
        raise ValueError(f"paths of different dimension: {ref.shape[1]} and {rep.shape[1]}")
    s = np.linspace(0.0, 1.0, n_points)[:, None]

    def deviation(p: NDArray[np.float64], goal: ArrayLike | None) -> NDArray[np.float64]:
        g = p[-1] if goal is None else np.asarray(goal, dtype=float).reshape(-1)
        return p - (p[0] + s * (g - p[0]))

    diff = deviation(rep, rep_goal) - deviation(ref, ref_goal)
    err = float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))
    if normalise:
        extent = float(np.max(np.linalg.norm(ref - ref[0], axis=1)))
        if extent <= 0:
            raise ValueError("reference path does not move: shape error undefined")
        err /= extent
    return err
