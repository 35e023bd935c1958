"""``dsmod sim``: the LCM simulation loop in one command, and its Python API :func:`run_sim`.

The orchestrator starts the Hoap2 joint server (``hoap2_sim``), the controller node (``dsm_node``) and, with
``log``, ``lcm-logger`` as child processes, sets the bucket scene, sends the goal (the bucket handle as the
grasp target), waits for the outcome (by default the loop at rest after the grasp, or the tick limit;
``stop_on_grasp``: the first grasp flag), stops every child, and returns a :class:`SimResult`; every node
command is checked for safety as it arrives. :func:`run_compare` (``dsmod sim --compare``) runs the same
scene with and without modulation, side by side. Everything runs inside one private network namespace of
its own by default (:mod:`dsmod.loop.netns`): the orchestrator re-executes itself there (``python -m dsmod.loop.sim
--inside SPEC``), so LCM's ``udpm`` never leaves the machine. ``network="real"`` uses the real network (a
real robot): then only the node is started unless ``with_sim``.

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
stops every child the same way. With ``$DSMOD_SIM_REPORT`` set to a file (a FIFO, for a supervisor or a test),
the orchestrator writes one line per event as it happens: ``orchestrator PID``, ``child NAME PID`` for each
child started, ``goal ID`` when the movement's goal is sent.

Scenes (``scene``, ``dsmod sim --scene``): ``"bucket"`` (default; the 5-DOF ``hoap2``, the goal the handle) or
``"tray"``, the two-arm task on the 9-DOF ``hoap2_bimanual``: ``handle`` is the tray's centre (default
:data:`~dsmod.loop.teacher.TRAY_CENTER`), the goal both handles (6-D, left hand first,
:func:`~dsmod.loop.teacher.tray_handles`), the model is trained on ``data/tray/demos.lcmlog`` by default, and
the joint server's tray scene judges both hands (``hoap2_sim --scene tray``; ``final_error`` is the larger of
the two hands' distances to their handles, ``hands_error`` both).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import events
from ..core.limits import MAX_GAMMA0, MAX_RUN_TICKS
from ..core.paths import REPO
from ..core.robot import ROBOT_FILE, Robot, load_robot
from . import netns
from .channels import CHANNELS
from .preflight import check_sim_inputs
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
from .teacher import HANDLE

__all__ = [
    "BOOT_TIMEOUT_S",
    "DEFAULT_BUCKET_YAW",
    "DEFAULT_DEMOS",
    "DEFAULT_HANDLE",
    "DEFAULT_HANDLE_SHIFT",
    "PHYSICS",
    "SCENES",
    "SCENE_ROBOT",
    "Perturbation",
    "SimResult",
    "Switch",
    "parse_perturb",
    "parse_switch",
    "compare_table",
    "compare_to_dict",
    "hoap2_sim_options",
    "node_real",
    "sim_control",
    "run_compare",
    "run_sim",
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
RESET_POSTURE_TOL_PHYSICS = 0.02  # rad: a physics reset's first state within this of the posture
CONVERGED_DTHETA = 1e-6  # rad per tick: the loop has come to rest
DEFAULT_MAX_TICKS_FACTOR = 4  # tick limit = factor · T
BOOT_TIMEOUT_S = 20.0
STALL_TIMEOUT_S = 10.0  # lockstep: no progress for this long is a failure
# lockstep: the node answers a start goal it takes with a command at once; the joint server republishes its
# state every 50 ms until then (its start guard). This many republished states without an answer: not taken.
GOAL_ANSWER_STATES = 100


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
        for key in ("handle", "goal", "hand_final", "hands_error"):
            d[key] = tuple(d.get(key, ()))
        return cls(**d)

    def __repr__(self) -> str:
        """One line: the outcome (what :meth:`summary` says), no trace."""
        return f"SimResult({self.summary()})"

    def summary(self) -> str:
        g = "model" if self.gamma0 is None else f"{self.gamma0:g}"
        # the goal differs from the handle after a target switch (the bucket does not move)
        near = not math.isfinite(self.goal_error) or abs(self.goal_error - self.final_error) < 1e-3
        goal = "" if near else f" ({1000 * self.goal_error:.1f} mm to the goal)"
        return (
            f"{'GRASP' if self.success else 'no grasp'} ({self.outcome}) gamma0={g}: "
            f"ticks {self.ticks}, final error {1000 * self.final_error:.1f} mm to the handle"
            f"{goal}, "
            f"contact ticks {self.contact_ticks}, max penetration {1000 * self.max_penetration:.1f} mm, "
            f"deadline misses {self.deadline_misses}, rejected {self.rejected_states}/{self.rejected_goals}, "
            f"timeouts {self.timeouts}"
            + ("" if self.physics == "kinematic" else
               f", bucket moved {1000 * self.bucket_displacement:.1f} mm (tilt "
               f"{math.degrees(self.bucket_tilt):.1f} deg), peak contact force {self.peak_contact_force:.2f} N")
        )


# ---- model / blob --------------------------------------------------------------------------------------
def _train_default(demos: Path, K: int | None, say: Callable[[str], None] | None = None,
                   robot: str = "hoap2") -> Any:
    from ..core.train import train
    from .lcmlog import load_demos

    say = say or (lambda _msg: None)
    t0 = time.monotonic()
    ds = load_demos(demos, robot=robot)
    say(f"training on {demos} ({len(ds)} demonstrations, "
        + ("K by BIC" if K is None else f"K = {K}") + ") ...")
    model = train(ds, n_components=K, robot=robot)
    say(f"trained: K = {model.n_components}, T = {model.n_steps} ticks ({time.monotonic() - t0:.1f} s)")
    return model


def _resolve_model(model: Any, demos: str | os.PathLike[str] | None, K: int | None,
                   say: Callable[[str], None], scene: str = "bucket") -> Any:
    """A Model: the one given, one loaded from a model file, or one trained on ``demos`` (default: the
    scene's shipped log) for the scene's robot."""
    if model is None:
        return _train_default(Path(demos) if demos else DEFAULT_SCENE_DEMOS[scene], K, say, SCENE_ROBOT[scene])
    if isinstance(model, (str, os.PathLike)):
        from ..core.model import Model

        say(f"loading the model {model}")
        return Model.load(model)
    return model


def _export_blob(model: Any, path: Path, real: str = "f64", clock: str | None = None,
                 rho_full: float | None = None) -> None:
    from ..core.controller import DEFAULT_CLOCK, DEFAULT_RHO_FULL
    from ..core.export import to_blob

    path.write_bytes(to_blob(model, real="f32" if real == "f32" else "f64", clock=clock or DEFAULT_CLOCK,
                             rho_full=DEFAULT_RHO_FULL if rho_full is None else float(rho_full)))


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


def node_real(node: Path) -> str | None:
    """The dsm_real ("f32"/"f64") the node was built with, from its build's facts
    (``<build>/firmware/dsm_build.json`` next to ``<build>/firmware/desktop/dsm_node``); None if unknown."""
    facts = node.parent.parent / "dsm_build.json"
    try:
        real = json.loads(facts.read_text()).get("real")
    except (OSError, ValueError, AttributeError):
        return None
    return real if real in ("f32", "f64") else None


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


# ---- the inside: runs in the namespace ---------------------------------------------------------------
def _lcm_types() -> Any:
    from .. import msg  # the message types of the LCM package dsm

    return msg


class _Loop:
    """The orchestrator's LCM side: subscriptions, the lockstep gate, schedules, outcome."""

    def __init__(self, spec: dict[str, Any], children: Children, robot: Robot) -> None:
        from . import lcmbus  # not lcm.LCM: its receiver dies of one malformed datagram (dsmod.loop.lcmbus)

        self.dsm = _lcm_types()
        self.spec = spec
        self.ch = {**CHANNELS, **spec.get("channels", {})}
        self.children = children
        self.robot = robot
        self.lc = lcmbus.LCM(spec.get("lcm_url") or "")
        self.lockstep = bool(spec["lockstep"])
        self.gate = self.lockstep and bool(spec.get("gate", True))
        self.tick_s = float(spec["tick"])
        self.T = int(spec["T"])
        self.state_msgs = 0
        self.last_state: Any = None
        self.last_task: Any = None
        self.last_status: Any = None
        self.commands = 0  # node commands seen (answered states)
        self.last_cmd: Any = None
        self.progress_t = time.monotonic()
        self.holding_ticks = 0
        self.max_timeouts = 0
        self.rejected_goals_seen = 0  # the node's count (a restarted node counts from 0 again)
        self.goal_failure: str | None = None  # set when the node rejects or cannot apply a goal we sent
        # schedules: tick -> list
        self.switches: dict[int, list[Switch]] = {}
        for s in spec.get("switch", []):
            sw = Switch(int(s["tick"]), tuple(s["x"]))
            self.switches.setdefault(sw.tick, []).append(sw)
        self.perturbs: dict[int, list[Perturbation]] = {}
        for p in spec.get("perturb", []):
            pt = Perturbation(int(p["tick"]), {int(k): float(v) for k, v in p["offsets"].items()},
                              float(p.get("duration_s", 0.0)), tuple(int(j) for j in p.get("hold", ())))
            self.perturbs.setdefault(pt.tick, []).append(pt)
        self.restart_at: int | None = spec.get("restart_sim_at")
        self.restart_node_at: int | None = spec.get("restart_node_at")
        self.node_restarted = False
        self.node_restart_pending = False
        self.status_msgs = 0
        self.restart_gap = float(spec.get("restart_gap_s", 0.5))
        self.sent_events: set[int] = set()
        self.goal = tuple(spec["handle"])
        self.goal_id = 0
        self.record = bool(spec.get("record"))
        self.trace: dict[str, Any] = {  # per-message lists, and the index of a node restart
            "state_utime": [], "state_position": [], "command_state_utime": [], "command_position": [],
            "command_velocity": [], "status_tick": [], "status_state": [], "status_gamma": [], "hand": [],
            "contact": [], "status_phase": [], "hands": [],
        }
        self.recent_states: OrderedDict[int, Any] = OrderedDict()
        self.model_tick = float(spec.get("model_tick", self.tick_s))
        self.lo = robot.lower + robot.limit_margin
        self.hi = robot.upper - robot.limit_margin
        self.step = robot.vmax * self.model_tick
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

    def _on_status(self, channel: str, data: bytes) -> None:
        msg = self.dsm.controller_status_t.decode(data)
        self.last_status = msg
        self.status_msgs += 1
        self.max_timeouts = max(self.max_timeouts, int(msg.timeouts))
        self._check_goal(msg)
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
        msg = self.dsm.joint_command_t.decode(data)
        self.last_cmd = msg
        self.commands += 1
        self.progress_t = time.monotonic()
        self._check_command(msg)
        if self.record:
            nj = msg.num_joints
            self.trace["command_state_utime"].append(int(msg.state_utime))
            self.trace["command_position"].append(list(msg.position[:nj]))
            self.trace["command_velocity"].append(list(msg.velocity[:nj]))
        if self.gate and not self.finished:
            # the command answers tick k = commands - 1; what is scheduled for tick k + 1 goes first
            self._events_for(self.commands)
            if self.restart_at is not None and not self.restarted and self.commands >= self.restart_at:
                self.restart_pending = True  # done by the main loop (no LCM re-entrancy in a handler)
                self.restarted = True
                return  # the command is lost with the joint server, as it would be
            self.lc.publish(self.ch["command"], data)
        elif (not self.gate and self.restart_at is not None and not self.restarted
              and self.commands >= self.restart_at):
            self.restart_pending = True
            self.restarted = True
        if (self.restart_node_at is not None and not self.node_restarted and not self.finished
                and self.commands >= self.restart_node_at):
            self.node_restart_pending = True  # the command was sent: the node dies after it
            self.node_restarted = True

    def _check_command(self, msg: Any) -> None:
        """The safety of one node command (see SimResult.unsafe_commands) and the tick interval."""
        self.checked += 1
        if self.prev_cmd_utime is not None:
            self.intervals.append(int(msg.utime) - self.prev_cmd_utime)
        self.prev_cmd_utime = int(msg.utime)
        rob = self.robot
        n = rob.n_joints
        why = ""
        if msg.num_joints != n:
            why = f"{msg.num_joints} joints"
        else:
            p = np.array(msg.position[:n])
            v = np.array(msg.velocity[:n])
            state = self.recent_states.get(int(msg.state_utime))
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
                why = "not finite"
            elif np.any(p < self.lo - 1e-9) or np.any(p > self.hi + 1e-9):
                why = "outside the joint limits"
            elif np.any(np.abs(v) * self.model_tick > self.step + 1e-9):
                why = "velocity over vmax"
            elif state is not None and np.any(np.abs(p - np.array(state)) > self.step + 1e-9):
                why = f"{float(np.max(np.abs(p - np.array(state)))):.3g} rad from its state"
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
                        yaw=self.spec.get("bucket_yaw", DEFAULT_BUCKET_YAW) if yaw is None else yaw)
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
        gamma0 = self.spec.get("gamma0")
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
        argv = list(self.spec["sim_argv"])
        if posture is not None:  # it comes up where the arm is (a posture that jumps is no joint state)
            argv += ["--start-posture", ",".join(f"{v:.17g}" for v in posture)]
        self.children.start("hoap2_sim", argv)
        n_before = self.state_msgs
        self.wait_for(lambda: self.state_msgs > n_before, BOOT_TIMEOUT_S, "restarted joint server",
                      ["hoap2_sim"])
        self.send_control(self.dsm.sim_control_t.CMD_RESET, self.spec["handle"], posture)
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
        self.children.start("dsm_node", self.spec["node_argv"])

        def republish() -> None:  # lockstep: the joint server waits for a command; have it republish its
            # state (CMD_MODE of the mode it is in re-arms its start guard and changes nothing else)
            if self.lockstep:
                self.send_control(self.dsm.sim_control_t.CMD_MODE, mode=self.dsm.joint_state_t.MODE_SERVO)

        self.wait_for(lambda: self.status_msgs > n_status and int(self.last_status.last_state_utime) >= utime,
                      BOOT_TIMEOUT_S, "the joint state at the restarted node", ["dsm_node"], poke=republish)
        self.send_goal(self.goal, start=True)
        self.progress_t = time.monotonic()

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


