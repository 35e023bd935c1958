"""``dsmod figures``: the paper's figures (and a few beyond it), computed by the real code paths.

Every curve comes from the code that runs the robot: the DS stage :func:`dsmod.core.controller.ds_update`, the
reference :class:`dsmod.Controller` through :func:`dsmod.reproduce` (its tick records give γ, W, the GMR
mean), :func:`dsmod.training_data` and the trained :class:`dsmod.Model` (GMR, mixture components), and for
the bucket scene (Fig. 8) the LCM loop itself: :func:`dsmod.loop.sim.run_sim` with the simulated Hoap2 joint
server and the C controller node, the hand positions as the joint server reports them. Nothing is drawn
by hand.

Each ``fig_*`` function takes what it plots from (models, demonstrations), writes one PNG and returns a
:class:`FigureResult` holding the arrays it plotted (so tests can check them against the code paths).
:func:`make_figures` trains the models from the shipped demonstration sets and writes every figure.

Figures (``--only`` names): ``ds`` (Fig. 2), ``gamma`` (Fig. 3), ``paper1d`` (Fig. 4), ``switch`` (Fig. 5),
``bucket_velocity`` (Fig. 7), ``bucket_scene`` (Fig. 8), ``weights``, ``perturbation``, ``obstruction``,
``shapes``, ``overview`` (the README's top picture, from the same LCM runs as Fig. 8), ``panda`` (the 7-DOF
reach of the shipped Franka Panda: paths in both engines, the weights, the null-space motion), ``tray`` (the
two-arm tray task on the 9-DOF Hoap2, ideal plant: both hands' paths, the weights of both hands and the shared
waist), and the obstacle avoidance (docs/numerics.md §8) around the bucket: ``obstacle_field`` (the hand point's
field in a vertical section through the handle, without and with the obstacle term), ``obstacle_paths`` (hand
paths from new starts, without and with it) and ``link_clearance`` (each control point's clearance over a run).

The figures live in modules by concern, this one re-exports them and runs them: ``fig_common`` (the data
paths, :class:`FigureResult`, saving), ``fig_paper`` (Fig. 2-5, 7, the weights), ``fig_robots`` (Panda, tray),
``fig_disturbances`` (perturbation, obstruction), ``fig_shapes``, ``fig_scene`` (Fig. 8 and the overview from
the LCM loop), ``fig_obstacles`` (the avoidance stage).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

from ..core.controller import DEFAULT_GAMMA0 as DEFAULT_GAMMA0
from ..core.demos import Demonstration
from ..core.model import Model
from ..core.paths import REPO
from ..core.train import train
from ..loop.lcmlog import load_demos
from .fig_common import BUCKET_LOG, DEMOS, PANDA_DESCRIPTION, FigureResult, Progress, velocity_peaks
from .fig_common import DPI as DPI
from .fig_common import LIGHT as LIGHT
from .fig_common import PANDA_GOAL_SHIFTS as PANDA_GOAL_SHIFTS
from .fig_common import SCENE_START_OFFSET as SCENE_START_OFFSET
from .fig_common import TRAY_SHIFTS as TRAY_SHIFTS
from .fig_disturbances import fig_obstruction, fig_perturbation
from .fig_disturbances import held_ticks_cut as held_ticks_cut
from .fig_obstacles import CLEARANCE_START as CLEARANCE_START
from .fig_obstacles import CP_NAMES as CP_NAMES
from .fig_obstacles import FIELD_GAIN as FIELD_GAIN
from .fig_obstacles import OBSTACLE_STARTS as OBSTACLE_STARTS
from .fig_obstacles import fig_link_clearance, fig_obstacle_field, fig_obstacle_paths
from .fig_paper import DS_PARAMS as DS_PARAMS
from .fig_paper import fig_bucket_velocity, fig_ds, fig_gamma, fig_paper1d, fig_switch, fig_weights
from .fig_robots import fig_panda_reach, fig_tray
from .fig_scene import SceneRuns, fig_bucket_scene, fig_overview, scene_runs
from .fig_shapes import SHAPE_OFFSETS as SHAPE_OFFSETS
from .fig_shapes import fig_shapes

__all__ = [
    "FIGURES",
    "FigureResult",
    "SceneRuns",
    "bucket_demos_path",
    "fig_bucket_scene",
    "fig_bucket_velocity",
    "fig_ds",
    "fig_gamma",
    "fig_link_clearance",
    "fig_obstacle_field",
    "fig_obstacle_paths",
    "fig_obstruction",
    "fig_overview",
    "fig_panda_reach",
    "fig_tray",
    "fig_perturbation",
    "fig_paper1d",
    "fig_shapes",
    "fig_switch",
    "fig_weights",
    "make_figures",
    "scene_runs",
    "velocity_peaks",
]

# ---- orchestration ------------------------------------------------------------------------------------
def bucket_demos_path() -> Path:
    """data/bucket/demos.lcmlog if present, else data/demos/hoap2_reach."""
    return BUCKET_LOG if BUCKET_LOG.is_file() else DEMOS / "hoap2_reach"


class _Context:
    """Models trained once per run from the shipped sets (K by BIC, as ``dsmod train`` would)."""

    def __init__(self, progress: Progress, scene_engine: str, engine: str) -> None:
        self.progress = progress
        self.scene_engine = scene_engine
        self.engine = engine

    def _train(self, what: str, demos: Sequence[Demonstration], **kw: Any) -> Model:
        t0 = time.monotonic()
        model = train(demos, **kw)
        self.progress(f"trained {what}: K={model.n_components}, T={model.n_steps} ({time.monotonic() - t0:.1f} s)")
        return model

    @cached_property
    def paper1d(self) -> Model:
        return self._train("paper1d", load_demos(DEMOS / "paper1d"))

    @cached_property
    def shape_demos(self) -> dict[str, list[Demonstration]]:
        return {s: load_demos(DEMOS / "shapes2d" / s) for s in ("s", "loop")}

    @cached_property
    def shapes(self) -> dict[str, Model]:
        return {s: self._train(f"shapes2d/{s}", d) for s, d in self.shape_demos.items()}

    @cached_property
    def bucket_demos(self) -> list[Demonstration]:
        return load_demos(bucket_demos_path(), robot="hoap2")

    @cached_property
    def bucket(self) -> Model:
        return self._train(str(bucket_demos_path().relative_to(REPO)), self.bucket_demos, robot="hoap2")

    @cached_property
    def panda_demos(self) -> list[Demonstration]:
        return load_demos(REPO / "data" / "panda" / "demos")

    @cached_property
    def panda(self) -> Model:
        return self._train("data/panda/demos", self.panda_demos, robot=str(PANDA_DESCRIPTION))

    @cached_property
    def tray_demos(self) -> list[Demonstration]:
        return load_demos(REPO / "data" / "tray" / "demos")

    @cached_property
    def tray(self) -> Model:
        return self._train("data/tray/demos", self.tray_demos, robot="hoap2_bimanual")

    @cached_property
    def runs(self) -> SceneRuns:
        t0 = time.monotonic()
        r = scene_runs(self.bucket, engine=self.scene_engine)
        self.progress(f"bucket scene ({r.engine}, {time.monotonic() - t0:.1f} s): modulated {r.summary_mod}")
        self.progress(f"bucket scene ({r.engine}): unmodulated {r.summary_unmod}")
        return r


_FigFn = Callable[[_Context, Path], FigureResult]

FIGURES: dict[str, tuple[str, _FigFn]] = {
    "ds": ("fig2_ds.png", lambda c, p: fig_ds(p)),
    "gamma": ("fig3_gamma.png", lambda c, p: fig_gamma(p, c.bucket, engine=c.engine)),
    "paper1d": ("fig4_paper1d.png", lambda c, p: fig_paper1d(p, c.paper1d, engine=c.engine)),
    "switch": ("fig5_switch.png", lambda c, p: fig_switch(p, c.paper1d, engine=c.engine)),
    "weights": ("weights.png", lambda c, p: fig_weights(p, c.bucket, engine=c.engine)),
    "perturbation": ("perturbation.png", lambda c, p: fig_perturbation(p, c.bucket, engine=c.engine)),
    "obstruction": ("obstruction.png", lambda c, p: fig_obstruction(p, c.bucket, engine=c.engine)),
    "shapes": ("shapes.png", lambda c, p: fig_shapes(p, c.shapes, c.shape_demos, engine=c.engine)),
    "bucket_velocity": ("fig7_bucket_velocity.png", lambda c, p: fig_bucket_velocity(
        p, c.bucket, c.bucket_demos, source=str(bucket_demos_path().relative_to(REPO)))),
    "bucket_scene": ("fig8_bucket_scene.png", lambda c, p: fig_bucket_scene(p, c.bucket, c.bucket_demos, c.runs)),
    "overview": ("overview.png", lambda c, p: fig_overview(p, c.bucket, c.bucket_demos, c.runs)),
    "panda": ("panda_reach.png", lambda c, p: fig_panda_reach(p, c.panda, c.panda_demos)),
    "tray": ("tray_weights.png", lambda c, p: fig_tray(p, c.tray, c.tray_demos)),
    "obstacle_field": ("obstacle_field.png", lambda c, p: fig_obstacle_field(p)),
    "obstacle_paths": ("obstacle_paths.png", lambda c, p: fig_obstacle_paths(p, c.bucket, engine=c.engine)),
    "link_clearance": ("link_clearance.png", lambda c, p: fig_link_clearance(p, c.bucket, engine=c.engine)),
}


def make_figures(out_dir: str | Path, only: Sequence[str] | None = None, scene_engine: str = "sim",
                 engine: str = "python", progress: Progress | None = None) -> list[FigureResult]:
    """Write the figures (all, or those named in ``only``) into ``out_dir``; returns their results."""
    say = progress or (lambda msg: None)
    names = list(FIGURES) if not only else list(only)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {', '.join(unknown)}; known: {', '.join(FIGURES)}")
    ctx = _Context(say, scene_engine, engine)
    out = Path(out_dir)
    results = []
    for name in names:
        fname, fn = FIGURES[name]
        t0 = time.monotonic()
        res = fn(ctx, out / fname)
        size = res.path.stat().st_size
        say(f"{name}: {res.path} ({size / 1024:.0f} KB, {time.monotonic() - t0:.1f} s)")
        for note in res.notes:
            say(f"  {note}")
        results.append(res)
    return results
