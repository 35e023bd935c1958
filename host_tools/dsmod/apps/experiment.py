"""``dsmod experiment bucket``: the paper's §5.2 experiment over bucket positions and start postures, as tables.

Every run goes through the LCM loop (:func:`dsmod.loop.sim.run_sim`, lockstep, each in a private network
namespace of its own): the simulated Hoap2 joint server judges contact and grasp, the C controller node runs
the model's parameter blob. One model is trained once from the shipped LCM-recorded demonstrations (K by
BIC, what ``dsmod sim`` trains by default) and exported once per clock; at most ``--jobs`` runs at a time.

Design. Handle positions: a ``--grid NXxNY`` of positions ``--spacing`` apart in x and y around the
demonstrated handle (z fixed). Start postures: the rest posture (reported separately: the demonstrations
start about there) and ``--starts`` new ones, drawn with a fixed seed from rest + uniform joint offsets
(waist ±:data:`START_WAIST`, the other joints ±:data:`START_SPREAD` rad), clamped to the joint limits, and
redrawn until each is at least :data:`START_MIN_DIST` rad (largest joint difference) from the mean
demonstrated start. A (position, start) pair is *feasible* when the controller's IK reaches the handle
within :data:`REACH_TOL` and the start hand is not over the bucket body (within its radius plus
:data:`FEASIBLE_MARGIN`) below the rim: from there every way up goes through the bucket.

Parts (``--parts``): ``rows`` — unmodulated (γ0 = 0), velocity (γ0 = 2), acceleration, each with the
time-anchored and the phase clock, and velocity with γ0 tuned by trial, each with the node's obstacle
avoidance off (the paper's controller) and on (``+ obstacles``: the bucket body and the handle bar that the
joint server publishes, numerics.md §8), as ``--avoid`` says; ``peer`` — two DMPs of the
``movement_primitives`` package: in joint space (:mod:`dsmod.apps.peer`) and in task space with the package's
obstacle coupling term (:mod:`dsmod.apps.peer_obstacle`, left out with ``--avoid off``); ``sweep`` — γ0 ∈
:data:`SWEEP_GAMMAS` in both modes; ``obstruction`` — the arm held (the joint server's KIND_HOLD) for
:data:`HOLD_SECONDS` at :data:`HOLD_AT` of T, time-anchored vs phase clock; ``push`` — :data:`PUSH_RAD` on
joint :data:`PUSH_JOINT` at :data:`PUSH_AT` of T; ``clutter`` — one extra object on the way
(:func:`clutter_draw`: :data:`CLUTTER_DRAWS` draws per pair, seed :data:`CLUTTER_SEED`), judged by the joint
server and published to the node with the scene's own objects, for every condition of the rows but the tuned
one, with avoidance off and on, and both peers. ``rows`` and ``peer`` run on the grid, the other parts on
``--sub-grid`` (same spacing and centre, so an odd sub-grid is the grid's centre) with the same starts. A run
is made once and shared by every table that needs it. ``--obstacle`` adds objects to every run (the joint
server judges contact with them, the node and the obstacle-aware peer avoid them).

Outcome of a run (as the joint server reports it): *success* = the grasp flag (hand within the grasp radius
of the handle, arrived from above, hand orientation right, no contact since the reset), still up when the
loop has come to rest. *contact* = any contact of hand or forearm with the bucket body, or of the forearm
(or a hand not coming down from above) with the bar, counted in ticks over the whole run.

The markdown output carries the command, the date, the wall time and the machine. If the output file exists
and holds the markers ``<!-- BEGIN GENERATED -->`` / ``<!-- END GENERATED -->``, only the text between them
is replaced (so a hand-written discussion around the table survives regeneration).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import inspect
import os
import platform
import re
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core import modulation as modes
from ..core.controller import DEFAULT_GAMMA0
from ..core.obstacles import Obstacle, distance, parse_obstacle
from ..core.paths import REPO
from ..core.robot import Robot, load_robot
from ..loop.teacher import BUCKET_RADIUS, HANDLE, bucket_clearance

__all__ = [
    "AVOID_CHOICES",
    "BEGIN",
    "CLUTTER_DRAWS",
    "CLUTTER_SEED",
    "END",
    "GRID_CENTER",
    "PARTS",
    "RunOutcome",
    "RunSpec",
    "avoid_available",
    "bucket_grid",
    "clutter_draw",
    "demonstrated_box",
    "feasible_pair",
    "parse_grid",
    "render_markdown",
    "result_from_json",
    "run_bucket_experiment",
    "start_postures",
    "write_markdown",
]

BEGIN = "<!-- BEGIN GENERATED -->"
END = "<!-- END GENERATED -->"
GRID_CENTER = HANDLE
DEFAULT_SPACING = 0.03
DEFAULT_NEAR = 0.025
REACH_TOL = 0.005  # m: IK residual below which a handle is reachable
FEASIBLE_MARGIN = 0.01  # m: beyond the bucket radius (the hand's own size)
START_SEED = 11
START_SPREAD = 0.35  # rad, shoulder pitch / roll / yaw, elbow
START_WAIST = 0.1  # rad
START_MIN_DIST = 0.15  # rad, largest joint difference from the mean demonstrated start
SWEEP_GAMMAS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
HOLD_SECONDS = (0.3, 0.6, 1.0)
HOLD_AT = (0.3, 0.6)
PUSH_RAD = 0.1
PUSH_JOINT = 1  # shoulder pitch
PUSH_AT = 0.5
CLOCKS = ("time", "phase")
RETRY_PAUSES_S = (5.0, 30.0)  # a failed loop run is tried again after these pauses
# every registered time-indexed modulation mode (dsmod.core.modulation) has its rows; a mode on the state
# (autonomous) runs on a model trained with its field, which the experiment does not train yet
MODES = tuple(m for m in modes.names() if modes.get(m).training_input == "time")
PARTS = ("rows", "peer", "sweep", "obstruction", "push", "clutter")
#: the main rows: (name, γ0, modulation mode); the tuned row and the peer are added by their parts. Each runs
#: with the node's obstacle avoidance off (the paper's controller) and on (``+ obstacles``), as --avoid says.
ROWS: tuple[tuple[str, float, str], ...] = (
    ("unmodulated", 0.0, "velocity"),
    *((m, DEFAULT_GAMMA0, m) for m in MODES),
)
AVOID_CHOICES = ("both", "on", "off")  # --avoid: which of the two the tables show
AVOID_OF = {"both": (False, True), "on": (True,), "off": (False,)}
PEER_LABEL = {"dmp": "DMP (movement_primitives 0.9.1, joint space)",
              "dmp_obstacle": "DMP + obstacle coupling (movement_primitives 0.9.1, task space)"}
# the clutter part's object (clutter_draw), fixed before any run
CLUTTER_SEED = 5
CLUTTER_DRAWS = 3  # objects per (position, start) pair, each a situation of its own
CLUTTER_ALONG = (0.3, 0.7)  # uniform fraction of the straight segment start hand → handle
CLUTTER_SIDE = 0.02  # m, uniform ± sideways (horizontal, across the segment)
CLUTTER_UP = (0.0, 0.03)  # m, uniform upwards
CLUTTER_SPHERE_R = (0.015, 0.03)  # m, a sphere's radius (half the draws)
CLUTTER_BOX_HALF = (0.01, 0.02)  # m, a box's half sizes, each uniform; yaw uniform in [0, π)
CLUTTER_KEEP_START = 0.02  # m: the object's surface at least this far from the start arm (points on its axis)
CLUTTER_KEEP_GOAL = 0.02  # m: ... from the arm at the goal posture
CLUTTER_KEEP_HANDLE = 0.03  # m: ... from the handle point (the hand comes down onto it from above)
CLUTTER_MAX_TRIES = 2000  # draws per object before the pair is found to have no room for one
ARM_SAMPLES = 11  # points on the forearm (elbow → hand) for the clutter checks, as the joint server samples it

Progress = Callable[[str], None]


# ---- the design ----------------------------------------------------------------------------------------
def parse_grid(text: str) -> tuple[int, int]:
    """'5x5' → (5, 5)."""
    try:
        nx, ny = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--grid: expected NXxNY (e.g. 5x5), got {text!r}") from None
    if nx < 1 or ny < 1:
        raise ValueError(f"--grid: sizes must be >= 1, got {text!r}")
    return nx, ny


def bucket_grid(nx: int, ny: int, spacing: float = DEFAULT_SPACING,
                center: Sequence[float] = GRID_CENTER) -> NDArray[np.float64]:
    """Handle positions (nx·ny, 3): x and y offsets ``(i − (n−1)/2)·spacing`` around ``center``, z fixed;
    x varies slowest."""
    c = np.asarray(center, dtype=float)
    ox = (np.arange(nx) - (nx - 1) / 2.0) * spacing
    oy = (np.arange(ny) - (ny - 1) / 2.0) * spacing
    gx, gy = np.meshgrid(ox, oy, indexing="ij")
    pts = np.stack([c[0] + gx.ravel(), c[1] + gy.ravel(), np.full(gx.size, c[2])], axis=1)
    return np.round(pts, 12)


def start_postures(n_new: int, robot: Robot, mean_start: Sequence[float] | None = None,
                   seed: int = START_SEED) -> NDArray[np.float64]:
    """(1 + n_new, n): the rest posture, then ``n_new`` postures drawn from rest + uniform offsets (waist
    ±START_WAIST, others ±START_SPREAD), clamped to the limits, redrawn while closer than START_MIN_DIST
    (largest joint difference) to ``mean_start`` (default: rest)."""
    if n_new < 0:
        raise ValueError(f"--starts must be >= 0, got {n_new}")
    ref = np.asarray(robot.rest if mean_start is None else mean_start, dtype=float)
    scale = np.full(robot.n_joints, START_SPREAD)
    scale[0] = START_WAIST
    rng = np.random.default_rng(seed)
    out = [robot.clamp(np.asarray(robot.rest, dtype=float))]
    while len(out) < 1 + n_new:
        q = robot.clamp(robot.rest + rng.uniform(-1.0, 1.0, robot.n_joints) * scale)
        if float(np.max(np.abs(q - ref))) >= START_MIN_DIST:
            out.append(q)
    return np.array(out)


def demonstrated_box(demos: Sequence[Any], robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lo, hi) of the demonstrations' final hand positions (the demonstrated handles)."""
    ends = np.array([robot.fk(d.theta[-1])[:3] for d in demos])
    return ends.min(axis=0), ends.max(axis=0)


