"""The view in the browser, with viser (its web client is part of the package: nothing is fetched at run time).

:class:`View` draws a :class:`~dsmod.apps.view.record.Recording` (live or replayed) in a viser scene and
panel, from a render thread at :data:`RATE_HZ`: the robot's links and joints (batched capsules and balls,
coloured by clearance where obstacles exist), a hand marker per end-effector (magenta: drawn at the robot's
FK), the hand's path so far, the goal, the scene and the obstacles in force at the frame, the learned skill
(the reference path for the current goal with its Σ̂ tube, the GMR mean path, the demonstrations as ghost
paths), and in the panel the frame's readout, the timeline (γ, phase, following error, contact, grasp, min
clearance up to the frame), play/pause, speed and a time scrubber.

With ``$DSMOD_VIEW_STATE`` set to a file, every redraw writes there (JSON, replaced atomically) the frame
shown, the ``utime`` of its joint state (the state's id on the bus: a live test looks up which posture it
published), whether a live view follows the newest frame (``follow``), the hand positions drawn from that
state and each client's camera as the browser reported it (position, wxyz in the OpenCV convention, fov,
image size): what a browser test needs to project a point and check the pixels. Frame, utime and hands are
those of one draw (set together by the render thread that writes the file).
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...core.robot import Robot
from .geometry import (
    JOINT_RADIUS,
    LINK_RADIUS,
    LinkClearance,
    Solid,
    bucket_solids,
    link_clearances,
    link_points,
    links,
    obstacle_solids,
    robot_base_solids,
    tray_solids,
)
from .record import STATE_NAMES, Recording
from .skill import TUBE_TICKS_DIV, Skill, SkillPath

__all__ = ["HAND_COLOR", "RATE_HZ", "STATE_ENV", "View", "ViewError", "check_port"]

RATE_HZ = 30.0  # redraws per second at most (replay)
LIVE_RATE_HZ = 10.0  # live: the loop's processes share the machine with the view and the browser
LIVE_SLOW_S = 0.25  # live: the hand path and the readout are redrawn this often (the robot at every redraw)
PATH_POINTS = 400  # the hand path drawn has at most this many points
PLOT_POINTS = 600  # a timeline chart has at most this many points
STATE_ENV = "DSMOD_VIEW_STATE"
HAND_COLOR = (255, 0, 255)
HAND_MARKER_RADIUS = 0.012
LINK_COLOR = (225, 225, 230)
JOINT_COLOR = (90, 90, 105)
PATH_COLOR = (230, 60, 40)
SKILL_COLOR = (40, 110, 230)
MEAN_COLOR = (120, 160, 230)
GHOST_COLOR = (175, 175, 175)
GOAL_COLOR = (20, 170, 60)
SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x", "4x")
CAMERA_POSITION = (0.52, 0.50, 0.16)
CAMERA_LOOK_AT = (0.05, 0.10, -0.04)
CAMERA_FOV = math.radians(50.0)


class ViewError(OSError):
    """The view cannot serve (the port is taken, the viewer is not installed); one line."""


def check_port(port: int, host: str = "127.0.0.1") -> None:
    """ViewError unless ``port`` can be bound on ``host`` now."""
    if not 1 <= int(port) <= 65535:
        raise ViewError(f"--port {port}: not a TCP port (1..65535)")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, int(port)))
        except OSError as exc:
            raise ViewError(f"port {port} on {host} is in use ({exc.strerror or exc}); choose another with "
                            "--port") from None


def _viser() -> Any:
    try:
        import viser
    except ImportError:
        raise ViewError("the viewer is not installed: pip install -e .[view] (viser)") from None
    return viser


def _quat_z_to(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions (w, x, y, z) (N, 4) turning +z onto the directions ``d`` (N, 3)."""
    n = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.where(n > 1e-12, d / np.maximum(n, 1e-12), np.array([0.0, 0.0, 1.0]))
    z = np.array([0.0, 0.0, 1.0])
    c = u @ z
    axis = np.cross(np.broadcast_to(z, u.shape), u)
    q = np.concatenate([(1.0 + c)[:, None], axis], axis=1)
    flip = c < -1.0 + 1e-9  # opposite: half a turn about x
    q[flip] = np.array([0.0, 1.0, 0.0, 0.0])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def _clearance_color(delta: float) -> tuple[int, int, int]:
    """Green far (≥ 3 cm) through yellow to red at or inside the inflated obstacle."""
    f = min(max(delta / 0.03, 0.0), 1.0)
    if f > 0.5:
        return (int(round(255 * (1.0 - f) * 2)), 200, 60)
    return (235, int(round(200 * f * 2)), 50)


@dataclass
class _Play:
    frame: int = 0
    playing: bool = False
    follow: bool = False
    speed: float = 1.0
    t_cursor: float = 0.0
    last_wall: float = field(default_factory=time.monotonic)


