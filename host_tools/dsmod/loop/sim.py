"""``dsmod sim``: the LCM simulation loop in one command, and its Python API (:func:`simulate` of a
:class:`~dsmod.loop.spec.SimSpec`; :func:`run_sim`, the same with the spec's fields as keywords).

The orchestrator starts the Hoap2 joint server (``hoap2_sim``), the controller node (``dsm_node``, or
``dsm_node_f32`` for a float blob) and, with ``log``, ``lcm-logger`` as child processes, sets the bucket
scene, sends the goal (the bucket handle as the grasp target), waits for the outcome (by default the loop at
rest after the grasp, or the tick limit; ``stop_on_grasp``: the first grasp flag), stops every child, and
returns a :class:`SimResult`; every node command is checked for safety as it arrives. :func:`run_compare`
(``dsmod sim --compare``) runs the same scene with and without modulation, side by side. Everything runs
inside one private network namespace of its own by default (:mod:`dsmod.loop.netns`): the orchestrator
re-executes itself there (``python -m dsmod.loop.sim --inside RUN.json``: the spec and the facts of the run,
:class:`LoopPlan`), so LCM's ``udpm`` never leaves the machine. ``network="real"`` uses the real network (a
real robot): then only the node is started unless ``with_sim``.

Obstacles (``obstacles``, ``dsmod sim --obstacle``): the joint server gets each as ``--obstacle SPEC``
(:meth:`~dsmod.core.obstacles.Obstacle.spec`) and puts it in its scene. With ``avoid`` (the default) it
publishes the scene's objects (the bucket body and its bar, or the tray and its bars, then the extra ones)
on ``DSM_OBSTACLES`` and the node avoids them; ``avoid=False`` (``--avoid off``) is the node as before the
avoidance stage (it uses no list). The result reports the obstacles, ``avoid``, the node's obstacle count
and the fewest clearance its status reported over the run.

Lockstep (the default). The joint server advances one tick per joint command and the node answers every
joint state with one command, so the pair runs as fast as it can and the run is deterministic. The node
publishes its commands on a gate channel (``DSM_NODE_COMMAND``) and the orchestrator forwards each to the
joint server: before forwarding the command of tick k it sends what is scheduled for tick k + 1 (target
switches to the node, pushes to the joint server), so that both take effect exactly before tick k + 1 —
on loopback multicast a message is queued at its receivers when it is sent, and the next joint state only
exists after the forwarded command. In real time (``lockstep=False``) the node runs on its own timer and
events are sent when the controller status reports the tick: the same, give or take a tick.

Stopping: every child runs in its own process group with a parent-death signal; on exit, Ctrl-C (SIGINT),
SIGTERM, SIGHUP or an exception, each gets SIGTERM, then SIGKILL after a grace period. The orchestrator that
runs inside the namespace has a parent-death signal too: when ``dsmod sim`` itself dies (even of SIGKILL), it
stops every child the same way. The two runs of ``--compare`` are two such orchestrators started side by side
from the one process: a signal stops both at once. With ``$DSMOD_SIM_REPORT`` set to a file (a FIFO, for a
supervisor or a test), the orchestrator writes one line per event as it happens: ``orchestrator PID``,
``child NAME PID`` for each child started, ``goal ID`` when the movement's goal is sent.

Scenes (``scene``, ``dsmod sim --scene``): ``"bucket"`` (default; the 5-DOF ``hoap2``, the goal the handle) or
``"tray"``, the two-arm task on the 9-DOF ``hoap2_bimanual``: ``handle`` is the tray's centre (default
:data:`~dsmod.loop.teacher.TRAY_CENTER`), the goal both handles (6-D, left hand first,
:func:`~dsmod.loop.teacher.tray_handles`), the model is trained on ``data/tray/demos.lcmlog`` by default, and
the joint server's tray scene judges both hands (``hoap2_sim --scene tray``; ``final_error`` is the larger of
the two hands' distances to their handles, ``hands_error`` both).

Outcomes (``SimResult.outcome``): ``"grasp"`` (``stop_on_grasp``: stopped at the first grasp flag),
``"converged"`` (at rest after T for :data:`CONVERGED_TICKS` ticks: the node's commanded step below
:data:`CONVERGED_DTHETA`; on the physics plant, which holds the arm against gravity and never stands exactly
still under the commands, the measured joints moving less than that per tick), ``"tick_limit"``,
``"stalled"`` (lockstep: no progress).
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.robot import ROBOT_FILE, Robot
from . import netns, repertoire
from .preflight import GOAL_MISSED_M, check_model_fits, check_sim_inputs
from .process import (
    PARENT_ENV,
    Children,
    SimError,
    find_binary,
    inside_main,
    lcm_logger,
    pythonpath,
    report,
    signals_raise,
)
from .spec import (
    DEFAULT_BUCKET_YAW,
    DEFAULT_DEMOS,
    DEFAULT_HANDLE,
    DEFAULT_HANDLE_SHIFT,
    DEFAULT_MAX_TICKS_FACTOR,
    DEFAULT_SCENE_DEMOS,
    DEMONSTRATED_HANDLE,
    PHYSICS,
    SCENE_ROBOT,
    SCENES,
    Perturbation,
    SimSpec,
    Switch,
    check_goal_reach,
    from_jsonable,
    parse_perturb,
    parse_switch,
    to_jsonable,
)

__all__ = [
    "BOOT_TIMEOUT_S",
    "CONVERGED_DTHETA",
    "CONVERGED_TICKS",
    "DEFAULT_BUCKET_YAW",
    "DEFAULT_DEMOS",
    "DEFAULT_HANDLE",
    "DEFAULT_HANDLE_SHIFT",
    "DEFAULT_MAX_TICKS_FACTOR",
    "DEFAULT_SCENE_DEMOS",
    "DEMONSTRATED_HANDLE",
    "PHYSICS",
    "SCENES",
    "SCENE_ROBOT",
    "LoopPlan",
    "Perturbation",
    "SimResult",
    "SimSpec",
    "Switch",
    "check_goal_reach",
    "compare_table",
    "compare_to_dict",
    "fitting_robot",
    "goal_ik_residual",
    "hoap2_sim_options",
    "node_argv",
    "node_for_blob",
    "node_real",
    "parse_perturb",
    "parse_switch",
    "run_compare",
    "run_sim",
    "sim_argv",
    "sim_control",
    "simulate",
    "teach_scene",
    "with_model",
]

RESET_POSTURE_TOL_PHYSICS = 0.02  # rad: a physics reset's first state within this of the posture
CONVERGED_DTHETA = 1e-6  # rad per tick: the node commands (the physics plant moves) next to nothing: at rest
CONVERGED_TICKS = 5  # so many quiet ticks in a row
BOOT_TIMEOUT_S = 20.0
STALL_TIMEOUT_S = 10.0  # lockstep: no progress for this long is a failure
# lockstep: the node answers a start goal it takes with a command at once; the joint server republishes its
# state every 50 ms until then (its start guard). This many republished states without an answer: not taken.
GOAL_ANSWER_STATES = 100


# ---- result ------------------------------------------------------------------------------------------
@dataclass
class SimResult:
    """Outcome of one run of the loop. By default the run goes on to rest (or the tick limit) and the
    fields describe its end: ``success`` is the joint server's grasp flag at the end (hand within the grasp
    radius of the handle, arrived from above, orientation right, no contact since the reset: the hand may
    rest on the bar it grasps, hoap2_sim/README.md), ``final_error`` the distance hand–handle there.
    ``grasp_tick`` is the first tick with the grasp flag (where the hand would close). With
    ``stop_on_grasp`` the run stops at that tick."""

    success: bool
    grasp_tick: int | None  # joint-server tick of the first grasp flag (the hand would close there)
    outcome: str  # "grasp", "converged", "tick_limit", "stalled"
    ticks: int  # controller ticks done
    final_error: float  # m, hand to handle at the end
    goal_error: float  # controller's max |x* - g2_x| at the end
    contact_ticks: int
    max_penetration: float  # m
    in_contact_at_end: bool
    at_handle: bool
    from_above: bool
    orientation_ok: bool
    deadline_misses: int
    rejected_states: int
    rejected_goals: int
    timeouts: int
    holding_ticks: int  # controller statuses seen in state HOLDING
    handle: tuple[float, ...]
    goal: tuple[float, ...]  # the last goal sent (differs from handle after a switch)
    gamma0: float | None
    lockstep: bool
    T: int
    wall_time_s: float
    hand_final: tuple[float, ...] = ()
    clock: str = "time"  # the blob's clock of the modulation (numerics.md §5)
    rho_full: float = 1.0  # and its ρ_full (phase clock)
    # the hand's way over the rim (task status): it came within bucket + hand radius of the bucket axis,
    # its height above the rim there, and how far it had come down from its highest point before it [m]
    over_rim: bool = False
    rim_height: float = 0.0
    rim_descent: float = 0.0
    # every node command checked as it arrived: finite, within the joint limits with margin, within
    # vmax·tick of the joint state it answers (state_utime); unsafe_commands counts those that are not
    commands_checked: int = 0
    unsafe_commands: int = 0
    # real time: the intervals between the node's commands (their utime: the node's clock at the tick)
    tick_interval_us: dict[str, float] = field(default_factory=dict)  # p50, p99, max, min, mean
    tick_jitter_us: dict[str, float] = field(default_factory=dict)  # |interval - period|: p50, p99, max
    sim_overruns: int | None = None  # real time: the joint server's late internal steps (from its log)
    # the joint server's plant: "kinematic" or "mujoco" (physics); with physics the task status's bucket
    # displacement [m] and tilt [rad] at the end and the peak robot–bucket contact force [N] since the reset
    physics: str = "kinematic"
    bucket_displacement: float = 0.0
    bucket_tilt: float = 0.0
    peak_contact_force: float = 0.0
    # the scene ("bucket" or "tray") and each judged hand's distance to its handle at the end [m]
    scene: str = "bucket"
    hands_error: tuple[float, ...] = ()
    # the goal's IK residual [m]: how far the closest posture within the joint limits the node's IK finds
    # (numerics.md §5, the joint goal) leaves the hand from the goal; above GOAL_MISSED_M the goal is out of
    # the arm's reach within its limits, and the run cannot end on it
    ik_residual: float = 0.0
    # the controller node that ran (dsm_node, or dsm_node_f32 for a float blob) and the blob's real type
    node: str = "dsm_node"
    real: str = "f64"
    # obstacles given to the run (their --obstacle forms), whether the node avoids them, the most the
    # node's status reported in use, and the fewest clearance it reported over the run [m] (None: none used)
    obstacles: tuple[str, ...] = ()
    avoid: bool = True
    obstacles_used: int = 0
    min_clearance: float | None = None
    # a sequence run (SimSpec.sequence, docs/repertoire.md): its state, the tick each step began at, where the
    # bucket ended (and how far from the place a chain that sets it down meant)
    sequence: dict[str, Any] = field(default_factory=dict)
    robot: str = "hoap2"  # the robot the joint server drove (its name in its description file)
    trace: dict[str, Any] = field(default_factory=dict)  # with record=True: per-tick data (see run_sim)
    notes: list[str] = field(default_factory=list)

    def to_dict(self, with_trace: bool = True) -> dict[str, Any]:
        d = asdict(self)
        if not with_trace:
            d.pop("trace")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimResult:
        d = dict(d)
        for key in ("handle", "goal", "hand_final", "hands_error", "obstacles"):
            d[key] = tuple(d.get(key, ()))
        return cls(**d)

    def __repr__(self) -> str:
        """One line: the outcome (what :meth:`summary` says), no trace."""
        return f"SimResult({self.summary()})"

    @property
    def out_of_reach(self) -> bool:
        """The goal's IK residual is above GOAL_MISSED_M: no posture within the joint limits reaches it."""
        return self.ik_residual > GOAL_MISSED_M

    def summary(self) -> str:
        g = "model" if self.gamma0 is None else f"{self.gamma0:g}"
        # the goal differs from the handle after a target switch (the bucket does not move)
        near = not math.isfinite(self.goal_error) or abs(self.goal_error - self.final_error) < 1e-3
        goal = "" if near else f" ({1000 * self.goal_error:.1f} mm to the goal)"
        reach = ("" if not self.out_of_reach else
                 f" (out of reach within the joint limits: IK residual {1000 * self.ik_residual:.1f} mm)")
        obst = ""
        if self.obstacles or self.obstacles_used:
            clear = "-" if self.min_clearance is None else f"{1000 * self.min_clearance:.1f} mm"
            obst = (f", obstacles {len(self.obstacles)} (avoid {'on' if self.avoid else 'off'}, node used "
                    f"{self.obstacles_used}, min clearance {clear})")
        return (
            (f"sequence {self.sequence.get('state')}{', placed' if self.success else ''} " if self.sequence else
             f"{'GRASP' if self.success else 'no grasp'} ")
            + f"({self.outcome}) gamma0={g}: "
            f"ticks {self.ticks}, final error {1000 * self.final_error:.1f} mm to the handle"
            f"{reach}{goal}, "
            f"contact ticks {self.contact_ticks}, max penetration {1000 * self.max_penetration:.1f} mm, "
            f"deadline misses {self.deadline_misses}, rejected {self.rejected_states}/{self.rejected_goals}, "
            f"timeouts {self.timeouts}"
            + ("" if self.physics == "kinematic" else
               f", bucket moved {1000 * self.bucket_displacement:.1f} mm (tilt "
               f"{math.degrees(self.bucket_tilt):.1f} deg), peak contact force {self.peak_contact_force:.2f} N")
            + obst
        )