def region_of(handle: NDArray[np.float64], box: tuple[NDArray[np.float64], NDArray[np.float64]],
              near: float = DEFAULT_NEAR) -> tuple[str, float]:
    """('inside' | 'near' | 'far', Chebyshev x–y distance outside the box in metres)."""
    lo, hi = box
    out = np.maximum(np.maximum(lo[:2] - handle[:2], handle[:2] - hi[:2]), 0.0)
    dist = float(np.max(out))
    return ("inside" if dist == 0.0 else "near" if dist <= near + 1e-12 else "far"), dist


def feasible_pair(robot: Robot, handle: Sequence[float], start: Sequence[float], ik_residual: float) -> str:
    """'' when feasible, else why not: 'unreachable' (IK residual ≥ REACH_TOL) or 'start under the bucket'
    (the start hand within the bucket radius + FEASIBLE_MARGIN of its axis, below the rim)."""
    if ik_residual >= REACH_TOL:
        return "unreachable"
    hand = robot.fk(np.asarray(start, dtype=float))[:3]
    if bucket_clearance(hand[None, :], handle, BUCKET_RADIUS + FEASIBLE_MARGIN) < 0.0:
        return "start under the bucket"
    return ""


@dataclass(frozen=True)
class RunSpec:
    """One loop run; equal specs are run once."""

    handle: tuple[float, ...]
    start: int
    kind: str  # "dsmod", "tuned" (γ0 by trial from gamma0), "dmp" or "dmp_obstacle"
    gamma0: float = 0.0
    modulation: str = "velocity"
    clock: str = "time"
    perturb: str = ""  # dsmod.loop.sim.parse_perturb syntax, '' = none
    hold_ticks: int = 0
    avoid: bool = False  # dsmod: the node's obstacle avoidance on
    clutter: str = ""  # the clutter object (Obstacle.spec()), '' = none
    coupling: str = ""  # dmp_obstacle: its coupling (peer_obstacle.Coupling.spec()), '' = the default


@dataclass
class RunOutcome:
    """One run of the loop, flattened for the tables and the JSON."""

    handle: tuple[float, ...]
    start: int
    kind: str
    gamma0: float
    modulation: str
    clock: str
    perturb: str
    region: str
    feasible: str  # '' = feasible, else why not
    success: bool
    outcome: str
    ticks: int
    grasp_tick: int | None
    final_error: float
    contact_ticks: int
    max_penetration: float
    at_handle: bool
    from_above: bool
    orientation_ok: bool
    deadline_misses: int
    wall_time_s: float
    trials: list[dict[str, Any]] = field(default_factory=list)  # tuned rows: every trial
    tune_stopped: str = ""  # tuned rows: why the search stopped (dsmod.apps.tune.STOPS)
    bucket_displacement: float = 0.0  # m, --physics mujoco: how far the bucket moved (the kinematic one never does)
    avoid: bool = False  # the node's obstacle avoidance was on (dsmod runs)
    clutter: str = ""  # the clutter object of the run (Obstacle.spec()), '' = none
    coupling: str = ""  # the obstacle-aware peer's coupling (peer_obstacle.Coupling.spec())
    min_clearance: float = float("nan")  # m: the node's smallest control-point clearance, where it reports one
    obstacles_used: int = 0  # the most obstacles the node reported in use (0: none, or the avoidance off)

    @property
    def failure(self) -> str:
        """Why a run failed ('' for a success): contact first, then what the grasp test missed."""
        if self.success:
            return ""
        if self.outcome.startswith("error"):
            return "loop error"
        if self.contact_ticks > 0:
            return "contact"
        if not self.at_handle:
            return "not at the handle"
        if not self.from_above:
            return "not from above"
        if not self.orientation_ok:
            return "hand orientation"
        return self.outcome


def clock_available() -> bool:
    """Whether the blob export knows the phase clock (``to_blob(..., clock=)``)."""
    from ..core.export import to_blob

    return "clock" in inspect.signature(to_blob).parameters


def _outcome_key(r: RunOutcome) -> tuple[Any, ...]:
    return (tuple(float(v) for v in r.handle), r.start, r.kind, float(r.gamma0), r.modulation, r.clock, r.perturb,
            bool(r.avoid), r.clutter, r.coupling)


def _spec_key(s: RunSpec, default_coupling: str = "") -> tuple[Any, ...]:
    cp = (s.coupling or default_coupling) if s.kind == "dmp_obstacle" else s.coupling
    return (tuple(float(v) for v in s.handle), s.start, s.kind, float(s.gamma0), s.modulation, s.clock, s.perturb,
            bool(s.avoid), s.clutter, cp)


def _short(spec: str) -> str:
    """An obstacle's shape and centre, for progress lines: ``sphere@(0.058,0.131,-0.071)``."""
    kind, _, body = spec.partition(":")
    vals = [float(v) for v in body.split(":")[0].split(",")[:3]]
    return f"{kind}@({','.join(f'{v:.3f}' for v in vals)})"


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def avoid_available() -> bool:
    """Whether the LCM loop takes obstacles and the avoidance switch (``run_sim(..., obstacles=, avoid=)``)."""
    from ..loop.sim import run_sim

    params = inspect.signature(run_sim).parameters
    return "avoid" in params and "obstacles" in params


def _arm_samples(robot: Robot, theta: NDArray[np.float64], n: int = ARM_SAMPLES) -> NDArray[np.float64]:
    """(2n, 3) points on the arm's two distal links at ``theta``: n on shoulder → elbow, n on elbow → hand."""
    origins, _axes, _rots = robot.frames(theta)
    elbow_joint = int(robot.effector_joints[0])
    shoulder = origins[robot.ancestors(elbow_joint)[1]] if len(robot.ancestors(elbow_joint)) > 1 else origins[0]
    elbow = origins[elbow_joint]
    tip = robot.fk(theta)[:3]
    f = np.linspace(0.0, 1.0, n)[:, None]
    return np.vstack([shoulder + f * (elbow - shoulder), elbow + f * (tip - elbow)])


def _clearance(ob: Obstacle, points: NDArray[np.float64]) -> float:
    return min(distance(ob, q) for q in points)


