"""Plots of trajectories and models that take and return matplotlib objects (``Trajectory.plot``,
``Model.plot``).

matplotlib is optional (``pip install 'dsmod[plot]'``): it is imported only when a plot is made, and importing
:mod:`dsmod` or :mod:`dsmod.core` never needs it. Nothing here selects a backend (no ``matplotlib.use``):
with ``ax=None`` a figure is made through ``matplotlib.pyplot`` with the backend in force, so a notebook shows
it and ``plt.show()`` works; :func:`save_figure` and the ``save_plot`` methods draw on a figure that pyplot
does not manage (``matplotlib.figure.Figure``), which writes a file with any backend, or none, in force.

What is drawn (units: ticks on the time axis, rad and m for states, per second for velocities):

- a trajectory: joint angles θ*_k (solid) with the goal g2 (dotted) and an optional reference such as the
  generalised demonstration (dashed); the end-effector positions x alike (m > 0), or the planar path for a
  2-D joint-only state, or θ̇* otherwise; the modulation factor γ where the controller uses it (velocity
  modulation, ticks before T, where the engine reports it) with max |θ̇*| in rad/s; perturbation and goal
  switch ticks as vertical lines and held ticks as shaded spans on every time axis, marked on a planar path.
  Every curve and marker has a legend entry.
- a model (Fig. 7 of the paper): per output, the GMR mean of the velocity (thick) with its 2σ band, each
  component's (t, output) marginal as a 2σ ellipse, and optionally the demonstrations' velocities (light).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import modulation as modes
from .coords import rate_label, rate_unit, state_label, state_name, state_unit

if TYPE_CHECKING:
    from .demos import Demonstration
    from .model import Model
    from .reproduce import Trajectory

__all__ = ["plot_trajectory", "plot_model", "save_figure", "ellipse", "new_figure", "require_matplotlib"]

LIGHT = "0.75"  # demonstrations
EVENT_STYLE = {"perturbation": dict(color="crimson", ls="--", lw=1.0),
               "goal switch": dict(color="darkviolet", ls="-.", lw=1.0)}
HELD_STYLE = dict(color="0.5", alpha=0.18, lw=0)
INSTALL_HINT = "plotting needs matplotlib: pip install 'dsmod[plot]'"


def _require() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ImportError(INSTALL_HINT) from None


def require_matplotlib(what: str) -> None:
    """ValueError ``WHAT: plotting needs matplotlib ...`` (one line, for the command line) without it."""
    try:
        _require()
    except ImportError as exc:
        raise ValueError(f"{what}: {exc}") from None


def new_figure(nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = (6.4, 4.8), managed: bool = True,
               **kw: Any) -> tuple[Any, NDArray[Any]]:
    """A figure and its axes (always an array). ``managed``: through ``pyplot.subplots`` (the backend in force
    shows it); else a ``matplotlib.figure.Figure`` that pyplot does not know (for writing files)."""
    _require()
    if managed:
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(nrows, ncols, figsize=figsize, squeeze=False, **kw)
    else:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, np.asarray(axes).reshape(-1)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write ``fig`` (any format matplotlib knows from the suffix); ValueError in one line if it cannot."""
    p = Path(path)
    try:
        fig.savefig(p, dpi=dpi)
    except OSError as exc:
        raise ValueError(f"{p}: cannot write plot ({exc.strerror or exc})") from None
    except ValueError as exc:  # unknown format
        raise ValueError(f"{p}: cannot write plot ({exc})") from None
    return p


def ellipse(mean: NDArray[np.float64], cov: NDArray[np.float64], n_sigma: float = 2.0,
            n_points: int = 60) -> NDArray[np.float64]:
    """Points (n_points, 2) of the n_sigma contour of a 2-D Gaussian."""
    w, v = np.linalg.eigh(cov)
    a = np.linspace(0.0, 2.0 * np.pi, n_points)
    circle = np.stack([np.cos(a), np.sin(a)], axis=1)
    return mean[None, :] + n_sigma * (circle * np.sqrt(np.maximum(w, 0.0))[None, :]) @ v.T