# ---- the facts of one run, worked out before it starts -------------------------------------------------
@dataclass(frozen=True)
class LoopPlan:
    """What the outside works out for a :class:`SimSpec` before anything starts, and the orchestrator
    reads back with it: the run's folder and result file, the blob it runs and what that blob says (real
    type, T, tick, clock), the tick period, each child's command line, the restart gap, the goal's IK
    residual."""

    workdir: str
    out: str
    blob: str
    real: str
    T: int
    model_tick: float  # s, the blob's tick (the decimal it stands for)
    period_ms: float
    clock: str
    rho_full: float
    node_argv: tuple[str, ...]
    sim_argv: tuple[str, ...] = ()
    logger_argv: tuple[str, ...] = ()
    restart_gap_s: float = 0.5
    ik_residual: float = 0.0

    @property
    def node(self) -> str:
        """The controller node's executable name (dsm_node, dsm_node_f32)."""
        return Path(self.node_argv[0]).name

    @property
    def tick_s(self) -> float:
        return self.period_ms / 1000.0

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = to_jsonable(self)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LoopPlan:
        out: LoopPlan = from_jsonable(cls, d)
        return out


# ---- model / blob --------------------------------------------------------------------------------------
def _train_default(demos: Path, K: int | None, say: Callable[[str], None] | None = None,
                   robot: str = "hoap2", modulation: str | None = None) -> Any:
    from .model_cache import train_model, training_modulation  # one training call, with the cache and without

    return train_model(demos, K, say, robot, training_modulation(modulation))


def teach_scene(spec: SimSpec, folder: Path, say: Callable[[str], None]) -> Path:
    """The demonstrations a run of a robot without a shipped log trains on (:attr:`SimSpec.taught`): the bucket
    teacher's (:func:`~dsmod.loop.teacher.teach_bucket`: the hand lifted over the rim, over the handle, down onto
    it, IK per sample) for the run's robot at its demonstrated handle, :data:`~dsmod.loop.spec.DEFAULT_RECORD_N`
    of them with the shipped log's seed, written as CSV under ``folder``; returns that folder."""
    from ..core.demos import save_demos_csv
    from .spec import DEFAULT_RECORD_N, DEFAULT_RECORD_SEED
    from .teacher import teach_bucket

    robot = spec.robot
    h = spec.demonstrated_handle
    say(f"teaching {DEFAULT_RECORD_N} demonstrations of {robot.name} in the bucket scene (handle at "
        f"{', '.join(f'{v:.3f}' for v in h)}, seed {DEFAULT_RECORD_SEED}) ...")
    demos = teach_bucket(DEFAULT_RECORD_N, seed=DEFAULT_RECORD_SEED, handle=h, robot=robot)
    out = folder / f"{robot.name}_bucket_demos"
    save_demos_csv(demos, out)
    return out


def with_model(spec: SimSpec, say: Callable[[str], None], check: Callable[[SimSpec], None] | None = None
               ) -> SimSpec:
    """``spec`` with the model it would train taken from the model cache
    (:func:`dsmod.loop.model_cache.with_cached_model`; a robot without a shipped log: trained on the bucket
    teacher's demonstrations for it, :func:`teach_scene`, keyed by their content like any other); unchanged
    when it has a blob or a model. ``check(spec)`` first: a run that cannot start trains nothing."""
    from .model_cache import cached_model, training_modulation, with_cached_model

    if not spec.taught:
        return with_cached_model(spec, say, check=check)
    if check is not None:
        check(spec)
    with tempfile.TemporaryDirectory(prefix="dsmod-teach-") as tmp:
        demos = teach_scene(spec, Path(tmp), say)
        got = cached_model(demos, spec.n_components, spec.robot_info.load, say,
                           modulation=training_modulation(spec.modulation))
    return spec.replace(model=got.model)


def fitting_robot(blob: str | os.PathLike[str] | None, model: str | os.PathLike[str] | None,
                  scene: str = "bucket") -> str | None:
    """The shipped robot a blob file (else a model file) is for: the first of the scene's robot and
    :data:`~dsmod.loop.spec.SHIPPED_ROBOT_FILES` (the Panda) whose kinematic description it carries
    (:func:`~dsmod.loop.preflight.check_blob_fits`); None when it fits none of them (or cannot be read: the
    checks of the run say why)."""
    from ..core.model import Model
    from .preflight import check_blob_fits, read_blob
    from .spec import SHIPPED_ROBOT_FILES, resolve_robot

    try:
        params: Any = read_blob(blob) if blob is not None else Model.load(model) if model is not None else None
    except (ValueError, OSError):
        return None
    if params is None:
        return None
    for name in (SCENE_ROBOT[scene], *SHIPPED_ROBOT_FILES):
        robot = resolve_robot(name, scene).robot
        try:
            if blob is not None:
                check_blob_fits(params, robot, "blob")
            else:
                check_model_fits(params, robot, "model")
        except ValueError:
            continue
        return name
    return None


def _resolve_model(spec: SimSpec, say: Callable[[str], None]) -> Any:
    """A Model: the spec's, one loaded from its model file, or one trained on its demonstrations (default:
    the scene's shipped log; a robot without one: the bucket teacher's, :func:`teach_scene`) for the run's
    robot."""
    if spec.model is None and spec.taught:
        with tempfile.TemporaryDirectory(prefix="dsmod-teach-") as tmp:
            return _train_default(teach_scene(spec, Path(tmp), say), spec.n_components, say,
                                  spec.robot_info.load, spec.modulation)
    if spec.model is None:
        return _train_default(spec.demos_or_default, spec.n_components, say, spec.robot_info.load,
                              spec.modulation)
    if isinstance(spec.model, str):
        from ..core.model import Model

        say(f"loading the model {spec.model}")
        return Model.load(spec.model)
    return spec.model


def _export_blob(model: Any, path: Path, real: str = "f64", clock: str | None = None,
                 rho_full: float | None = None) -> None:
    from ..core.controller import DEFAULT_CLOCK, DEFAULT_RHO_FULL
    from ..core.export import to_blob

    path.write_bytes(to_blob(model, real="f32" if real == "f32" else "f64", clock=clock or DEFAULT_CLOCK,
                             rho_full=DEFAULT_RHO_FULL if rho_full is None else float(rho_full)))


