"""The obstacle figures: the avoidance stage around the bucket, docs/numerics.md §8 (:mod:`dsmod.apps.figures`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.controller import DEFAULT_BETA, DEFAULT_GAMMA0
from ..core.model import Model
from ..core.reproduce import reproduce
from .fig_common import FigureResult, _plt, _save

# ---- obstacles: the avoidance stage around the bucket (docs/numerics.md §8) ---------------------------
#: the experiment's new start postures (dsmod.apps.experiment.start_postures, seed 11) drawn in the obstacle
#: figures: hands beside and below the near rim, from where the paper's velocity mode meets the bucket
OBSTACLE_STARTS = (4, 5, 6, 8)
CLEARANCE_START = 5  # the one of the link-clearance figure
FIELD_GAIN = DEFAULT_BETA  # u = β (g − p): the first-order reaching field the obstacle figure modulates
CP_NAMES = ("upper arm ⅓", "upper arm ⅔", "elbow", "forearm ⅓", "forearm ⅔", "hand")


def _obstacle_scene(handle: ArrayLike) -> list[Any]:
    from .peer_obstacle import bucket_obstacles

    return bucket_obstacles(handle)


def _experiment_starts(model: Model, which: Sequence[int]) -> NDArray[np.float64]:
    """The experiment's start postures ``which`` (seed 11, around the mean demonstrated start of ``model``)."""
    from .experiment import start_postures

    assert model.robot is not None
    return start_postures(max(which), model.robot, model.start[model.m:].tolist())[list(which)]


def _section_box(ax: Any, handle: NDArray[np.float64], view: str = "xz") -> None:
    """The bucket body's section (tan) and the bar (brown) in the plane y = handle y (``xz``) or from above."""
    from .peer_obstacle import BAR_LENGTH, BAR_RADIUS, BUCKET_HEIGHT, BUCKET_RADIUS, RIM_DROP

    h = handle
    if view == "xz":
        ax.fill_between([h[0] - BUCKET_RADIUS, h[0] + BUCKET_RADIUS], h[2] - RIM_DROP - BUCKET_HEIGHT,
                        h[2] - RIM_DROP, color="tan", alpha=0.6, lw=0, label="bucket body")
        ax.add_patch(_plt().Circle((h[0], h[2]), BAR_RADIUS, color="saddlebrown"))
    else:
        a = np.linspace(0.0, 2.0 * np.pi, 60)
        ax.fill(h[0] + BUCKET_RADIUS * np.cos(a), h[1] + BUCKET_RADIUS * np.sin(a), color="tan", alpha=0.6, lw=0,
                label="bucket body")
        ax.plot([h[0], h[0]], [h[1] - BAR_LENGTH / 2, h[1] + BAR_LENGTH / 2], color="saddlebrown", lw=3)


