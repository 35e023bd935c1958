"""Fig. 8 and the overview: the bucket scene from the LCM loop (:mod:`dsmod.apps.figures`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.controller import DEFAULT_GAMMA0
from ..core.demos import Demonstration
from ..core.model import Model
from ..core.reproduce import reproduce
from ..core.shape import generalised_path
from ..core.train import training_data
from .fig_common import LIGHT, SCENE_START_OFFSET, FigureResult, _plt, _save


# ---- Fig. 8: the bucket scene from the LCM loop ---------------------------------------------------------
@dataclass
class SceneRuns:
    """The two runs of Fig. 8: modulated (γ0 = 2) and unmodulated (γ0 = 0), same start and bucket.

    ``hand_*`` (N, 3) hand positions per tick, ``contact_*`` (N,) flags (LCM loop only), the outcome
    lines, and ``engine`` ("sim": the LCM loop with the C node and the joint server; "python": the
    Python reference against the ideal plant — a preview, not the loop)."""

    engine: str
    handle: NDArray[np.float64]
    start_posture: NDArray[np.float64]
    hand_mod: NDArray[np.float64]
    hand_unmod: NDArray[np.float64]
    contact_mod: NDArray[np.float64]
    contact_unmod: NDArray[np.float64]
    summary_mod: str
    summary_unmod: str
    success_mod: bool | None = None
    success_unmod: bool | None = None


def scene_runs(model: Model, handle: Sequence[float] | None = None,
               start_posture: Sequence[float] | None = None, engine: str = "sim") -> SceneRuns:
    """Run the bucket scene with and without modulation. ``engine="sim"``: :func:`dsmod.loop.sim.run_sim`
    (lockstep, inside a private network namespace, per-tick trace recorded; the hand positions are the
    joint server's task status); ``engine="python"``: :func:`dsmod.reproduce` (ideal plant)."""
    from ..loop.sim import DEFAULT_HANDLE

    if model.robot is None:
        raise ValueError("the bucket scene needs a model with a robot")
    h = np.asarray(handle if handle is not None else DEFAULT_HANDLE, dtype=float)
    start = np.asarray(start_posture if start_posture is not None
                       else model.robot.clamp(model.robot.rest + np.asarray(SCENE_START_OFFSET)), dtype=float)
    if engine == "sim":
        from ..loop.sim import SimError, run_sim

        out = {}
        for g0 in (DEFAULT_GAMMA0, 0.0):
            try:
                r = run_sim(model=model, handle=h.tolist(), start_posture=start.tolist(), gamma0=g0, record=True)
            except SimError as exc:
                raise ValueError(f"bucket scene: {exc}") from None
            hand = np.asarray(r.trace.get("hand", []), dtype=float).reshape(-1, 3)
            contact = np.asarray(r.trace.get("contact", []), dtype=float)
            out[g0] = (hand, contact, r.summary(), bool(r.success))
        (hm, cm, sm, okm), (hu, cu, su, oku) = out[DEFAULT_GAMMA0], out[0.0]
        return SceneRuns("sim", h, start, hm, hu, cm, cu, sm, su, okm, oku)
    if engine == "python":
        trs = {g0: reproduce(model, start_theta=start, goal_x=h, gamma0=g0) for g0 in (DEFAULT_GAMMA0, 0.0)}
        tm, tu = trs[DEFAULT_GAMMA0], trs[0.0]
        nan = lambda tr: np.full(tr.x.shape[0], np.nan)  # noqa: E731
        return SceneRuns("python", h, start, tm.x[:, :3], tu.x[:, :3], nan(tm), nan(tu),
                         tm.summary(), tu.summary())
    raise ValueError(f"bucket scene engine must be 'sim' or 'python', got {engine!r}")


def _bucket_surfaces(ax: Any, handle: NDArray[np.float64], yaw: float = np.pi / 2) -> None:
    """Bucket body (cylinder below the rim) and handle bar, with the joint server's default geometry."""
    from ..loop.teacher import BUCKET_RADIUS, RIM_DROP

    height, bar = 0.06, 0.05  # hoap2_sim SceneParams: bucket_height, handle_length
    a = np.linspace(0.0, 2.0 * np.pi, 40)
    z = np.linspace(handle[2] - RIM_DROP - height, handle[2] - RIM_DROP, 2)
    A, Z = np.meshgrid(a, z)
    ax.plot_surface(handle[0] + BUCKET_RADIUS * np.cos(A), handle[1] + BUCKET_RADIUS * np.sin(A), Z,
                    color="tan", alpha=0.25, linewidth=0)
    ax.plot(handle[0] + BUCKET_RADIUS * np.cos(a), handle[1] + BUCKET_RADIUS * np.sin(a),
            np.full_like(a, handle[2] - RIM_DROP), color="saddlebrown", lw=1.2)
    d = np.array([np.cos(yaw), np.sin(yaw), 0.0]) * bar / 2
    ax.plot(*np.stack([handle - d, handle + d]).T, color="saddlebrown", lw=3)
    ax.scatter(*handle, color="saddlebrown", s=20)


def _draw_scene(ax: Any, model: Model, demos: Sequence[Demonstration], runs: SceneRuns) -> dict[str, Any]:
    data = training_data(demos, n_steps=model.n_steps, robot=model.robot, tick=model.tick)
    demo_x = data.positions[:, :, :3]
    for j in range(demo_x.shape[0]):
        ax.plot(*demo_x[j].T, color=LIGHT, lw=0.9, label="demonstrations" if j == 0 else None)
    ref = generalised_path(model)[:, :3]
    ax.plot(*ref.T, "k", lw=2.0, label="model (generalised demonstration)")
    from ..loop.teacher import BUCKET_RADIUS, RIM_DROP

    shown = demo_x[:, -1, :].mean(axis=0)  # the demonstrated handle (mean of the demonstrations' ends)
    a = np.linspace(0.0, 2.0 * np.pi, 40)
    ax.plot(shown[0] + BUCKET_RADIUS * np.cos(a), shown[1] + BUCKET_RADIUS * np.sin(a),
            np.full_like(a, shown[2] - RIM_DROP), color="0.55", ls=":", lw=1.0, label="demonstrated bucket rim")
    _bucket_surfaces(ax, runs.handle)
    ok = lambda s: "" if s is None else (" — grasp" if s else " — no grasp")  # noqa: E731
    ax.plot(*runs.hand_mod.T, color="C0", lw=2.2, label=f"modulated, γ0 = {DEFAULT_GAMMA0:g}{ok(runs.success_mod)}")
    ax.plot(*runs.hand_unmod.T, color="C3", lw=1.6, ls="--", label=f"unmodulated, γ0 = 0{ok(runs.success_unmod)}")
    hit = runs.contact_unmod > 0
    if np.any(hit):
        ax.scatter(*runs.hand_unmod[hit].T, color="C3", s=8, label="contact with the bucket")
    hit_m = runs.contact_mod > 0
    if np.any(hit_m):
        ax.scatter(*runs.hand_mod[hit_m].T, color="C0", marker="x", s=10, label="contact (modulated)")
    ax.scatter(*runs.hand_mod[0], color="k", marker="o", s=18, label="new start")
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.set_zlabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=6)
    return {"demo_x": demo_x, "reference": ref}