def _exported(spec: SimSpec, path: Path, real: str, say: Callable[[str], None]) -> SimSpec:
    """The spec with its model (or the model trained from its demonstrations) exported to the blob ``path``:
    what the run executes, and what can be serialised."""
    model = _resolve_model(spec, say)
    from .preflight import check_model_fits

    check_model_fits(model, spec.robot, spec.model if isinstance(spec.model, str) else "the model")
    _export_blob(model, path, real, spec.clock, spec.rho_full)
    say(f"exported the parameter blob ({path.stat().st_size} bytes, {real}, {spec.clock or 'time'} clock)")
    return spec.replace(blob=str(path), model=None)


def check_blob_clock(params: Any, path: Path, clock: str | None, rho_full: float | None) -> None:
    """ValueError (one line) if the blob's clock (or, for the phase clock, its ρ_full) is not the one asked
    for: a blob given to ``dsmod sim`` is run as it is, never overridden."""
    from ..core.export import RHO_FULL_SCALE

    if clock is not None and params.clock != clock:
        raise ValueError(f"{path}: a {params.clock}-clock blob, but --clock {clock} was asked for (export it "
                         f"with dsmod export --clock {clock})")
    if (rho_full is not None and params.clock == "phase"
            and round(float(rho_full) * RHO_FULL_SCALE) != round(params.rho_full * RHO_FULL_SCALE)):
        raise ValueError(f"{path}: rho_full {params.rho_full:g}, but --rho-full {rho_full:g} was asked for "
                         "(export it with dsmod export --rho-full)")


#: The float node beside the double one in a host build (firmware/desktop/CMakeLists.txt).
F32_NODE = "dsm_node_f32"
#: The safety check of a float node's commands allows this many float32 epsilons (times the largest joint
#: limit) beyond the double bounds: the node's bound, lower + margin, and its clamped command are floats.
F32_BOUND_ULPS = 4.0


def node_real(node: Path) -> str | None:
    """The dsm_real ("f32"/"f64") the node was built with, from its build's facts (``dsm_nodes.json`` next
    to the node, written by firmware/desktop/CMakeLists.txt, else ``<build>/firmware/dsm_build.json`` for a
    ``dsm_node``); None if unknown."""
    for facts, key in ((node.parent / "dsm_nodes.json", node.name),
                       (node.parent.parent / "dsm_build.json", "real" if node.name == "dsm_node" else None)):
        if key is None:
            continue
        try:
            real = json.loads(facts.read_text()).get(key)
        except (OSError, ValueError, AttributeError):
            continue
        if real in ("f32", "f64"):
            return str(real)
    return None


def node_for_blob(real: str, node_bin: str | os.PathLike[str] | None = None) -> Path:
    """The controller node for a blob of ``real`` ("f32" or "f64"): ``node_bin`` if given (ValueError, one
    line, if its build is known to be of the other type: it would reject the blob with DSM_E_REAL), else
    the node found by :func:`~dsmod.loop.process.find_binary` if it is of that type, else the float node
    built beside it (:data:`F32_NODE`) for a float blob."""
    node = find_binary("dsm_node", node_bin)
    built = node_real(node)
    if node_bin is not None or os.environ.get("DSMOD_NODE") or built in (None, real):
        if built is not None and built != real:
            raise ValueError(f"an {real} blob, but {node} is built for {built} (the node would reject it: "
                             f"DSM_E_REAL); export it with --real {built}, or give the {real} node")
        return node
    other = node.parent / (F32_NODE if real == "f32" else "dsm_node")
    if other.is_file() and os.access(other, os.X_OK) and node_real(other) == real:
        return other.resolve()
    raise ValueError(f"an {real} blob, but {node} is built for {built} and no {real} node is built beside it "
                     f"({other}; the node would reject the blob: DSM_E_REAL); build it with /work/build.sh "
                     f"host, or export the blob with --real {built}")


def goal_ik_residual(params: Any, robot: Robot, x: Sequence[float]) -> float:
    """‖FK(IK(x)) − x‖ [m] of the goal x with the blob's IK (its iterations, μ and damping, seeded at the
    mean demonstrated final posture, clamped to the joint limits: numerics.md §5, the joint goal), as the
    node computes it when the goal arrives; for two hands, the larger of the two."""
    from ..core.controller import ik

    g = np.asarray(x, dtype=float)
    th = ik(robot, g, np.asarray(params.end[robot.m:], dtype=float), int(params.ik_iters), float(params.ik_mu),
            float(params.ik_damping))
    r = (robot.fk(th) - g).reshape(-1, 3)
    return float(np.max(np.linalg.norm(r, axis=1)))


def sim_control(command: int, *, handle: Sequence[float] | None = None, posture: Sequence[float] | None = None,
                mode: int = 0, yaw: float = DEFAULT_BUCKET_YAW) -> Any:
    """A ``dsm.sim_control_t`` for hoap2_sim, stamped now: ``command`` / ``mode`` as given, the bucket handle
    position if given, its yaw, and the start posture (num_joints of them, the rest of the array zero) if
    given."""
    m = _lcm_types().sim_control_t()
    m.utime = int(time.time() * 1e6)
    m.command = command
    m.mode = mode
    if handle is not None:
        m.bucket_position = [float(v) for v in handle]
    m.bucket_yaw = float(yaw)
    if posture is not None:
        post = [float(v) for v in posture]
        m.num_joints = len(post)
        m.posture = post + [0.0] * (len(m.posture) - len(post))
    return m


# ---- command lines of the children -----------------------------------------------------------------
def hoap2_sim_options(robot: Robot, period_ms: float, lockstep: bool, lcm_url: str | None,
                      robot_file: str | os.PathLike[str] | None = None) -> list[str]:
    """Command-line options of hoap2_sim for this run (see ``hoap2_sim --help``): ``robot`` of the description
    file ``robot_file`` (default the package's, :data:`~dsmod.core.robot.ROBOT_FILE`)."""
    opts = ["--robot-file", os.fspath(robot_file) if robot_file is not None else str(ROBOT_FILE), "--robot", robot.name,
            "--rate", f"{1000.0 / period_ms:.17g}"]
    opts.append("--lockstep" if lockstep else "--realtime")
    if lcm_url:
        opts += ["--lcm-url", lcm_url]
    return opts


# hoap2_sim's channel options, by the role of dsmod.loop.channels.CHANNELS
_SIM_CHANNEL_OPTIONS = {"state": "--channel-state", "command": "--channel-command", "teach": "--channel-teach",
                        "control": "--channel-control", "perturbation": "--channel-perturbation",
                        "task": "--channel-task", "obstacles": "--obstacles-channel"}


def node_argv(spec: SimSpec, node: str | os.PathLike[str], blob: str | os.PathLike[str],
              period_ms: float) -> list[str]:
    """The controller node's command line for the run of ``spec`` (see ``dsm_node --help``)."""
    ch = spec.channel_map
    argv = [os.fspath(node), "--blob", str(Path(blob).resolve()),
            "--channel-state", ch["state"], "--channel-goal", ch["goal"],
            "--channel-command", ch["gate"] if spec.lockstep and spec.gate else ch["command"],
            "--channel-status", ch["status"], "--period-ms", f"{period_ms:.17g}",
            "--channel-obstacles", ch["obstacles"], "--timeout-ms", f"{spec.node_timeout_ms():g}",
            "--avoid", "on" if spec.avoid else "off"]
    if spec.modulation is not None:
        argv += ["--modulation", spec.modulation]
    if spec.lockstep:
        argv.append("--lockstep")
    if spec.quiet:
        argv.append("--quiet")
    if spec.lcm_url:
        argv += ["--lcm-url", spec.lcm_url]
    return argv + repertoire.node_args(spec)  # more skills, the sequence's channels (none: as before)


def sim_argv(spec: SimSpec, sim: str | os.PathLike[str], period_ms: float,
             mjcf: str | os.PathLike[str] | None = None) -> list[str]:
    """The joint server's command line for the run of ``spec`` (see ``hoap2_sim --help``): its scene, plant
    (``mjcf``: the MuJoCo model, with ``physics="mujoco"``), every obstacle as ``--obstacle SPEC``, with
    ``avoid`` ``--obstacles-publish`` (the scene's own objects are published for the node to avoid; without
    avoidance the joint server publishes only when there are extra objects, and the node uses none),
    channels that differ from the defaults, then ``sim_args``."""
    from .channels import CHANNELS

    argv = [os.fspath(sim), *hoap2_sim_options(spec.robot, period_ms, spec.lockstep, spec.lcm_url,
                                               spec.robot_info.file)]
    if spec.scene == "tray":
        argv += ["--scene", "tray"]
    for key, chan in spec.channels:
        if key in _SIM_CHANNEL_OPTIONS and chan != CHANNELS[key]:
            argv += [_SIM_CHANNEL_OPTIONS[key], chan]
    for ob in spec.obstacles:
        argv += ["--obstacle", ob.spec()]
    if spec.avoid:  # the scene's own objects too (the bucket body and its bar, the tray and its bars)
        argv.append("--obstacles-publish")
    argv += list(spec.sim_args)
    if spec.physics == "mujoco":
        if mjcf is None:
            raise ValueError("physics mujoco: the run needs the MJCF model (dsmod.loop.mjcf)")
        argv += ["--physics", "mujoco", "--mjcf", os.fspath(mjcf)]
    return argv


def _lcm_types() -> Any:
    from .. import msg  # the message types of the LCM package dsm

    return msg


