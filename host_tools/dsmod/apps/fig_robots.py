"""The figures of the other robots: the 7-DOF Panda reach and the two-arm tray task (:mod:`dsmod.apps.figures`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core.demos import Demonstration
from ..core.model import Model
from ..core.reproduce import reproduce
from .fig_common import PANDA_GOAL_SHIFTS, TRAY_SHIFTS, FigureResult, _plt, _save


# ---- the 7-DOF arm ------------------------------------------------------------------------------------
def fig_panda_reach(path: str | Path, model: Model, demos: Sequence[Demonstration],
                    shifts: Sequence[Sequence[float]] = PANDA_GOAL_SHIFTS) -> FigureResult:
    """The Panda's reach from above: hand paths (side and top view) of the demonstrations and of
    reproductions to the demonstrated end and moved goals, Python reference (solid) and C runtime (dots);
    the weights W_x, W_θ of Eq. 21 per tick of the first reproduction; and how its joint velocity splits
    into the part that moves the hand (J⁺J θ̇) and the null-space part (θ̇ − J⁺J θ̇) the joint-space term
    decides (7 joints, 3-D target). Data: ``paths`` / ``paths_c`` (per goal, (N+1, 3)), ``goals``,
    ``final_errors`` / ``final_errors_c`` (m), ``W`` (N, 10), ``k``, ``range_norm``, ``null_norm`` (N,)."""
    plt = _plt()
    rob = model.robot
    if rob is None or rob.m != 3:
        raise ValueError("fig_panda_reach needs a model of a robot with one end-effector")
    goals = [model.end[:3] + np.asarray(sh, dtype=float) for sh in shifts]
    runs = [reproduce(model, goal_x=g) for g in goals]
    runs_c = [reproduce(model, goal_x=g, engine="c") for g in goals]
    first = runs[0]
    k = first.ticks[:-1]
    jac = rob.jacobian(first.theta[:-1])
    ranged = np.einsum("kij,kj->ki", np.linalg.pinv(jac) @ jac, first.dtheta)
    null = first.dtheta - ranged
    fig = plt.figure(figsize=(11.0, 7.2))
    ax_side, ax_top = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2)
    ax_w, ax_n = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    for i, d in enumerate(demos):
        kw = {"label": "demonstrations"} if i == 0 else {}
        hand = rob.fk(d.theta) if d.x is None else d.x
        ax_side.plot(hand[:, 0], hand[:, 2], color="0.75", lw=1.0, **kw)
        ax_top.plot(hand[:, 0], hand[:, 1], color="0.75", lw=1.0)
    for i, (g, tr, tc) in enumerate(zip(goals, runs, runs_c, strict=True)):
        col = f"C{i}"
        lab = "demonstrated end" if i == 0 else f"goal moved {np.round(np.asarray(shifts[i]) * 100, 1)} cm"
        ax_side.plot(tr.x[:, 0], tr.x[:, 2], color=col, lw=1.8, label=f"Python, {lab}")
        ax_side.plot(tc.x[::12, 0], tc.x[::12, 2], ".", color=col, ms=3.5)
        ax_top.plot(tr.x[:, 0], tr.x[:, 1], color=col, lw=1.8)
        ax_top.plot(tc.x[::12, 0], tc.x[::12, 1], ".", color=col, ms=3.5)
        for ax, (a, b) in ((ax_side, (0, 2)), (ax_top, (0, 1))):
            ax.plot(g[a], g[b], "x", color=col, ms=8, mew=2)
    ax_side.plot([], [], "k.", label="C runtime (every 12th tick)")
    ax_side.set(xlabel="x [m]", ylabel="z [m]", title="Panda hand, side view (base frame)")
    ax_side.legend(fontsize=7, loc="upper right")
    ax_top.set(xlabel="x [m]", ylabel="y [m]", title="top view")
    for ax in (ax_side, ax_top):
        ax.set_aspect("equal", adjustable="datalim")
    names = ["hand x", "hand y", "hand z", *[f"joint {i + 1}" for i in range(rob.n_joints)]]
    for i in range(model.d):
        ax_w.semilogy(k, first.W[:, i], "-" if i < 3 else "--", lw=1.8 if i < 3 else 1.0,
                      label=("W_x " if i < 3 else "W_θ ") + names[i])
    horizon = (0, int(1.5 * model.n_steps))
    ax_w.set(xlabel="tick", ylabel="weight (max = 1)", xlim=horizon,
             title="Eq. 21 weights per tick (demonstrated end)")
    ax_w.legend(fontsize=6, ncol=2, loc="center right")
    rn, nn = np.linalg.norm(ranged, axis=1), np.linalg.norm(null, axis=1)
    ax_n.plot(k, rn, lw=1.6, label="|J⁺J θ̇| (moves the hand)")
    ax_n.plot(k, nn, lw=1.6, label="|θ̇ − J⁺J θ̇| (null space of J)")
    ax_n.set(xlabel="tick", ylabel="rad / tick", xlim=horizon,
             title=f"{rob.n_joints} joints for a 3-D target: Eq. 21's null-space motion")
    ax_n.legend(fontsize=7)
    fig.tight_layout()
    errs = [tr.final_error for tr in runs]
    errs_c = [tc.final_error for tc in runs_c]
    notes = [f"final hand error per goal: Python {', '.join(f'{e * 1e6:.1f}' for e in errs)} µm; C "
             f"{', '.join(f'{e * 1e6:.1f}' for e in errs_c)} µm; null-space share of |θ̇| up to "
             f"{float(np.max(nn / np.maximum(rn + nn, 1e-300))):.0%}"]
    return FigureResult(_save(fig, path), {
        "paths": [tr.x for tr in runs], "paths_c": [tc.x for tc in runs_c], "goals": goals,
        "final_errors": errs, "final_errors_c": errs_c, "W": first.W.copy(), "k": k, "range_norm": rn,
        "null_norm": nn}, notes)


# ---- the two-arm tray task ---------------------------------------------------------------------------
def fig_tray(path: str | Path, model: Model, demos: Sequence[Demonstration],
             shifts: Sequence[Sequence[float]] = TRAY_SHIFTS) -> FigureResult:
    """The two-arm tray task (hoap2_bimanual, ideal plant): both hands' paths (side view x–z, and y over
    ticks) of the demonstrations and of reproductions with the tray at the demonstrated place and moved
    (both hand goals shifted alike), Python reference (solid) and C runtime (dots); the Eq. 21 weights per
    tick of the first reproduction: W_x of each hand (mean over x, y, z), W_θ of the shared waist and of
    each arm's joints (mean); and the waist angle. Data: ``paths`` / ``paths_c`` (per tray, (N+1, 6)),
    ``goals`` (per tray, (6,)), ``final_errors`` / ``final_errors_c``, ``W`` (N, 15), ``k``."""
    plt = _plt()
    rob = model.robot
    if rob is None or rob.n_effectors != 2:
        raise ValueError("fig_tray needs a model of a two-hand robot")
    goals = [model.end[:6] + np.tile(np.asarray(sh, dtype=float), 2) for sh in shifts]
    runs = [reproduce(model, goal_x=g) for g in goals]
    runs_c = [reproduce(model, goal_x=g, engine="c") for g in goals]
    first = runs[0]
    k = first.ticks[:-1]
    fig, ((ax_side, ax_y), (ax_w, ax_waist)) = plt.subplots(2, 2, figsize=(11.0, 7.2))
    for d in demos:
        hand = rob.fk(d.theta) if d.x is None else d.x
        for h in range(2):
            ax_side.plot(hand[:, 3 * h], hand[:, 3 * h + 2], color="0.75", lw=1.0)
            ax_y.plot(d.t / model.tick, hand[:, 3 * h + 1], color="0.75", lw=1.0)
    for i, (g, tr, tc) in enumerate(zip(goals, runs, runs_c, strict=True)):
        col = f"C{i}"
        lab = "tray as demonstrated" if i == 0 else f"tray moved {np.round(np.asarray(shifts[i]) * 100, 1)} cm"
        for h in range(2):
            ax_side.plot(tr.x[:, 3 * h], tr.x[:, 3 * h + 2], color=col, lw=1.8, label=lab if h == 0 else None)
            ax_side.plot(tc.x[::12, 3 * h], tc.x[::12, 3 * h + 2], ".", color=col, ms=3.5)
            ax_side.plot(g[3 * h], g[3 * h + 2], "x", color=col, ms=8, mew=2)
            ax_y.plot(tr.ticks, tr.x[:, 3 * h + 1], color=col, lw=1.8)
    ax_side.plot([], [], "k.", label="C runtime (every 12th tick)")
    ax_side.plot([], [], color="0.75", label="demonstrations")
    ax_side.set(xlabel="x [m]", ylabel="z [m]", title="both hands, side view (chest frame): down onto the handles")
    ax_side.legend(fontsize=7)
    horizon = (0, int(1.5 * model.n_steps))
    ax_y.set(xlabel="tick", ylabel="y [m]", xlim=horizon, title="left (+y) and right (−y) hand")
    w = first.W
    series = {"W_x left hand": w[:, 0:3].mean(axis=1), "W_x right hand": w[:, 3:6].mean(axis=1),
              "W_θ waist (shared)": w[:, 6], "W_θ left arm": w[:, 7:11].mean(axis=1),
              "W_θ right arm": w[:, 11:15].mean(axis=1)}
    for i, (name, v) in enumerate(series.items()):
        ax_w.semilogy(k, v, "-" if name.startswith("W_x") else "--", lw=2.2 if "waist" in name else 1.5,
                      color=f"C{i}", label=name)
    ax_w.set(xlabel="tick", ylabel="weight (max = 1)", xlim=horizon,
             title="Eq. 21 with two hands and a shared waist: weights per tick")
    ax_w.legend(fontsize=7)
    for d in demos:
        ax_waist.plot(d.t / model.tick, d.theta[:, 0], color="0.75", lw=1.0)
    for i, tr in enumerate(runs):
        ax_waist.plot(tr.ticks, tr.theta[:, 0], color=f"C{i}", lw=1.8)
    ax_waist.set(xlabel="tick", ylabel="waist pitch [rad]", xlim=horizon, title="the shared waist")
    fig.tight_layout()
    errs = [tr.final_error for tr in runs]
    errs_c = [tc.final_error for tc in runs_c]
    notes = [f"final error (both hands) per tray position: Python {', '.join(f'{e * 1e6:.1f}' for e in errs)} µm; "
             f"C {', '.join(f'{e * 1e6:.1f}' for e in errs_c)} µm"]
    return FigureResult(_save(fig, path), {
        "paths": [tr.x for tr in runs], "paths_c": [tc.x for tc in runs_c], "goals": goals, "final_errors": errs,
        "final_errors_c": errs_c, "W": w.copy(), "k": k}, notes)


