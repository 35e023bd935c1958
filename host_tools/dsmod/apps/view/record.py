"""What the view shows, as data: a :class:`Recording` of the loop's LCM messages, frame by frame.

A frame is one ``dsm.joint_state_t`` (the robot's posture). Every other message is attributed to the latest
frame at its arrival and held until a newer one of its kind arrives (sample and hold, in the order the
messages were received or logged): a frame shows the controller status computed from its joint state, the
task status the joint server published with it, the goal, scene reset and obstacle list in force. Frame
time is the joint server's clock (``utime``, seconds since the first state; lockstep runs keep simulated
time, so a replay plays at the movement's own speed).

The same class fills from a live bus (:meth:`Recording.feed`, one message at a time, from another thread)
and from an LCM log (:func:`read_log`). Bad input gives a ``ValueError`` with one line naming the file.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...core.obstacles import Obstacle, ObstacleError, Shape
from ...loop.channels import CHANNELS

__all__ = ["Goal", "Recording", "SceneReset", "decode_obstacles", "read_log"]

#: the fields of controller_status_t the view follows (timeline and readout)
STATUS_FIELDS = ("tick", "state", "gamma", "phase", "max_abs_error", "min_clearance", "num_obstacles",
                 "avoid_active", "deadline_misses", "goal_id")
STATE_NAMES = {0: "waiting", 1: "running", 2: "holding", 3: "fault", 4: "blind"}


@dataclass(frozen=True)
class Goal:
    """A goal the controller was sent (goal_t): task target x (3 per end-effector, may be empty), whether it
    restarts the movement, its γ0 (None: the node's), and the frame at which it arrived."""

    x: tuple[float, ...]
    start: bool
    gamma0: float | None
    frame: int
    goal_id: int


@dataclass(frozen=True)
class SceneReset:
    """A scene reset of the joint server (sim_control_t CMD_RESET): handle (or tray centre) and yaw."""

    handle: tuple[float, float, float]
    yaw: float
    frame: int


def decode_obstacles(msg: Any) -> list[Obstacle]:
    """The obstacles of a ``dsm.obstacles_t`` (as many as ``count``, at most its arrays' length); an entry the
    avoidance stage would refuse (docs/numerics.md §8) raises ObstacleError."""
    n = int(msg.count)
    if not 0 <= n <= len(msg.shape):
        raise ObstacleError(f"obstacles_t with count {n}")
    codes = {int(s) for s in Shape}
    out = []
    for i in range(n):
        code = int(msg.shape[i])
        if code not in codes:
            raise ObstacleError(f"obstacle shape {code} is none of sphere, box, cylinder, capsule")
        ob = Obstacle(Shape(code), _v3(msg.p[i]), _v3(msg.size[i]), q=_v3(msg.q[i]), yaw=float(msg.yaw[i]),
                      velocity=_v3(msg.velocity[i]), flags=int(msg.flags[i]) & 0xFF, id=int(msg.id[i]))
        ob.validate()
        out.append(ob)
    return out


def _v3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass
class Recording:
    """The messages of one source, by frame (see the module docstring). ``lock`` guards every list: a live
    source appends from its own thread while the view reads."""

    source: str = ""
    channels: dict[str, str] = field(default_factory=lambda: dict(CHANNELS))
    # per frame
    t: list[float] = field(default_factory=list)
    utime: list[int] = field(default_factory=list)  # the joint state's own utime (its id on the bus)
    theta: list[NDArray[np.float64]] = field(default_factory=list)
    status_of: list[int] = field(default_factory=list)  # index into statuses, -1 none yet
    task_of: list[int] = field(default_factory=list)
    goal_of: list[int] = field(default_factory=list)
    scene_of: list[int] = field(default_factory=list)
    obstacles_of: list[int] = field(default_factory=list)
    demo_of: list[int] = field(default_factory=list)  # demonstration segment (-1 outside one)
    # messages
    statuses: list[dict[str, float]] = field(default_factory=list)
    tasks: list[dict[str, Any]] = field(default_factory=list)
    goals: list[Goal] = field(default_factory=list)
    scenes: list[SceneReset] = field(default_factory=list)
    obstacle_lists: list[list[Obstacle]] = field(default_factory=list)
    demos: list[tuple[int, int]] = field(default_factory=list)  # (first frame, last frame) per demonstration
    bad_messages: dict[str, int] = field(default_factory=dict)  # channel -> messages that did not decode
    refused_obstacles: int = 0
    n_joints: int = 0
    version: int = 0  # grows with every change (the view redraws what changed)
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)
    _utime0: int | None = None
    _last_utime: int | None = None
    _t_offset: float = 0.0
    _demo_open: int | None = None

    # ---- filling --------------------------------------------------------------------------------
    def feed(self, channel: str, data: bytes) -> None:
        """One message (any channel: those the view does not follow are ignored)."""
        from ... import msg as dsm

        ch = self.channels
        decoders: dict[str, Any] = {
            ch["state"]: dsm.joint_state_t, ch["status"]: dsm.controller_status_t, ch["task"]: dsm.task_status_t,
            ch["goal"]: dsm.goal_t, ch["control"]: dsm.sim_control_t, ch["obstacles"]: dsm.obstacles_t,
            ch["marker"]: dsm.demo_marker_t,
        }
        kind = decoders.get(channel)
        if kind is None:
            return
        try:
            m = kind.decode(data)
        except (ValueError, struct.error):
            self.bad_messages[channel] = self.bad_messages.get(channel, 0) + 1
            return
        with self.lock:
            self._apply(channel, m)
            self.version += 1

    def _apply(self, channel: str, m: Any) -> None:
        ch = self.channels
        if channel == ch["state"]:
            nj = int(m.num_joints)
            if not 1 <= nj <= len(m.position) or (self.n_joints and nj != self.n_joints):
                self.bad_messages[channel] = self.bad_messages.get(channel, 0) + 1
                return
            theta = np.array(m.position[:nj], dtype=float)
            if not np.all(np.isfinite(theta)):
                self.bad_messages[channel] = self.bad_messages.get(channel, 0) + 1
                return
            self.n_joints = nj
            self._new_frame(int(m.utime), theta)
            return
        if not self.t:  # before the first posture there is nothing to attribute a message to
            if channel == ch["control"]:
                self._scene(m)
            elif channel == ch["goal"]:
                self._goal(m)
            elif channel == ch["obstacles"]:
                self._obstacles(m)
            elif channel == ch["marker"]:
                from ... import msg as dsm

                if m.event == dsm.demo_marker_t.EVENT_BEGIN:
                    self._demo_open = 0  # the first demonstration starts with the first state
            return
        if channel == ch["status"]:
            self.statuses.append({f: float(getattr(m, f)) for f in STATUS_FIELDS})
            self.status_of[-1] = len(self.statuses) - 1
        elif channel == ch["task"]:
            nh = max(1, min(2, int(m.num_hands)))
            self.tasks.append({
                "hand": tuple(float(v) for v in m.hand_position), "handle": tuple(float(v) for v in m.handle_position),
                "handle_distance": float(m.handle_distance), "in_contact": bool(m.in_contact),
                "contact_ticks": int(m.contact_ticks), "grasp": bool(m.grasp), "at_handle": bool(m.at_handle),
                "from_above": bool(m.from_above), "num_hands": nh,
                "hands": [tuple(float(v) for v in m.hands_position[3 * k: 3 * k + 3]) for k in range(nh)],
                "hands_handle": [tuple(float(v) for v in m.hands_handle_position[3 * k: 3 * k + 3])
                                 for k in range(nh)],
            })
            self.task_of[-1] = len(self.tasks) - 1
        elif channel == ch["goal"]:
            self._goal(m)
            self.goal_of[-1] = len(self.goals) - 1
        elif channel == ch["control"]:
            if self._scene(m):
                self.scene_of[-1] = len(self.scenes) - 1
        elif channel == ch["obstacles"]:
            if self._obstacles(m):
                self.obstacles_of[-1] = len(self.obstacle_lists) - 1
        elif channel == ch["marker"]:
            from ... import msg as dsm

            frame = len(self.t) - 1
            if m.event == dsm.demo_marker_t.EVENT_BEGIN:
                self._demo_open = frame + 1  # the demonstration's states come after its BEGIN
            elif m.event == dsm.demo_marker_t.EVENT_END and self._demo_open is not None:
                if frame >= self._demo_open:
                    self.demos.append((self._demo_open, frame))
                    for i in range(self._demo_open, frame + 1):
                        self.demo_of[i] = len(self.demos) - 1
                self._demo_open = None

    def _new_frame(self, utime: int, theta: NDArray[np.float64]) -> None:
        if self._utime0 is None:
            self._utime0 = utime
        elif self._last_utime is not None and utime < self._last_utime:
            # the joint server started again (a new clock): time goes on from the last frame
            step = self.t[-1] - self.t[-2] if len(self.t) > 1 else 0.01
            self._t_offset = self.t[-1] + max(step, 0.0) - 1e-6 * (utime - self._utime0)
        self._last_utime = utime
        self.t.append(self._t_offset + 1e-6 * (utime - self._utime0))
        self.utime.append(utime)
        self.theta.append(theta)
        for col in (self.status_of, self.task_of, self.goal_of, self.scene_of, self.obstacles_of):
            col.append(col[-1] if col else -1)
        self.demo_of.append(-1)
        if not self.goal_of or self.goal_of[-1] < 0:
            self.goal_of[-1] = len(self.goals) - 1
        if self.scene_of[-1] < 0:
            self.scene_of[-1] = len(self.scenes) - 1
        if self.obstacles_of[-1] < 0:
            self.obstacles_of[-1] = len(self.obstacle_lists) - 1

    def _goal(self, m: Any) -> None:
        nx = int(m.num_x) if m.has_x else 0
        x = tuple(float(v) for v in m.x[: max(0, min(nx, len(m.x)))])
        g0 = float(m.gamma0) if m.has_gamma0 else None
        self.goals.append(Goal(x, bool(m.start), g0, max(len(self.t) - 1, 0), int(m.goal_id)))

    def _scene(self, m: Any) -> bool:
        from ... import msg as dsm

        if m.command != dsm.sim_control_t.CMD_RESET:
            return False
        h = tuple(float(v) for v in m.bucket_position)
        if not all(math.isfinite(v) for v in h) or not math.isfinite(m.bucket_yaw):
            return False
        self.scenes.append(SceneReset((h[0], h[1], h[2]), float(m.bucket_yaw), max(len(self.t) - 1, 0)))
        return True

    def _obstacles(self, m: Any) -> bool:
        try:
            obs = decode_obstacles(m)
        except (ObstacleError, ValueError):
            self.refused_obstacles += 1
            return False
        if self.obstacle_lists and self.obstacle_lists[-1] == obs:
            return False  # the same list again (the publisher repeats it): nothing changes
        self.obstacle_lists.append(obs)
        return True

    # ---- reading --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.t)

    def series(self) -> dict[str, NDArray[np.float64]]:
        """Per-frame arrays for the timeline: t, tick, gamma, phase, error (m), clearance (m), contact, grasp,
        state (NaN where no message of that kind is held yet)."""
        with self.lock:
            n = len(self.t)
            st = np.array(self.status_of[:n], dtype=int)
            tk = np.array(self.task_of[:n], dtype=int)
            out: dict[str, NDArray[np.float64]] = {"t": np.array(self.t[:n], dtype=float)}
            for key, name in (("tick", "tick"), ("gamma", "gamma"), ("phase", "phase"), ("error", "max_abs_error"),
                              ("clearance", "min_clearance"), ("state", "state")):
                vals = np.array([self.statuses[i][name] if i >= 0 else np.nan for i in st], dtype=float)
                out[key] = vals
            if "clearance" in out and len(self.obstacle_lists) == 0:
                out["clearance"] = np.full(n, np.nan)
            for key in ("in_contact", "grasp"):
                out[key] = np.array([float(self.tasks[i][key]) if i >= 0 else np.nan for i in tk], dtype=float)
            return out

    def status(self, frame: int) -> dict[str, float] | None:
        i = self.status_of[frame]
        return self.statuses[i] if i >= 0 else None

    def task(self, frame: int) -> dict[str, Any] | None:
        i = self.task_of[frame]
        return self.tasks[i] if i >= 0 else None

    def goal(self, frame: int) -> Goal | None:
        i = self.goal_of[frame]
        return self.goals[i] if i >= 0 else None

    def scene(self, frame: int) -> SceneReset | None:
        i = self.scene_of[frame]
        return self.scenes[i] if i >= 0 else None

    def obstacles(self, frame: int) -> list[Obstacle]:
        i = self.obstacles_of[frame]
        return self.obstacle_lists[i] if i >= 0 else []

    def movement(self, frame: int) -> tuple[int, list[Goal]] | None:
        """The movement in force at ``frame``: the index of its start goal and that goal followed by the
        target switches (start = 0) sent after it up to ``frame``; None before any start goal."""
        gi = self.goal_of[frame]
        while gi >= 0 and not self.goals[gi].start:
            gi -= 1
        if gi < 0:
            return None
        out = [self.goals[gi]]
        for g in self.goals[gi + 1: self.goal_of[frame] + 1]:
            if g.start:
                break
            out.append(g)
        return gi, out