# ---- the inside: runs in the namespace ---------------------------------------------------------------
class _Loop:
    """The orchestrator's LCM side: subscriptions, the lockstep gate, schedules, outcome."""

    def __init__(self, spec: SimSpec, plan: LoopPlan, children: Children, lc: Any = None) -> None:
        from . import lcmbus  # not lcm.LCM: its receiver dies of one malformed datagram (dsmod.loop.lcmbus)

        self.dsm = _lcm_types()
        self.spec = spec
        self.plan = plan
        self.ch = spec.channel_map
        self.children = children
        self.robot = robot = spec.robot
        # the bus: liblcm, or an endpoint with its interface (dsmod.loop.udpm, the persistent workers')
        self.lc = lc if lc is not None else lcmbus.LCM(spec.lcm_url or "")
        self.lockstep = spec.lockstep
        self.gate = self.lockstep and spec.gate
        self.tick_s = plan.tick_s
        self.T = plan.T
        self.state_msgs = 0
        self.last_state: Any = None
        self.state_step = math.inf  # rad: the largest joint motion between the last two joint states
        self.last_task: Any = None
        self.last_status: Any = None
        self.commands = 0  # node commands seen (answered states)
        self.last_cmd: Any = None
        self.progress_t = time.monotonic()
        self.holding_ticks = 0
        self.max_timeouts = 0
        self.rejected_goals_seen = 0  # the node's count (a restarted node counts from 0 again)
        self.goal_failure: str | None = None  # set when the node rejects or cannot apply a goal we sent
        self.seq = repertoire.SequenceWatch(spec.sequence)  # a sequence the node runs (none: a goal)
        # obstacles: the most the node reported in use, and the fewest clearance it reported with them
        self.obstacles_used = 0
        self.min_clearance: float | None = None
        # schedules: tick -> list
        self.switches: dict[int, list[Switch]] = {}
        for sw in spec.switch:
            self.switches.setdefault(sw.tick, []).append(sw)
        self.perturbs: dict[int, list[Perturbation]] = {}
        for pt in spec.perturb:
            self.perturbs.setdefault(pt.tick, []).append(pt)
        self.restart_at: int | None = spec.restart_sim_at
        self.restart_node_at: int | None = spec.restart_node_at
        self.node_restarted = False
        self.node_restart_pending = False
        self.status_msgs = 0
        self.restart_gap = plan.restart_gap_s
        self.sent_events: set[int] = set()
        self.goal = spec.handle_or_default
        self.goal_id = 0
        self.record = spec.record
        self.trace: dict[str, Any] = {  # per-message lists, and the index of a node restart
            "state_utime": [], "state_position": [], "command_state_utime": [], "command_position": [],
            "command_velocity": [], "status_tick": [], "status_state": [], "status_gamma": [], "hand": [],
            "contact": [], "status_phase": [], "hands": [], "handle": [], "held": [],
        }
        self.recent_states: OrderedDict[int, Any] = OrderedDict()
        self.model_tick = plan.model_tick
        self.lo = robot.lower + robot.limit_margin
        self.hi = robot.upper - robot.limit_margin
        self.step = robot.vmax * self.model_tick
        # the bounds of the safety check per joint as doubles (the same sums numpy makes element by element);
        # the float node (an f32 blob) clamps in float arithmetic, a few float roundings of the double bounds
        # away (measured: 1.1e-7 rad below the elbow's lower bound), which is no violation
        tol = 1e-9 if plan.real != "f32" else 1e-9 + F32_BOUND_ULPS * float(np.finfo(np.float32).eps) * max(
            1.0, float(np.max(np.abs(np.concatenate([robot.lower, robot.upper])))))
        self._lo_tol = [float(v) for v in self.lo - tol]
        self._hi_tol = [float(v) for v in self.hi + tol]
        self._step = [float(v) for v in self.step]
        self._step_tol = [float(v) for v in self.step + tol]
        self.checked = 0
        self.unsafe = 0
        self.intervals: list[int] = []
        self.prev_cmd_utime: int | None = None
        self.contact_before_restart = 0
        self.tick_offset = 0  # joint server ticks before a restart (its tick count starts again)
        self.pen_before_restart = 0.0
        self.restarted = False
        self.restart_pending = False
        self.started = False
        self.finished = False  # outcome decided: the gate forwards nothing more
        self.after_cmd: Any = None  # the first node command that arrived once finished (not forwarded)
        self.status_after = False  # a controller status arrived after it
        self.notes: list[str] = []
        lc = self.lc
        lc.subscribe(self.ch["state"], self._on_state)
        lc.subscribe(self.ch["task"], self._on_task)
        lc.subscribe(self.ch["status"], self._on_status)
        lc.subscribe(self.ch["gate"] if self.gate else self.ch["command"], self._on_command)

    # -- handlers
    def _on_state(self, channel: str, data: bytes) -> None:
        msg = self.dsm.joint_state_t.decode(data)
        self.state_msgs += 1
        prev = self.last_state
        if prev is not None and int(prev.utime) != int(msg.utime) and prev.num_joints == msg.num_joints:
            nj = msg.num_joints
            self.state_step = max(abs(a - b) for a, b in zip(msg.position[:nj], prev.position[:nj], strict=True))
        self.last_state = msg
        self.progress_t = time.monotonic()
        self.recent_states[int(msg.utime)] = msg.position[: msg.num_joints]
        while len(self.recent_states) > 512:
            self.recent_states.popitem(last=False)
        if self.record and self.started:
            nj = msg.num_joints
            self.trace["state_utime"].append(int(msg.utime))
            self.trace["state_position"].append(list(msg.position[:nj]))

    def _on_task(self, channel: str, data: bytes) -> None:
        msg = self.dsm.task_status_t.decode(data)
        self.last_task = msg
        if self.record and self.started:
            self.trace["hand"].append(list(msg.hand_position))
            self.trace["hands"].append(list(msg.hands_position[: 3 * max(1, int(msg.num_hands))]))
            self.trace["contact"].append(int(msg.in_contact))
            self.trace["handle"].append(list(msg.bucket_handle))  # where the bucket's handle point is now
            self.trace["held"].append(int(msg.held))

    def _on_status(self, channel: str, data: bytes) -> None:
        msg = self.dsm.controller_status_t.decode(data)
        self.last_status = msg
        if self.after_cmd is not None:
            self.status_after = True
        self.status_msgs += 1
        self.max_timeouts = max(self.max_timeouts, int(msg.timeouts))
        if int(msg.num_obstacles) > 0:
            self.obstacles_used = max(self.obstacles_used, int(msg.num_obstacles))
            c = float(msg.min_clearance)
            if math.isfinite(c) and (self.min_clearance is None or c < self.min_clearance):
                self.min_clearance = c
        self._check_goal(msg)
        self.seq.on_status(msg, self.commands)
        if self.seq.failure is not None and self.goal_failure is None:
            self.goal_failure = self.seq.failure
        if msg.state == self.dsm.controller_status_t.STATE_HOLDING:
            self.holding_ticks += 1
        if self.record and self.started:
            self.trace["status_tick"].append(int(msg.tick))
            self.trace["status_state"].append(int(msg.state))
            self.trace["status_gamma"].append(float(msg.gamma))
            self.trace["status_phase"].append(float(msg.phase))
        if not self.lockstep:
            self._events_for(int(msg.tick) + 1)

    def _check_goal(self, msg: Any) -> None:
        """A goal we sent was rejected (the node's rejected_goals count grew) or could not be applied (the
        node waits with our goal's id and a runtime error): the run cannot do what was asked."""
        if self.goal_failure is not None or self.goal_id == 0:
            return
        from ..core.status import Status, status_name

        x = ", ".join(f"{v:g}" for v in self.goal)
        if int(msg.rejected_goals) > self.rejected_goals_seen:
            self.goal_failure = (f"the controller node rejected goal {self.goal_id} (x = {x}): counts, finite "
                                 f"values and a target within its bound are required (rejected goals: "
                                 f"{int(msg.rejected_goals)})")
        elif (msg.state == self.dsm.controller_status_t.STATE_WAITING and int(msg.goal_id) == self.goal_id
              and int(msg.last_status) not in (Status.DSM_OK, Status.DSM_E_WORKSPACE)):
            self.goal_failure = (f"the controller node could not apply goal {self.goal_id} (x = {x}): "
                                 f"{status_name(int(msg.last_status))}")
        self.rejected_goals_seen = max(self.rejected_goals_seen, int(msg.rejected_goals))

    def _on_command(self, channel: str, data: bytes) -> None:
        self.commands += 1
        lost = False
        if self.gate and not self.finished:
            # the command answers tick k = commands - 1; what is scheduled for tick k + 1 goes first; then the
            # command goes on as it came (decoded and checked after: the joint server and the node work meanwhile)
            self._events_for(self.commands)
            if self.restart_at is not None and not self.restarted and self.commands >= self.restart_at:
                self.restart_pending = True  # done by the main loop (no LCM re-entrancy in a handler)
                self.restarted = True
                lost = True  # the command is lost with the joint server, as it would be
            else:
                self.lc.publish(self.ch["command"], data)
        msg = self.dsm.joint_command_t.decode(data)
        self.last_cmd = msg
        if self.finished and self.after_cmd is None:
            self.after_cmd = msg
        self.progress_t = time.monotonic()
        self._check_command(msg)
        if self.record:
            nj = msg.num_joints
            self.trace["command_state_utime"].append(int(msg.state_utime))
            self.trace["command_position"].append(list(msg.position[:nj]))
            self.trace["command_velocity"].append(list(msg.velocity[:nj]))
        if lost:
            return
        if (not self.gate and self.restart_at is not None and not self.restarted
                and self.commands >= self.restart_at):
            self.restart_pending = True
            self.restarted = True
        if (self.restart_node_at is not None and not self.node_restarted and not self.finished
                and self.commands >= self.restart_node_at):
            self.node_restart_pending = True  # the command was sent: the node dies after it
            self.node_restarted = True

    def _check_command(self, msg: Any) -> None:
        """The safety of one node command (see SimResult.unsafe_commands) and the tick interval (per joint, in
        doubles: a few joints, no arrays)."""
        self.checked += 1
        if self.prev_cmd_utime is not None:
            self.intervals.append(int(msg.utime) - self.prev_cmd_utime)
        self.prev_cmd_utime = int(msg.utime)
        n = self.robot.n_joints
        why = ""
        if msg.num_joints != n:
            why = f"{msg.num_joints} joints"
        else:
            p = msg.position[:n]
            v = msg.velocity[:n]
            state = self.recent_states.get(int(msg.state_utime))
            tick = self.model_tick
            isfinite = math.isfinite
            if not (all(isfinite(a) for a in p) and all(isfinite(a) for a in v)):
                why = "not finite"
            elif any(a < lo for a, lo in zip(p, self._lo_tol, strict=True)) or any(
                    a > hi for a, hi in zip(p, self._hi_tol, strict=True)):
                why = "outside the joint limits"
            elif any(abs(b) * tick > s for b, s in zip(v, self._step_tol, strict=True)):
                why = "velocity over vmax"
            elif state is not None and any(abs(a - b) > s for a, b, s in zip(p, state, self._step_tol, strict=True)):
                why = f"{max(abs(a - b) for a, b in zip(p, state, strict=True)):.3g} rad from its state"
        if why:
            self.unsafe += 1
            if self.unsafe <= 5:
                self.notes.append(f"unsafe command {self.checked}: {why}")

    def mark_started(self) -> None:
        """The movement starts: the node answers the current joint state first."""
        self.started = True
        if self.record and self.last_state is not None:
            msg = self.last_state
            self.trace["state_utime"].append(int(msg.utime))
            self.trace["state_position"].append(list(msg.position[: msg.num_joints]))

    # -- sending
    def send_control(self, command: int, handle: Sequence[float] | None = None,
                     posture: Sequence[float] | None = None, mode: int = 0, yaw: float | None = None) -> None:
        m = sim_control(command, handle=handle, posture=posture, mode=mode,
                        yaw=self.spec.bucket_yaw if yaw is None else yaw)
        self.lc.publish(self.ch["control"], m.encode())

    def send_goal(self, x: Sequence[float], start: bool) -> None:
        g = self.dsm.goal_t()
        g.utime = int(time.time() * 1e6)
        self.goal_id += 1
        g.goal_id = self.goal_id
        g.has_x = 1
        g.num_x = len(x)
        g.x = [float(v) for v in x] + [0.0] * (6 - len(x))
        g.has_theta = 0
        g.num_joints = 0
        g.start = 1 if start else 0
        gamma0 = self.spec.gamma0
        g.has_gamma0 = 0 if gamma0 is None else 1  # γ0 travels with the goal (no blob re-export)
        g.gamma0 = 0.0 if gamma0 is None else float(gamma0)
        self.goal = tuple(float(v) for v in x)
        self.lc.publish(self.ch["goal"], g.encode())

    def send_perturbation(self, p: Perturbation) -> None:
        m = self.dsm.perturbation_t()
        m.utime = int(time.time() * 1e6)
        m.kind = self.dsm.perturbation_t.KIND_HOLD if p.hold else self.dsm.perturbation_t.KIND_OFFSET
        n = self.robot.n_joints
        m.num_joints = n
        off = [0.0] * 16
        for j, v in p.offsets.items():
            off[j] = v
        m.offset = off
        m.hold = [1 if j in p.hold else 0 for j in range(16)]
        m.duration_s = p.duration_s
        self.lc.publish(self.ch["perturbation"], m.encode())

    def _events_for(self, tick: int) -> None:
        if tick in self.sent_events:
            return
        if tick in self.switches or tick in self.perturbs:
            self.sent_events.add(tick)
        for sw in self.switches.get(tick, []):
            self.send_goal(sw.x, start=False)
        for p in self.perturbs.get(tick, []):
            self.send_perturbation(p)

    def _restart_sim(self) -> None:
        """Fault injection: the joint server dies; after a gap a new one starts where the arm was."""
        self.restart_pending = False
        kill_tick = self.commands
        posture = list(self.last_state.position[: self.robot.n_joints]) if self.last_state else None
        if self.last_task is not None:
            self.tick_offset += int(self.last_task.sim_tick)
            self.contact_before_restart = int(self.last_task.contact_ticks)
            self.pen_before_restart = float(self.last_task.max_penetration)
        self.children.stop("hoap2_sim")
        t_end = time.monotonic() + self.restart_gap
        while time.monotonic() < t_end:  # keep listening: the node holds meanwhile
            self.lc.handle_timeout(20)
        self.notes.append(f"joint server killed at tick {kill_tick}, restarted {self.restart_gap:g} s later")
        argv = list(self.plan.sim_argv)
        if posture is not None:  # it comes up where the arm is (a posture that jumps is no joint state)
            argv += ["--start-posture", ",".join(f"{v:.17g}" for v in posture)]
        self.children.start("hoap2_sim", argv)
        n_before = self.state_msgs
        self.wait_for(lambda: self.state_msgs > n_before, BOOT_TIMEOUT_S, "restarted joint server",
                      ["hoap2_sim"])
        self.send_control(self.dsm.sim_control_t.CMD_RESET, self.spec.handle_or_default, posture)
        self.progress_t = time.monotonic()

    def _restart_node(self) -> None:
        """Fault injection: the controller node is killed (SIGKILL) mid-movement; after a gap a new one
        starts, gets the measured state and the current goal with start = 1: it re-initialises from the
        measured state (its tick counter starts again)."""
        self.node_restart_pending = False
        kill_tick = self.commands
        self.children.stop("dsm_node", sig=signal.SIGKILL)
        self.rejected_goals_seen = 0  # the new node counts from 0
        t_end = time.monotonic() + self.restart_gap
        while time.monotonic() < t_end:  # the joint server holds meanwhile (nothing commands it)
            self.lc.handle_timeout(20)
        self.notes.append(f"controller node killed at tick {kill_tick}, restarted {self.restart_gap:g} s later")
        if self.record:
            self.trace["node_restart_command_index"] = len(self.trace["command_position"])
        n_status = self.status_msgs
        utime = int(self.last_state.utime) if self.last_state is not None else 0
        self.children.start("dsm_node", self.plan.node_argv)

        def republish() -> None:  # lockstep: the joint server waits for a command; have it republish its
            # state (CMD_MODE of the mode it is in re-arms its start guard and changes nothing else)
            if self.lockstep:
                self.send_control(self.dsm.sim_control_t.CMD_MODE, mode=self.dsm.joint_state_t.MODE_SERVO)

        self.wait_for(lambda: self.status_msgs > n_status and int(self.last_status.last_state_utime) >= utime,
                      BOOT_TIMEOUT_S, "the joint state at the restarted node", ["dsm_node"], poke=republish)
        self.send_goal(self.goal, start=True)
        self.progress_t = time.monotonic()

    def last_tick_in(self) -> bool:
        """Lockstep through the gate, once finished: the node's answer to the joint state the last forwarded
        command made has arrived (it is not forwarded: nothing moves after it), the controller status after
        that answer, and the task status of that joint state."""
        c, t = self.after_cmd, self.last_task
        return (c is not None and self.status_after and t is not None
                and int(t.utime) >= int(c.state_utime))

    # -- waiting
    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str, watch: Sequence[str],
                 poke: Callable[[], None] | None = None) -> None:
        t_end = time.monotonic() + timeout
        next_poke = 0.0
        while not cond():
            now = time.monotonic()
            if now > t_end:
                tails = "; ".join(f"{n}: {self.children.tail(n)}" for n in watch)
                raise SimError(f"timed out after {timeout:g} s waiting for {what} ({tails})")
            if poke is not None and now >= next_poke:
                poke()
                next_poke = now + 0.5
            self.children.check(watch)
            self.lc.handle_timeout(20)