def clutter_draw(robot: Robot, handle: ArrayLike, start: ArrayLike, goal_theta: ArrayLike, draw: int,
                 seed: int = CLUTTER_SEED) -> tuple[Obstacle | None, int]:
    """The clutter object of (``handle``, ``start``) number ``draw`` and the draws rejected before it (None
    when :data:`CLUTTER_MAX_TRIES` draws were all rejected: the pair has no room for one).

    Distribution (fixed before any run): a = the start hand, b = the handle; the centre is
    a + u·(b − a) with u ~ U(:data:`CLUTTER_ALONG`), moved sideways (horizontal, across a → b) by
    U(±:data:`CLUTTER_SIDE`) and up by U(:data:`CLUTTER_UP`); a sphere (radius U(:data:`CLUTTER_SPHERE_R`))
    or, as often, a box (half sizes U(:data:`CLUTTER_BOX_HALF`) each, yaw U(0, π)). A draw is rejected (and
    drawn again) when it would swallow the start, the goal or the bucket: its surface within
    :data:`CLUTTER_KEEP_START` of the start arm (points on the axes of its two distal links), within
    :data:`CLUTTER_KEEP_GOAL` of the arm at the goal posture ``goal_theta`` or :data:`CLUTTER_KEEP_HANDLE`
    of the handle point, or its centre inside the bucket body or the bar (an object may lean on the bucket:
    the straight segment runs along its wall). One generator per (seed, start hand, handle, draw): a pair's
    objects do not depend on the rest of the design."""
    from .peer_obstacle import bucket_obstacles

    a = robot.fk(np.asarray(start, dtype=float))[:3]
    b = np.asarray(handle, dtype=float)
    key = [int(seed), int(draw), *(int(round(v * 1e5)) % (2**32) for v in (*a, *b))]
    rng = np.random.default_rng(key)
    d = b - a
    side = np.cross(d, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-12 else np.array([0.0, 1.0, 0.0])
    start_arm = _arm_samples(robot, np.asarray(start, dtype=float))
    goal_arm = _arm_samples(robot, np.asarray(goal_theta, dtype=float))
    scene = bucket_obstacles(b)
    for tries in range(CLUTTER_MAX_TRIES):
        u = rng.uniform(*CLUTTER_ALONG)
        c = a + u * d + rng.uniform(-CLUTTER_SIDE, CLUTTER_SIDE) * side + np.array([0.0, 0.0, rng.uniform(*CLUTTER_UP)])
        centre = (float(c[0]), float(c[1]), float(c[2]))
        if rng.uniform() < 0.5:
            ob = Obstacle.sphere(centre, float(rng.uniform(*CLUTTER_SPHERE_R)), name="clutter")
        else:
            half = rng.uniform(*CLUTTER_BOX_HALF, size=3)
            ob = Obstacle.box(centre, (float(half[0]), float(half[1]), float(half[2])), float(rng.uniform(0.0, np.pi)),
                              name="clutter")
        # round-trip through the command-line form: the object every process sees is this one
        ob = parse_obstacle(ob.spec())
        if (_clearance(ob, start_arm) < CLUTTER_KEEP_START or _clearance(ob, goal_arm) < CLUTTER_KEEP_GOAL
                or distance(ob, b) < CLUTTER_KEEP_HANDLE or min(distance(s, np.asarray(ob.p)) for s in scene) < 0.0):
            continue
        return ob, tries
    return None, CLUTTER_MAX_TRIES


def tuner() -> Any:
    """The γ0-by-trial API (:mod:`dsmod.apps.tune`), or None where it is not there."""
    try:
        from . import tune
    except ImportError:
        return None
    return tune


# ---- running ----------------------------------------------------------------------------------------------
@dataclass
class Design:
    handles: NDArray[np.float64]
    sub_handles: NDArray[np.float64]
    starts: NDArray[np.float64]
    parts: tuple[str, ...]
    clocks: tuple[str, ...]
    T: int
    tick: float
    tuned: bool = True
    avoids: tuple[bool, ...] = (False,)  # the node's avoidance in the rows and the clutter part
    obstacle_peer: bool = False  # the task-space DMP with the obstacle coupling term
    couplings: tuple[str, ...] = ("",)  # its couplings (Coupling.spec(); '' = the default)
    clutter: dict[tuple[tuple[float, ...], int], tuple[str, ...]] = field(default_factory=dict)
    clutter_dsmod: bool = True  # the clutter part's dsmod conditions (False: the peers only)

    def peers(self, h: tuple[float, ...], s: int, clutter: str = "") -> list[RunSpec]:
        out = [RunSpec(h, s, "dmp", clutter=clutter)]
        if self.obstacle_peer:
            out += [RunSpec(h, s, "dmp_obstacle", clutter=clutter, coupling=cp) for cp in self.couplings]
        return out

    def specs(self) -> dict[str, list[RunSpec]]:
        """Part → its runs (a spec may appear in several parts)."""
        T, n = self.T, len(self.starts)
        main = [(tuple(float(v) for v in h), s) for h in self.handles for s in range(n)]
        sub = [(tuple(float(v) for v in h), s) for h in self.sub_handles for s in range(n)]
        out: dict[str, list[RunSpec]] = {}
        if "rows" in self.parts:
            out["rows"] = [RunSpec(h, s, "dsmod", g, m, c, avoid=a) for h, s in main for a in self.avoids
                           for _n, g, m in ROWS for c in self.clocks]
            if self.tuned:
                out["tuned"] = [RunSpec(h, s, "tuned", DEFAULT_GAMMA0, "velocity", c, avoid=a) for h, s in main
                                for a in self.avoids for c in self.clocks]
        if "peer" in self.parts:
            out["peer"] = [p for h, s in main for p in self.peers(h, s)]
        if "sweep" in self.parts:
            out["sweep"] = [RunSpec(h, s, "dsmod", g, m) for h, s in sub for m in MODES for g in SWEEP_GAMMAS]
        if "obstruction" in self.parts:
            hs = [(f"{int(round(a * T))}:hold@{d:g}", int(round(d / self.tick))) for a in HOLD_AT
                  for d in HOLD_SECONDS]
            out["obstruction"] = [RunSpec(h, s, "dsmod", DEFAULT_GAMMA0, m, c, p, k) for h, s in sub
                                  for m in MODES for c in self.clocks for p, k in [("", 0), *hs]]
        if "push" in self.parts:
            p = f"{int(round(PUSH_AT * T))}:{PUSH_JOINT}={PUSH_RAD:g}"
            out["push"] = [RunSpec(h, s, "dsmod", DEFAULT_GAMMA0, m, c, pp) for h, s in sub for m in MODES
                           for c in self.clocks for pp in ("", p)]
        if "clutter" in self.parts:
            cl: list[RunSpec] = []
            for h, s in sub:
                for ob in self.clutter.get((h, s), ()):
                    if self.clutter_dsmod:
                        cl += [RunSpec(h, s, "dsmod", g, m, c, avoid=a, clutter=ob) for a in self.avoids
                               for _n, g, m in ROWS for c in self.clocks]
                    cl += self.peers(h, s, ob)
            out["clutter"] = cl
        return out


def run_bucket_experiment(
    grid: tuple[int, int] = (5, 5),
    n_starts: int = 8,
    start_seed: int = START_SEED,
    sub_grid: tuple[int, int] = (3, 3),
    spacing: float = DEFAULT_SPACING,
    center: Sequence[float] = GRID_CENTER,
    near: float = DEFAULT_NEAR,
    demos: str | os.PathLike[str] | None = None,
    model: Any = None,
    jobs: int = 2,
    parts: Sequence[str] = PARTS,
    progress: Progress | None = None,
    run: Callable[..., Any] | None = None,
    run_peer: Callable[..., Any] | None = None,
    physics: str = "kinematic",
    avoid: str = "both",
    obstacles: Sequence[Obstacle | str] = (),
    clutter_draws: int = CLUTTER_DRAWS,
    clutter_seed: int = CLUTTER_SEED,
    couplings: Sequence[str] = ("",),
    clutter_dsmod: bool = True,
    reuse: Sequence[dict[str, Any]] = (),
    clocks: Sequence[str] = CLOCKS,
    tuned: bool = True,
) -> dict[str, Any]:
    """Run the experiment; returns ``{"runs": {part: [RunOutcome...]}, "meta": {...}}``. ``model``: a Model
    or a model file (default: trained from ``demos``, default the shipped ``data/bucket/demos.lcmlog``).
    ``run`` / ``run_peer`` replace :func:`dsmod.loop.sim.run_sim` / :func:`dsmod.apps.peer.run_joint_trajectory`
    (same keywords) — for tests of the bookkeeping only. ``physics="mujoco"``: every loop run on the joint
    server's physics backend (run_sim's ``physics``), the DMP peers' playback too (run_joint_trajectory's).
    ``avoid`` (:data:`AVOID_CHOICES`): the rows and the clutter part with the node's avoidance off, on, or
    both; ``obstacles``: extra objects (Obstacle or ``--obstacle`` strings) in every run; ``clutter_draws`` /
    ``clutter_seed``: the clutter part's objects per pair (:func:`clutter_draw`); ``couplings``: the
    obstacle-aware peer's couplings (:meth:`dsmod.apps.peer_obstacle.Coupling.spec`, '' the default), one
    peer row each (its tuning); ``clutter_dsmod=False``: the clutter part with the peers only. ``reuse``:
    results of earlier runs of the same design (the same model, starts and extra objects; results as
    :func:`result_from_json` gives them): a run they hold is taken from them, not made again (a 5 × 5 run
    after the 3 × 3 one makes only the outer positions' runs)."""
    from ..loop import workers
    from ..loop.sim import run_sim

    _check_experiment_options(parts, physics, avoid, clutter_draws)
    extra = tuple(o if isinstance(o, Obstacle) else parse_obstacle(o) for o in obstacles)
    say = progress or (lambda msg: None)
    t0 = time.monotonic()
    plan = _plan_experiment(grid=grid, n_starts=n_starts, start_seed=start_seed, sub_grid=sub_grid, spacing=spacing,
                            center=center, demos=demos, model=model, parts=parts, scripted=run is not None,
                            avoid=avoid, extra=extra, clutter_draws=clutter_draws, clutter_seed=clutter_seed,
                            couplings=couplings, clutter_dsmod=clutter_dsmod, clocks=clocks, tuned=tuned, say=say,
                            t0=t0)
    model, starts, unique = plan.model, plan.starts, plan.unique
    jobs = max(1, min(int(jobs), os.cpu_count() or 1))
    blobs = _write_blobs(model, plan.clocks)
    runs_of = _BucketRuns(robot=plan.robot, model=model, starts=starts, goal_theta=plan.goal_theta, box=plan.box,
                          near=near, feas=plan.feas, extra=extra, physics=physics,
                          loop_obstacles=plan.loop_obstacles, runner=run or run_sim, blobs=blobs, tune=plan.tune,
                          demo_list=plan.demo_list, unique=unique, run_peer=run_peer)
    say(f"{len(plan.design.handles)} handle positions (sub-grid {len(plan.design.sub_handles)}) x {len(starts)} "
        f"start postures (rest + {n_starts}); parts {', '.join(parts)}; clocks {', '.join(plan.clocks)}; "
        f"{len(unique)} runs through the LCM loop, {jobs} at a time")
    done, reused = _reused_outcomes(reuse, unique, starts, model, physics, extra)
    n_reused = len(done)
    if n_reused:
        say(f"{n_reused} of the {len(unique)} runs taken from the earlier run(s)")
    # the loop runs through `jobs` persistent workers (dsmod.loop.workers: reset between runs, not restarted)
    loops = workers.pool(jobs) if run is None else contextlib.nullcontext()
    try:
        _run_all(runs_of.one, unique, done, jobs, loops, say, t0, n_reused)
    finally:
        for b in blobs.values():
            b.unlink(missing_ok=True)
    runs = {part: [done[s] for s in specs] for part, specs in plan.by_part.items()}
    wall = time.monotonic() - t0
    loop_runs = len(runs_of.memo) + sum(s.kind in ("dmp", "dmp_obstacle") and s not in reused for s in unique)
    meta = _experiment_meta(plan, grid=grid, sub_grid=sub_grid, spacing=spacing, center=center, n_starts=n_starts,
                            start_seed=start_seed, near=near, jobs=jobs, wall=wall, loop_runs=loop_runs,
                            n_reused=n_reused, parts=parts, physics=physics, avoid=avoid, extra=extra,
                            clutter_draws=clutter_draws, clutter_seed=clutter_seed, couplings=couplings)
    return {"runs": runs, "meta": meta}


@dataclass
class _Plan:
    """What a bucket experiment runs: the model and its demonstrations, the start postures, the goal postures,
    the clutter objects, the design and its runs (by part and each once), and which pairs are feasible."""

    robot: Robot
    model: Any
    demos_path: Path
    demo_list: Sequence[Any]
    box: tuple[NDArray[np.float64], NDArray[np.float64]]
    mean_start: NDArray[np.float64]
    starts: NDArray[np.float64]
    clocks: tuple[str, ...]
    tune: Any
    loop_obstacles: bool
    avoids: tuple[bool, ...]
    goal_theta: dict[tuple[float, ...], NDArray[np.float64]]
    clutter: dict[tuple[tuple[float, ...], int], tuple[str, ...]]
    clutter_rejected: int
    no_room: list[str]
    design: Design
    by_part: dict[str, list[RunSpec]]
    feas: dict[tuple[tuple[float, ...], int], str]
    unique: list[RunSpec]


def _plan_experiment(*, grid: tuple[int, int], n_starts: int, start_seed: int, sub_grid: tuple[int, int],
                     spacing: float, center: Sequence[float], demos: str | os.PathLike[str] | None, model: Any,
                     parts: Sequence[str], scripted: bool, avoid: str, extra: tuple[Obstacle, ...],
                     clutter_draws: int, clutter_seed: int, couplings: Sequence[str], clutter_dsmod: bool,
                     clocks: Sequence[str], tuned: bool, say: Progress, t0: float) -> _Plan:
    """The :class:`_Plan` of :func:`run_bucket_experiment`'s arguments (``scripted``: a scripted loop, which
    takes obstacles); the model is trained or loaded here unless given."""
    from ..core.model import Model
    from ..core.train import train
    from ..loop.lcmlog import load_demos
    from ..loop.sim import DEFAULT_DEMOS

    robot = load_robot("hoap2")
    demos_path = Path(demos) if demos else DEFAULT_DEMOS
    demo_list = load_demos(demos_path, robot="hoap2")
    if model is None:
        model = train(demo_list, robot="hoap2")
        say(f"trained on {demos_path}: K={model.n_components}, T={model.n_steps} "
            f"({time.monotonic() - t0:.1f} s)")
    elif isinstance(model, (str, os.PathLike)):
        model = Model.load(model)
    if model.robot is None or model.m != 3:
        raise ValueError("the bucket experiment needs a Hoap2 model with one end-effector (m = 3)")
    box = demonstrated_box(demo_list, robot)
    mean_start = np.mean([np.asarray(d.theta[0], dtype=float) for d in demo_list], axis=0)
    starts = start_postures(n_starts, robot, mean_start, seed=start_seed)
    clocks = _experiment_clocks(clocks)
    tune: Any = tuner() if tuned else None
    # the node's avoidance and the joint server's extra objects: in the loop, or a scripted loop (tests)
    loop_obstacles = scripted or avoid_available()
    if not loop_obstacles and ("clutter" in parts or extra):
        raise ValueError("the clutter part and --obstacle need the LCM loop's obstacles (run_sim(obstacles=...)), "
                         "which this build does not have")
    avoids = AVOID_OF[avoid] if loop_obstacles else (False,)
    handles, sub_handles = bucket_grid(*grid, spacing, center), bucket_grid(*sub_grid, spacing, center)
    goal_theta, residual = _goal_postures(robot, model, handles, sub_handles)
    clutter, clutter_rejected, no_room = (_clutter_objects(robot, sub_handles, starts, goal_theta, clutter_draws,
                                                           clutter_seed) if "clutter" in parts else ({}, 0, []))
    design = Design(handles, sub_handles, starts, tuple(parts), clocks, int(model.n_steps), float(model.tick),
                    tune is not None, avoids=avoids, obstacle_peer=avoid != "off", couplings=tuple(couplings),
                    clutter=clutter, clutter_dsmod=clutter_dsmod)
    by_part = design.specs()
    all_handles = {h for specs in by_part.values() for h in (s.handle for s in specs)}
    feas = {(h, s): feasible_pair(robot, h, starts[s], residual[h]) for h in all_handles for s in range(len(starts))}
    unique = list(dict.fromkeys(s for specs in by_part.values() for s in specs))
    return _Plan(robot=robot, model=model, demos_path=demos_path, demo_list=demo_list, box=box,
                 mean_start=mean_start, starts=starts, clocks=clocks, tune=tune, loop_obstacles=loop_obstacles,
                 avoids=avoids, goal_theta=goal_theta, clutter=clutter, clutter_rejected=clutter_rejected,
                 no_room=no_room, design=design, by_part=by_part, feas=feas, unique=unique)


def _experiment_meta(plan: _Plan, *, grid: tuple[int, int], sub_grid: tuple[int, int], spacing: float,
                     center: Sequence[float], n_starts: int, start_seed: int, near: float, jobs: int, wall: float,
                     loop_runs: int, n_reused: int, parts: Sequence[str], physics: str, avoid: str,
                     extra: tuple[Obstacle, ...], clutter_draws: int, clutter_seed: int,
                     couplings: Sequence[str]) -> dict[str, Any]:
    """The result's ``meta``: the design, the model, what ran, the date and the build's capabilities."""
    robot, model, starts, box, feas, clutter = plan.robot, plan.model, plan.starts, plan.box, plan.feas, plan.clutter
    return {
        "grid": list(grid), "sub_grid": list(sub_grid), "spacing": spacing, "center": list(center),
        "n_starts": n_starts, "start_seed": start_seed, "starts": starts.tolist(),
        "mean_demo_start": plan.mean_start.tolist(),
        "start_hands": [robot.fk(s)[:3].tolist() for s in starts], "near": near, "jobs": jobs,
        "demonstrated_box": [box[0].tolist(), box[1].tolist()], "demos": str(plan.demos_path),
        "K": model.n_components, "T": model.n_steps, "tick": float(model.tick), "wall_time_s": wall,
        "n_runs": len(plan.unique), "loop_runs": loop_runs,
        "reused": n_reused,
        "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "parts": list(parts), "clocks": list(plan.clocks), "physics": physics,
        "clock_available": clock_available(), "tuner_available": tuner() is not None,
        "infeasible": {f"{h[0]:.3f},{h[1]:.3f} start {s}": why for (h, s), why in feas.items() if why},
        "avoid": avoid, "avoids": list(plan.avoids), "avoid_available": plan.loop_obstacles,
        "obstacles": [o.spec() for o in extra],
        "clutter": {f"{h[0]:.3f},{h[1]:.3f} start {s}": list(v) for (h, s), v in clutter.items()},
        "clutter_draws": clutter_draws, "clutter_seed": clutter_seed, "clutter_rejected": plan.clutter_rejected,
        "clutter_no_room": plan.no_room,
        "couplings": list(couplings),
    }


def _check_experiment_options(parts: Sequence[str], physics: str, avoid: str, clutter_draws: int) -> None:
    """The options of :func:`run_bucket_experiment` that need nothing loaded, each refused in one line."""
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise ValueError(f"--parts: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(PARTS)}")
    if physics not in ("kinematic", "mujoco"):
        raise ValueError(f"--physics must be kinematic or mujoco, got {physics!r}")
    if avoid not in AVOID_CHOICES:
        raise ValueError(f"--avoid must be one of on, off, both, got {avoid!r}")
    if clutter_draws < 1:
        raise ValueError(f"--clutter-draws must be >= 1, got {clutter_draws}")


def _experiment_clocks(clocks: Sequence[str]) -> tuple[str, ...]:
    """The clocks asked for, checked, in :data:`CLOCKS` order; the phase clock only where this build has it."""
    bad_clocks = [c for c in clocks if c not in CLOCKS]
    if bad_clocks or not clocks:
        raise ValueError(f"clocks: unknown {', '.join(bad_clocks) or '(none given)'}; known: {', '.join(CLOCKS)}")
    return tuple(c for c in CLOCKS if c in clocks and (c == "time" or clock_available())) or ("time",)


def _goal_postures(robot: Robot, model: Any, handles: NDArray[np.float64], sub_handles: NDArray[np.float64],
                   ) -> tuple[dict[tuple[float, ...], NDArray[np.float64]], dict[tuple[float, ...], float]]:
    """Per handle position of either grid, the IK goal posture (seeded at the model's mean final posture) and
    its residual (m)."""
    from ..core.controller import ik

    goal_theta: dict[tuple[float, ...], NDArray[np.float64]] = {}
    residual: dict[tuple[float, ...], float] = {}
    for hh in sorted({tuple(float(v) for v in h) for h in (*handles, *sub_handles)}):
        th = ik(robot, np.asarray(hh), model.end[model.m:])
        goal_theta[hh] = th
        residual[hh] = float(np.linalg.norm(robot.fk(th)[:3] - np.asarray(hh)))
    return goal_theta, residual


def _clutter_objects(robot: Robot, sub_handles: NDArray[np.float64], starts: NDArray[np.float64],
                     goal_theta: dict[tuple[float, ...], NDArray[np.float64]], clutter_draws: int, clutter_seed: int,
                     ) -> tuple[dict[tuple[tuple[float, ...], int], tuple[str, ...]], int, list[str]]:
    """The clutter part's objects per (sub-grid handle, start) pair (:func:`clutter_draw`), the draws rejected
    in all, and the pairs with no room for an object."""
    clutter: dict[tuple[tuple[float, ...], int], tuple[str, ...]] = {}
    clutter_rejected = 0
    no_room: list[str] = []
    for hh in (tuple(float(v) for v in h) for h in sub_handles):
        for si in range(len(starts)):
            specs_hs = []
            for d in range(clutter_draws):
                ob, rejected = clutter_draw(robot, hh, starts[si], goal_theta[hh], d, clutter_seed)
                if ob is None:
                    no_room.append(f"{hh[0]:.3f},{hh[1]:.3f} start {si}")
                    break
                clutter_rejected += rejected
                specs_hs.append(ob.spec())
            clutter[(hh, si)] = tuple(specs_hs)
    return clutter, clutter_rejected, no_room


def _write_blobs(model: Any, clocks: Sequence[str]) -> dict[str, Path]:
    """The model's f64 blob per clock, written to the temporary directory (the caller removes them)."""
    from ..core.export import to_blob

    tmp = Path(os.environ.get("TMPDIR", "/tmp"))
    blobs: dict[str, Path] = {}
    for c in clocks:
        blobs[c] = tmp / f"dsmod-experiment-{os.getpid()}-{c}.bin"
        kw: dict[str, Any] = {"clock": c} if c != "time" else {}
        blobs[c].write_bytes(to_blob(model, real="f64", **kw))
    return blobs


class _BucketRuns:
    """How one run of the experiment is made: through the loop (each situation once, memoised; γ0 found by
    trials for the tuned rows) or, for the DMP peers, their trajectory played on the joint server; a failed
    loop run is tried again."""

    def __init__(self, *, robot: Robot, model: Any, starts: NDArray[np.float64],
                 goal_theta: dict[tuple[float, ...], NDArray[np.float64]],
                 box: tuple[NDArray[np.float64], NDArray[np.float64]], near: float,
                 feas: dict[tuple[tuple[float, ...], int], str], extra: tuple[Obstacle, ...], physics: str,
                 loop_obstacles: bool, runner: Callable[..., Any], blobs: dict[str, Path], tune: Any,
                 demo_list: Sequence[Any], unique: Sequence[RunSpec], run_peer: Callable[..., Any] | None) -> None:
        self.robot, self.model, self.starts, self.goal_theta = robot, model, starts, goal_theta
        self.box, self.near, self.feas, self.extra, self.physics = box, near, feas, extra, physics
        self.loop_obstacles, self.runner, self.blobs, self.tune = loop_obstacles, runner, blobs, tune
        self.memo: dict[tuple[Any, ...], Any] = {}
        self.memo_lock = threading.Lock()
        self.peer: Any = None
        self.task_peer: Any = None
        self.play: Callable[..., Any] | None = None
        if any(s.kind in ("dmp", "dmp_obstacle") for s in unique):
            from .peer import fit_dmp, run_joint_trajectory
            from .peer_obstacle import fit_task_dmp

            self.peer = fit_dmp(demo_list, int(model.n_steps), float(model.tick))
            if any(s.kind == "dmp_obstacle" for s in unique):
                self.task_peer = fit_task_dmp(demo_list, int(model.n_steps), float(model.tick), robot)
            self.play = run_peer or run_joint_trajectory

    def extras(self, spec: RunSpec) -> list[Obstacle]:
        """The objects of a run beyond the scene's own: --obstacle's, then its clutter object."""
        return [*self.extra, *([parse_obstacle(spec.clutter)] if spec.clutter else [])]

    def loop_run(self, spec: RunSpec, gamma0: float) -> Any:
        """One run of the loop, made once per (situation, γ0, clock, perturbation, avoidance, clutter)."""
        from ..loop.sim import parse_perturb

        key = (spec.handle, spec.start, float(gamma0), spec.modulation, spec.clock, spec.perturb, spec.avoid,
               spec.clutter)
        with self.memo_lock:
            if key in self.memo:
                return self.memo[key]
        pert = [parse_perturb(spec.perturb, self.robot)] if spec.perturb else []
        min_ticks = (pert[0].tick + spec.hold_ticks + 1) if pert else None
        kw: dict[str, Any] = {"physics": self.physics} if self.physics != "kinematic" else {}  # fakes: run_sim's
        if self.loop_obstacles:
            kw.update(avoid=spec.avoid, obstacles=self.extras(spec))
        res = self.runner(blob=self.blobs[spec.clock], handle=spec.handle, start_posture=self.starts[spec.start],
                          gamma0=gamma0, modulation=spec.modulation, perturb=pert, min_ticks=min_ticks, **kw)
        with self.memo_lock:
            self.memo[key] = res
        return res

    def one(self, spec: RunSpec) -> RunOutcome:
        """The run, tried again up to twice (after RETRY_PAUSES_S: a binary being rebuilt on a shared
        machine comes back) when the loop fails; a third failure is recorded as an error."""
        from ..loop.sim import SimError

        why = ""
        for pause in (*RETRY_PAUSES_S, None):
            try:
                return self.attempt(spec)
            except (SimError, ValueError) as exc:
                why = str(exc)
            if pause is not None:
                time.sleep(pause)
        region, _dist = region_of(np.asarray(spec.handle), self.box, self.near)
        return RunOutcome(spec.handle, spec.start, spec.kind, spec.gamma0, spec.modulation, spec.clock,
                          spec.perturb, region, self.feas[(spec.handle, spec.start)], False,
                          f"error: {why[:300]}", 0, None, float("nan"), 0, 0.0, False, False, False, 0,
                          0.0, avoid=spec.avoid, clutter=spec.clutter, coupling=spec.coupling)

    def attempt(self, spec: RunSpec) -> RunOutcome:
        """One try of the run: its outcome, or SimError / ValueError from the loop."""
        from ..loop.sim import SimError

        region, _dist = region_of(np.asarray(spec.handle), self.box, self.near)
        base: dict[str, Any] = {"handle": spec.handle, "start": spec.start, "kind": spec.kind, "gamma0": spec.gamma0,
                "modulation": spec.modulation, "clock": spec.clock, "perturb": spec.perturb, "region": region,
                "feasible": self.feas[(spec.handle, spec.start)]}
        base.update(avoid=spec.avoid, clutter=spec.clutter, coupling=spec.coupling)
        try:
            if spec.kind in ("dmp", "dmp_obstacle"):
                return self._play_peer(spec, base)
            trials, stopped, res = self._loop_result(spec)
        except SimError as exc:
            raise SimError(f"run (handle {spec.handle}, start {spec.start}, {spec.kind} {spec.modulation} "
                           f"γ0 {spec.gamma0:g} clock {spec.clock} {spec.perturb}): {exc}") from None
        return RunOutcome(**base, success=bool(res.success), outcome=str(res.outcome), ticks=int(res.ticks),
                          grasp_tick=res.grasp_tick, final_error=float(res.final_error),
                          contact_ticks=int(res.contact_ticks), max_penetration=float(res.max_penetration),
                          at_handle=bool(res.at_handle), from_above=bool(res.from_above),
                          orientation_ok=bool(res.orientation_ok), deadline_misses=int(res.deadline_misses),
                          wall_time_s=float(res.wall_time_s), trials=trials, tune_stopped=stopped,
                          bucket_displacement=float(getattr(res, "bucket_displacement", 0.0)),
                          min_clearance=_num(getattr(res, "min_clearance", None)),
                          obstacles_used=int(getattr(res, "obstacles_used", 0)))

    def _play_peer(self, spec: RunSpec, base: dict[str, Any]) -> RunOutcome:
        """A DMP peer's run: its joint trajectory (the task-space one with the obstacle coupling for
        ``dmp_obstacle``, whose coupling goes into ``base``) played on the joint server."""
        from .peer_obstacle import DEFAULT_COUPLING, bucket_obstacles, parse_coupling

        assert self.peer is not None and self.play is not None
        t1 = time.monotonic()
        if spec.kind == "dmp":
            traj = self.peer.trajectory(self.starts[spec.start], self.goal_theta[spec.handle])
        else:
            assert self.task_peer is not None
            cp = parse_coupling(spec.coupling) if spec.coupling else DEFAULT_COUPLING
            base["coupling"] = cp.spec()
            traj, _path = self.task_peer.trajectory(self.robot, self.starts[spec.start], spec.handle,
                                                    [*bucket_obstacles(spec.handle), *self.extras(spec)], cp)
        more = self.extras(spec)
        pkw: dict[str, Any] = {"obstacles": more} if more else {}
        if self.physics != "kinematic":  # fakes: run_joint_trajectory's keywords
            pkw["physics"] = self.physics
        r = self.play(traj, float(self.model.tick), spec.handle, self.starts[spec.start], what=PEER_LABEL[spec.kind],
                      **pkw)
        return RunOutcome(**base, success=bool(r["success"]), outcome="played", ticks=int(r["ticks"]),
                          grasp_tick=r["grasp_tick"], final_error=float(r["final_error"]),
                          contact_ticks=int(r["contact_ticks"]), max_penetration=float(r["max_penetration"]),
                          at_handle=bool(r["at_handle"]), from_above=bool(r["from_above"]),
                          orientation_ok=bool(r["orientation_ok"]), deadline_misses=0,
                          wall_time_s=time.monotonic() - t1,
                          bucket_displacement=float(r.get("bucket_displacement", 0.0)))

    def _loop_result(self, spec: RunSpec) -> tuple[list[dict[str, Any]], str, Any]:
        """A dsmod run's loop result, with the trials and why the search stopped for a tuned row (else none)."""
        trials: list[dict[str, Any]] = []
        stopped = ""
        if spec.kind == "tuned":
            tune = self.tune
            last: list[Any] = []
            start_hand = self.robot.fk(self.starts[spec.start])[:3]

            def trial(g: float) -> tuple[str, str]:
                last[:] = [self.loop_run(spec, g)]
                outcome, why = tune.classify(last[0], start_hand)
                return str(outcome), str(why)

            tr = tune.tune_gamma(trial, spec.gamma0, max_trials=tune.DEFAULT_MAX_TRIALS)
            trials = [dict(gamma0=t.gamma0, outcome=t.outcome, why=t.why) for t in tr.trials]
            stopped = str(tr.stopped)
            res = last[0]
        else:
            res = self.loop_run(spec, spec.gamma0)
        return trials, stopped, res


def _reused_outcomes(reuse: Sequence[dict[str, Any]], unique: Sequence[RunSpec], starts: NDArray[np.float64],
                     model: Any, physics: str, extra: tuple[Obstacle, ...],
                     ) -> tuple[dict[RunSpec, RunOutcome], set[RunSpec]]:
    """The runs of ``unique`` that earlier results of the same design hold (ValueError if a design differs):
    their outcomes, and the set of them."""
    done: dict[RunSpec, RunOutcome] = {}
    reused: set[RunSpec] = set()
    earlier: dict[tuple[Any, ...], RunOutcome] = {}
    for prev in reuse:
        pm = prev["meta"]
        same = (np.array_equal(np.asarray(pm["starts"]), starts) and pm["K"] == model.n_components
                and pm["T"] == model.n_steps and pm["tick"] == float(model.tick)
                and pm.get("physics", "kinematic") == physics
                and list(pm.get("obstacles", [])) == [o.spec() for o in extra])
        if not same:
            raise ValueError("--reuse: that run's design differs (model K/T, start postures, plant or extra objects)")
        for rs in prev["runs"].values():
            for r in rs:
                earlier[_outcome_key(r)] = r
    default_cp = ""
    if earlier and any(s.kind == "dmp_obstacle" for s in unique):
        from .peer_obstacle import DEFAULT_COUPLING as _dc

        default_cp = _dc.spec()
    for s in unique:
        o_prev = earlier.get(_spec_key(s, default_cp))
        if o_prev is not None:
            done[s] = o_prev
            reused.add(s)
    return done, reused


def _run_all(one: Callable[[RunSpec], RunOutcome], unique: Sequence[RunSpec], done: dict[RunSpec, RunOutcome],
             jobs: int, loops: Any, say: Progress, t0: float, n_reused: int) -> None:
    """Every run of ``unique`` not ``done`` yet, ``jobs`` at a time inside ``loops`` (the loop's workers), into
    ``done``, one progress line each; the first error cancels the runs not started and ends it."""
    lock = threading.Lock()
    with loops, ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = {pool.submit(one, s): s for s in unique if s not in done}
        for fut in as_completed(futs):
            spec = futs[fut]
            try:
                o = fut.result()
            except BaseException:
                for f in futs:  # nothing more is started: the error ends the experiment now
                    f.cancel()
                raise
            with lock:
                done[spec] = o
                k = len(done)
            el = time.monotonic() - t0
            eta = el / max(k - n_reused, 1) * (len(unique) - k)
            what = ("DMP peer" if o.kind == "dmp" else f"DMP + coupling ({o.coupling})" if o.kind == "dmp_obstacle"
                    else f"{o.modulation} γ0 tuned ({len(o.trials)} trials) {o.clock}" if o.kind == "tuned"
                    else f"{o.modulation} γ0 {o.gamma0:g} {o.clock}")
            what += (" + obstacles" if o.avoid else "") + (f" {o.perturb}" if o.perturb else "")
            what += f" clutter {_short(o.clutter)}" if o.clutter else ""
            say(f"{k:4d}/{len(unique)} handle ({o.handle[0]:.3f}, {o.handle[1]:.3f}) start {o.start} {what}: "
                f"{'GRASP' if o.success else 'fail (' + o.failure + ')'} "
                f"[{el:.0f} s, ~{eta:.0f} s left]")


def _rel(path: str) -> str:
    """A path relative to the repository when it lies inside it (or inside a snapshot of it, an export of a
    commit in a directory ``snap-<commit>``: the same file of that commit)."""
    snap = re.search(r"/snap-[0-9a-f]{7,40}/(.+)$", str(path))
    if snap:
        return snap.group(1)
    try:
        return str(Path(path).resolve().relative_to(REPO))
    except ValueError:
        return str(path)


# ---- the tables -------------------------------------------------------------------------------------------
def _rate(runs: Sequence[RunOutcome]) -> str:
    if not runs:
        return "–"
    k = sum(r.success for r in runs)
    return f"{k}/{len(runs)} = {100 * k / len(runs):.0f} %"


def _frac(runs: Sequence[RunOutcome]) -> float:
    return sum(r.success for r in runs) / len(runs) if runs else float("nan")


def _sel(runs: Sequence[RunOutcome], **kw: Any) -> list[RunOutcome]:
    return [r for r in runs if all(getattr(r, k) == v for k, v in kw.items())]


def _feasible_new(runs: Sequence[RunOutcome]) -> list[RunOutcome]:
    return [r for r in runs if r.start > 0 and not r.feasible]


def _row_cells(runs: Sequence[RunOutcome]) -> str:
    new = [r for r in runs if r.start > 0]
    rest = [r for r in runs if r.start == 0]
    cont = sum(r.contact_ticks > 0 for r in new)
    return (f"{_rate(_feasible_new(runs))} | {_rate(new)} | {_rate([r for r in rest if not r.feasible])} | "
            f"{cont}/{len(new)}" if new else "– | – | – | –")


def _avoids(result: dict[str, Any]) -> list[bool]:
    return [bool(a) for a in result["meta"].get("avoids", [False])]


def _ob(avoid: bool) -> str:
    return "+obstacles" if avoid else ""


def _peer_groups(runs: Sequence[RunOutcome]) -> list[tuple[str, str, list[RunOutcome]]]:
    """(key, label, runs) per peer: the joint-space DMP, then the obstacle-aware one per coupling (its label
    names the coupling only when there are several: a tuning run)."""
    out: list[tuple[str, str, list[RunOutcome]]] = []
    dmp = _sel(runs, kind="dmp")
    if dmp:
        out.append(("dmp", PEER_LABEL["dmp"], dmp))
    obst = _sel(runs, kind="dmp_obstacle")
    cps = list(dict.fromkeys(r.coupling for r in obst))
    for cp in cps:
        sel = [r for r in obst if r.coupling == cp]
        if len(cps) == 1:
            out.append(("dmp_obstacle", PEER_LABEL["dmp_obstacle"], sel))
        else:
            from .peer_obstacle import parse_coupling

            label = parse_coupling(cp).label() if cp else "the default coupling"
            out.append((f"dmp_obstacle {cp}", f"{PEER_LABEL['dmp_obstacle']}: {label}", sel))
    return out


def keyed_runs(result: dict[str, Any]) -> dict[str, list[RunOutcome]]:
    """Each condition's runs by the key :func:`summary` reports it under: ``NAME[+obstacles]/CLOCK`` for the
    dsmod rows (``velocity+tuned...`` the tuned ones), ``dmp`` / ``dmp_obstacle`` for the peers, and the same
    keys after ``clutter `` for the clutter part."""
    runs = result["runs"]
    clocks = result["meta"]["clocks"]
    out: dict[str, list[RunOutcome]] = {}
    rows = runs.get("rows", [])
    avoids = _avoids(result)
    for a in avoids:
        for name, g, m in ROWS:
            for c in clocks:
                out[f"{name}{_ob(a)}/{c}"] = _sel(rows, gamma0=g, modulation=m, clock=c, avoid=a)
        for c in clocks:
            sel = _sel(runs.get("tuned", []), clock=c, avoid=a)
            if sel:
                out[f"velocity+tuned{_ob(a)}/{c}"] = sel
    for key, _label, sel in _peer_groups(runs.get("peer", [])):
        out[key] = sel
    cl = runs.get("clutter", [])
    for a in avoids:
        for name, g, m in ROWS:
            for c in clocks:
                sel = _sel(cl, kind="dsmod", gamma0=g, modulation=m, clock=c, avoid=a)
                if sel:
                    out[f"clutter {name}{_ob(a)}/{c}"] = sel
    for key, _label, sel in _peer_groups(cl):
        out[f"clutter {key}"] = sel
    return out


def summary(result: dict[str, Any]) -> dict[str, float]:
    """The numbers the targets are judged on (fractions of feasible new-start pairs; the clutter part's
    keys start with ``clutter``)."""
    return {k: _frac(_feasible_new(v)) for k, v in keyed_runs(result).items()}


def _contacts(runs: Sequence[RunOutcome]) -> int:
    """Feasible new-start runs with contact."""
    return sum(r.contact_ticks > 0 for r in _feasible_new(runs))


def result_from_json(data: dict[str, Any]) -> dict[str, Any]:
    """The result of :func:`run_bucket_experiment` back from its JSON (``--json``), to render it again."""
    names = {f.name for f in fields(RunOutcome)}

    def outcome(r: dict[str, Any]) -> RunOutcome:
        kw: dict[str, Any] = {k: (tuple(v) if k == "handle" else v) for k, v in r.items() if k in names}
        return RunOutcome(**kw)

    runs = {part: [outcome(r) for r in rs] for part, rs in data["runs"].items()}
    return {"runs": runs, "meta": data["meta"]}


def subset_grid(result: dict[str, Any], grid: tuple[int, int]) -> dict[str, Any]:
    """The result restricted to the handle positions of a smaller ``grid`` (same spacing and centre: an
    odd grid inside an odd one is its centre): the rows, tuned and peer parts keep the runs at those
    positions (the other parts, on the sub-grid, are kept whole); the meta says which run it came from."""
    meta = dict(result["meta"])
    keep = {tuple(float(v) for v in h) for h in bucket_grid(*grid, meta["spacing"], meta["center"])}
    runs = {part: [r for r in rs if part not in ("rows", "tuned", "peer") or tuple(r.handle) in keep]
            for part, rs in result["runs"].items()}
    big = meta["grid"]
    if not keep <= {tuple(r.handle) for rs in result["runs"].values() for r in rs}:
        raise ValueError(f"--grid {grid[0]}x{grid[1]}: not inside the run's {big[0]} x {big[1]} grid")
    labels = {f"{h[0]:.3f},{h[1]:.3f}" for h in keep}
    meta["infeasible"] = {k: v for k, v in meta["infeasible"].items() if k.split(" start")[0] in labels}
    unique = {(tuple(r.handle), r.start, r.kind, r.gamma0, r.modulation, r.clock, r.perturb, r.avoid, r.clutter,
               r.coupling) for rs in runs.values() for r in rs}
    extra = sum(max(len(r.trials) - 1, 0) for r in runs.get("tuned", []))
    meta.update(grid=list(grid), n_runs=len(unique), loop_runs=len(unique) + extra,
                subset_of=f"{big[0]} x {big[1]}")
    return {"runs": runs, "meta": meta}


TARGET_BEST = 0.90
TARGET_TUNED = 0.80
TARGET_KEPT = 0.90
TARGET_OBST_BEST = 0.98  # the best dsmod row with obstacles (and 0 contact runs)
TARGET_MARGIN = 0.05  # ... above the better DMP peer
TARGET_OBST_VELOCITY = 0.90  # velocity mode + obstacles
TARGET_CLUTTER = 0.95  # the clutter part's best dsmod row (and 0 contact runs)


def _clutter_section(cl: Sequence[RunOutcome], meta: dict[str, Any], clocks: Sequence[str],
                     avoids: Sequence[bool]) -> list[str]:
    """The clutter part's table: every condition over the situations (position, start, object)."""
    n_sub = meta["sub_grid"][0] * meta["sub_grid"][1]
    ns, nd = meta["n_starts"], meta.get("clutter_draws", CLUTTER_DRAWS)
    objs = [o for v in meta.get("clutter", {}).values() for o in v]
    n_sph = sum(o.startswith("sphere") for o in objs)
    no_room = meta.get("clutter_no_room", [])
    nf = len({(r.handle, r.start, r.clutter) for r in _feasible_new(cl)})
    n_new = len({(r.handle, r.start, r.clutter) for r in cl if r.start > 0})
    L = ["", f"### Clutter: one object on the way ({n_sub} position{'s' if n_sub != 1 else ''} × {ns} new starts, "
         f"{nd} object{'s' if nd != 1 else ''} each where there is room: {n_new} new-start situations, {nf} "
         "feasible; the rest-posture start separately)", "",
         f"Objects (seed {meta.get('clutter_seed', CLUTTER_SEED)}): centre at a uniform {CLUTTER_ALONG[0]:g}–"
         f"{CLUTTER_ALONG[1]:g} of the straight segment start hand → handle, moved sideways by up to "
         f"±{100 * CLUTTER_SIDE:g} cm and up by {100 * CLUTTER_UP[0]:g}–{100 * CLUTTER_UP[1]:g} cm; a sphere of "
         f"radius {100 * CLUTTER_SPHERE_R[0]:g}–{100 * CLUTTER_SPHERE_R[1]:g} cm or a box of half sizes "
         f"{100 * CLUTTER_BOX_HALF[0]:g}–{100 * CLUTTER_BOX_HALF[1]:g} cm ({n_sph} spheres, {len(objs) - n_sph} boxes "
         f"here); a draw whose surface comes within {100 * CLUTTER_KEEP_START:g} cm of the start arm's axis, "
         f"{100 * CLUTTER_KEEP_GOAL:g} cm of the arm's at the goal posture or {100 * CLUTTER_KEEP_HANDLE:g} cm of the "
         f"handle, or whose centre lies inside the bucket or the bar, is drawn again ({meta.get('clutter_rejected', 0)}"
         f" were)" + (f"; no room for an object after {CLUTTER_MAX_TRIES} draws (left out): " + "; ".join(no_room)
                      if no_room else "")
         + ". The joint server judges contact with it as with the bucket and publishes it to the node with its own "
         "objects.", "",
         "| condition | clock | grasped, feasible new-start situations | grasped, all new-start situations | "
         "grasped from rest (feasible) | new-start runs with contact |", "|---|---|---|---|---|---|"]
    if any(r.kind == "dsmod" for r in cl):
        for a in avoids:
            L += _condition_rows(cl, clocks, a)
    for _key, label, sel in _peer_groups(cl):
        L.append(f"| {label} | time | " + _row_cells(sel) + " |")
    return L


def _targets(result: dict[str, Any]) -> list[str]:
    """The experiment's targets (TARGET_*), each with the measured number and met / missed by how much."""
    runs, meta = result["runs"], result["meta"]
    summ = summary(result)
    L = ["", "### Targets (fractions of feasible new-start pairs)", "", "| target | measured | |", "|---|---|---|"]

    def mark(v: float, t: float) -> str:
        if not np.isfinite(v):
            return "not measured"
        return "**met**" if v >= t - 1e-12 else f"**missed** by {100 * (t - v):.0f} points"

    keyed = keyed_runs(result)

    def is_dsmod(k: str) -> bool:
        return not k.startswith(("dmp", "unmodulated", "clutter"))

    dsm = {k: v for k, v in summ.items() if is_dsmod(k)}
    if dsm:
        best = max(dsm, key=lambda k: dsm[k])
        L.append(f"| best mode dsmod ships ≥ {100 * TARGET_BEST:.0f} % | {best}: {100 * dsm[best]:.0f} % | "
                 f"{mark(dsm[best], TARGET_BEST)} |")
    ob_rows = {k: v for k, v in dsm.items() if "+obstacles" in k}
    peers = {k: v for k, v in summ.items() if k.startswith("dmp") and np.isfinite(v)}
    if ob_rows:
        # the best dsmod row (either avoidance): its rate, its contacts, its margin over the better DMP peer
        best = max(dsm, key=lambda k: (dsm[k], -_contacts(keyed[k])))
        v, nc = dsm[best], _contacts(keyed[best])
        L.append(f"| best dsmod row ≥ {100 * TARGET_OBST_BEST:.0f} % | {best}: {100 * v:.0f} % | "
                 f"{mark(v, TARGET_OBST_BEST)} |")
        L.append(f"| ... with 0 feasible new-start runs in contact | {nc} | "
                 f"{'**met**' if nc == 0 else f'**missed** by {nc} runs'} |")
        if peers:
            pk = max(peers, key=lambda k: peers[k])
            L.append(f"| ... and ≥ the better DMP peer + {100 * TARGET_MARGIN:.0f} points | {pk}: "
                     f"{100 * peers[pk]:.0f} %, margin {100 * (v - peers[pk]):+.0f} points | "
                     f"{mark(v - peers[pk], TARGET_MARGIN)} |")
        for k in [k for k in ob_rows if k.startswith("velocity+obstacles/")]:
            L.append(f"| velocity + obstacles ≥ {100 * TARGET_OBST_VELOCITY:.0f} % | {k}: {100 * ob_rows[k]:.0f} % | "
                     f"{mark(ob_rows[k], TARGET_OBST_VELOCITY)} |")
    cl = {k: v for k, v in summ.items() if k.startswith("clutter ") and is_dsmod(k[len("clutter "):])}
    if cl:
        best = max(cl, key=lambda k: (cl[k], -_contacts(keyed[k])))
        v, nc = cl[best], _contacts(keyed[best])
        L.append(f"| clutter: best dsmod row ≥ {100 * TARGET_CLUTTER:.0f} % of feasible situations | {best}: "
                 f"{100 * v:.0f} % | {mark(v, TARGET_CLUTTER)} |")
        L.append(f"| ... with 0 feasible new-start runs in contact | {nc} | "
                 f"{'**met**' if nc == 0 else f'**missed** by {nc} runs'} |")
    tuned = {k: v for k, v in summ.items() if k.startswith("velocity+tuned")}
    for k, v in tuned.items():
        L.append(f"| velocity + γ0 tuned by trial ≥ {100 * TARGET_TUNED:.0f} % | {k}: {100 * v:.0f} % | "
                 f"{mark(v, TARGET_TUNED)} |")
    if not tuned:
        L.append(f"| velocity + γ0 tuned by trial ≥ {100 * TARGET_TUNED:.0f} % | – | not measured |")
    ob = runs.get("obstruction", [])
    if "phase" in meta["clocks"] and ob:
        T = meta["T"]
        for m in MODES:
            sel = _feasible_new(_sel(ob, modulation=m, clock="phase"))
            free = _frac([r for r in sel if not r.perturb])
            for a in HOLD_AT:
                p = f"{int(round(a * T))}:hold@0.6"
                kept = _frac([r for r in sel if r.perturb == p]) / free if free > 0 else float("nan")
                L.append(f"| phase clock, {m}, 0.6 s hold at {100 * a:.0f} % of T: keeps ≥ "
                         f"{100 * TARGET_KEPT:.0f} % of its unobstructed rate | {100 * kept:.0f} % | "
                         f"{mark(kept, TARGET_KEPT)} |")
    return L


_LABEL = {"unmodulated": "unmodulated (γ0 = 0)",
          **{m: f"{m} (γ0 = {DEFAULT_GAMMA0:g})" if modes.get(m).uses_gamma else m for m in MODES}}


def _condition_rows(runs: Sequence[RunOutcome], clocks: Sequence[str], avoid: bool) -> list[str]:
    """The table lines of the dsmod conditions (ROWS × clocks) with the avoidance ``avoid``."""
    L = []
    for name, g, m in ROWS:
        label = _LABEL[name] + (" + obstacles" if avoid else "")
        for c in CLOCKS:
            if c not in clocks:
                if not clock_available():
                    L.append(f"| {label} | {c} | missing: the blob export has no phase clock yet | | | |")
                continue
            L.append(f"| {label} | {c} | " + _row_cells(_sel(runs, kind="dsmod", gamma0=g, modulation=m, clock=c,
                                                              avoid=avoid)) + " |")
    return L


def render_markdown(result: dict[str, Any], command: str = "dsmod experiment bucket") -> str:
    """The generated part of docs/experiment.md."""
    runs: dict[str, list[RunOutcome]] = result["runs"]
    meta = result["meta"]
    clocks = meta["clocks"]
    avoids = _avoids(result)
    L = _md_header(result, command)
    L += _md_rows(runs, meta, avoids)
    if "sweep" in runs:
        L += _md_sweep(runs["sweep"], meta)
    if "obstruction" in runs:
        L += _md_obstruction(runs["obstruction"], meta)
    if "push" in runs:
        L += _md_push(runs["push"], meta)
    if "clutter" in runs:
        L += _clutter_section(runs["clutter"], meta, clocks, avoids)
    L += _targets(result)
    L += _md_position_maps(runs, avoids)
    L += _md_failures(runs, meta)
    L += _md_footer(runs, meta)
    return "\n".join(L) + "\n"


def _md_header(result: dict[str, Any], command: str) -> list[str]:
    """The opening: how and where it ran, the model, the grid, the start postures and the feasible pairs."""
    runs: dict[str, list[RunOutcome]] = result["runs"]
    meta = result["meta"]
    lo, hi = meta["demonstrated_box"]
    date = meta.get("date") or _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    cpu = platform.processor() or platform.machine()
    ns = meta["n_starts"]
    moved = [r.bucket_displacement for r in runs.get("rows", []) if not r.feasible] or [0.0]
    wall = (f"{meta['wall_time_s']:.0f} s wall time" if "subset_of" not in meta else
            f"the central {meta['grid'][0]} × {meta['grid'][1]} positions of a {meta['subset_of']} run of "
            f"{meta['wall_time_s']:.0f} s wall time")
    if meta.get("reused"):
        wall += f", {meta['reused']} table entries taken from the earlier run of the same design (--reuse)"
    L = [
        f"Generated by `{command}` on {date} — {meta['n_runs']} table entries, "
        f"{meta.get('loop_runs', meta['n_runs'])} runs through the LCM loop (tuning trials included); {wall} "
        f"({meta['jobs']} at a time; {os.cpu_count()} cores, {cpu}, Python {platform.python_version()}).",
        "",
        *([f"Joint server: **physics** (hoap2_sim --physics mujoco): a grasp is judged physically (from above, "
           f"orientation, the bucket moved < 5 mm and tilted < 5°); contact = MuJoCo's robot–bucket contacts. "
           f"Bucket displacement over the rows' feasible pairs: median {1000 * float(np.median(moved)):.1f} mm, "
           f"max {1000 * max(moved):.1f} mm (an infeasible start under the bucket resets it onto the arm, "
           "which throws it off the table).", ""]
          if meta.get("physics", "kinematic") != "kinematic" else []),
        f"Model: trained on `{_rel(meta['demos'])}` (K = {meta['K']} by dsmod train's default criterion, "
        f"T = {meta['T']} ticks of {1000 * meta['tick']:g} ms). Grid: {meta['grid'][0]} × {meta['grid'][1]} "
        "handle positions "
        f"{100 * meta['spacing']:g} cm apart in x and y around ({', '.join(f'{v:g}' for v in meta['center'])}) m, "
        f"z fixed (sweep, obstruction and push: the central {meta['sub_grid'][0]} × {meta['sub_grid'][1]}); "
        f"demonstrated handles x {lo[0]:.3f}–{hi[0]:.3f}, y {lo[1]:.3f}–{hi[1]:.3f} m. Starts: the rest "
        f"posture (start 0) and {ns} new ones (seed {meta.get('start_seed', START_SEED)}: rest + uniform "
        f"offsets, waist ±{START_WAIST:g}, other joints ±{START_SPREAD:g} rad, each ≥ {START_MIN_DIST:g} rad "
        "from the mean demonstrated start in some joint).",
        "",
        "| start | posture (rad) | hand (m) | largest joint distance to the mean demonstrated start (rad) |",
        "|---|---|---|---|",
    ]
    ms = np.asarray(meta["mean_demo_start"])
    for i, (q, hand) in enumerate(zip(meta["starts"], meta["start_hands"], strict=True)):
        L.append(f"| {i}{' (rest)' if i == 0 else ''} | {', '.join(f'{v:.2f}' for v in q)} | "
                 f"{', '.join(f'{v:.3f}' for v in hand)} | {float(np.max(np.abs(np.asarray(q) - ms))):.2f} |")
    inf = meta["infeasible"]
    L += ["", f"Feasible pairs: the controller's IK reaches the handle within {1000 * REACH_TOL:g} mm, and the "
          f"start hand is not within {100 * (BUCKET_RADIUS + FEASIBLE_MARGIN):g} cm of the bucket axis below the "
          f"rim. Infeasible: {len(inf)} of the pairs"
          + (" (" + "; ".join(f"{k}: {v}" for k, v in sorted(inf.items())) + ")" if inf else "") + "."]
    return L


def _md_rows(runs: dict[str, list[RunOutcome]], meta: dict[str, Any], avoids: Sequence[bool]) -> list[str]:
    """The main rows' table (dsmod conditions, the tuned rows, the DMP peers), if the run has them."""
    clocks = meta["clocks"]
    n_pos = meta["grid"][0] * meta["grid"][1]
    ns = meta["n_starts"]
    n_main = n_pos * (ns + 1)
    L: list[str] = []
    rows = runs.get("rows", [])
    if rows or "peer" in runs:
        nf = len({(r.handle, r.start) for r in _feasible_new(rows or runs.get("peer", []))})
        L += ["", f"### Rows ({n_pos} positions × {ns} new starts = {n_pos * ns} pairs, {nf} feasible; "
              "the rest-posture start separately)", "",
              "| condition | clock | grasped, feasible new-start pairs | grasped, all new-start pairs | "
              "grasped from rest (feasible) | new-start runs with contact |", "|---|---|---|---|---|---|"]
        for a in avoids if rows else ():
            L += _condition_rows(rows, clocks, a)
            tuned = _sel(runs.get("tuned", []), avoid=a)
            if not tuned and not a and not meta.get("tuner_available", True):
                L.append("| velocity + γ0 tuned by trial | | missing: dsmod.apps.tune is not there | | | |")
            for c in clocks:
                sel = _sel(tuned, clock=c)
                if not sel:
                    continue
                nt = [len(r.trials) for r in _feasible_new(sel)]
                stops = [r.tune_stopped for r in _feasible_new(sel) if r.tune_stopped and r.tune_stopped != "success"]
                why = ", ".join(f"{stops.count(k)} {k}" for k in dict.fromkeys(sorted(stops)))
                L.append(f"| velocity + γ0 tuned by trial{' + obstacles' if a else ''} (≤ 8 trials from γ0 = "
                         f"{DEFAULT_GAMMA0:g}; trials per "
                         f"feasible pair: mean {np.mean(nt) if nt else float('nan'):.1f}, max {max(nt, default=0)}"
                         + (f"; searches stopped without a grasp: {why}" if why else "") + ") "
                         f"| {c} | " + _row_cells(sel) + " |")
        if rows and meta.get("avoid", "off") != "off" and True not in avoids:
            L.append("| + obstacles (the node's avoidance) | | missing: the LCM loop has no obstacles yet | | | |")
        for _key, label, sel in _peer_groups(runs.get("peer", [])):
            L.append(f"| {label} | time | " + _row_cells(sel) + " |")
        L += ["", f"(The main rows: {n_main} pairs per condition including the rest start.)"]
    return L


def _sub_design(meta: dict[str, Any]) -> str:
    """'N position(s) × S new starts' of the sub-grid parts (sweep, obstruction, push, clutter)."""
    n_sub = meta["sub_grid"][0] * meta["sub_grid"][1]
    return f"{n_sub} position{'s' if n_sub != 1 else ''} × {meta['n_starts']} new starts"


def _md_sweep(sw: Sequence[RunOutcome], meta: dict[str, Any]) -> list[str]:
    """The γ0 sweep's table."""
    L: list[str] = []
    L += ["", f"### γ0 sweep ({_sub_design(meta)}, time-anchored "
          "clock; γ0 does not enter acceleration mode)", "",
          "| γ0 | velocity: feasible | velocity: all | acceleration: feasible | acceleration: all |",
          "|---|---|---|---|---|"]
    for g in SWEEP_GAMMAS:
        cells = []
        for m in MODES:
            sel = [r for r in _sel(sw, gamma0=g, modulation=m) if r.start > 0]
            cells += [_rate([r for r in sel if not r.feasible]), _rate(sel)]
        L.append(f"| {g:g} | " + " | ".join(cells) + " |")
    return L


def _md_obstruction(ob: Sequence[RunOutcome], meta: dict[str, Any]) -> list[str]:
    """The obstruction part's table: each hold's grasp rate and the fraction of the unobstructed one kept."""
    clocks = meta["clocks"]
    L: list[str] = []
    holds = sorted({r.perturb for r in ob if r.perturb}, key=lambda p: (int(p.split(":")[0]), p))
    L += ["", f"### Obstruction: the arm held (feasible pairs of {_sub_design(meta)}, γ0 = {DEFAULT_GAMMA0:g})", "",
          "| mode | clock | unobstructed | " + " | ".join(
              f"hold {p.split('@')[1]} s at tick {p.split(':')[0]}" for p in holds) + " |",
          "|---|---|---|" + "---|" * len(holds)]
    for m in MODES:
        for c in clocks:
            sel = _feasible_new(_sel(ob, modulation=m, clock=c))
            free = _frac([r for r in sel if not r.perturb])
            cells = [_rate([r for r in sel if not r.perturb])]
            for p in holds:
                ps = [r for r in sel if r.perturb == p]
                kept = _frac(ps) / free if free > 0 else float("nan")
                cells.append(f"{_rate(ps)} (kept {100 * kept:.0f} %)")
            L.append(f"| {m} | {c} | " + " | ".join(cells) + " |")
    return L


def _md_push(pu: Sequence[RunOutcome], meta: dict[str, Any]) -> list[str]:
    """The push part's table."""
    clocks = meta["clocks"]
    L: list[str] = []
    L += ["", f"### Push: {PUSH_RAD:g} rad on joint {PUSH_JOINT} at {100 * PUSH_AT:g} % of T (feasible pairs "
          f"of {_sub_design(meta)}, γ0 = {DEFAULT_GAMMA0:g})", "",
          "| mode | clock | unpushed | pushed |", "|---|---|---|---|"]
    for m in MODES:
        for c in clocks:
            sel = _feasible_new(_sel(pu, modulation=m, clock=c))
            L.append(f"| {m} | {c} | {_rate([r for r in sel if not r.perturb])} | "
                     f"{_rate([r for r in sel if r.perturb])} |")
    return L


def _md_position_maps(runs: dict[str, list[RunOutcome]], avoids: Sequence[bool]) -> list[str]:
    """Per condition of the main rows (time clock) and per peer, the grasps at each handle position."""
    rows = runs.get("rows", [])
    L: list[str] = []
    # per position maps of the main rows (time clock)
    if rows:
        xs = sorted({r.handle[0] for r in rows})
        ys = sorted({r.handle[1] for r in rows})
        maps = [(f"{n}{' + obstacles' if a else ''} (time)",
                 _sel(rows, gamma0=g, modulation=m, clock="time", avoid=a)) for a in avoids for n, g, m in ROWS[1:]]
        for _key, label, sel_peer in _peer_groups(runs.get("peer", [])):
            maps.append(("DMP" if _key == "dmp" else label.replace(" (movement_primitives 0.9.1, task space)", ""),
                         sel_peer))
        for title, sel_all in maps:
            L += ["", f"### Grasps per handle position, {title} (new starts grasped / feasible new starts)", "",
                  "| x \\ y [m] | " + " | ".join(f"{y:.3f}" for y in ys) + " |", "|---|" + "---|" * len(ys)]
            for x in xs:
                cells = []
                for y in ys:
                    sel = _feasible_new([r for r in sel_all if r.handle[0] == x and r.handle[1] == y])
                    cells.append(f"{sum(r.success for r in sel)}/{len(sel)}")
                L.append(f"| {x:.3f} | " + " | ".join(cells) + " |")
    return L


def _md_failures(runs: dict[str, list[RunOutcome]], meta: dict[str, Any]) -> list[str]:
    """Why the feasible new-start runs of the rows, tuned, peer and clutter parts failed, per condition."""
    L: list[str] = []
    # why runs failed
    known = ["contact", "not at the handle", "not from above", "hand orientation"]
    L += ["", "### Why feasible new-start runs of the rows failed", "", "| part | condition | " + " | ".join(known)
          + " | other |", "|---|---|" + "---|" * (len(known) + 1)]
    for part, pr in runs.items():
        if part not in ("rows", "tuned", "peer", "clutter"):
            continue
        groups: dict[str, list[RunOutcome]] = {}
        for r in _feasible_new(pr):
            g0 = "tuned" if r.kind == "tuned" else f"{r.gamma0:g}"
            key = ("DMP" if r.kind == "dmp" else
                   "DMP + coupling" + (f" {r.coupling}" if len(meta.get("couplings", [""])) > 1 else "")
                   if r.kind == "dmp_obstacle" else
                   f"{r.modulation} γ0 {g0} {r.clock}" + (" + obstacles" if r.avoid else "")
                   + (f" {r.perturb}" if r.perturb else ""))
            groups.setdefault(key, []).append(r)
        for key, grp in groups.items():
            fails = [r.failure for r in grp if not r.success]
            if not fails:
                continue
            counts = [sum(f == k for f in fails) for k in known] + [sum(f not in known for f in fails)]
            L.append(f"| {part} | {key} | " + " | ".join(str(v) for v in counts) + " |")
    return L


def _md_footer(runs: dict[str, list[RunOutcome]], meta: dict[str, Any]) -> list[str]:
    """The closing lines: runs that failed in the loop, deadline misses, what success and contact mean."""
    L: list[str] = []
    misses = sum(r.deadline_misses for pr in runs.values() for r in pr)
    errors = [r.outcome for pr in runs.values() for r in pr if r.outcome.startswith("error")]
    if errors:
        L += ["", f"Runs that failed three times in the loop (counted as failures above): {len(errors)} — "
              + "; ".join(sorted(set(errors))[:3])]
    if meta.get("physics", "kinematic") == "kinematic":
        judged = ("no contact since the reset), still up when the loop has come to rest. Contact = hand or "
                  "forearm inside the bucket body below the rim, or touching the bar from the side"
                  + (", or touching an extra object (clutter, --obstacle)" if "clutter" in runs or meta.get("obstacles")
                     else "") + ".")
    else:
        judged = ("the bucket moved < 5 mm and tilted < 5° since the reset), still up when the loop has come to "
                  "rest. Contact = a MuJoCo contact of the arm with the bucket (wall, bottom, bail; the hand "
                  "passes around the bar it closes on).")
    L += ["", f"Deadline misses over all runs: {misses} (lockstep). Success = the joint server's grasp flag "
          f"(hand within 15 mm of the handle, arrived from above, orientation right, {judged}"]
    return L


def write_markdown(path: str | Path, generated: str, title: str = "# The bucket experiment (the paper's §5.2)") -> None:
    """Write ``generated`` between the markers of an existing file, or a new file with a title."""
    p = Path(path)
    block = f"{BEGIN}\n{generated}{END}\n"
    if p.is_file():
        text = p.read_text()
        if BEGIN in text and END in text:
            head, _, rest = text.partition(BEGIN)
            _, _, tail = rest.partition(END)
            p.write_text(head + block + tail.lstrip("\n"))
            return
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(f"{title}\n\n{block}")