def _inside(spec: dict[str, Any]) -> dict[str, Any]:
    """Run the loop (in the namespace, or on the real network) and return the result as a dict."""
    t0 = time.monotonic()
    robot = load_robot(spec.get("robot", "hoap2"))
    workdir = Path(spec["workdir"])
    with signals_raise(), Children(workdir, quiet=spec.get("quiet", True)) as children:
        report(f"orchestrator {os.getpid()}")
        loop = _Loop(spec, children, robot)
        dsm = loop.dsm
        watch: list[str] = []
        if spec.get("log"):
            children.start("lcm-logger", spec["logger_argv"])
            watch.append("lcm-logger")
            time.sleep(0.2)  # the logger subscribes before anything is sent
        if spec["with_sim"]:
            children.start("hoap2_sim", spec["sim_argv"])
            watch.append("hoap2_sim")
            loop.wait_for(lambda: loop.state_msgs > 0, BOOT_TIMEOUT_S, "the first joint state", watch)
        children.start("dsm_node", spec["node_argv"])
        watch.append("dsm_node")
        loop.wait_for(lambda: loop.last_status is not None, BOOT_TIMEOUT_S, "the controller node", watch,
                      poke=None)
        if spec["with_sim"]:
            handle = spec["handle"]
            posture = spec.get("posture")
            n0 = loop.state_msgs

            # the kinematic joints stand exactly at the posture; physical ones sag under gravity from the first
            # internal step on (real time: before the first state is published)
            tol = 1e-6 if spec.get("physics", "kinematic") == "kinematic" else RESET_POSTURE_TOL_PHYSICS

            def reset_done() -> bool:
                t, s = loop.last_task, loop.last_state
                if loop.state_msgs <= n0 or t is None or s is None:
                    return False
                ok = max(abs(a - b) for a, b in zip(t.handle_position, handle, strict=True)) < 1e-9
                if posture is not None:
                    ok = ok and max(abs(a - b) for a, b in zip(s.position, posture, strict=False)) < tol
                return ok

            # once: the joint server is up and subscribed (its state arrived), and a reset that arrived late
            # must never hit a running movement
            loop.send_control(dsm.sim_control_t.CMD_MODE, mode=dsm.joint_state_t.MODE_SERVO)
            loop.send_control(dsm.sim_control_t.CMD_RESET, handle, posture)
            loop.wait_for(reset_done, BOOT_TIMEOUT_S, "the scene reset", watch)
        loop.mark_started()
        loop.send_goal(spec.get("goal") or spec["handle"], start=True)
        states_at_goal = loop.state_msgs
        report(f"goal {loop.goal_id}")
        max_ticks = int(spec["max_ticks"])
        min_ticks = int(spec.get("min_ticks") or 0)
        outcome = "tick_limit"
        k_end = None
        grasp_tick: int | None = None
        while True:
            loop.lc.handle_timeout(20)
            if loop.restart_pending:
                loop._restart_sim()
            if loop.node_restart_pending:
                loop._restart_node()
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
                if spec.get("stop_on_grasp", False):
                    outcome = "grasp"
                    break
            cmd = loop.last_cmd
            if (cmd is not None and k >= loop.T and st.state == dsm.controller_status_t.STATE_RUNNING
                    and max(abs(v) for v in cmd.velocity[: cmd.num_joints]) * loop.tick_s < CONVERGED_DTHETA
                    and k > max([0, *loop.switches, *loop.perturbs]) and k >= min_ticks):
                k_end = k if k_end is None else k_end
                if k >= k_end + 5:  # five quiet ticks in a row: at rest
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
            if not loop.lockstep and time.monotonic() - t0 > float(spec.get("wall_limit_s", 1e9)):
                break
        # the outcome is that of this moment: close the gate, then let in what is on its way
        loop.finished = True
        st, task = loop.last_status, loop.last_task
        t_drain = time.monotonic() + 0.05
        while time.monotonic() < t_drain:
            loop.lc.handle_timeout(5)
        if loop.gate:  # nothing moved since: the last messages of the last tick
            st, task = loop.last_status, loop.last_task
        if spec["with_sim"]:
            loop.send_control(dsm.sim_control_t.CMD_QUIT)
        if spec.get("log"):
            time.sleep(0.25)  # lcm-logger flushes every 100 ms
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
        handle=tuple(spec["handle"]),
        goal=loop.goal,
        gamma0=spec.get("gamma0"),
        lockstep=loop.lockstep,
        T=loop.T,
        wall_time_s=time.monotonic() - t0,
        hand_final=tuple(task.hand_position) if task else (),
        clock=str(spec.get("clock", "time")),
        rho_full=float(spec.get("rho_full", 1.0)),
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
        physics=str(spec.get("physics", "kinematic")),
        bucket_displacement=float(task.bucket_displacement) if task else 0.0,
        bucket_tilt=float(task.bucket_tilt) if task else 0.0,
        peak_contact_force=float(task.peak_contact_force) if task else 0.0,
        scene=str(spec.get("scene", "bucket")),
        hands_error=tuple(float(v) for v in task.hands_handle_distance[: max(1, int(task.num_hands))]) if task else (),
    )
    return res.to_dict()