def _inside_payload(payload: dict[str, Any]) -> dict[str, Any]:
    """The orchestrator's entry inside the namespace: the spec and the plan from the run's JSON."""
    return _inside(SimSpec.from_dict(payload["spec"]), LoopPlan.from_dict(payload["plan"]))


def _reset_done(loop: _Loop, spec: SimSpec, n0: int) -> Callable[[], bool]:
    """Whether the joint server's reset to the spec's scene has come back: a joint state after the first n0,
    the task status at the handle and the joints at the start posture (the kinematic joints stand exactly at
    the posture; physical ones sag under gravity from the first internal step on, real time: before the first
    state is published)."""
    handle = spec.handle_or_default
    posture = spec.posture
    tol = 1e-6 if spec.physics == "kinematic" else RESET_POSTURE_TOL_PHYSICS

    def done() -> bool:
        t, s = loop.last_task, loop.last_state
        if loop.state_msgs <= n0 or t is None or s is None:
            return False
        ok = max(abs(a - b) for a, b in zip(t.handle_position, handle, strict=True)) < 1e-9
        if posture is not None:
            ok = ok and max(abs(a - b) for a, b in zip(s.position, posture, strict=False)) < tol
        return ok

    return done


def _inside(spec: SimSpec, plan: LoopPlan) -> dict[str, Any]:
    """Run the loop (in the namespace, or on the real network) and return the result as a dict."""
    t0 = time.monotonic()
    workdir = Path(plan.workdir)
    with signals_raise(), Children(workdir, quiet=spec.quiet) as children:
        report(f"orchestrator {os.getpid()}")
        loop = _Loop(spec, plan, children)
        dsm = loop.dsm
        watch: list[str] = []
        if spec.log is not None:
            children.start("lcm-logger", plan.logger_argv)
            watch.append("lcm-logger")
            time.sleep(0.2)  # the logger subscribes before anything is sent
        if spec.with_sim:
            children.start("hoap2_sim", plan.sim_argv)
            watch.append("hoap2_sim")
            loop.wait_for(lambda: loop.state_msgs > 0, BOOT_TIMEOUT_S, "the first joint state", watch)
        children.start("dsm_node", plan.node_argv)
        watch.append("dsm_node")
        loop.wait_for(lambda: loop.last_status is not None, BOOT_TIMEOUT_S, "the controller node", watch,
                      poke=None)
        if spec.with_sim:
            n0 = loop.state_msgs
            # once: the joint server is up and subscribed (its state arrived), and a reset that arrived late
            # must never hit a running movement
            loop.send_control(dsm.sim_control_t.CMD_MODE, mode=dsm.joint_state_t.MODE_SERVO)
            loop.send_control(dsm.sim_control_t.CMD_RESET, spec.handle_or_default, spec.posture)
            loop.wait_for(_reset_done(loop, spec, n0), BOOT_TIMEOUT_S, "the scene reset", watch)
        outcome, grasp_tick, st, task = _movement(loop, spec, plan, children, watch, t0)
        if spec.with_sim:
            loop.send_control(dsm.sim_control_t.CMD_QUIT)
        if spec.log is not None:
            time.sleep(0.25)  # lcm-logger flushes every 100 ms
    return _result(loop, spec, plan, outcome, grasp_tick, st, task, t0)


