"""One view served until interrupted (:class:`Service`), and the commands that serve a log (``dsmod view LOG``)
or write it as MCAP: the robot and the skill a recording is shown with.

:class:`Service` prints ``serving on http://127.0.0.1:P/`` as the command's first line of output, opens a
browser where there is a display (unless told not to), and serves until interrupted: Ctrl-C ends it with
status 130 (``dsmod: interrupted``), SIGTERM cleanly with 0 (``dsmod sim --view``: with the run's status).
The live sources (:mod:`.live`) and the experiment's replay (:mod:`.experiment`) build on this module; it
imports neither.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import webbrowser
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ...core.robot import Robot, load_robot
from .record import Recording, read_log
from .server import View

__all__ = ["DEFAULT_PORT", "Service", "default_demos", "export_log", "robot_for", "scene_for", "serve", "serve_log",
           "skill_loader"]

DEFAULT_PORT = 8080
SHIPPED_ROBOTS = ("hoap2", "hoap2_bimanual")


def robot_for(n_joints: int, robot: str | Robot | None, source: str) -> Robot:
    """The robot of a recording: ``robot`` (a name, ``FILE.json[:NAME]`` or a Robot) if given, else the shipped
    description with that many joints; ValueError (one line) when there is none or they differ."""
    if robot is not None:
        r = load_robot(robot)
        if r.n_joints != n_joints:
            raise ValueError(f"{source}: joint states of {n_joints} joints, but robot {r.name!r} has {r.n_joints}")
        return r
    for name in SHIPPED_ROBOTS:
        r = load_robot(name)
        if r.n_joints == n_joints:
            return r
    have = ", ".join(f"{n} ({load_robot(n).n_joints} joints)" for n in SHIPPED_ROBOTS)
    raise ValueError(f"{source}: joint states of {n_joints} joints, and no robot description has {n_joints} "
                     f"(shipped: {have}); give one with --robot FILE.json[:NAME]")


def scene_for(robot: Robot) -> str | None:
    """The joint server's scene of a robot: the bucket (hoap2), the tray (hoap2_bimanual), else none."""
    return {"hoap2": "bucket", "hoap2_bimanual": "tray"}.get(robot.name)


def default_demos(robot: Robot) -> Path | None:
    """The shipped demonstrations of a robot's scene (what ``dsmod sim`` trains on by default)."""
    from ...loop.sim import DEFAULT_SCENE_DEMOS

    scene = scene_for(robot)
    return DEFAULT_SCENE_DEMOS[scene] if scene in DEFAULT_SCENE_DEMOS else None


def skill_loader(robot: Robot, model: str | None, demos: str | os.PathLike[str] | None,
                 say: Callable[[str], None]) -> Callable[[], Any] | None:
    """A callable that makes the view's skill: the model file ``model``, else a model trained on ``demos``
    (default: the scene's shipped demonstrations, K by the BIC elbow as ``dsmod sim`` does); None when there is
    neither."""
    from .skill import skill_from_model

    if model is not None:
        def load() -> Any:
            from ...core.model import Model

            m = Model.load(model)
            if m.n != robot.n_joints:
                raise ValueError(f"{model}: a model of {m.n} joints, the recording has {robot.n_joints}")
            return skill_from_model(m, f"{model}: K = {m.n_components}, T = {m.n_steps}, {m.modulation} mode",
                                    robot, None)
        return load
    path = Path(demos) if demos is not None else default_demos(robot)
    if path is None:
        return None

    def train_it() -> Any:
        from ...core.train import train
        from ...loop.lcmlog import load_demos

        ds = load_demos(path, robot=robot)
        say(f"training the skill on {path} ({len(ds)} demonstrations, K by BIC) for the view ...")
        m = train(ds, robot=robot)
        say(f"the skill is trained: K = {m.n_components}, T = {m.n_steps}")
        return skill_from_model(m, f"trained on {path}: K = {m.n_components}, T = {m.n_steps}, {m.modulation} mode",
                                robot, path)
    return train_it


class Service:
    """One view served until interrupted (see the module docstring)."""

    def __init__(self, rec: Recording, robot: Robot, *, title: str, port: int, open_browser: bool,
                 skill: Callable[[], Any] | None = None, live: bool = False, scene: str | None = None,
                 notes: list[str] | None = None) -> None:
        self.view = View(rec, robot, title=title, port=port, skill=skill, live=live, scene=scene, notes=notes)
        self.open_browser = open_browser
        self._term = threading.Event()
        self._waiting = False
        self._old_term: Any = None

    def start(self) -> None:
        self.view.start()
        print(f"serving on {self.view.url}", flush=True)
        self._old_term = signal.signal(signal.SIGTERM, self._on_term)
        if self.open_browser:
            if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform == "darwin":
                try:
                    webbrowser.open(self.view.url)
                except webbrowser.Error:
                    pass
            else:
                print(f"dsmod view: no display here: open {self.view.url} in a browser", file=sys.stderr,
                      flush=True)

    @property
    def terminated(self) -> bool:
        """Whether SIGTERM has arrived since :meth:`start` (while this view's handler was in place)."""
        return self._term.is_set()

    def _on_term(self, signum: int, frame: object) -> None:
        self._term.set()
        if not self._waiting:
            raise KeyboardInterrupt("SIGTERM")

    def wait(self) -> None:
        """Serve until SIGTERM (returns) or Ctrl-C (KeyboardInterrupt)."""
        self._waiting = True
        try:
            while not self._term.wait(0.5):
                pass
        finally:
            self._waiting = False

    def stop(self) -> None:
        self.view.stop()
        if self._old_term is not None:
            signal.signal(signal.SIGTERM, self._old_term)
            self._old_term = None


def serve_log(path: str, *, port: int, open_browser: bool, robot: str | None = None, model: str | None = None,
              demos: str | None = None, say: Callable[[str], None]) -> int:
    """``dsmod view LOG``: replay an LCM log."""
    rec = read_log(path)
    rob = robot_for(rec.n_joints, robot, path)
    kind = ("demonstrations" if rec.demos else "a run" if rec.statuses or rec.goals else "joint states")
    notes = [f"{path}: {len(rec)} joint states ({kind}"
             + (f", {len(rec.demos)} demonstrations: the ghost paths" if rec.demos else "") + f"), robot {rob.name}"]
    skill_demos = demos if demos is not None else (path if rec.demos and model is None else None)
    svc = Service(rec, rob, title=Path(path).name, port=port, open_browser=open_browser,
                  skill=skill_loader(rob, model, skill_demos, say), scene=scene_for(rob), notes=notes)
    return serve(svc)


def export_log(path: str, out: str, *, robot: str | None = None) -> int:
    """``dsmod view LOG --mcap OUT.mcap``: the log as MCAP with Foxglove schemas (:mod:`.mcap_export`)."""
    from .mcap_export import export_mcap

    rec = read_log(path)
    rob = robot_for(rec.n_joints, robot, path)
    n = export_mcap(rec, rob, out, scene_for(rob))
    print(f"wrote {out}: {n} frames of {path} (topics /dsmod/robot, /dsmod/status, /dsmod/scene)")
    return 0


def serve(svc: Service) -> int:
    """Start ``svc``, serve until SIGTERM (returns 0) or Ctrl-C (KeyboardInterrupt), stop it."""
    try:
        svc.start()
        svc.wait()
        return 0
    finally:
        svc.stop()