# ---- the outside: builds the spec, enters the namespace --------------------------------------------------
def run_sim(
    blob: str | os.PathLike[str] | None = None,
    model: Any = None,
    *,
    handle: Sequence[float] | None = None,
    bucket_yaw: float = DEFAULT_BUCKET_YAW,
    start_posture: Sequence[float] | None = None,
    gamma0: float | None = None,
    modulation: str | None = None,
    clock: str | None = None,
    rho_full: float | None = None,
    perturb: Sequence[Perturbation | str] = (),
    switch: Sequence[Switch | str] = (),
    lockstep: bool = True,
    gate: bool = True,
    max_ticks: int | None = None,
    timeout_ms: float | None = None,
    period_ms: float | None = None,
    log: str | os.PathLike[str] | None = None,
    json_path: str | os.PathLike[str] | None = None,
    network: str = "netns",
    with_sim: bool = True,
    lcm_url: str | None = None,
    record: bool = False,
    stop_on_grasp: bool = False,
    restart_sim_at: int | None = None,
    restart_node_at: int | None = None,
    restart_gap_s: float | None = None,
    node_bin: str | os.PathLike[str] | None = None,
    sim_bin: str | os.PathLike[str] | None = None,
    sim_args: Sequence[str] = (),
    demos: str | os.PathLike[str] | None = None,
    n_components: int | None = None,
    wall_limit_s: float = 120.0,
    timeout_s: float = 300.0,
    quiet: bool = True,
    progress: Callable[[str], None] | None = None,
    min_ticks: int | None = None,
    check_goals: bool = True,
    physics: str = "kinematic",
    scene: str = "bucket",
) -> SimResult:
    """Run the loop once and return its :class:`SimResult`.

    The controller's parameters come from ``blob`` (a parameter blob file), else from ``model`` (a
    :class:`~dsmod.Model` or a model file, exported here), else a model is trained from ``demos`` (default:
    the shipped ``data/bucket/demos.lcmlog``). ``handle``: the bucket handle (default
    :data:`DEFAULT_HANDLE`, moved from the demonstrated one); ``start_posture``: default the robot's rest
    posture. ``gamma0`` None keeps the blob's (0 = no modulation); it is sent with every goal (goal_t
    ``has_gamma0``/``gamma0``; finite, 0..``limits.MAX_GAMMA0``). ``clock`` / ``rho_full``: the clock of the
    modulation (numerics.md §5) the blob exported here gets (default the time clock, ρ_full
    ``DEFAULT_RHO_FULL``); a given ``blob`` whose clock or ρ_full differs is refused. ``perturb``, ``switch``: schedules
    (objects or the CLI strings). ``record=True`` fills ``trace`` with every joint state and node command
    of the movement, the task and controller status. ``restart_sim_at``: fault injection, the joint server
    is killed at that tick and restarted ``restart_gap_s`` later (default three node timeouts) where the arm
    was. ``min_ticks``: the run does not end at rest before that many node ticks (long runs: load, soak).
    ``restart_node_at``: the controller node is killed (SIGKILL) after its command of that tick and
    restarted ``restart_gap_s`` later; it gets the current goal with start = 1. ``progress`` receives
    one-line messages (training, exporting, running). The handle and every switch position must be within
    the arm's reach (:func:`check_goal_reach`; ``check_goals=False`` sends them as given, to exercise the
    node's own checks); a goal the node rejects or cannot apply ends the run at once with a SimError.
    ``physics="mujoco"``: the joint server's physics backend (the model of :mod:`dsmod.loop.mjcf`, written
    into the run's folder; the grasp is judged physically, hoap2_sim/README.md). ``scene="tray"``: the
    two-arm tray task (the module docstring), ``handle`` the tray's centre.
    """
    t_start = time.monotonic()
    say = progress or (lambda _msg: None)
    if scene not in SCENES:
        raise ValueError(f"--scene must be one of {', '.join(SCENES)}, got {scene!r}")
    robot = load_robot(SCENE_ROBOT[scene])
    if network not in ("netns", "real"):
        raise ValueError(f"network must be 'netns' or 'real', got {network!r}")
    if physics not in PHYSICS:
        raise ValueError(f"--physics must be one of {', '.join(PHYSICS)}, got {physics!r}")
    if scene == "tray" and physics != "kinematic":
        raise ValueError("--scene tray: the kinematic joint server only (no --physics mujoco)")
    from .teacher import TRAY_CENTER, TRAY_HALF_WIDTH

    default_handle = TRAY_CENTER if scene == "tray" else DEFAULT_HANDLE
    handle_t = tuple(float(v) for v in (handle if handle is not None else default_handle))
    if len(handle_t) != 3 or not all(math.isfinite(v) for v in handle_t):
        raise ValueError(f"handle needs 3 finite numbers, got {handle_t}")
    goal_t: tuple[float, ...] = handle_t
    if scene == "tray":  # both handles, left hand first (the tray's yaw turns them about its centre)
        d = np.array([math.cos(bucket_yaw), math.sin(bucket_yaw), 0.0])
        c = np.array(handle_t)
        goal_t = tuple(float(v) for v in np.concatenate([c + TRAY_HALF_WIDTH * d, c - TRAY_HALF_WIDTH * d]))
    posture = [float(v) for v in (start_posture if start_posture is not None else robot.rest)]
    if len(posture) != robot.n_joints:
        raise ValueError(f"start posture needs {robot.n_joints} joint angles, got {len(posture)}")
    perturbs = [p if isinstance(p, Perturbation) else parse_perturb(p, robot) for p in perturb]
    switches = [s if isinstance(s, Switch) else parse_switch(s) for s in switch]
    if gamma0 is not None and not (math.isfinite(gamma0) and 0.0 <= gamma0 <= MAX_GAMMA0):
        raise ValueError(f"--gamma0 must be finite and in [0, {MAX_GAMMA0:g}], got {gamma0:g}")
    if max_ticks is not None and not 1 <= max_ticks <= MAX_RUN_TICKS:
        raise ValueError(f"--max-ticks must be in 1..{MAX_RUN_TICKS}, got {max_ticks}")
    if check_goals:
        check_goal_reach(goal_t, robot, "--handle")
        for sw in switches:
            check_goal_reach(sw.x, robot, f"--switch at tick {sw.tick}")
    if network == "netns" and not netns.inside():
        why = netns.reason_unavailable()
        if why is not None:
            raise SimError(f"cannot make a private network namespace ({why}); use network='real' "
                           "(--network real) on a machine with a multicast route")
    # binaries built; blob or model of the simulator's robot (joints, m, kinematics): before anything starts
    check_sim_inputs(blob, model, robot, node_bin=node_bin, sim_bin=sim_bin, with_sim=with_sim)

    with tempfile.TemporaryDirectory(prefix="dsmod-sim-") as tmp:
        work = Path(tmp)
        blob_path = work / "params.bin"
        node = find_binary("dsm_node", node_bin)
        built_real = node_real(node)
        if blob is not None:
            blob_path = Path(blob)
            if not blob_path.is_file():
                raise ValueError(f"{blob_path}: no such blob file")
        else:
            model = _resolve_model(model, demos, n_components, say, scene)
            _export_blob(model, blob_path, built_real or "f64", clock, rho_full)
            say(f"exported the parameter blob ({blob_path.stat().st_size} bytes, {built_real or 'f64'}, "
                f"{clock or 'time'} clock)")
        from ..core.export import load_blob

        params = load_blob(blob_path)  # the format's one reader: every rule, either real size
        check_blob_clock(params, blob_path, clock, rho_full)
        if built_real is not None and params.real != built_real:
            raise ValueError(f"{blob_path}: an {params.real} blob, but {node} is built for {built_real} (the "
                             f"node would reject it: DSM_E_REAL); export it with --real {built_real}")
        T, tick = params.T, params.tick
        if params.real == "f32":  # the decimal the float stands for (0.01, not 0.0099999998): the rates divide
            tick = float(np.format_float_positional(np.float32(tick), unique=True))
        period = period_ms if period_ms is not None else 1000.0 * tick
        ch = dict(CHANNELS)
        gate_on = lockstep and gate
        node_argv = [str(node), "--blob", str(blob_path.resolve()),
                     "--channel-state", ch["state"], "--channel-goal", ch["goal"],
                     "--channel-command", ch["gate"] if gate_on else ch["command"],
                     "--channel-status", ch["status"], "--period-ms", f"{period:.17g}"]
        # lockstep: a generous timeout, so that a slow machine never holds spuriously
        node_timeout_ms = float(timeout_ms if timeout_ms is not None else (1000 if lockstep else 100))
        node_argv += ["--timeout-ms", f"{node_timeout_ms:g}"]
        if restart_gap_s is None:
            restart_gap_s = 3.0 * node_timeout_ms / 1000.0  # long enough for the node to hold
        if modulation is not None:
            node_argv += ["--modulation", modulation]
        if lockstep:
            node_argv.append("--lockstep")
        if quiet:
            node_argv.append("--quiet")
        if lcm_url:
            node_argv += ["--lcm-url", lcm_url]
        sim_argv: list[str] = []
        if with_sim:
            sim_argv = [str(find_binary("hoap2_sim", sim_bin)),
                        *hoap2_sim_options(robot, period, lockstep, lcm_url),
                        *(["--scene", "tray"] if scene == "tray" else []),
                        *sim_args]
            if physics == "mujoco":
                from .mjcf import write_mjcf

                sim_argv += ["--physics", "mujoco", "--mjcf", str(write_mjcf(work / "hoap2.xml", robot))]
        logger_argv: list[str] = []
        if log is not None:
            logger_argv = [lcm_logger(), "-f", "-q", str(Path(log).resolve())]
            if lcm_url:
                logger_argv += ["-l", lcm_url]
        spec: dict[str, Any] = {
            "workdir": str(work), "robot": robot.name, "handle": list(handle_t), "goal": list(goal_t),
            "scene": scene, "posture": posture, "physics": physics,
            "bucket_yaw": float(bucket_yaw), "clock": params.clock, "rho_full": float(params.rho_full),
            "gamma0": gamma0, "lockstep": lockstep, "gate": gate, "tick": period / 1000.0, "T": T,
            "max_ticks": max_ticks if max_ticks is not None else DEFAULT_MAX_TICKS_FACTOR * T,
            "min_ticks": min_ticks, "model_tick": tick,
            "perturb": [{"tick": p.tick, "offsets": {str(k): v for k, v in p.offsets.items()},
                         "duration_s": p.duration_s, "hold": list(p.hold)} for p in perturbs],
            "switch": [{"tick": s.tick, "x": list(s.x)} for s in switches],
            "record": record, "stop_on_grasp": stop_on_grasp, "restart_sim_at": restart_sim_at,
            "restart_node_at": restart_node_at,
            "restart_gap_s": restart_gap_s,
            "node_argv": node_argv, "sim_argv": sim_argv, "logger_argv": logger_argv, "log": log is not None,
            "with_sim": with_sim, "lcm_url": lcm_url, "quiet": quiet, "wall_limit_s": wall_limit_s,
        }
        spec_path = work / "spec.json"
        out_path = work / "result.json"
        spec["out"] = str(out_path)
        spec_path.write_text(json.dumps(spec))
        say(f"running the loop: hoap2_sim + dsm_node, {'lockstep' if lockstep else 'real time'}, "
            f"gamma0 {'of the model' if gamma0 is None else f'{float(gamma0):g}'}, handle "
            f"({', '.join(f'{v:.3f}' for v in handle_t)})"
            + (", private network namespace" if network == "netns" else ", real network"))
        if network == "netns" and not netns.inside():
            argv = [sys.executable, "-m", "dsmod.loop.sim", "--inside", str(spec_path)]
            env = dict(os.environ)
            env["PYTHONPATH"] = pythonpath(env)
            env[PARENT_ENV] = str(os.getpid())  # the orchestrator dies with this process
            try:
                with signals_raise():  # SIGTERM / SIGHUP too stop the orchestrator (netns.run's cleanup)
                    r = netns.run(argv, env=env, timeout=timeout_s, capture_output=True)
            except subprocess.TimeoutExpired:
                raise SimError(f"the simulation loop did not finish within {timeout_s:g} s") from None
            if r.returncode != 0 or not out_path.exists():
                msg = (r.stderr or "").strip().splitlines()
                raise SimError(f"the simulation loop failed (exit {r.returncode}): "
                               f"{msg[-1] if msg else 'no message'}")
            result = SimResult.from_dict(json.loads(out_path.read_text()))
        else:
            result = SimResult.from_dict(_inside(spec))
    result.wall_time_s = time.monotonic() - t_start
    if json_path is not None:
        Path(json_path).write_text(json.dumps(result.to_dict(with_trace=record), indent=1) + "\n")
    return result