def _movement(loop: _Loop, spec: SimSpec, plan: LoopPlan, children: Children, watch: Sequence[str],
              t0: float) -> tuple[str, int | None, Any, Any]:
    """The movement of one run, the scene reset done and the node waiting: the goal, the loop to the outcome,
    the last tick's messages. Returns the outcome, the first grasp tick and the last controller and task
    status (shared by :func:`_inside` and the persistent workers of :mod:`dsmod.loop.workers`)."""
    dsm = loop.dsm
    loop.mark_started()
    if spec.sequence:  # the node runs the steps itself; the loop watches
        loop.seq.send(loop.lc, loop.dsm, loop.ch["sequence"], spec.gamma0)
    else:
        loop.send_goal(spec.goal, start=True)
    states_at_goal = loop.state_msgs
    report(f"goal {loop.goal_id}")
    max_ticks = spec.ticks_limit(plan.T)
    min_ticks = spec.min_ticks or 0
    outcome = "tick_limit"
    k_end = None

    def at_rest(cmd: Any) -> bool:
        """The kinematic plant follows its commands: at rest when the node commands (next to) nothing.
        A physical one never stands exactly still under the node's commands (the servo holds the arm
        against gravity while the node still sees the sag as an error): at rest when it stops moving."""
        if spec.physics == "kinematic":
            return max(abs(v) for v in cmd.velocity[: cmd.num_joints]) * loop.tick_s < CONVERGED_DTHETA
        return loop.state_step < CONVERGED_DTHETA
    grasp_tick: int | None = None
    polls = 0
    while True:
        got = loop.lc.handle_timeout(20)
        if loop.restart_pending:
            loop._restart_sim()
        if loop.node_restart_pending:
            loop._restart_node()
        polls += 1
        if got == 0 or polls % 256 == 0:  # a child that died sends nothing: seen at the first quiet moment
            children.check(watch)
        if loop.goal_failure is not None:
            raise SimError(loop.goal_failure)
        if loop.lockstep and loop.commands == 0 and loop.state_msgs - states_at_goal > GOAL_ANSWER_STATES:
            rej = int(loop.last_status.rejected_goals) if loop.last_status is not None else 0
            raise SimError(f"the controller node did not start the movement: goal {loop.goal_id} (x = "
                           f"{', '.join(f'{v:g}' for v in loop.goal)}) unanswered over "
                           f"{GOAL_ANSWER_STATES} joint states (rejected goals when last reported: {rej}; "
                           f"dsm_node: {children.tail('dsm_node', 2)})")
        st = loop.last_status
        k = int(st.tick) if st is not None else 0
        task = loop.last_task
        if task is not None and task.grasp and loop.commands > 0 and grasp_tick is None:
            grasp_tick = loop.tick_offset + int(task.sim_tick)  # the joint server's tick: no race
            if spec.stop_on_grasp:
                outcome = "grasp"
                break
        cmd = loop.last_cmd
        if (cmd is not None and (loop.seq.over if spec.sequence else k >= loop.T)
                and st.state == dsm.controller_status_t.STATE_RUNNING
                and at_rest(cmd) and k > max([0, *loop.switches, *loop.perturbs]) and k >= min_ticks):
            k_end = k if k_end is None else k_end
            if k >= k_end + CONVERGED_TICKS:  # quiet ticks in a row: at rest
                outcome = "converged"
                break
        else:
            k_end = None
        if k >= max_ticks:
            break
        if loop.lockstep and time.monotonic() - loop.progress_t > STALL_TIMEOUT_S:
            outcome = "stalled"
            loop.notes.append(f"no progress for {STALL_TIMEOUT_S:g} s at tick {k}")
            break
        if not loop.lockstep and time.monotonic() - t0 > spec.wall_limit_s:
            break
    # the outcome is that of this moment: close the gate, then let in what is on its way
    loop.finished = True
    st, task = loop.last_status, loop.last_task
    if loop.gate and outcome != "stalled":
        # lockstep through the gate: the command last forwarded makes exactly one more joint state, its task
        # status, the node's answer to it (which is not forwarded) and the status after that answer; nothing
        # moves after them: the last messages of the last tick, waited for as events
        t_end = time.monotonic() + STALL_TIMEOUT_S  # (none in time: what came, as before)
        while not loop.last_tick_in() and time.monotonic() < t_end:
            children.check(watch)
            loop.lc.handle_timeout(20)
        st, task = loop.last_status, loop.last_task
    else:
        t_drain = time.monotonic() + 0.05
        while time.monotonic() < t_drain:
            loop.lc.handle_timeout(5)
        if loop.gate:  # nothing moved since: the last messages of the last tick
            st, task = loop.last_status, loop.last_task
    return outcome, grasp_tick, st, task


def _result(loop: _Loop, spec: SimSpec, plan: LoopPlan, outcome: str, grasp_tick: int | None, st: Any, task: Any,
            t0: float) -> dict[str, Any]:
    """The result of one run as a dict (:class:`SimResult`'s fields), from what the loop saw."""
    workdir = Path(plan.workdir)
    if loop.lc.dropped:
        loop.notes.append(f"{loop.lc.dropped} malformed LCM datagrams dropped (dsmod.loop.lcmbus)")
    nan = float("nan")
    iv = np.array(loop.intervals[5:], dtype=float)  # past the start
    period_us = 1e6 * loop.tick_s
    stats: dict[str, float] = {}
    jitter: dict[str, float] = {}
    if not loop.lockstep and iv.size:
        stats = {"p50": float(np.percentile(iv, 50)), "p99": float(np.percentile(iv, 99)),
                 "max": float(iv.max()), "min": float(iv.min()), "mean": float(iv.mean()), "n": float(iv.size)}
        dev = np.abs(iv - period_us)
        jitter = {"p50": float(np.percentile(dev, 50)), "p99": float(np.percentile(dev, 99)),
                  "max": float(dev.max())}
    overruns = None
    if not loop.lockstep:
        log = workdir / "hoap2_sim.log"
        if log.exists():
            m = re.search(r"overruns (\d+)", log.read_text(errors="replace"))
            overruns = int(m.group(1)) if m else None
    res = SimResult(
        # the grasp flag at the end (it holds only with no contact since the reset): at rest on the handle
        success=bool(task is not None and task.grasp) and loop.contact_before_restart == 0,
        grasp_tick=grasp_tick,
        outcome=outcome,
        ticks=int(st.tick) if st else 0,
        final_error=float(task.handle_distance) if task else nan,
        goal_error=float(st.max_abs_error) if st else nan,
        contact_ticks=(int(task.contact_ticks) if task else 0) + loop.contact_before_restart,
        max_penetration=max(float(task.max_penetration) if task else 0.0, loop.pen_before_restart),
        in_contact_at_end=bool(task.in_contact) if task else False,
        at_handle=bool(task.at_handle) if task else False,
        from_above=bool(task.from_above) if task else False,
        orientation_ok=bool(task.orientation_ok) if task else False,
        deadline_misses=int(st.deadline_misses) if st else 0,
        rejected_states=int(st.rejected_states) if st else 0,
        rejected_goals=int(st.rejected_goals) if st else 0,
        timeouts=int(st.timeouts) if st else 0,
        holding_ticks=loop.holding_ticks,
        handle=spec.handle_or_default,
        goal=loop.goal,
        gamma0=spec.gamma0,
        lockstep=loop.lockstep,
        T=loop.T,
        wall_time_s=time.monotonic() - t0,
        hand_final=tuple(task.hand_position) if task else (),
        clock=plan.clock,
        rho_full=plan.rho_full,
        over_rim=bool(task.over_rim) if task else False,
        rim_height=float(task.rim_height) if task else 0.0,
        rim_descent=float(task.rim_descent) if task else 0.0,
        trace=loop.trace if loop.record else {},
        notes=loop.notes,
        commands_checked=loop.checked,
        unsafe_commands=loop.unsafe,
        tick_interval_us=stats,
        tick_jitter_us=jitter,
        sim_overruns=overruns,
        physics=spec.physics,
        bucket_displacement=float(task.bucket_displacement) if task else 0.0,
        bucket_tilt=float(task.bucket_tilt) if task else 0.0,
        peak_contact_force=float(task.peak_contact_force) if task else 0.0,
        scene=spec.scene,
        hands_error=tuple(float(v) for v in task.hands_handle_distance[: max(1, int(task.num_hands))]) if task else (),
        ik_residual=plan.ik_residual,
        node=plan.node,
        real=plan.real,
        obstacles=tuple(ob.spec() for ob in spec.obstacles),
        avoid=spec.avoid,
        obstacles_used=loop.obstacles_used,
        min_clearance=loop.min_clearance,
        robot=loop.robot.name,
    )
    if spec.sequence:
        res.sequence = loop.seq.result(task)
        res.success = loop.seq.success(res.sequence)
        res.notes.append(repertoire.SequenceWatch.summary(res.sequence))
    return res.to_dict()



# ---- the outside: works out the plan, enters the namespace ---------------------------------------------
Say = Callable[[str], None]