# ---- trajectories --------------------------------------------------------------------------------------
def event_ticks(traj: Trajectory) -> dict[str, list[int]]:
    """Ticks of each kind of event of ``traj.events`` ("perturbation", "goal switch", "held")."""
    out: dict[str, list[int]] = {"perturbation": [], "goal switch": [], "held": []}
    for ev in traj.events:
        kind, sep, tick = ev.rpartition(" at tick ")
        if sep and kind in out:
            out[kind].append(int(tick))
    return out


def _held_spans(ticks: list[int]) -> list[tuple[int, int]]:
    """Runs of consecutive held ticks as (first, last + 1)."""
    spans: list[tuple[int, int]] = []
    for k in sorted(ticks):
        if spans and spans[-1][1] == k:
            spans[-1] = (spans[-1][0], k + 1)
        else:
            spans.append((k, k + 1))
    return spans


def _mark_events(ax: Any, events: dict[str, list[int]]) -> None:
    """Vertical lines at perturbations and goal switches, shaded held ticks; one legend entry per kind."""
    for kind in ("perturbation", "goal switch"):
        for i, k in enumerate(events[kind]):
            ax.axvline(k, **EVENT_STYLE[kind], label=kind if i == 0 else None)
    for i, (a, b) in enumerate(_held_spans(events["held"])):
        ax.axvspan(a, b, **HELD_STYLE, label="held" if i == 0 else None)


def _style_entries(ax: Any, goal: bool, reference: bool) -> None:
    """Legend entries for the line styles shared by every coloured curve (drawn nowhere)."""
    if goal:
        ax.plot([], [], ":", color="k", label="goal g2 (dotted)")
    if reference:
        ax.plot([], [], "--", color="k", lw=0.8, label="reference (dashed)")


def _states(ax: Any, traj: Trajectory, which: str, reference: NDArray[np.float64] | None,
            events: dict[str, list[int]]) -> None:
    m, n = traj.m, traj.n
    k = traj.ticks
    cols = range(m, m + n) if which == "theta" else range(m)
    data = traj.theta if which == "theta" else traj.x
    for j, c in enumerate(cols):
        (line,) = ax.plot(k, data[:, j], label=state_name(traj, c, f"θ{j}" if which == "theta" else f"x{j}"))
        ax.plot(k[:-1], traj.goal[:, c], ":", color=line.get_color())
        if reference is not None:
            ax.plot(np.arange(reference.shape[0]), reference[:, c], "--", color=line.get_color(), lw=0.8)
    _style_entries(ax, goal=True, reference=reference is not None)
    _mark_events(ax, events)
    if which == "theta":
        ax.set(xlabel="tick", ylabel=state_unit(traj, cols, "rad"),
               title="joints θ*" if traj.names is None else "state θ*")
    else:
        ax.set(xlabel="tick", ylabel="m", title="end-effector x")
    ax.legend(fontsize=7, ncol=2)


def _path(ax: Any, traj: Trajectory, reference: NDArray[np.float64] | None, events: dict[str, list[int]]) -> None:
    th = traj.theta
    ax.plot(th[:, 0], th[:, 1], label="reproduction")
    ax.plot(th[0, 0], th[0, 1], "ko", ms=4, label="start")
    ax.plot(traj.goal[-1, 0], traj.goal[-1, 1], "k*", ms=9, label="final goal")
    if reference is not None:
        ax.plot(reference[:, 0], reference[:, 1], "--", color="k", lw=0.8, label="reference (dashed)")
    for kind, marker in (("perturbation", "x"), ("goal switch", "D")):
        ks = [k for k in events[kind] if k < th.shape[0]]
        if ks:
            ax.plot(th[ks, 0], th[ks, 1], marker, color=EVENT_STYLE[kind]["color"], ls="none", label=kind)
    held = [k for k in events["held"] if k < th.shape[0]]
    if held:
        ax.plot(th[held, 0], th[held, 1], "s", color="0.4", ms=3, ls="none", label="held")
    ax.set(xlabel=state_label(traj, traj.m, "q0 [rad]"), ylabel=state_label(traj, traj.m + 1, "q1 [rad]"), title="path",
           aspect="equal")
    ax.legend(fontsize=7)