class View:
    """One viser server showing one recording (see the module docstring).

    ``skill``: a callable returning the :class:`Skill` (run in a worker thread: training may take a while;
    None: no skill), ``live``: the recording is still filling (the view follows its last frame until the user
    scrubs or presses play; :meth:`finish_live` ends that), ``notes``: lines for the panel (what was re-run,
    what is missing)."""

    def __init__(self, rec: Recording, robot: Robot, *, title: str, port: int, host: str = "127.0.0.1",
                 skill: Callable[[], Skill | None] | None = None, live: bool = False, scene: str | None = None,
                 notes: list[str] | None = None) -> None:
        self.rec = rec
        self.robot = robot
        self.title = title
        self.port = int(port)
        self.host = host
        self.live = live
        self.scene_kind = scene
        self.notes = list(notes or [])
        self._skill_fn = skill
        self.skill: Skill | None = None
        self.skill_state = "none" if skill is None else "loading"
        self._skill_paths: dict[tuple[Any, ...], SkillPath | str] = {}
        self._skill_wanted: tuple[Any, ...] | None = None
        self._skill_lock = threading.Lock()
        self._skill_event = threading.Event()
        self.links = links(robot)
        self.play = _Play(follow=live, frame=0 if live else max(len(rec) - 1, 0))  # a replay opens on its end
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._drawn: dict[str, Any] = {}
        self._state_path = os.environ.get(STATE_ENV) or None
        self.server: Any = None
        self.frames_drawn = 0
        self.frame_changed = threading.Condition()
        self._keys: dict[str, Any] = {}
        self._redraw_skill = False
        self._hands: NDArray[np.float64] = np.zeros((0, 3))
        self._shown_frame = -1
        self._shown_utime = -1
        self._robot_key: tuple[int, ...] = ()
        self._path_frame = -1
        self._scene_note = ""
        self._plot_key: Any = None
        self._client_ready = threading.Event()
        self._client_drawn = threading.Event()
        self._path_drawn = 0.0
        self._readout_drawn = 0.0

    # ---- lifetime -------------------------------------------------------------------------------
    def start(self) -> None:
        """Bind the port and start serving (raises ViewError if the port is taken or viser is missing)."""
        viser = _viser()
        check_port(self.port, self.host)
        logging.getLogger("websockets").setLevel(logging.CRITICAL)
        with _quiet():
            self.server = viser.ViserServer(host=self.host, port=self.port, label="dsmod view", verbose=False)
        if self.server.get_port() != self.port:  # viser moves on to the next free port: not what was asked
            with _quiet():
                self.server.stop()
            raise ViewError(f"port {self.port} on {self.host} is in use; choose another with --port")
        s = self.server
        s.scene.set_up_direction("+z")
        # no shadows and no environment map: a software-rendering browser (a headless one, a VM without a
        # GPU) draws the scene at a usable rate; the default lights keep it shaded
        s.scene.configure_default_lights(enabled=True, cast_shadow=False)
        s.scene.configure_environment_map(hdri=None)
        s.initial_camera.position = CAMERA_POSITION
        s.initial_camera.look_at = CAMERA_LOOK_AT
        s.initial_camera.up = (0.0, 0.0, 1.0)
        s.initial_camera.fov = CAMERA_FOV
        self._build_gui()
        self._build_static()
        s.on_client_connect(self._on_client)
        for target, name in ((self._render_loop, "dsmod-view-render"), (self._skill_loop, "dsmod-view-skill")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)

    def _on_client(self, client: Any) -> None:
        client.camera.on_update(lambda _cam: self._client_ready.set())

    def wait_for_client(self, timeout: float) -> bool:
        """Wait until a browser shows the view: its canvas reported its camera, then drew the scene (a small
        render of it came back: a browser without a GPU takes seconds, more on a loaded machine, for its first
        picture); False after ``timeout`` s."""
        t_end = time.monotonic() + timeout
        if self._client_drawn.is_set():
            return True
        if not self._client_ready.wait(timeout):
            return False
        for client in list(self.server.get_clients().values()):
            left = t_end - time.monotonic()
            if left <= 0:
                break
            try:
                client.camera.get_render(16, 16, timeout=left)
            except Exception:  # gone, or no picture in time: the next one, else not shown
                continue
            self._client_drawn.set()
            return True
        return False

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def stop(self) -> None:
        self._stop.set()
        self._skill_event.set()
        for th in self._threads:
            th.join(timeout=5)
        if self.server is not None:
            with _quiet():
                self.server.stop()
            self.server = None

    def finish_live(self, note: str | None = None) -> None:
        """The live source has ended: the view becomes a replay, paused at the last frame if it followed the
        source (a frame held with "Follow live" unticked stays shown)."""
        with self.rec.lock:  # the render thread reads the playback state under this lock
            if self.play.follow:
                self.play.frame = max(len(self.rec) - 1, 0)
            self.live = False
            self.play.follow = False
        if note:
            self.notes.append(note)
        self._set_notes()

    # ---- GUI ------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        g = self.server.gui
        g.configure_theme(control_width="large", show_logo=False, dark_mode=False)
        g.add_markdown(f"**dsmod view** — {self.title}")
        self.gui_notes = g.add_markdown("")
        self._set_notes()
        self.gui_status = g.add_markdown("")
        with g.add_folder("Playback"):
            self.gui_play = g.add_button("Play", icon=None)
            self.gui_speed = g.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self.gui_frame = g.add_slider("Time (frame)", min=0, max=max(len(self.rec) - 1, 1), step=1,
                                          initial_value=self.play.frame)
            if self.live:
                self.gui_follow = g.add_checkbox("Follow live", initial_value=True)
                self.gui_follow.on_update(self._on_follow)
        self.gui_readout = g.add_markdown("")
        with g.add_folder("Timeline"):
            self.gui_plots = self._make_plots(*self._timeline(self.play.frame))
        with g.add_folder("Layers", expand_by_default=False):
            self.gui_layers = {name: g.add_checkbox(name, initial_value=True)
                               for name in ("robot", "hand path", "learned skill", "demonstrations", "scene",
                                            "obstacles")}
        for name, cb in self.gui_layers.items():
            cb.on_update(lambda ev, name=name: self._on_layer(name, ev.target.value))
        self.gui_skill = g.add_markdown("")
        self.gui_play.on_click(self._on_play)
        self.gui_speed.on_update(self._on_speed)
        self.gui_frame.on_update(self._on_scrub)

    def _set_notes(self) -> None:
        if hasattr(self, "gui_notes"):
            self.gui_notes.content = "\n\n".join(f"*{n}*" for n in self.notes)

    def _on_play(self, ev: Any) -> None:
        p = self.play
        n = len(self.rec)
        if p.playing:
            p.playing = False
        else:
            if p.frame >= n - 1:  # at the end: from the start again
                p.frame = 0
            p.t_cursor = self.rec.t[p.frame] if n else 0.0
            p.last_wall = time.monotonic()
            p.playing = True
            p.follow = False
            if hasattr(self, "gui_follow"):
                self.gui_follow.value = False
        self.gui_play.label = "Pause" if p.playing else "Play"

    def _on_speed(self, ev: Any) -> None:
        self.play.speed = float(str(ev.target.value).rstrip("x"))

    def _on_scrub(self, ev: Any) -> None:
        if ev.client is None:  # the render loop moved it
            return
        p = self.play
        p.playing = False
        p.follow = False
        if hasattr(self, "gui_follow"):
            self.gui_follow.value = False
        self.gui_play.label = "Play"
        p.frame = int(min(max(int(ev.target.value), 0), max(len(self.rec) - 1, 0)))

    def _on_follow(self, ev: Any) -> None:
        if ev.client is not None:
            self.play.follow = bool(ev.target.value) and self.live
            if self.play.follow:
                self.play.playing = False

    def _on_layer(self, name: str, visible: bool) -> None:
        for key, h in list(self._drawn.items()):
            if key.split("/", 2)[1] == _LAYER_ROOT[name]:
                h.visible = visible

    # ---- timeline -------------------------------------------------------------------------------
    def _timeline(self, upto: int) -> tuple[list[tuple[NDArray[np.float64], ...]], float]:
        """Per chart of :data:`CHARTS`, its data up to frame ``upto`` (later frames NaN), and the time span."""
        s = self.rec.series()
        n = len(s["t"])
        k = min(max(upto + 1, 1), n) if n else 0
        t_end = float(s["t"][-1]) if n else 1.0
        T = float(self.skill.T) if self.skill is not None else float("nan")

        t = s["t"][:k]
        phase = s["phase"] / T if math.isfinite(T) and T > 0 else np.full(n, np.nan)
        vals = {"gamma": s["gamma"], "phase": phase, "error": 1000.0 * s["error"], "contact": s["in_contact"],
                "grasp": s["grasp"], "clearance": 1000.0 * s["clearance"]}
        data = []
        for _title, chart in CHARTS:  # the frames up to ``upto`` where the chart's values are known
            ys = [vals[key][:k] for key, _label, _color in chart]
            ok = np.all(np.isfinite(np.array(ys)), axis=0) if k else np.zeros(0, dtype=bool)
            if not np.any(ok):  # uPlot needs numbers: one point at 0 says "nothing yet"
                data.append((np.zeros(1), *(np.zeros(1) for _ in ys)))
            else:
                sel = np.flatnonzero(ok)
                sel = sel[np.unique(np.linspace(0, len(sel) - 1, min(len(sel), PLOT_POINTS)).round().astype(int))]
                data.append((t[sel], *(y[sel] for y in ys)))
        return data, max(t_end, 1e-3)

    def _make_plots(self, data: list[tuple[NDArray[np.float64], ...]], t_end: float) -> list[Any]:
        from viser import uplot

        out = []
        for (title, chart), d in zip(CHARTS, data, strict=True):
            series = (uplot.Series(label="t [s]"),
                      *(uplot.Series(label=label, stroke=color, width=1.5) for _key, label, color in chart))
            out.append(self.server.gui.add_uplot(
                d, series, title=title, height=110, legend=uplot.Legend(show=False),
                scales={"x": uplot.Scale(time=False, auto=False, range=(0.0, t_end))}))
        return out

    # ---- static scene ---------------------------------------------------------------------------
    def _build_static(self) -> None:
        s = self.server.scene
        z_floor = -0.14
        s.add_grid("/ground", width=0.6, height=0.6, cell_size=0.05, position=(0.1, 0.0, z_floor),
                   plane="xy", section_size=0.25)
        for sol in robot_base_solids(self.robot):
            self._solid("/robot/base/" + sol.name, sol)
        self._cyl = _unit_cylinder()
        self._ball = _unit_sphere()
        L = len(self.links)
        ident = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (max(L, 1), 1))
        self._drawn["/robot/links"] = s.add_batched_meshes_simple(
            "/robot/links", self._cyl[0], self._cyl[1], batched_wxyzs=ident[:L],
            batched_positions=np.zeros((L, 3)), batched_scales=np.ones((L, 3)),
            batched_colors=np.tile(np.array(LINK_COLOR, dtype=np.uint8), (L, 1)), lod="off", cast_shadow=False,
            receive_shadow=False)
        nb = self.robot.n_joints + 2 * L
        self._drawn["/robot/joints"] = s.add_batched_meshes_simple(
            "/robot/joints", self._ball[0], self._ball[1],
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (nb, 1)), batched_positions=np.zeros((nb, 3)),
            batched_scales=np.ones(nb), batched_colors=np.tile(np.array(JOINT_COLOR, dtype=np.uint8), (nb, 1)),
            lod="off", cast_shadow=False, receive_shadow=False)
        for e in range(self.robot.n_effectors):
            self._drawn[f"/robot/hand{e}"] = s.add_icosphere(f"/robot/hand{e}", radius=HAND_MARKER_RADIUS,
                                                             color=HAND_COLOR, subdivisions=3, cast_shadow=False)
        self._draw_ghosts(self._recorded_demos())

    def _solid(self, name: str, sol: Solid) -> None:
        s = self.server.scene
        op = None if sol.opacity >= 1.0 else sol.opacity
        if sol.kind == "box":
            h = s.add_box(name, dimensions=tuple(2.0 * v for v in sol.size[:3]), color=sol.color, opacity=op,
                          position=sol.p, wxyz=_quat_yaw(sol.yaw), cast_shadow=False)
        elif sol.kind == "sphere":
            h = s.add_icosphere(name, radius=sol.size[0], color=sol.color, opacity=op, position=sol.p,
                                cast_shadow=False)
        elif sol.kind == "cylinder":
            v, f = _unit_cylinder()
            r, H = sol.size[0], sol.size[1]
            h = s.add_mesh_simple(name, v * np.array([r, r, H]) + np.array([0.0, 0.0, 0.5 * H]), f,
                                  color=sol.color, opacity=op, position=sol.p, cast_shadow=False)
        else:
            a, b = np.asarray(sol.p), np.asarray(sol.q)
            v, f = _capsule(float(np.linalg.norm(b - a)), sol.size[0])
            h = s.add_mesh_simple(name, v, f, color=sol.color, opacity=op, position=tuple(0.5 * (a + b)),
                                  wxyz=tuple(_quat_z_to((b - a)[None, :])[0]), cast_shadow=False)
        self._drawn[name] = h

    def _remove(self, prefix: str) -> None:
        for key in [k for k in self._drawn if k.startswith(prefix)]:
            with contextlib.suppress(Exception):
                self._drawn.pop(key).remove()

    def _lines(self, name: str, pts: NDArray[np.float64], color: tuple[int, int, int], width: float) -> None:
        """A polyline (L, 3) as line segments (replaces the one of that name)."""
        self._remove(name)
        if len(pts) < 2:
            return
        seg = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
        self._drawn[name] = self.server.scene.add_line_segments(name, seg, colors=color, thickness=width,
                                                                thickness_units="screen")

    def _recorded_demos(self) -> list[NDArray[np.float64]]:
        """The hand paths of the recording's demonstration segments (a demonstrations log)."""
        if not self.rec.demos or self.robot.n_effectors == 0:
            return []
        th = np.array(self.rec.theta)
        return [self.robot.fk(th[a: b + 1]) for a, b in self.rec.demos]

    def _draw_ghosts(self, paths: list[NDArray[np.float64]]) -> None:
        for i, p in enumerate(paths):
            for e in range(p.shape[1] // 3):
                self._lines(f"/demos/{i}/{e}", p[:, 3 * e: 3 * e + 3], GHOST_COLOR, 1.5)

    # ---- the skill ------------------------------------------------------------------------------
    def _skill_loop(self) -> None:
        _be_nice()
        if self._skill_fn is not None:
            try:
                self.skill = self._skill_fn()
                self.skill_state = "ready" if self.skill is not None else "none"
            except Exception as exc:  # the view goes on without it: say why in the panel
                self.skill_state = f"not available: {' '.join(str(exc).split())}"
        if self.skill is not None:
            with contextlib.suppress(Exception):
                if not self.rec.demos:
                    self._draw_ghosts(self.skill.demos)
                gx = self.skill.generalised_x()
                for e in range(gx.shape[1] // 3):
                    self._lines(f"/skill/mean{e}", gx[:, 3 * e: 3 * e + 3], MEAN_COLOR, 1.5)
        self._redraw_skill = True
        while not self._stop.is_set():
            self._skill_event.wait(0.5)
            self._skill_event.clear()
            with self._skill_lock:
                key = self._skill_wanted
            if key is None or key in self._skill_paths or self.skill is None:
                continue
            try:
                path: SkillPath | str = self.skill.path_for(np.array(key[1]), list(key[2]), list(key[3]))
            except Exception as exc:
                path = f"no path for this goal: {' '.join(str(exc).split())}"
            with self._skill_lock:
                self._skill_paths[key] = path
            self._redraw_skill = True

    def _movement_key(self, frame: int) -> tuple[Any, ...] | None:
        mv = self.rec.movement(frame)
        if mv is None:
            return None
        gi, goals = mv
        start = self.rec.theta[goals[0].frame]
        ticks = []
        for g in goals[1:]:
            st = self.rec.status(g.frame)
            ticks.append(int(st["tick"]) if st is not None else 0)
        return (gi, tuple(float(v) for v in start), tuple(goals), tuple(ticks))

    def _update_skill(self, frame: int) -> None:
        key = self._movement_key(frame) if len(self.rec) else None
        if key is not None:
            kid = (key[0], len(key[2]))
            with self._skill_lock:
                if self._skill_wanted is None or (self._skill_wanted[0], len(self._skill_wanted[2])) != kid:
                    self._skill_wanted = key
                    self._skill_event.set()
                    self._redraw_skill = True
                key = self._skill_wanted
        if not self._redraw_skill:
            return
        self._redraw_skill = False
        path = None
        if key is not None:
            with self._skill_lock:
                path = self._skill_paths.get(key)
        self._remove("/skill/path")
        self._remove("/skill/tube")
        if isinstance(path, SkillPath):
            vis = self.gui_layers["learned skill"].value
            for e in range(path.x.shape[1] // 3):
                self._lines(f"/skill/path{e}", path.x[:, 3 * e: 3 * e + 3], SKILL_COLOR, 3.0)
                c, a = path.tube_centres[:, 3 * e: 3 * e + 3], path.tube_axes[:, 3 * e: 3 * e + 3]
                if len(c):
                    v, f = self._ball
                    self._drawn[f"/skill/tube{e}"] = self.server.scene.add_batched_meshes_simple(
                        f"/skill/tube{e}", v, f, batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (len(c), 1)),
                        batched_positions=c, batched_scales=np.maximum(a, 1e-4), batched_colors=SKILL_COLOR,
                        opacity=0.18, lod="off", cast_shadow=False, receive_shadow=False)
            for k, h in self._drawn.items():
                if k.startswith("/skill/"):
                    h.visible = vis
        sk = self.skill
        lines = []
        if self.skill_state == "loading":
            lines.append("learned skill: loading …")
        elif sk is None:
            lines.append(f"learned skill: {self.skill_state}")
        else:
            lines.append(f"learned skill: {sk.label}")
            if isinstance(path, SkillPath):
                g = ", ".join(f"{v:.3f}" for v in path.goal)
                lines.append(path.note or f"blue: the reference controller's path for the goal ({g}) from the "
                             "movement's start posture (ideal plant)")
                lines.append(f"tube: Σ̂ ellipsoids, σ of the hand velocity × T/{TUBE_TICKS_DIV:g} ticks")
            elif isinstance(path, str):
                lines.append(path)
            elif key is None:
                lines.append("no goal in this recording: the GMR mean path only")
            else:
                lines.append("computing the path for this goal …")
            lines.append("light blue: the GMR mean path (generalised demonstration); grey: demonstrations")
        self.gui_skill.content = "\n\n".join(lines)

    # ---- per frame ------------------------------------------------------------------------------
    def _render_loop(self) -> None:
        _be_nice()
        last_key: tuple[Any, ...] = ()
        last_plot = 0.0
        last_len = -1
        while not self._stop.wait(1.0 / (LIVE_RATE_HZ if self.live else RATE_HZ)):
            try:
                with self.rec.lock:
                    n = len(self.rec)
                    frame = self._advance(n)
                    key = (frame, n if self.live else 0, self.rec.version if self.live else 0)
                    if n and key != last_key and self.server.get_clients():  # nobody looks: nothing to send
                        self._draw_frame(frame, n)
                        last_key = key
                    if n != last_len:
                        self.gui_frame.max = max(n - 1, 1)
                        last_len = n
                    now = time.monotonic()
                    if n and now - last_plot > (1.0 if self.live else 0.1) and key != self._plot_key:
                        data, t_end = self._timeline(frame)
                        for plot, d in zip(self.gui_plots, data, strict=True):
                            plot.data = d
                            plot.scales = {"x": {"time": False, "auto": False, "range": (0.0, t_end)}}
                        self._plot_key = key
                        last_plot = now
                    if n:
                        self._update_skill(frame)
                self._write_state()
            except Exception as exc:  # never let the view die of one bad frame: say it in the panel
                self.gui_status.content = f"*render error: {' '.join(str(exc).split())}*"

    def _advance(self, n: int) -> int:
        p = self.play
        if n == 0:
            return 0
        if p.follow and self.live:
            p.frame = n - 1
        elif p.playing:
            now = time.monotonic()
            p.t_cursor += (now - p.last_wall) * p.speed
            p.last_wall = now
            t = self.rec.t
            f = p.frame
            while f + 1 < n and t[f + 1] <= p.t_cursor:
                f += 1
            p.frame = f
            if f >= n - 1 and not self.live:
                p.playing = False
                self.gui_play.label = "Play"
        p.frame = min(max(p.frame, 0), n - 1)
        return p.frame

    def _draw_frame(self, frame: int, n: int) -> None:
        rec, rob = self.rec, self.robot
        theta = rec.theta[frame]
        A, B, origins = link_points(rob, theta, self.links)
        obstacles = rec.obstacles(frame)
        clear = link_clearances(rob, theta, obstacles, self.links)
        robot_key = (frame, rec.obstacles_of[frame])
        if robot_key != self._robot_key:  # a held frame (live, not following) is not sent again
            self._draw_robot(frame, A, B, origins, clear)
            self._draw_clearance_labels(A, B, clear, obstacles)
            self._robot_key = robot_key
        # hand path of the current movement (or demonstration) up to the frame
        now = time.monotonic()
        if rob.n_effectors and self._path_frame != frame and (not self.live or now - self._path_drawn >= LIVE_SLOW_S):
            first = self._path_start(frame)
            # at most PATH_POINTS points (the last one the frame's): a slow browser keeps up
            idx = np.unique(np.linspace(first, frame, min(frame - first + 1, PATH_POINTS)).round().astype(int))
            hp = rob.fk(np.array([rec.theta[i] for i in idx]))
            for e in range(rob.n_effectors):
                self._lines(f"/trace/hand{e}", hp[:, 3 * e: 3 * e + 3], PATH_COLOR, 2.5)
            self._path_drawn = now
            self._path_frame = frame
        self._draw_goal(frame)
        self._draw_scene(frame)
        self._draw_obstacles(frame, obstacles)
        if not self.live or now - self._readout_drawn >= LIVE_SLOW_S:
            self._readout(frame, n, clear)
            self._readout_drawn = now
        if not self.play.playing or self.live:
            self.gui_frame.value = frame
        elif self.frames_drawn % 3 == 0:
            self.gui_frame.value = frame
        self.frames_drawn += 1
        vis = {name: cb.value for name, cb in self.gui_layers.items()}
        for key, hnd in self._drawn.items():
            root = key.split("/", 2)[1]
            for name, r_ in _LAYER_ROOT.items():
                if r_ == root and key.startswith(f"/{root}/"):
                    if hnd.visible != vis[name]:
                        hnd.visible = vis[name]
        with self.frame_changed:
            self.frame_changed.notify_all()

    def _draw_robot(self, frame: int, A: NDArray[np.float64], B: NDArray[np.float64], origins: NDArray[np.float64],
                    clear: list[LinkClearance]) -> None:
        """The robot at ``frame``: links coloured by clearance, joints, hand markers."""
        rec, rob = self.rec, self.robot
        theta = rec.theta[frame]
        d = B - A
        L = len(self.links)
        colors = np.tile(np.array(LINK_COLOR, dtype=np.uint8), (L, 1))
        for c in clear:
            if c.link >= 0:
                colors[c.link] = _clearance_color(c.delta)
        h = self._drawn["/robot/links"]
        h.batched_positions = 0.5 * (A + B)
        h.batched_wxyzs = _quat_z_to(d)
        h.batched_scales = np.column_stack([np.full(L, LINK_RADIUS), np.full(L, LINK_RADIUS),
                                            np.linalg.norm(d, axis=1)])
        h.batched_colors = colors
        balls = np.vstack([origins, A, B])
        r = np.concatenate([np.full(len(origins), JOINT_RADIUS), np.full(2 * L, LINK_RADIUS)])
        jb = self._drawn["/robot/joints"]
        jb.batched_positions = balls
        jb.batched_scales = r
        jb.batched_colors = np.vstack([np.tile(np.array(JOINT_COLOR, dtype=np.uint8), (len(origins), 1)),
                                       colors, colors])
        hands = rob.fk(theta).reshape(-1, 3) if rob.n_effectors else np.zeros((0, 3))
        for e, x in enumerate(hands):
            self._drawn[f"/robot/hand{e}"].position = tuple(float(v) for v in x)
        self._hands = hands
        self._shown_frame = frame
        self._shown_utime = rec.utime[frame]

    def _path_start(self, frame: int) -> int:
        rec = self.rec
        di = rec.demo_of[frame]
        if di >= 0:
            return rec.demos[di][0]
        mv = rec.movement(frame)
        return mv[1][0].frame if mv is not None else 0

    def _draw_goal(self, frame: int) -> None:
        g = self.rec.goal(frame)
        key = None if g is None else g.x
        if self._drawn_key("goal") == key:
            return
        self._remove("/goal/")
        if g is not None and g.x:
            for e in range(len(g.x) // 3):
                x = g.x[3 * e: 3 * e + 3]
                self._drawn[f"/goal/{e}"] = self.server.scene.add_icosphere(
                    f"/goal/{e}", radius=0.006, color=GOAL_COLOR, position=x, cast_shadow=False)
        self._keys["goal"] = key

    def _drawn_key(self, what: str) -> Any:
        return self._keys.get(what, "unset")

    def _scene_pose(self, frame: int) -> tuple[tuple[float, float, float], float, str] | None:
        from ...loop.teacher import HANDLE, TRAY_CENTER

        sr = self.rec.scene(frame)
        if sr is not None:
            return sr.handle, sr.yaw, "the joint server's scene reset"
        task = self.rec.task(frame)
        kind = self.scene_kind
        if task is not None and kind == "bucket":
            h = task["handle"]
            return (h[0], h[1], h[2]), math.pi / 2, "the task status's handle"
        if kind == "bucket":
            return HANDLE, math.pi / 2, "the demonstrated handle (no scene reset in the recording)"
        if kind == "tray":
            return TRAY_CENTER, math.pi / 2, "the demonstrated tray (no scene reset in the recording)"
        return None

    def _draw_scene(self, frame: int) -> None:
        pose = self._scene_pose(frame)
        key = None if pose is None else (pose[0], pose[1])
        if self._drawn_key("scene") == key:
            return
        self._remove("/scene/")
        if pose is not None:
            sols = (tray_solids(pose[0], pose[1]) if self.scene_kind == "tray" else
                    bucket_solids(pose[0], pose[1]))
            for sol in sols:
                self._solid("/scene/" + sol.name, sol)
            self._scene_note = pose[2]
        self._keys["scene"] = key

    def _draw_obstacles(self, frame: int, obstacles: list[Any]) -> None:
        key = self.rec.obstacles_of[frame]
        if self._drawn_key("obstacles") == key:
            return
        self._remove("/obstacles/")
        for sol in obstacle_solids(obstacles):
            self._solid("/obstacles/" + sol.name, sol)
        self._keys["obstacles"] = key

    def _draw_clearance_labels(self, A: NDArray[np.float64], B: NDArray[np.float64],
                               clear: list[LinkClearance], obstacles: list[Any]) -> None:
        if not clear:
            self._remove("/clearance/")
            return
        for c in clear:
            name = f"/clearance/{c.link}"
            mid = tuple(float(v) for v in 0.5 * (A[c.link] + B[c.link]))
            text = f"{1000 * c.delta:.0f} mm"
            h = self._drawn.get(name)
            if h is None:
                self._drawn[name] = self.server.scene.add_label(name, text, position=mid, font_screen_scale=0.7)
            else:
                h.text = text
                h.position = mid

    def _readout(self, frame: int, n: int, clear: list[LinkClearance]) -> None:
        rec = self.rec
        st, task = rec.status(frame), rec.task(frame)
        mode = "live" if self.live else "replay"
        t = rec.t[frame]
        head = f"**{mode}** — frame {frame} of {n - 1}, t = {t:.2f} s"
        di = rec.demo_of[frame]
        if di >= 0:
            head += f" — demonstration {di + 1} of {len(rec.demos)}"
        self.gui_status.content = head
        rows = []
        if st is not None:
            T = self.skill.T if self.skill is not None else None
            rows.append(f"controller: {STATE_NAMES.get(int(st['state']), str(int(st['state'])))}, tick "
                        f"{int(st['tick'])}{f' of T = {T}' if T else ''}, phase {st['phase']:.1f}, "
                        f"γ = {st['gamma']:.3f}")
            rows.append(f"following error |x* − g| = {1000 * st['max_abs_error']:.1f} mm")
            if int(st["num_obstacles"]) > 0:
                rows.append(f"obstacles {int(st['num_obstacles'])}, min clearance {1000 * st['min_clearance']:.1f} mm "
                            f"(controller), {int(st['avoid_active'])} points modulated")
        if task is not None:
            rows.append(f"hand–handle {1000 * task['handle_distance']:.1f} mm, contact "
                        f"{'**yes**' if task['in_contact'] else 'no'} ({task['contact_ticks']} ticks), grasp "
                        f"{'**yes**' if task['grasp'] else 'no'}")
        for c in clear:
            name = self.links[c.link].name if c.link >= 0 else "?"
            rows.append(f"clearance {name}: {1000 * c.delta:.1f} mm (to obstacle {c.obstacle}, inflated)")
        if not rows:
            rows.append("joint states only (no controller or joint-server status in this recording)")
        if self.rec.bad_messages:
            rows.append("undecodable messages skipped: " + ", ".join(f"{k} {v}" for k, v in
                                                                      sorted(self.rec.bad_messages.items())))
        if self._scene_note:
            rows.append(f"scene from {self._scene_note}")
        self.gui_readout.content = "\n\n".join(rows)

    # ---- automation ------------------------------------------------------------------------------
    def _write_state(self) -> None:
        if not self._state_path or self.server is None or self._shown_frame < 0:
            return
        clients = {}
        for cid, c in self.server.get_clients().items():
            cam = c.camera
            if cam.image_height <= 0:
                continue
            clients[str(cid)] = {"position": [float(v) for v in cam.position], "wxyz": [float(v) for v in cam.wxyz],
                                 "fov": float(cam.fov), "image_width": int(cam.image_width),
                                 "image_height": int(cam.image_height)}
        state = {"frame": self._shown_frame, "utime": self._shown_utime, "n_frames": len(self.rec),
                 "live": self.live, "follow": self.play.follow, "playing": self.play.playing,
                 "hands": self._hands.tolist(), "clients": clients, "skill": self.skill_state}
        tmp = Path(self._state_path + ".tmp")
        tmp.write_text(json.dumps(state))
        os.replace(tmp, self._state_path)


#: the timeline's charts: title, then (series key, label, colour) per line
CHARTS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("γ (modulation)", (("gamma", "γ", "#2563eb"),)),
    ("phase s / T", (("phase", "s / T", "#7c3aed"),)),
    ("following error |x* − g| [mm]", (("error", "error [mm]", "#dc2626"),)),
    ("contact (orange), grasp (green)", (("contact", "contact", "#ea580c"), ("grasp", "grasp", "#16a34a"))),
    ("min clearance [mm] (with obstacles)", (("clearance", "clearance [mm]", "#0891b2"),)),
)

_LAYER_ROOT = {"robot": "robot", "hand path": "trace", "learned skill": "skill", "demonstrations": "demos",
               "scene": "scene", "obstacles": "obstacles"}


VIEW_NICE = 10  # the view's own threads and its tap yield the CPU to the loop's processes


def _be_nice() -> None:
    """Lower this thread's scheduling priority (Linux: nice is per thread) by VIEW_NICE; where that is refused,
    leave it."""
    with contextlib.suppress(OSError, AttributeError):
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(os.getpriority(os.PRIO_PROCESS, tid) + VIEW_NICE, 19))


@contextlib.contextmanager
def _quiet() -> Any:
    """viser prints a banner and a goodbye to stdout: the view's first line of output is its own."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def _unit_cylinder() -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A cylinder of radius 1 and height 1 along z, centred at the origin (vertices, faces)."""
    import trimesh

    m = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=20)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def _unit_sphere() -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def _capsule(length: float, radius: float) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A capsule along z centred at the origin: its axis ``length`` long, radius ``radius``."""
    import trimesh

    m = trimesh.creation.capsule(height=max(length, 1e-6), radius=radius, count=[16, 16])
    v = np.asarray(m.vertices, dtype=np.float64)
    v[:, 2] -= 0.5 * (v[:, 2].max() + v[:, 2].min())
    return v.astype(np.float32), np.asarray(m.faces, dtype=np.uint32)