def _prepare(spec: SimSpec, work: Path, say: Say) -> tuple[SimSpec, LoopPlan]:
    """Everything before the first child starts: the blob (the given one, or the model exported into
    ``work``), checked against what was asked (clock, ρ_full) and the node picked for its real type; the
    goal's IK residual (a warning when no posture within the joint limits reaches it); the children's
    command lines. Returns the spec with its blob, and the plan."""
    from ..core.export import load_blob

    if spec.blob is None:
        default_real = node_real(find_binary("dsm_node", spec.node_bin)) or "f64"
        spec = _exported(spec, work / "params.bin", default_real, say)
    blob_path = Path(str(spec.blob))
    if not blob_path.is_file():
        raise ValueError(f"{blob_path}: no such blob file")
    params = load_blob(blob_path)  # the format's one reader: every rule, either real size
    if spec.skills:  # every skill a blob of the first one's real type
        spec = repertoire.prepare_skills(spec, work, params.real, say, spec.robot_info.load)
    check_blob_clock(params, blob_path, spec.clock, spec.rho_full)
    try:
        node = node_for_blob(params.real, spec.node_bin)
    except ValueError as exc:
        raise ValueError(f"{blob_path}: {exc}") from None
    T, tick = int(params.T), float(params.tick)
    if params.real == "f32":  # the decimal the float stands for (0.01, not 0.0099999998): the rates divide
        tick = float(np.format_float_positional(np.float32(tick), unique=True))
    period = spec.period_ms if spec.period_ms is not None else 1000.0 * tick
    robot = spec.robot
    residual = goal_ik_residual(params, robot, spec.goal)
    if residual > GOAL_MISSED_M:
        what = "the tray's handles" if spec.scene == "tray" else "--handle"
        warnings.warn(f"{what} ({', '.join(f'{v:g}' for v in spec.goal)}) is out of reach within the joint "
                      f"limits: the node's IK for it ends {1000 * residual:.1f} mm away (IK residual), the run "
                      "cannot end there", stacklevel=3)
    mjcf = None
    if spec.with_sim and spec.physics == "mujoco":
        from .mjcf import write_mjcf

        # the extra objects are bodies of the physics model too (hoap2_sim checks them against --obstacle)
        scene = repertoire.table_scene(spec)  # a chain that sets the bucket down: its table holds the place
        mjcf = (write_mjcf(work / "hoap2.xml", robot, scene, obstacles=spec.obstacles) if spec.obstacles
                else write_mjcf(work / "hoap2.xml", robot, scene))
    sim = sim_argv(spec, find_binary("hoap2_sim", spec.sim_bin), period, mjcf) if spec.with_sim else []
    logger: list[str] = []
    if spec.log is not None:
        logger = [lcm_logger(), "-f", "-q", str(Path(spec.log).resolve())]
        if spec.lcm_url:
            logger += ["-l", spec.lcm_url]
    gap = spec.restart_gap_s if spec.restart_gap_s is not None else 3.0 * spec.node_timeout_ms() / 1000.0
    plan = LoopPlan(workdir=str(work), out=str(work / "result.json"), blob=str(blob_path.resolve()),
                    real=params.real, T=T, model_tick=tick, period_ms=period, clock=params.clock,
                    rho_full=float(params.rho_full), node_argv=tuple(node_argv(spec, node, blob_path, period)),
                    sim_argv=tuple(sim), logger_argv=tuple(logger), restart_gap_s=gap, ik_residual=residual)
    return spec, plan


def _check_network(spec: SimSpec) -> None:
    if spec.network == "netns" and not netns.inside():
        why = netns.reason_unavailable()
        if why is not None:
            raise SimError(f"cannot make a private network namespace ({why}); use network='real' "
                           "(--network real) on a machine with a multicast route")


def _checked(spec: SimSpec) -> None:
    """What can be checked before anything is trained, exported or started: the namespace, the binaries,
    the blob or model file against the scene's robot (the spec has validated itself)."""
    _check_network(spec)
    check_sim_inputs(spec.blob, spec.model, spec.robot, node_bin=spec.node_bin, sim_bin=spec.sim_bin,
                     with_sim=spec.with_sim)


class _Run:
    """One orchestrator re-executed in a private network namespace of its own (:func:`netns.popen`, a
    process group of its own), started by :meth:`start` and waited for by :meth:`wait`; :meth:`stop`
    signals its group (the orchestrator stops its children on SIGTERM)."""

    def __init__(self, spec: SimSpec, plan: LoopPlan) -> None:
        self.spec, self.plan = spec, plan
        self.proc: subprocess.Popen | None = None
        self.err_path = Path(plan.workdir) / "orchestrator.err"

    def start(self) -> None:
        path = Path(self.plan.workdir) / "run.json"
        path.write_text(json.dumps({"spec": self.spec.to_dict(), "plan": self.plan.to_dict(), "out": self.plan.out}))
        argv = [sys.executable, "-m", "dsmod.loop.sim", "--inside", str(path)]
        env = dict(os.environ)
        env["PYTHONPATH"] = pythonpath(env)
        env[PARENT_ENV] = str(os.getpid())  # the orchestrator dies with this process
        with open(self.err_path, "w") as err:
            self.proc = netns.popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=err, start_new_session=True)

    def wait(self, deadline: float) -> SimResult:
        assert self.proc is not None
        try:
            self.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            raise SimError(f"the simulation loop did not finish within {self.spec.timeout_s:g} s") from None
        out = Path(self.plan.out)
        if self.proc.returncode != 0 or not out.exists():
            msg = self.err_path.read_text(errors="replace").strip().splitlines() if self.err_path.exists() else []
            raise SimError(f"the simulation loop failed (exit {self.proc.returncode}): "
                           f"{msg[-1] if msg else 'no message'}")
        return SimResult.from_dict(json.loads(out.read_text()))

    def signal(self, sig: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, sig)

    def stop(self) -> None:
        if self.proc is not None:
            netns.stop_group(self.proc)


def _stop_all(runs: Sequence[_Run]) -> None:
    """SIGTERM to every run's group at once, then each is waited for (SIGKILL after its grace)."""
    for r in runs:
        r.signal(signal.SIGTERM)
    for r in runs:
        r.stop()


def _running_message(spec: SimSpec, plan: LoopPlan, label: str = "") -> str:
    robot = "" if spec.robot_info.shipped else f"{spec.robot.name}, "
    return (f"running the loop{label}: {robot}{'hoap2_sim + ' if spec.with_sim else ''}{plan.node} ({plan.real} blob), "
            f"{'lockstep' if spec.lockstep else 'real time'}, "
            f"gamma0 {'of the model' if spec.gamma0 is None else f'{spec.gamma0:g}'}, handle "
            f"({', '.join(f'{v:.3f}' for v in spec.handle_or_default)})"
            + (f", {len(spec.obstacles)} obstacle{'s' if len(spec.obstacles) != 1 else ''} (avoid "
               f"{'on' if spec.avoid else 'off'})" if spec.obstacles else "")
            + (", private network namespace" if spec.network == "netns" else ", real network"))


def _run_all(specs: Sequence[SimSpec], say: Say, labels: Sequence[str] = (), checked: bool = False
             ) -> list[SimResult]:
    """Run the loop of each spec (each checked up front unless ``checked``); in private namespaces of their
    own they run side by side, started from this thread: Ctrl-C, SIGTERM or SIGHUP stop every one at once.
    Inside a namespace already (or on the real network) they run one after the other in this process."""
    t_start = time.monotonic()
    if not checked:
        for s in specs:
            _checked(s)
    labels = list(labels) or [""] * len(specs)
    with contextlib.ExitStack() as stack:
        prepared: list[tuple[SimSpec, LoopPlan]] = []
        for s in specs:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="dsmod-sim-")))
            prepared.append(_prepare(s, work, say))
        separate = all(s.network == "netns" for s, _ in prepared) and not netns.inside()
        results: list[SimResult] = []
        # a pool exists only inside dsmod.loop.workers.pool(), so only once that module is imported (looked up,
        # not imported here: the workers build on this module)
        workers: Any = sys.modules.get(f"{__package__}.workers")
        pool = workers.active() if workers is not None else None
        said = False
        if separate and pool is not None and all(workers.poolable(s) and pool.takes(p.node_argv[0])
                                                 for s, p in prepared):
            # persistent workers (dsmod.loop.workers): the same runs, without starting processes for each
            for (s, p), label in zip(prepared, labels, strict=True):
                say(_running_message(s, p, label))
            said = True
            try:
                if len(prepared) == 1:
                    results = [SimResult.from_dict(pool.run(*prepared[0]))]
                else:
                    from concurrent.futures import ThreadPoolExecutor

                    with ThreadPoolExecutor(max_workers=len(prepared)) as ex:
                        results = [SimResult.from_dict(d) for d in ex.map(lambda sp: pool.run(*sp), prepared)]
            except workers.Unsupported:
                results = []  # the node takes no resets: fresh processes, as without a pool
        if separate and not results:
            runs = [_Run(s, p) for s, p in prepared]
            try:
                with signals_raise():  # SIGTERM / SIGHUP too: every orchestrator is stopped below
                    for r, label in zip(runs, labels, strict=True):
                        if not said:
                            say(_running_message(r.spec, r.plan, label))
                        r.start()
                    deadline = time.monotonic() + max(s.timeout_s for s, _ in prepared)
                    results = [r.wait(deadline) for r in runs]
            finally:
                if any(r.proc is not None and r.proc.poll() is None for r in runs):
                    _stop_all(runs)
        elif not separate:
            for (s, p), label in zip(prepared, labels, strict=True):
                say(_running_message(s, p, label))
                results.append(SimResult.from_dict(_inside(s, p)))
    for res in results:
        res.wall_time_s = time.monotonic() - t_start
    return results


def simulate(spec: SimSpec, progress: Say | None = None) -> SimResult:
    """Run the loop of ``spec`` once and return its :class:`SimResult` (written to ``spec.json_path`` as
    JSON if set; the trace with ``spec.record``). ``progress`` receives one-line messages (training,
    exporting, running). Checks before anything starts: the binaries, the blob or model against the
    scene's robot (:func:`~dsmod.loop.preflight.check_sim_inputs`), the blob's clock and real type; a goal
    out of reach within the joint limits is warned about (its IK residual is in the result). A goal the
    node rejects or cannot apply ends the run at once with a SimError."""
    say = progress or (lambda _msg: None)
    (result,) = _run_all([spec], say)
    if spec.json_path is not None:
        Path(spec.json_path).write_text(json.dumps(result.to_dict(with_trace=spec.record), indent=1) + "\n")
    return result