def fig_obstacle_field(path: str | Path, handle: Sequence[float] | None = None, n: tuple[int, int] = (57, 45),
                       gain: float = FIELD_GAIN) -> FigureResult:
    """The hand point's velocity field around the bucket in the vertical section through the handle
    (y = handle y; x forward, z up), without and with the obstacle term: the first-order reaching field
    u = β (g − p) toward the handle g, and ũ = :func:`dsmod.core.obstacles.modulate_point` of it for a hand
    point (radius ``DEFAULT_HAND_RADIUS``, its goal g: the goal-aware influence; the bar, the grasp target, is
    not avoided by the hand) against the scene's objects. Data: ``x`` (nx,), ``z`` (nz,), ``u`` and ``u_mod``
    (nz, nx, 3), ``inside`` (nz, nx) the points in the bucket body (not drawn), ``delta`` (nz, nx) δ to the
    inflated body."""
    from ..core.obstacles import (
        DEFAULT_AVOID_INFLUENCE,
        DEFAULT_AVOID_MARGIN,
        DEFAULT_HAND_RADIUS,
        distance,
        modulate_point,
    )
    from ..loop.teacher import HANDLE

    plt = _plt()
    h = np.asarray(handle if handle is not None else HANDLE, dtype=float)
    obs = _obstacle_scene(h)
    body = obs[0]
    xs = np.linspace(h[0] - 0.10, h[0] + 0.07, n[0])
    zs = np.linspace(h[2] - 0.11, h[2] + 0.05, n[1])
    u = np.zeros((zs.size, xs.size, 3))
    um = np.zeros_like(u)
    inside = np.zeros((zs.size, xs.size), dtype=bool)
    delta = np.zeros((zs.size, xs.size))
    for i, z in enumerate(zs):
        for j, x in enumerate(xs):
            p = np.array([x, h[1], z])
            u[i, j] = gain * (h - p)
            d = distance(body, p)
            inside[i, j] = d < 0.0
            delta[i, j] = d - DEFAULT_HAND_RADIUS - DEFAULT_AVOID_MARGIN
            um[i, j] = modulate_point(p, u[i, j], obs, DEFAULT_HAND_RADIUS, hand=True, goal=h).u_mod
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.6), sharey=True)
    for ax, field_, title in ((axes[0], u, "without the obstacle term: u = β (g − p)"),
                              (axes[1], um, "with it: ũ (Khansari's modulation, numerics.md §8)")):
        fx = np.ma.masked_where(inside, field_[..., 0])
        fz = np.ma.masked_where(inside, field_[..., 2])
        ax.streamplot(xs, zs, fx, fz, color="C0", density=1.1, linewidth=0.7, arrowsize=0.8)
        _section_box(ax, h)
        ax.contour(xs, zs, delta, levels=[0.0], colors="0.3", linestyles="--", linewidths=0.9)
        ax.contour(xs, zs, delta, levels=[DEFAULT_AVOID_INFLUENCE], colors="0.5", linestyles=":", linewidths=0.9)
        ax.plot(h[0], h[2], "*", color="k", ms=10)
        ax.set(xlabel="x (forward) [m]", aspect="equal", xlim=(xs[0], xs[-1]), ylim=(zs[0], zs[-1]))
        ax.set_title(title, fontsize=9)
    axes[0].set_ylabel("z (up) [m]")
    fig.suptitle(f"The hand point's field around the bucket, vertical section y = {h[1]:.3f} m through the handle "
                 "(★)\ndashed: the inflated body (δ = 0: hand radius + margin); dotted: the influence distance "
                 "(away from the goal)",
                 fontsize=9)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"x": xs, "z": zs, "u": u, "u_mod": um, "inside": inside, "delta": delta,
                                           "handle": h})


def fig_obstacle_paths(path: str | Path, model: Model, starts: Sequence[int] = OBSTACLE_STARTS,
                       handle: Sequence[float] | None = None, modulation: str = "velocity",
                       engine: str = "python") -> FigureResult:
    """Hand paths from several of the experiment's starts to the handle, with the node's obstacle term off
    (dashed) and on (solid): :func:`dsmod.reproduce` with the scene's objects (ideal plant), the paper's
    ``modulation`` (γ0 = 2). Side view (x–z) and top view (x–y). Data: ``starts`` (postures), ``hand_off`` /
    ``hand_on`` (lists of (N+1, 3)), ``clearance_off`` / ``clearance_on`` (each run's smallest δ, m)."""
    from ..loop.teacher import HANDLE

    plt = _plt()
    h = np.asarray(handle if handle is not None else HANDLE, dtype=float)
    obs = _obstacle_scene(h)
    postures = _experiment_starts(model, starts)
    hand: dict[bool, list[NDArray[np.float64]]] = {False: [], True: []}
    clear: dict[bool, list[float]] = {False: [], True: []}
    for q in postures:
        for av in (False, True):
            tr = reproduce(model, start_theta=q, goal_x=h, modulation=modulation, engine=engine, obstacles=obs,
                           avoid=av)
            hand[av].append(tr.x[:, :3])
            clear[av].append(tr.clearance)
    fig, (side, top) = plt.subplots(1, 2, figsize=(11.0, 4.6))
    _section_box(side, h, "xz")
    _section_box(top, h, "xy")
    for k, i in enumerate(starts):
        col = f"C{k}"
        for av in (False, True):
            x = hand[av][k]
            kw = {"color": col, "lw": 1.8 if av else 1.1, "ls": "-" if av else "--",
                  "label": f"start {i}, {'with' if av else 'without'} the obstacle term"}
            side.plot(x[:, 0], x[:, 2], **kw)
            top.plot(x[:, 0], x[:, 1], **kw)
        side.plot(*hand[True][k][0, [0, 2]], "o", color=col, ms=4)
        top.plot(*hand[True][k][0, [0, 1]], "o", color=col, ms=4)
    for ax, yl in ((side, "z (up) [m]"), (top, "y (left) [m]")):
        ax.plot(h[0], h[2] if ax is side else h[1], "*", color="k", ms=10)
        ax.set(xlabel="x (forward) [m]", ylabel=yl, aspect="equal")
        ax.tick_params(labelsize=7)
    side.set_title("side view", fontsize=9)
    top.set_title("from above", fontsize=9)
    top.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(f"Hand paths from new starts, {modulation} mode (γ0 = {DEFAULT_GAMMA0:g}), Python reference with "
                 "an ideal plant: dashed without, solid with the obstacle term", fontsize=9)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"starts": postures, "hand_off": hand[False], "hand_on": hand[True],
                                           "clearance_off": clear[False], "clearance_on": clear[True], "handle": h})