def run_compare(
    blob: str | os.PathLike[str] | None = None,
    model: Any = None,
    *,
    demos: str | os.PathLike[str] | None = None,
    n_components: int | None = None,
    gamma0: float | None = None,
    json_path: str | os.PathLike[str] | None = None,
    record: bool = False,
    parallel: bool = True,
    progress: Callable[[str], None] | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """The same scene with modulation (``gamma0``, default the model's γ0) and without (γ0 = 0).

    The parameters come from ``blob``, else ``model``, else a model trained on ``demos`` (default the
    shipped log), exported once for both runs. The two runs are independent loops, each in a private network
    namespace of its own, run side by side (``parallel``). Other keywords go to :func:`run_sim` for both.
    Returns ``{"handle", "gamma0", "modulated": SimResult, "unmodulated": SimResult}`` (results as
    :class:`SimResult`; :func:`compare_to_dict` makes it JSON).
    """
    from concurrent.futures import ThreadPoolExecutor

    from ..core.export import parse_blob

    say = progress or (lambda _msg: None)
    with tempfile.TemporaryDirectory(prefix="dsmod-compare-") as tmp:
        if blob is None:
            m = _resolve_model(model, demos, n_components, say, str(kwargs.get("scene", "bucket")))
            blob = Path(tmp) / "params.bin"
            _export_blob(m, Path(blob), clock=kwargs.get("clock"), rho_full=kwargs.get("rho_full"))
            say(f"exported the parameter blob ({Path(blob).stat().st_size} bytes, f64)")
        elif not Path(blob).is_file():
            raise ValueError(f"{blob}: no such blob file")
        g_mod = float(parse_blob(Path(blob).read_bytes()).gamma0) if gamma0 is None else float(gamma0)
        if g_mod == 0.0:
            raise ValueError("--compare: the modulated run needs gamma0 > 0 (the other one is gamma0 = 0)")
        kw = dict(kwargs, record=record)
        if parallel:
            with ThreadPoolExecutor(max_workers=2) as pool:
                f_mod = pool.submit(run_sim, blob, gamma0=g_mod, progress=say, **kw)
                f_flat = pool.submit(run_sim, blob, gamma0=0.0, progress=say, **kw)
                mod, flat = f_mod.result(), f_flat.result()
        else:
            mod = run_sim(blob, gamma0=g_mod, progress=say, **kw)
            flat = run_sim(blob, gamma0=0.0, progress=say, **kw)
    out = {"handle": mod.handle, "gamma0": g_mod, "modulated": mod, "unmodulated": flat}
    if json_path is not None:
        Path(json_path).write_text(json.dumps(compare_to_dict(out, with_trace=record), indent=1) + "\n")
    return out


def compare_to_dict(cmp: dict[str, Any], with_trace: bool = False) -> dict[str, Any]:
    """The result of :func:`run_compare` as plain JSON-able data."""
    return {"handle": list(cmp["handle"]), "gamma0": cmp["gamma0"],
            "modulated": cmp["modulated"].to_dict(with_trace=with_trace),
            "unmodulated": cmp["unmodulated"].to_dict(with_trace=with_trace)}


def compare_table(cmp: dict[str, Any]) -> str:
    """Both results of :func:`run_compare` side by side, one row per figure."""
    a: SimResult = cmp["modulated"]
    b: SimResult = cmp["unmodulated"]

    def mm(v: float) -> str:
        return "-" if not math.isfinite(v) else f"{1000 * v:.1f}"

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
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [f"{r[0]:<{w[0]}}  {r[1]:>{w[1]}}  {r[2]:>{w[2]}}" for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    h = ", ".join(f"{v:.3f}" for v in cmp["handle"])
    where = "tray centre" if a.scene == "tray" else "bucket handle"
    return (f"{where} at ({h}) m, {'lockstep' if a.lockstep else 'real time'}, {a.physics} joint server\n"
            + "\n".join(lines))


def hoap2_sim_options(robot: Robot, period_ms: float, lockstep: bool, lcm_url: str | None) -> list[str]:
    """Command-line options of hoap2_sim for this run (see ``hoap2_sim --help``)."""
    opts = ["--robot-file", str(ROBOT_FILE), "--robot", robot.name,
            "--rate", f"{1000.0 / period_ms:.17g}"]
    opts.append("--lockstep" if lockstep else "--realtime")
    if lcm_url:
        opts += ["--lcm-url", lcm_url]
    return opts


# ---- entry point inside the namespace ----------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.sim --inside SPEC.json``: the orchestrator inside the namespace (the command
    line is :mod:`dsmod.cli.sim`)."""
    return inside_main(argv, "dsmod.loop.sim", "dsmod sim", _inside, say_interrupted=True)

if __name__ == "__main__":
    sys.exit(main())