def _speeds(ax: Any, traj: Trajectory, events: dict[str, list[int]]) -> None:
    k = traj.ticks[:-1]
    for j in range(traj.n):
        ax.plot(k, traj.dtheta[:, j] / traj.tick, label=rate_label(traj, traj.m + j, f"θ̇*{j}"))
    _mark_events(ax, events)
    ax.set(xlabel="tick", ylabel=rate_unit(traj, range(traj.m, traj.m + traj.n), "rad/s"),
           title="joint velocities θ̇*" if traj.names is None else "velocities θ̇*")
    ax.legend(fontsize=7, ncol=2)


def gamma_shown(traj: Trajectory) -> NDArray[np.bool_]:
    """The ticks where γ means something: a mode that uses it (velocity), before T, reported by the engine."""
    k = traj.ticks[:-1]
    uses = modes.is_known(traj.modulation) and modes.get(traj.modulation).uses_gamma
    return uses & (k < traj.n_steps) & np.isfinite(traj.gamma)


def _gamma(ax: Any, traj: Trajectory, events: dict[str, list[int]]) -> None:
    k = traj.ticks[:-1]
    show = gamma_shown(traj)
    handles = []
    if np.any(show):
        (h,) = ax.plot(k[show], traj.gamma[show], color="C0", label="γ (velocity modulation, k < T)")
        handles.append(h)
        ax.set_ylabel("γ")
        title = "modulation γ and max |θ̇*|"
    else:
        why = (f"{traj.modulation} modulation" if not (modes.is_known(traj.modulation)
                                                       and modes.get(traj.modulation).uses_gamma)
               else "not reported by the engine")
        ax.set_yticks([])
        title = f"max |θ̇*| (no γ: {why})"
    ax2 = ax.twinx()
    speed = np.max(np.abs(traj.dtheta), axis=1) / traj.tick if traj.n and traj.n_ticks else np.zeros(len(k))
    unit = rate_unit(traj, range(traj.m, traj.m + traj.n), "rad/s")
    (h,) = ax2.plot(k, speed, color="C3", lw=0.9, label=f"max |θ̇*| [{unit}]")
    handles.append(h)
    ax2.set_ylabel(unit)
    _mark_events(ax, events)
    handles += [h for h in ax.get_legend_handles_labels()[0] if h not in handles]
    ax.set(xlabel="tick", title=title)
    ax.legend(handles=handles, fontsize=7, loc="upper right")


def plot_trajectory(traj: Trajectory, ax: Any = None, reference: NDArray[np.float64] | None = None,
                    managed: bool = True) -> Any:
    """Draw ``traj`` and return the Figure. ``ax=None``: a new figure with three panels (joints; the
    end-effector, the planar path or the joint velocities; γ and max |θ̇*|). ``ax`` an Axes: the main panel
    only (the end-effector for m > 0, else the joints) into it. ``reference`` (T+1, d), e.g.
    :func:`dsmod.core.shape.generalised_path`, is drawn dashed. ``managed=False`` makes a figure pyplot
    does not manage (see :func:`new_figure`)."""
    events = event_ticks(traj)
    if reference is not None:
        reference = np.asarray(reference, dtype=float)
        if reference.ndim != 2 or reference.shape[1] != traj.m + traj.n:
            raise ValueError(f"reference must be (L, {traj.m + traj.n}), got shape {reference.shape}")
    if ax is not None:
        _states(ax, traj, "x" if traj.m > 0 else "theta", reference, events)
        return ax.figure
    fig, axes = new_figure(1, 3, figsize=(15, 4.2), managed=managed)
    _states(axes[0], traj, "theta", reference, events)
    if traj.m > 0:
        _states(axes[1], traj, "x", reference, events)
    elif traj.n == 2:
        _path(axes[1], traj, reference, events)
    else:
        _speeds(axes[1], traj, events)
    _gamma(axes[2], traj, events)
    fig.suptitle(f"{traj.n_ticks} ticks, {traj.engine}, {traj.modulation} modulation, {traj.clock} clock; "
                 f"final error {traj.final_error:.3g} {traj.error_unit}", fontsize=9)
    fig.tight_layout()
    return fig