def fig_bucket_scene(path: str | Path, model: Model, demos: Sequence[Demonstration], runs: SceneRuns,
                     overview: bool = False) -> FigureResult:
    """Fig. 8: the bucket scene in 3-D with the demonstrations' hand paths, the model trajectory, and the
    modulated and unmodulated reproductions of ``runs`` (from the LCM loop when ``runs.engine == "sim"``).
    ``overview``: a compact version with a side view (the README's top picture). Data: ``hand_mod``,
    ``hand_unmod``, ``demo_x``, ``reference``."""
    plt = _plt()
    src = ("LCM loop: C controller node + simulated Hoap2 joint server (dsmod sim, lockstep)"
           if runs.engine == "sim" else "PYTHON REFERENCE, ideal plant — preview, not the LCM loop")
    if overview:
        fig = plt.figure(figsize=(11.0, 4.4))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        side = fig.add_subplot(1, 2, 2)
    else:
        fig = plt.figure(figsize=(7.6, 6.4))
        ax = fig.add_subplot(1, 1, 1, projection="3d")
        side = None
    extra = _draw_scene(ax, model, demos, runs)
    ax.view_init(elev=22, azim=-125)
    if side is not None:
        from ..loop.teacher import BUCKET_RADIUS, RIM_DROP

        h = runs.handle
        for j in range(extra["demo_x"].shape[0]):
            side.plot(extra["demo_x"][j, :, 0], extra["demo_x"][j, :, 2], color=LIGHT, lw=0.9)
        side.plot(runs.hand_mod[:, 0], runs.hand_mod[:, 2], color="C0", lw=2.2)
        side.plot(runs.hand_unmod[:, 0], runs.hand_unmod[:, 2], color="C3", lw=1.6, ls="--")
        side.fill_between([h[0] - BUCKET_RADIUS, h[0] + BUCKET_RADIUS], h[2] - RIM_DROP - 0.06, h[2] - RIM_DROP,
                          color="tan", alpha=0.4, lw=0)
        side.plot(h[0], h[2], "o", color="saddlebrown")
        side.set(xlabel="x (forward) [m]", ylabel="z (up) [m]", aspect="equal", title="side view")
        side.title.set_fontsize(9)
        side.tick_params(labelsize=7)
        handles, labels = ax.get_legend_handles_labels()
        side.legend(handles, labels, fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
        fig.suptitle("dsmod: reaching a moved bucket handle from a new start — modulated (blue) comes down "
                     "from above,\nunmodulated (red) cuts through the bucket", fontsize=9)
    else:
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"Fig. 8 — bucket handle moved to ({', '.join(f'{v:.3f}' for v in runs.handle)}) m\n"
                     f"{src}", fontsize=9)
    fig.tight_layout()
    return FigureResult(_save(fig, path), {"hand_mod": runs.hand_mod, "hand_unmod": runs.hand_unmod, **extra},
                        notes=[f"modulated: {runs.summary_mod}", f"unmodulated: {runs.summary_unmod}"])


def fig_overview(path: str | Path, model: Model, demos: Sequence[Demonstration], runs: SceneRuns) -> FigureResult:
    """The README's top picture: Fig. 8's scene with a side view."""
    return fig_bucket_scene(path, model, demos, runs, overview=True)