def read_log(path: str | os.PathLike[str], channels: dict[str, str] | None = None) -> Recording:
    """A :class:`Recording` of every message of the LCM log ``path`` (one line ``ValueError`` if the file is
    missing, not an LCM log, or has no joint state: nothing to show). A truncated last event is dropped with
    a warning, as :func:`dsmod.loop.lcmlog.load_demos` does."""
    from ...loop.lcmlog import _scan_lcm_log

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    try:
        events, problem = _scan_lcm_log(p)
    except OSError as exc:
        raise ValueError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if problem is not None:
        warnings.warn(f"{p}: {problem}; keeping the {len(events)} complete events", stacklevel=2)
    rec = Recording(source=str(p), channels={**CHANNELS, **(channels or {})})
    for ch, data in events:
        rec.feed(ch, data)
    state = rec.channels["state"]
    if not rec.t:
        bad = rec.bad_messages.get(state, 0)
        why = (f"its {bad} messages on {state} are not dsm.joint_state_t with 1..16 finite joint angles" if bad
               else f"no dsm.joint_state_t messages on {state}")
        raise ValueError(f"{p}: nothing to show: {why} (a log of dsmod sim --log or dsmod demos record has them)")
    if rec._demo_open is not None and rec._demo_open <= len(rec.t) - 1:
        warnings.warn(f"{p}: the last demonstration has no END marker (recording interrupted): shown as "
                      "far as it goes", stacklevel=2)
        rec.demos.append((rec._demo_open, len(rec.t) - 1))
        for i in range(rec._demo_open, len(rec.t)):
            rec.demo_of[i] = len(rec.demos) - 1
    return rec