def run_sim(blob: str | os.PathLike[str] | None = None, model: Any = None, *, progress: Say | None = None,
            **kwargs: Any) -> SimResult:
    """Run the loop once: :func:`simulate` of ``SimSpec.of(blob=blob, model=model, **kwargs)``.

    The keywords are the fields of :class:`~dsmod.loop.spec.SimSpec`: the controller's parameters come from
    ``blob`` (a parameter blob file), else from ``model`` (a :class:`~dsmod.Model` or a model file, exported
    here), else a model is trained from ``demos`` (default: the shipped ``data/bucket/demos.lcmlog``).
    ``handle``: the bucket handle (default :data:`DEFAULT_HANDLE`, moved from the demonstrated one);
    ``start_posture``: default the robot's rest posture, within the joint limits. ``gamma0`` None keeps the
    blob's (0 = no modulation); it is sent with every goal (goal_t ``has_gamma0``/``gamma0``; finite,
    0..``limits.MAX_GAMMA0``). ``clock`` / ``rho_full``: the clock of the modulation (numerics.md §5) the
    blob exported here gets; a given ``blob`` whose clock or ρ_full differs is refused. ``perturb``,
    ``switch``: schedules (objects or the CLI strings). ``obstacles`` (Obstacle objects or ``--obstacle``
    strings) and ``avoid`` (default True: the node avoids them; False: it runs as without the avoidance
    stage). ``record=True`` fills ``trace`` with every joint state and node command of the movement, the
    task and controller status. ``restart_sim_at``: fault injection, the joint server is killed at that
    tick and restarted ``restart_gap_s`` later (default three node timeouts) where the arm was.
    ``min_ticks``: the run does not end at rest before that many node ticks (long runs: load, soak).
    ``restart_node_at``: the controller node is killed (SIGKILL) after its command of that tick and
    restarted ``restart_gap_s`` later; it gets the current goal with start = 1. The handle and every switch
    position must be within the arm's reach (:func:`check_goal_reach`; ``check_goals=False`` sends them as
    given, to exercise the node's own checks). ``physics="mujoco"``: the joint server's physics backend
    (the model of :mod:`dsmod.loop.mjcf`, written into the run's folder; the grasp is judged physically,
    hoap2_sim/README.md). ``scene="tray"``: the two-arm tray task (the module docstring), ``handle`` the
    tray's centre.
    """
    return simulate(SimSpec.of(blob=blob, model=model, **kwargs), progress)


def compare(spec: SimSpec, gamma0: float | None = None, *, parallel: bool = True,
            progress: Say | None = None) -> dict[str, Any]:
    """The scene of ``spec`` with modulation (``gamma0``, default the blob's γ0) and without (γ0 = 0).

    The parameters come from the spec's blob, else its model, else a model trained on its demonstrations,
    exported once for both runs. The two runs are independent loops, each in a private network namespace
    of its own, side by side (``parallel``; a signal stops both at once). Returns ``{"handle", "gamma0",
    "modulated": SimResult, "unmodulated": SimResult}`` (:func:`compare_to_dict` makes it JSON; written to
    ``spec.json_path`` if set)."""
    from ..core.export import parse_blob

    say = progress or (lambda _msg: None)
    _checked(spec)
    with tempfile.TemporaryDirectory(prefix="dsmod-compare-") as tmp:
        if spec.blob is None:
            spec = _exported(spec, Path(tmp) / "params.bin", "f64", say)
        elif not Path(spec.blob).is_file():
            raise ValueError(f"{spec.blob}: no such blob file")
        blob = Path(str(spec.blob))
        g_mod = float(parse_blob(blob.read_bytes()).gamma0) if gamma0 is None else float(gamma0)
        if g_mod == 0.0:
            raise ValueError("--compare: the modulated run needs gamma0 > 0 (the other one is gamma0 = 0)")
        both = [spec.replace(gamma0=g_mod, json_path=None), spec.replace(gamma0=0.0, json_path=None)]
        labels = [" (modulated)", " (unmodulated)"]
        if parallel:
            mod, flat = _run_all(both, say, labels, checked=True)
        else:
            (mod,) = _run_all(both[:1], say, labels[:1], checked=True)
            (flat,) = _run_all(both[1:], say, labels[1:], checked=True)
    out = {"handle": mod.handle, "gamma0": g_mod, "modulated": mod, "unmodulated": flat}
    if spec.json_path is not None:
        Path(spec.json_path).write_text(json.dumps(compare_to_dict(out, with_trace=spec.record), indent=1) + "\n")
    return out


def run_compare(blob: str | os.PathLike[str] | None = None, model: Any = None, *, gamma0: float | None = None,
                parallel: bool = True, progress: Say | None = None, **kwargs: Any) -> dict[str, Any]:
    """:func:`compare` of ``SimSpec.of(blob=blob, model=model, **kwargs)``: the same scene with modulation
    (``gamma0``, default the model's γ0) and without (γ0 = 0); the other keywords are the spec's fields
    (``json_path``, ``record``, ``demos``, ``n_components``, ``handle``, ...)."""
    return compare(SimSpec.of(blob=blob, model=model, **kwargs), gamma0, parallel=parallel, progress=progress)


def _with_spec_signature(func: Callable[..., Any], before: Sequence[inspect.Parameter]) -> None:
    """Give ``func`` (``blob, model, *, ..., **kwargs``) the signature its keywords have: ``before``, then every
    field of SimSpec, keyword-only with its default (so that inspect.signature lists them)."""
    P = inspect.Parameter
    names = {p.name for p in before}
    params = [P("blob", P.POSITIONAL_OR_KEYWORD, default=None), P("model", P.POSITIONAL_OR_KEYWORD, default=None),
              *before]
    for f in dataclasses.fields(SimSpec):
        if f.name not in ("blob", "model") and f.name not in names:
            params.append(P(f.name, P.KEYWORD_ONLY, default=f.default, annotation=f.type))
    func.__signature__ = inspect.Signature(params, return_annotation=inspect.signature(func).return_annotation)  # type: ignore[attr-defined]


_with_spec_signature(run_sim, [inspect.Parameter("progress", inspect.Parameter.KEYWORD_ONLY, default=None)])
_with_spec_signature(run_compare, [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d)
                                   for n, d in (("gamma0", None), ("parallel", True), ("progress", None))])


def compare_to_dict(cmp: dict[str, Any], with_trace: bool = False) -> dict[str, Any]:
    """The result of :func:`run_compare` as plain JSON-able data."""
    return {"handle": list(cmp["handle"]), "gamma0": cmp["gamma0"],
            "modulated": cmp["modulated"].to_dict(with_trace=with_trace),
            "unmodulated": cmp["unmodulated"].to_dict(with_trace=with_trace)}


def compare_table(cmp: dict[str, Any]) -> str:
    """Both results of :func:`run_compare` side by side, one row per figure."""
    a: SimResult = cmp["modulated"]
    b: SimResult = cmp["unmodulated"]

    def mm(v: float | None) -> str:
        return "-" if v is None or not math.isfinite(v) else f"{1000 * v:.1f}"

    rows = [
        ("", f"modulated (gamma0 = {cmp['gamma0']:g})", "unmodulated (gamma0 = 0)"),
        ("success (grasp)", "yes" if a.success else "no", "yes" if b.success else "no"),
        ("outcome", a.outcome, b.outcome),
        ("first grasp flag at tick", str(a.grasp_tick) if a.grasp_tick is not None else "-",
         str(b.grasp_tick) if b.grasp_tick is not None else "-"),
        ("final error [mm]", mm(a.final_error), mm(b.final_error)),
        ("contact ticks", str(a.contact_ticks), str(b.contact_ticks)),
        ("max penetration [mm]", mm(a.max_penetration), mm(b.max_penetration)),
        ("ticks", str(a.ticks), str(b.ticks)),
        ("deadline misses", str(a.deadline_misses), str(b.deadline_misses)),
    ]
    if a.scene == "tray":
        rows.insert(5, ("final error left / right hand [mm]", " / ".join(mm(v) for v in a.hands_error),
                        " / ".join(mm(v) for v in b.hands_error)))
    if a.physics != "kinematic":
        rows += [("bucket displacement [mm]", mm(a.bucket_displacement), mm(b.bucket_displacement)),
                 ("bucket tilt [deg]", f"{math.degrees(a.bucket_tilt):.1f}", f"{math.degrees(b.bucket_tilt):.1f}"),
                 ("peak contact force [N]", f"{a.peak_contact_force:.2f}", f"{b.peak_contact_force:.2f}")]
    if a.obstacles or a.obstacles_used or b.obstacles_used:
        rows += [("obstacles used by the node", str(a.obstacles_used), str(b.obstacles_used)),
                 ("min clearance [mm]", mm(a.min_clearance), mm(b.min_clearance))]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [f"{r[0]:<{w[0]}}  {r[1]:>{w[1]}}  {r[2]:>{w[2]}}" for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    h = ", ".join(f"{v:.3f}" for v in cmp["handle"])
    where = "tray centre" if a.scene == "tray" else "bucket handle"
    head = f"{where} at ({h}) m, {'lockstep' if a.lockstep else 'real time'}, {a.physics} joint server"
    if a.obstacles:
        head += f"\nobstacles: {'; '.join(a.obstacles)} (avoid {'on' if a.avoid else 'off'})"
    if a.out_of_reach:
        head += (f"\nthe goal is out of reach within the joint limits: IK residual {1000 * a.ik_residual:.1f} mm")
    return head + "\n" + "\n".join(lines)


# ---- entry point inside the namespace ----------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.sim --inside RUN.json``: the orchestrator inside the namespace (the command
    line is :mod:`dsmod.cli.sim`); RUN.json holds the spec and the plan, the result goes to the plan's
    ``out``."""
    return inside_main(argv, "dsmod.loop.sim", "dsmod sim", _inside_payload, say_interrupted=True)


if __name__ == "__main__":
    sys.exit(main())