def fig_link_clearance(path: str | Path, model: Model, start: int = CLEARANCE_START,
                       handle: Sequence[float] | None = None, modulation: str = "velocity",
                       engine: str = "python") -> FigureResult:
    """The clearance of each control point of the arm over one run, without and with the obstacle term: per
    tick, the distance of the point's sphere (radius ``DEFAULT_HAND_RADIUS`` / ``DEFAULT_LINK_RADIUS``) to the
    nearest object it avoids (the hand does not avoid the bar it grasps); below 0 the sphere is in the
    object, below the margin the avoidance holds it back. :func:`dsmod.reproduce` (ideal plant) from the
    experiment's start ``start`` to the handle. Data: ``clearance_off`` / ``clearance_on`` (N+1, P),
    ``theta_off`` / ``theta_on`` (N+1, n), ``names`` (P,)."""
    from ..core.obstacles import (
        DEFAULT_AVOID_MARGIN,
        DEFAULT_HAND_RADIUS,
        DEFAULT_LINK_RADIUS,
        considered,
        control_points,
        distance,
    )
    from ..loop.teacher import HANDLE

    plt = _plt()
    assert model.robot is not None
    h = np.asarray(handle if handle is not None else HANDLE, dtype=float)
    obs = _obstacle_scene(h)
    q0 = _experiment_starts(model, [start])[0]
    out: dict[str, Any] = {}
    for av in (False, True):
        tr = reproduce(model, start_theta=q0, goal_x=h, modulation=modulation, engine=engine, obstacles=obs, avoid=av)
        rows = []
        for th in tr.theta:
            cp = control_points(model.robot, th)
            rows.append([min(distance(obs[k], cp.p[i]) for k in considered(obs, c.hand))
                         - (DEFAULT_HAND_RADIUS if c.hand else DEFAULT_LINK_RADIUS) for i, c in enumerate(cp.layout)])
        out[f"clearance_{'on' if av else 'off'}"] = np.array(rows)
        out[f"theta_{'on' if av else 'off'}"] = tr.theta
    n_p = out["clearance_on"].shape[1]
    names = list(CP_NAMES) if n_p == len(CP_NAMES) else [f"point {i}" for i in range(n_p)]
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2), sharey=True)
    for ax, key, title in ((axes[0], "clearance_off", "without the obstacle term"),
                           (axes[1], "clearance_on", "with it")):
        c = 1000.0 * out[key]
        for i in range(n_p):
            ax.plot(c[:, i], lw=1.2, label=names[i])
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axhline(1000.0 * DEFAULT_AVOID_MARGIN, color="0.5", lw=0.8, ls=":")
        ax.set(xlabel="tick", title=f"{title}: smallest {1000 * float(np.min(out[key])):.1f} mm")
        ax.title.set_fontsize(9)
        ax.set_ylim(min(-20.0, float(np.min(c)) - 2.0), 80.0)
        ax.set_xlim(0, 3 * model.n_steps)  # the movement (with the term the hand creeps onto the goal longer)
    axes[0].set_ylabel("clearance to the nearest object [mm]")
    axes[1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Clearance of the arm's control points over one run (start {start}, {modulation} mode, Python "
                 "reference with an ideal plant); dotted: the safety margin", fontsize=9)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {**out, "names": names, "start": q0, "handle": h})


