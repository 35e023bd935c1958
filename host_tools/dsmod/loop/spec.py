"""What one run of the LCM loop is: :class:`SimSpec`, typed, validated once, serialised once.

A :class:`SimSpec` names everything a run of ``dsmod sim`` depends on: the controller's parameters (a blob,
a model file or the demonstrations to train on), the scene and its robot, the goal (the bucket handle or
the tray's centre), the start posture, the clock and modulation of the controller, γ0, the scheduled
perturbations and target switches, the obstacles and whether the node avoids them, the joint server's
plant (kinematic or MuJoCo), lockstep or real time, the tick limit, the channels and what is logged. Each
default lives here once; the command line (:mod:`dsmod.cli.sim`), the γ tuner (:mod:`dsmod.apps.tune`) and
:func:`dsmod.loop.sim.run_sim` build one, and the orchestrator inside the private network namespace reads
it back from JSON (:meth:`SimSpec.to_dict` / :meth:`SimSpec.from_dict`, exact: floats round-trip).

Construction validates every field (a ValueError of one line naming the option) against the scene's robot
(:func:`scene_robot`, loaded once per process): the start posture within the joint limits, the handle and
every switch within the arm's reach, perturbations of existing joints, obstacles the avoidance stage
accepts. :meth:`SimSpec.of` takes the loose forms of the Python API and the command line (lists, the
``--perturb`` / ``--switch`` / ``--obstacle`` strings) and converts them.

:class:`RecordSpec` is the same for ``dsmod demos record`` (:mod:`dsmod.loop.record`). Both serialise with
:func:`to_jsonable` / :func:`from_jsonable`, which read the dataclass's own type hints.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..core import events
from ..core import modulation as modes
from ..core.controller import CLOCKS
from ..core.limits import MAX_GAMMA0, MAX_OBSTACLES, MAX_RUN_TICKS
from ..core.obstacles import Obstacle, parse_obstacle, validate_obstacles
from ..core.paths import REPO
from ..core.robot import ROBOT_FILE, Robot, load_robot
from .channels import CHANNELS
from .preflight import GOAL_MISSED_M, check_posture
from .repertoire import Step, sequence_max_ticks
from .repertoire import check_spec as check_repertoire
from .teacher import HANDLE, HOAP2_ROBOTS, TRAY_CENTER, TRAY_HALF_WIDTH, bucket_reach_residual, default_bucket_handle

__all__ = [
    "DEFAULT_BUCKET_YAW",
    "DEFAULT_DEMOS",
    "DEFAULT_HANDLE",
    "DEFAULT_HANDLE_SHIFT",
    "DEFAULT_MAX_TICKS_FACTOR",
    "DEFAULT_RECORD_N",
    "DEFAULT_RECORD_SEED",
    "DEFAULT_SCENE_DEMOS",
    "NETWORKS",
    "PHYSICS",
    "SCENES",
    "SCENE_ROBOT",
    "SHIPPED_ROBOT_FILES",
    "Perturbation",
    "RobotRef",
    "RecordSpec",
    "SimSpec",
    "Switch",
    "check_goal_reach",
    "check_posture",
    "from_jsonable",
    "parse_perturb",
    "parse_switch",
    "resolve_robot",
    "scene_robot",
    "to_jsonable",
]

DEFAULT_DEMOS = REPO / "data" / "bucket" / "demos.lcmlog"
DEMONSTRATED_HANDLE = HANDLE  # the teacher's handle
DEFAULT_HANDLE_SHIFT = (0.0, 0.03, 0.0)  # "a position moved from the demonstrated one"
DEFAULT_HANDLE = tuple(float(a + b) for a, b in zip(DEMONSTRATED_HANDLE, DEFAULT_HANDLE_SHIFT, strict=True))
DEFAULT_BUCKET_YAW = math.pi / 2  # the handle bar along y (hoap2_sim's default)
PHYSICS = ("kinematic", "mujoco")  # the joint server's plants (hoap2_sim --physics)
SCENE_ROBOT = {"bucket": "hoap2", "tray": "hoap2_bimanual"}  # the joint server's scenes and their robots
SCENES = tuple(SCENE_ROBOT)
DEFAULT_SCENE_DEMOS = {"bucket": DEFAULT_DEMOS, "tray": REPO / "data" / "tray" / "demos.lcmlog"}
#: where the processes talk: a private network namespace of the run's own, or the real network (a real robot)
NETWORKS = ("netns", "real")
DEFAULT_MAX_TICKS_FACTOR = 5  # tick limit = factor · T (an approach from above comes to rest after ~4.3 T)
DEFAULT_WALL_LIMIT_S = 120.0  # real time: the run ends after this long
DEFAULT_TIMEOUT_S = 300.0  # the whole run, start-up included
DEFAULT_RECORD_N = 6  # dsmod demos record: demonstrations
DEFAULT_RECORD_SEED = 7  # and the teacher's seed (the shipped log's)


#: robots shipped as description files beside the package's Hoap2 (``dsmod sim --robot NAME``)
SHIPPED_ROBOT_FILES = {"panda": REPO / "data" / "robots" / "panda.json"}


@functools.lru_cache(maxsize=8)
def scene_robot(scene: str) -> Robot:
    """The robot of a scene (:data:`SCENE_ROBOT`), loaded once per process."""
    if scene not in SCENE_ROBOT:
        raise ValueError(f"--scene must be one of {', '.join(SCENES)}, got {scene!r}")
    return load_robot(SCENE_ROBOT[scene])


@dataclass(frozen=True)
class RobotRef:
    """The robot a run drives: the description (``robot``), the file the joint server reads it from
    (``hoap2_sim --robot-file FILE --robot NAME``) and the reference :func:`~dsmod.core.robot.load_robot` takes
    (``load``: what training and reading demonstrations are given, a name of the package's file or
    ``FILE.json:NAME``)."""

    robot: Robot
    file: Path
    load: str

    @property
    def shipped(self) -> bool:
        """One of the package's Hoap2 descriptions (the robots of the shipped scenes, their logs, MuJoCo's
        masses)."""
        return self.file == ROBOT_FILE and self.robot.name in HOAP2_ROBOTS


def _robot_path(ref: str) -> str:
    """``FILE.json[:NAME]`` with FILE absolute (the orchestrator inside the namespace reads it too)."""
    path, sep, name = ref.partition(":") if ".json:" in ref else (ref, "", "")
    return os.path.abspath(path) + sep + name


@functools.lru_cache(maxsize=16)
def resolve_robot(ref: str | None, scene: str = "bucket") -> RobotRef:
    """The robot of ``dsmod sim --robot REF`` for ``scene``: None, the scene's (:data:`SCENE_ROBOT`); a name of
    the package's description file (hoap2, hoap2_bimanual) or of :data:`SHIPPED_ROBOT_FILES` (panda); or a
    description file ``FILE.json`` (its one robot) / ``FILE.json:NAME`` (``dsmod robot import`` writes
    them). ValueError (one line) for anything else."""
    if ref is None:
        return RobotRef(scene_robot(scene), ROBOT_FILE, SCENE_ROBOT[scene])
    if ref in SHIPPED_ROBOT_FILES:
        path = str(SHIPPED_ROBOT_FILES[ref])
        return RobotRef(load_robot(path), Path(path), path)
    if ".json" in ref:
        load = _robot_path(ref)
        robot = load_robot(load)
        return RobotRef(robot, Path(load.partition(".json")[0] + ".json"), load)
    try:
        robot = load_robot(ref)
    except ValueError:
        known = ", ".join([*SCENE_ROBOT.values(), *SHIPPED_ROBOT_FILES])
        raise ValueError(f"--robot: unknown robot {ref!r} (one of {known}, or a description file FILE.json[:NAME] "
                         "of dsmod robot import)") from None
    return RobotRef(robot, ROBOT_FILE, ref)


@functools.lru_cache(maxsize=64)
def _reach_residual(load: str, handle: tuple[float, ...]) -> float:
    return bucket_reach_residual(load, handle)


def check_scene_reach(handle: Sequence[float], ref: RobotRef, what: str = "--handle") -> None:
    """ValueError (one line) unless the hand of ``ref``'s robot reaches the bucket handle from above: the
    teacher's IK along the way from the hand at rest to above the handle and down onto it
    (:func:`~dsmod.loop.teacher.bucket_reach_residual`) within GOAL_MISSED_M."""
    res = _reach_residual(ref.load, tuple(float(v) for v in handle))
    if res > GOAL_MISSED_M:
        raise ValueError(f"{what} ({', '.join(f'{v:g}' for v in handle)}) is out of reach of {ref.robot.name}'s "
                         f"hand from above: the IK stays {1000 * res:.1f} mm from the way down onto it (place the "
                         "bucket nearer, e.g. with --bucket-at)")


# ---- schedules ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Perturbation:
    """A push at controller tick ``tick``: joint offsets (rad), added once (``duration_s`` = 0) or spread
    over ``duration_s`` (the joint server's KIND_OFFSET). With ``hold`` (joint indices) the joint server
    instead freezes those joints where they are for ``duration_s`` (KIND_HOLD; ``offsets`` unused)."""

    tick: int
    offsets: dict[int, float]
    duration_s: float = 0.0
    hold: tuple[int, ...] = ()


@dataclass(frozen=True)
class Switch:
    """A target switch at controller tick ``tick``: the new handle position (goal x)."""

    tick: int
    x: tuple[float, ...]


def parse_perturb(text: str, robot: Robot | None = None) -> Perturbation:
    """A ``--perturb`` of the events grammar (:mod:`dsmod.core.events`: ``TICK:J=D,...[@SECONDS]``, joint J by
    index or name, D in rad; ``TICK:D0,D1,...[@SECONDS]`` in joint order; ``TICK:hold@SECONDS`` holds every
    joint of the arm) → :class:`Perturbation`. TICK >= 1."""
    ev = events.parse_perturb(text, joint_names=robot.joint_names if robot is not None else (),
                              n_joints=robot.n_joints if robot is not None else None, first=1)
    if ev.hold:
        if robot is None:
            raise ValueError("--perturb: hold needs the robot (its joints)")
        return Perturbation(ev.tick, {}, ev.duration, tuple(range(robot.n_joints)))
    return Perturbation(ev.tick, ev.offsets, ev.duration)


def parse_switch(text: str) -> Switch:
    """A ``--switch`` of the events grammar (``TICK:X,Y,Z`` or ``TICK:x=X,Y,Z``, TICK >= 1) → :class:`Switch`
    (the LCM loop moves the end-effector target only)."""
    tick, goal = events.parse_switch(text, first=1)
    if "theta" in goal:
        raise ValueError(f"--switch: the LCM loop switches the end-effector target only (x), got {text!r}")
    x = goal["x"]
    if len(x) != 3:
        raise ValueError(f"--switch position: expected 3 numbers, got {len(x)} in {text!r}")
    return Switch(tick, x)


# ---- checks against the robot -----------------------------------------------------------------------------
def check_goal_reach(x: Sequence[float], robot: Robot, what: str) -> None:
    """ValueError (one line) if the goal x (3 numbers per end-effector, from the first) is out of reach of
    its end-effector whatever the joints do (:meth:`Robot.reach`): the node would reject it, or drive
    towards it for ever."""
    xs = np.asarray(x, dtype=float).reshape(-1, 3)
    reach = robot.reach()
    for e, xe in enumerate(xs):
        d = float(np.linalg.norm(xe))
        r = float(reach[e])
        if not d <= r:
            hand = "" if len(xs) == 1 else f" (hand {e})"
            raise ValueError(f"{what}{hand} ({', '.join(f'{v:g}' for v in xe)}) is {d:.3g} m from the base of "
                             f"{robot.name}, out of the arm's reach ({r:.3g} m)")


# ---- serialisation -------------------------------------------------------------------------------------
T = TypeVar("T")


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data of a spec: dataclasses as dicts of their fields, tuples as lists, enums as ints,
    dict keys as strings, paths as strings."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, IntEnum):
        return int(obj)
    if isinstance(obj, (tuple, list)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise ValueError(f"cannot serialise a {type(obj).__name__} into a run's spec")


def from_jsonable(tp: Any, value: Any) -> Any:
    """The inverse of :func:`to_jsonable` for a value of type ``tp`` (a dataclass, an enum, ``X | None``,
    ``tuple[X, ...]``, ``tuple[X, Y]``, ``dict[K, V]``, bool, int, float, str)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return from_jsonable(a, value)
            except (TypeError, ValueError, KeyError) as exc:
                errors.append(str(exc))
        raise ValueError(f"{value!r} is none of {tp}: {'; '.join(errors)}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_jsonable(args[0], v) for v in value)
        if len(args) != len(value):
            raise ValueError(f"expected {len(args)} items, got {len(value)}")
        return tuple(from_jsonable(a, v) for a, v in zip(args, value, strict=True))
    if origin is dict:
        kt, vt = typing.get_args(tp)
        if not isinstance(value, dict):
            raise TypeError(f"expected an object, got {value!r}")
        # JSON keys are strings: an int key is read back from its decimal form
        return {(int(k) if kt is int else from_jsonable(kt, k)): from_jsonable(vt, v) for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise TypeError(f"expected an object for {tp.__name__}, got {value!r}")
        hints = typing.get_type_hints(tp)
        known = {f.name for f in dataclasses.fields(tp) if f.init}
        unknown = set(value) - known
        if unknown:
            raise KeyError(f"{tp.__name__}: unknown fields {sorted(unknown)}")
        return tp(**{k: from_jsonable(hints[k], v) for k, v in value.items()})
    if isinstance(tp, type) and issubclass(tp, IntEnum):
        return tp(int(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise TypeError(f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise TypeError(f"expected a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"cannot read a {tp} from a run's spec")


def _spec_from_dict(cls: type[T], d: Mapping[str, Any]) -> T:
    out: T = from_jsonable(cls, dict(d))
    return out


# ---- the spec of one run -------------------------------------------------------------------------------
def _opt_path(v: str | os.PathLike[str] | None) -> str | None:
    return None if v is None else os.fspath(v)


def _floats(v: Sequence[float] | None) -> tuple[float, ...] | None:
    return None if v is None else tuple(float(x) for x in v)


@dataclass(frozen=True)
class SimSpec:
    """One run of the LCM loop (the module docstring). Every field has its default here; construction
    validates the whole spec (ValueError, one line). ``blob`` (a parameter blob file) wins over ``model`` (a
    model file, or a :class:`~dsmod.Model` in memory: exported for the run; a spec holding one cannot be
    serialised), which wins over training on ``demos`` (default: the scene's shipped log) with
    ``n_components`` (default: by BIC)."""

    # -- the controller's parameters
    blob: str | None = None
    model: Any = None  # a model file (str) or a dsmod.Model
    demos: str | None = None
    n_components: int | None = None
    # -- the scene and the task
    scene: str = "bucket"
    robot_ref: str | None = None  # the robot (resolve_robot): None the scene's; a name or FILE.json[:NAME]
    handle: tuple[float, ...] | None = None  # the bucket handle / the tray's centre; None: the scene's default
    bucket_yaw: float = DEFAULT_BUCKET_YAW
    start_posture: tuple[float, ...] | None = None  # None: the robot's rest posture
    check_goals: bool = True  # the handle and every switch within the arm's reach
    # -- the controller (None: the blob's)
    gamma0: float | None = None
    modulation: str | None = None
    clock: str | None = None  # of the blob exported here; a given blob must have it
    rho_full: float | None = None
    # -- events
    perturb: tuple[Perturbation, ...] = ()
    switch: tuple[Switch, ...] = ()
    # -- the motor repertoire (docs/repertoire.md, dsmod.loop.repertoire): more skills (name, blob / model file /
    #    demonstrations), the node's name of the first one, and a sequence of steps the node runs by itself
    #    (sent instead of the one goal)
    skills: tuple[tuple[str, str], ...] = ()
    skill_name: str | None = None
    sequence: tuple[Step, ...] = ()
    # -- obstacles: extra objects in the joint server's scene; with avoid it publishes them and the scene's
    #    own (the bucket's), and the node avoids them; avoid False: the node as before the avoidance stage
    obstacles: tuple[Obstacle, ...] = ()
    avoid: bool = True
    # -- the plant and the clock
    physics: str = "kinematic"
    lockstep: bool = True
    gate: bool = True  # lockstep: the orchestrator forwards each node command (events land on their tick)
    max_ticks: int | None = None  # None: DEFAULT_MAX_TICKS_FACTOR · T
    min_ticks: int | None = None  # the run does not end at rest before this many ticks
    timeout_ms: float | None = None  # node's joint-state timeout (None: 1000 in lockstep, 100 in real time)
    period_ms: float | None = None  # None: the blob's tick
    stop_on_grasp: bool = False
    wall_limit_s: float = DEFAULT_WALL_LIMIT_S
    timeout_s: float = DEFAULT_TIMEOUT_S
    # -- fault injection
    restart_sim_at: int | None = None
    restart_node_at: int | None = None
    restart_gap_s: float | None = None  # None: three node timeouts
    # -- processes and network
    network: str = "netns"
    with_sim: bool = True
    lcm_url: str | None = None
    channels: tuple[tuple[str, str], ...] = ()  # overrides of dsmod.loop.channels.CHANNELS (key, channel)
    node_bin: str | None = None
    sim_bin: str | None = None
    sim_args: tuple[str, ...] = ()
    # -- what is kept
    log: str | None = None  # lcm-logger records every message here
    json_path: str | None = None  # the result as JSON
    record: bool = False  # the per-tick trace in the result
    quiet: bool = True  # children print nothing to their logs

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name in ("blob", "demos", "log", "json_path", "node_bin", "sim_bin", "lcm_url"):
            put(name, _opt_path(getattr(self, name)))
        if self.robot_ref is not None:
            ref = os.fspath(self.robot_ref)
            put("robot_ref", _robot_path(ref) if ".json" in ref else ref)
        if isinstance(self.model, os.PathLike):
            put("model", os.fspath(self.model))
        put("handle", _floats(self.handle))
        put("start_posture", _floats(self.start_posture))
        put("bucket_yaw", float(self.bucket_yaw))
        for name in ("gamma0", "rho_full", "timeout_ms", "period_ms", "restart_gap_s"):
            v = getattr(self, name)
            put(name, None if v is None else float(v))
        put("perturb", tuple(self.perturb))
        put("switch", tuple(self.switch))
        put("skills", tuple((str(k), os.fspath(v)) for k, v in self.skills))
        put("sequence", tuple(self.sequence))
        put("obstacles", tuple(self.obstacles))
        put("channels", tuple((str(k), str(v)) for k, v in self.channels))
        put("sim_args", tuple(str(a) for a in self.sim_args))
        self._validate()

    # -- validation: every rule once
    def _validate(self) -> None:
        if self.scene not in SCENES:
            raise ValueError(f"--scene must be one of {', '.join(SCENES)}, got {self.scene!r}")
        if self.network not in NETWORKS:
            raise ValueError(f"network must be 'netns' or 'real', got {self.network!r}")
        if self.physics not in PHYSICS:
            raise ValueError(f"--physics must be one of {', '.join(PHYSICS)}, got {self.physics!r}")
        if self.scene == "tray" and self.physics != "kinematic":
            raise ValueError("--scene tray: the kinematic joint server only (no --physics mujoco)")
        ref = self.robot_info
        hands = 2 if self.scene == "tray" else 1
        if ref.robot.n_effectors != hands:
            raise ValueError(f"--robot {ref.robot.name}: the {self.scene} scene needs a robot with "
                             f"{'two end-effectors' if hands == 2 else 'one end-effector'}, it has "
                             f"{ref.robot.n_effectors}")
        if self.physics != "kinematic" and not ref.shipped:
            raise ValueError(f"--physics {self.physics}: the MuJoCo model has the Hoap2's masses only "
                             f"(dsmod.loop.mjcf); {ref.robot.name} runs on the kinematic joint server")
        if self.modulation is not None and not modes.is_known(self.modulation):
            raise ValueError(f"--modulation must be one of {', '.join(modes.names())}, got {self.modulation!r}")
        if self.clock is not None and self.clock not in CLOCKS:
            raise ValueError(f"--clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if self.rho_full is not None and not (math.isfinite(self.rho_full) and 0.0 < self.rho_full <= 1.0):
            raise ValueError(f"--rho-full must be in (0, 1], got {self.rho_full:g}")
        if self.gamma0 is not None and not (math.isfinite(self.gamma0) and 0.0 <= self.gamma0 <= MAX_GAMMA0):
            raise ValueError(f"--gamma0 must be finite and in [0, {MAX_GAMMA0:g}], got {self.gamma0:g}")
        if self.skills or self.sequence or self.skill_name is not None:
            check_repertoire(self)
        if self.max_ticks is not None and not 1 <= self.max_ticks <= MAX_RUN_TICKS:
            raise ValueError(f"--max-ticks must be in 1..{MAX_RUN_TICKS}, got {self.max_ticks}")
        if self.min_ticks is not None and not 0 <= self.min_ticks <= MAX_RUN_TICKS:
            raise ValueError(f"min_ticks must be in 0..{MAX_RUN_TICKS}, got {self.min_ticks}")
        for name in ("timeout_ms", "period_ms"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"--{name.replace('_', '-')} must be finite and > 0, got {v:g}")
        if self.n_components is not None and self.n_components < 1:
            raise ValueError(f"-K must be at least 1, got {self.n_components}")
        if self.handle is not None and (len(self.handle) != 3 or not all(math.isfinite(v) for v in self.handle)):
            raise ValueError(f"handle needs 3 finite numbers, got {self.handle}")
        robot = self.robot
        if self.start_posture is not None:
            check_posture(self.start_posture, robot, "--start-posture")
        for p in self.perturb:
            if not isinstance(p, Perturbation):
                raise ValueError(f"--perturb: expected a Perturbation, got {p!r}")
            if p.tick < 1:
                raise ValueError(f"--perturb: tick must be >= 1, got {p.tick}")
            bad = [j for j in (*p.offsets, *p.hold) if not 0 <= j < robot.n_joints]
            if bad:
                raise ValueError(f"--perturb at tick {p.tick}: joint {bad[0]} is not one of {robot.name}'s "
                                 f"{robot.n_joints} joints")
        for s in self.switch:
            if not isinstance(s, Switch) or len(s.x) != 3 or s.tick < 1:
                raise ValueError(f"--switch: expected a tick >= 1 and 3 numbers, got {s!r}")
        if self.obstacles:
            if not all(isinstance(o, Obstacle) for o in self.obstacles):
                raise ValueError("--obstacle: expected Obstacle objects (dsmod.core.obstacles.parse_obstacle)")
            validate_obstacles(self.obstacles, MAX_OBSTACLES)
        if self.check_goals:
            check_goal_reach(self.goal, robot, "--handle")
            for s in self.switch:
                check_goal_reach(s.x, robot, f"--switch at tick {s.tick}")
            if not ref.shipped:  # a robot of its own: the bucket where its hand comes down onto it
                check_scene_reach(self.goal, ref)
        unknown = [k for k, _ in self.channels if k not in CHANNELS]
        if unknown:
            raise ValueError(f"channels: unknown key {unknown[0]!r} (one of {', '.join(CHANNELS)})")

    # -- what follows from it
    @property
    def robot_info(self) -> RobotRef:
        """The run's robot, its file and load reference (:func:`resolve_robot`)."""
        return resolve_robot(self.robot_ref, self.scene)

    @property
    def robot(self) -> Robot:
        """The run's robot: ``robot_ref``'s, by default the scene's (:func:`scene_robot`)."""
        return self.robot_info.robot

    @property
    def demonstrated_handle(self) -> tuple[float, ...]:
        """Where the bucket teacher demonstrates the grasp for the run's robot
        (:func:`~dsmod.loop.teacher.default_bucket_handle`: the Hoap2's :data:`DEMONSTRATED_HANDLE`)."""
        ref = self.robot_info
        return DEMONSTRATED_HANDLE if ref.shipped else default_bucket_handle(ref.robot)

    @property
    def handle_or_default(self) -> tuple[float, ...]:
        """The handle (tray: the tray's centre), or the scene's default: for the bucket the demonstrated handle
        moved by :data:`DEFAULT_HANDLE_SHIFT` (the Hoap2's :data:`DEFAULT_HANDLE`)."""
        if self.handle is not None:
            return self.handle
        if self.scene == "tray":
            return tuple(float(v) for v in TRAY_CENTER)
        if self.robot_info.shipped:
            return tuple(float(v) for v in DEFAULT_HANDLE)
        return tuple(float(a + b) for a, b in zip(self.demonstrated_handle, DEFAULT_HANDLE_SHIFT, strict=True))

    @property
    def goal(self) -> tuple[float, ...]:
        """The goal x sent to the node: the handle, or (tray) both handles, left hand first (the tray's yaw
        turns them about its centre)."""
        h = self.handle_or_default
        if self.scene != "tray":
            return h
        d = np.array([math.cos(self.bucket_yaw), math.sin(self.bucket_yaw), 0.0])
        c = np.array(h)
        return tuple(float(v) for v in np.concatenate([c + TRAY_HALF_WIDTH * d, c - TRAY_HALF_WIDTH * d]))

    @property
    def posture(self) -> tuple[float, ...]:
        """The start posture, or the robot's rest posture."""
        if self.start_posture is not None:
            return self.start_posture
        return tuple(float(v) for v in self.robot.rest)

    @property
    def channel_map(self) -> dict[str, str]:
        """Every channel of the run: :data:`~dsmod.loop.channels.CHANNELS` with the spec's overrides."""
        return {**CHANNELS, **dict(self.channels)}

    @property
    def taught(self) -> bool:
        """The run trains on demonstrations the bucket teacher makes for its robot: neither blob, model nor
        demonstrations given, and a robot without a shipped log (any but the Hoap2s)."""
        return self.blob is None and self.model is None and not self.demos and not self.robot_info.shipped

    @property
    def demos_or_default(self) -> Path:
        return Path(self.demos) if self.demos else DEFAULT_SCENE_DEMOS[self.scene]

    def ticks_limit(self, T: int) -> int:
        """The tick limit for a model of T ticks."""
        if self.max_ticks is None and self.sequence:
            return sequence_max_ticks(self.sequence, T)
        return self.max_ticks if self.max_ticks is not None else DEFAULT_MAX_TICKS_FACTOR * T

    def node_timeout_ms(self) -> float:
        """The node's joint-state timeout: lockstep gets a generous one, so that a slow machine never holds
        spuriously."""
        return self.timeout_ms if self.timeout_ms is not None else (1000.0 if self.lockstep else 100.0)

    def replace(self, **changes: Any) -> SimSpec:
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- the loose forms of the API and the command line
    @classmethod
    def of(cls, *, perturb: Sequence[Perturbation | str] = (), switch: Sequence[Switch | str] = (),
           obstacles: Sequence[Obstacle | str] = (), **kw: Any) -> SimSpec:
        """A spec from the keywords of :func:`dsmod.loop.sim.run_sim`: ``perturb``, ``switch`` and
        ``obstacles`` may be the command-line strings (parsed against the scene's robot)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kw) - names)
        if unknown:
            raise TypeError(f"SimSpec: unknown keyword {unknown[0]!r}")
        robot = resolve_robot(kw.get("robot_ref"), str(kw.get("scene", "bucket"))).robot
        return cls(perturb=tuple(p if isinstance(p, Perturbation) else parse_perturb(p, robot) for p in perturb),
                   switch=tuple(s if isinstance(s, Switch) else parse_switch(s) for s in switch),
                   obstacles=tuple(o if isinstance(o, Obstacle) else parse_obstacle(o) for o in obstacles),
                   **kw)

    # -- JSON, for the orchestrator in the namespace and for the record
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data; :meth:`from_dict` reads it back to an equal spec. A model in memory cannot be
        serialised (export it to a blob first: the run does)."""
        if self.model is not None and not isinstance(self.model, str):
            raise ValueError("a SimSpec with a Model in memory cannot be serialised: save it, or export a blob")
        d: dict[str, Any] = to_jsonable(self)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SimSpec:
        """The spec of :meth:`to_dict` (validated again)."""
        d = dict(d)
        model = d.pop("model", None)
        if model is not None and not isinstance(model, str):
            raise ValueError(f"spec: model must be a file name, got {model!r}")
        spec = _spec_from_dict(cls, d)
        return spec if model is None else spec.replace(model=model)


@dataclass(frozen=True)
class RecordSpec:
    """One recording of ``dsmod demos record`` (:func:`dsmod.loop.record.record_demos`), as the recorder
    inside the namespace reads it: the task, how many demonstrations with which seed, the scene, the clock,
    who writes the log and where, and the joint server's (and lcm-logger's) command lines."""

    workdir: str
    log: str
    result: str
    task: str = "bucket"
    n: int = DEFAULT_RECORD_N
    seed: int = DEFAULT_RECORD_SEED
    tick: float = 0.01
    lockstep: bool = True
    handle: tuple[float, ...] | None = None
    bucket_yaw: float = DEFAULT_BUCKET_YAW
    lcm_url: str | None = None
    logger: str = "inprocess"
    sim_argv: tuple[str, ...] = ()
    logger_argv: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = to_jsonable(self)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RecordSpec:
        return _spec_from_dict(cls, d)