# ---- models --------------------------------------------------------------------------------------------
def plot_model(model: Model, ax: Any = None, outputs: Sequence[int] | None = None,
               demos: Sequence[Demonstration] | None = None, n_sigma: float = 2.0, managed: bool = True) -> Any:
    """The GMR of ``model`` as in Fig. 7 of the paper; returns the Figure. ``outputs``: indices into the
    velocity [ẋ; θ̇] (default: the end-effector's for m > 0, else every joint), one panel each; ``ax`` an Axes
    (one output) or a sequence of Axes (one per output), else a new figure. ``demos`` (the training
    demonstrations) are resampled onto the model's grid and drawn light."""
    from .dataset import training_data  # not the trainer: it imports the model, which imports this module

    d = model.d
    outs = list(range(min(model.m, 3))) if outputs is None and model.m > 0 else (
        list(range(d)) if outputs is None else [int(o) for o in outputs])
    if not outs or any(not 0 <= o < d for o in outs):
        raise ValueError(f"outputs must be indices in 0..{d - 1}, got {outputs!r}")
    if ax is None:
        fig, axes = new_figure(len(outs), 1, figsize=(6.6, 2.4 * len(outs) + 0.6), managed=managed, sharex=True)
        axs = list(axes)
    else:
        axs = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
        if len(axs) != len(outs):
            raise ValueError(f"{len(axs)} Axes for {len(outs)} outputs")
        fig = axs[0].figure
    scale = 1.0 / model.tick
    t = np.arange(model.n_steps + 1, dtype=float)
    g = model.gmr(t)
    vel = None
    if demos is not None:
        vel = training_data(demos, n_steps=model.n_steps, robot=model.robot, tick=model.tick).velocities * scale
    names = [f"ẋ{i}" for i in range(model.m)] + [f"θ̇{j}" for j in range(model.n)]
    units = ["m/s"] * model.m + ["rad/s"] * model.n
    for a, o in zip(axs, outs, strict=True):
        if vel is not None:
            for j in range(vel.shape[0]):
                a.plot(t, vel[j, :, o], color=LIGHT, lw=1.0, label="demonstrations" if j == 0 else None)
        for k in range(model.n_components):
            idx = [0, 1 + o]
            mu = model.means[k, idx] * np.array([1.0, scale])
            cov = model.covs[k][np.ix_(idx, idx)] * np.outer([1.0, scale], [1.0, scale])
            e = ellipse(mu, cov, n_sigma)
            a.fill(e[:, 0], e[:, 1], color="C0", alpha=0.12, lw=0)
            a.plot(e[:, 0], e[:, 1], color="C0", lw=0.8,
                   label=f"components ({n_sigma:g}σ)" if k == 0 else None)
        mean = g.mean[:, o] * scale
        sd = np.sqrt(g.var[:, o]) * scale
        a.fill_between(t, mean - n_sigma * sd, mean + n_sigma * sd, color="k", alpha=0.10, lw=0,
                       label=f"GMR ± {n_sigma:g}σ")
        a.plot(t, mean, "k", lw=2.2, label="GMR mean")
        a.set_ylabel(rate_label(model, o, f"{names[o]} [{units[o]}]"))
        a.legend(fontsize=7, loc="upper right")
    axs[-1].set_xlabel(f"t [ticks of {model.tick * 1e3:g} ms]")
    axs[0].set_title(f"GMR of the velocity, K = {model.n_components}, T = {model.n_steps}", fontsize=10)
    if ax is None:
        fig.tight_layout()
    return fig
