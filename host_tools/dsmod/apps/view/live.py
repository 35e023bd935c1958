"""Live sources for the view: the LCM bus of this process's network namespace, or that of a running
``dsmod sim`` (whose loop runs in a private namespace of its own), joined through the orchestrator's report.

``dsmod sim --view`` (:func:`sim_with_view`) sets ``$DSMOD_SIM_REPORT`` to a FIFO before the run. The
orchestrator's first report, ``orchestrator PID``, names the process whose namespaces the loop uses; the view
then starts its tap there (:mod:`dsmod.apps.view.tap`, through ``nsenter -U -n``) and reads the FIFO again only
once the tap has subscribed. The orchestrator opens the FIFO for each report and an open for writing waits
for a reader, so it cannot start a child (nor send the goal) before the tap listens: the view sees the run
from its first joint state. Every report line is passed on to the file ``$DSMOD_SIM_REPORT`` named before, if
any.

The run of ``dsmod sim --view`` is watched (:func:`watched`): it ends by its outcome or its tick limit, never by
the wall clock, and SIGTERM while it runs stops it cleanly (its loop stopped, its log closed): the command
prints ``stopped by SIGTERM at tick K (N joint states followed live): no outcome`` and exits with 1. SIGTERM
once the run has ended (the replay) exits with the run's status.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ...loop.spec import SimSpec
from .record import Recording
from .tap import HEADER

__all__ = ["BusSource", "TapSource", "attach_to_sim", "serve_live", "sim_with_view", "watched"]

REPORT_ENV = "DSMOD_SIM_REPORT"
# the tap says when it has subscribed, or exits (its error): this bound only guards a tap that hangs; a tap at
# nice 10 on a loaded machine takes seconds to start, and the run waits for it (the view has its first state)
TAP_READY_TIMEOUT_S = 120.0
CLIENT_WAIT_S = 30.0  # dsmod sim --view: the run waits this long at most for a browser to show the view


class TapSource:
    """The tap (:mod:`dsmod.apps.view.tap`) as a child process, in the network namespace of process ``pid``
    (None: this one), feeding ``rec`` from a reader thread. :meth:`stop` lets it pass on what it has and
    ends it."""

    def __init__(self, rec: Recording, pid: int | None = None, lcm_url: str | None = None) -> None:
        self.rec = rec
        self.error: str | None = None
        self.ready = threading.Event()
        self.ended = threading.Event()
        argv = [sys.executable, "-m", "dsmod.apps.view.tap", lcm_url or ""]
        if pid is not None and _other_netns(pid):
            if shutil.which("nsenter") is None:
                raise OSError("nsenter not found (util-linux): the view cannot join the loop's network namespace")
            argv = ["nsenter", "-t", str(pid), "-U", "-n", "--preserve-credentials", "--", *argv]
        env = dict(os.environ)
        from ...loop.process import pythonpath

        env["PYTHONPATH"] = pythonpath(env)
        env["DSMOD_VIEW_PARENT"] = str(os.getpid())
        env.pop(REPORT_ENV, None)
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     env=env, start_new_session=True)
        self._thread = threading.Thread(target=self._read, name="dsmod-view-tap", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        out = self.proc.stdout
        assert out is not None
        try:
            while True:
                head = out.read(HEADER.size)
                if len(head) < HEADER.size:
                    break
                nc, nd = HEADER.unpack(head)
                body = out.read(nc + nd)
                if len(body) < nc + nd:
                    break
                if nc == 0:
                    self.ready.set()
                    continue
                self.rec.feed(body[:nc].decode("utf-8", "replace"), body[nc:])
        finally:
            if not self.ready.is_set():
                err = (self.proc.stderr.read() if self.proc.stderr else b"").decode(errors="replace").strip()
                self.error = err.splitlines()[-1] if err else f"the tap exited ({self.proc.poll()})"
            self.ready.set()
            self.ended.set()

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc.poll() is None:  # its group: nsenter and the tap, whether nsenter forked or not
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.ended.wait(timeout)
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()


class BusSource:
    """The LCM bus of this process (``lcm_url``, default $LCM_DEFAULT_URL or liblcm's), read by a thread of
    this process into ``rec``."""

    def __init__(self, rec: Recording, lcm_url: str | None = None) -> None:
        from ...loop import lcmbus
        from .tap import CHANNEL_PATTERN

        self.rec = rec
        self._stop = threading.Event()
        self.lc = lcmbus.LCM(lcm_url or "")
        self.lc.subscribe(CHANNEL_PATTERN, lambda ch, data: rec.feed(ch, data))
        self._thread = threading.Thread(target=self._run, name="dsmod-view-bus", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.lc.handle_timeout(100)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.lc.close()


def serve_live(*, port: int, open_browser: bool, robot: str | None = None, model: str | None = None,
               lcm_url: str | None = None, say: Callable[[str], None]) -> int:
    """``dsmod view`` without a log: follow the LCM bus of this network namespace live (it listens before the
    address is printed: the view has every state published after that line)."""
    from ...core.robot import load_robot
    from .service import Service, scene_for, serve, skill_loader

    rec = Recording(source="the LCM bus")
    rob = load_robot(robot or "hoap2")
    rec.n_joints = rob.n_joints
    src = BusSource(rec, lcm_url)
    try:
        svc = Service(rec, rob, title=f"live, LCM bus {lcm_url or os.environ.get('LCM_DEFAULT_URL') or '(default)'}",
                      port=port, open_browser=open_browser, skill=skill_loader(rob, model, None, say), live=True,
                      scene=scene_for(rob))
        return serve(svc)
    finally:
        src.stop()


def _other_netns(pid: int) -> bool:
    try:
        return os.stat(f"/proc/{pid}/ns/net").st_ino != os.stat("/proc/self/ns/net").st_ino
    except OSError:
        return False


@contextlib.contextmanager
def attach_to_sim(rec: Recording, say: Callable[[str], None], lcm_url: str | None = None) -> Iterator[dict[str, Any]]:
    """While the block runs a ``dsmod sim`` loop (:func:`dsmod.loop.sim.run_sim` in this process), its messages
    go to ``rec`` (see the module docstring). Yields a dict that gets ``"tap"`` (the :class:`TapSource`) once
    attached and ``"error"`` if attaching failed (the run goes on without the view's data then)."""
    outer = os.environ.get(REPORT_ENV)
    tmp = Path(tempfile.mkdtemp(prefix="dsmod-view-"))
    fifo = tmp / "report"
    os.mkfifo(fifo)
    info: dict[str, Any] = {}
    done = threading.Event()

    def forward(line: str) -> None:
        if outer:
            with contextlib.suppress(OSError), open(outer, "a") as fh:
                fh.write(line + "\n")

    def reader() -> None:
        try:
            with open(fifo, "rb", buffering=0) as fh:  # waits for the orchestrator's first report
                first = b""
                while not first.endswith(b"\n"):
                    chunk = fh.read(1)
                    if not chunk:
                        break
                    first += chunk
            if done.is_set():
                return
            line = first.decode(errors="replace").strip()
            forward(line)
            parts = line.split()
            if len(parts) == 2 and parts[0] == "orchestrator" and parts[1].isdigit():
                try:
                    tap = TapSource(rec, int(parts[1]), lcm_url)
                    info["tap"] = tap
                    if not tap.ready.wait(TAP_READY_TIMEOUT_S) or tap.error:
                        info["error"] = tap.error or "the tap did not subscribe in time"
                except OSError as exc:
                    info["error"] = str(exc)
            else:
                info["error"] = f"unexpected first report {line!r}"
        except OSError as exc:
            info["error"] = str(exc)
        finally:
            if info.get("error"):
                say(f"the view cannot follow the run live: {info['error']}")
            # from now on a reader is always there: the orchestrator's next reports go through at once
            fd = os.open(fifo, os.O_RDWR)
            info["fd"] = fd
            buf = b""
            while not done.is_set():
                try:
                    chunk = os.read(fd, 4096)
                except OSError:
                    break
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    ln, buf = buf.split(b"\n", 1)
                    if ln == b"\x00":
                        continue
                    forward(ln.decode(errors="replace"))

    th = threading.Thread(target=reader, name="dsmod-view-report", daemon=True)
    th.start()
    os.environ[REPORT_ENV] = str(fifo)
    try:
        yield info
    finally:
        if outer is None:
            os.environ.pop(REPORT_ENV, None)
        else:
            os.environ[REPORT_ENV] = outer
        done.set()
        if th.is_alive():  # wake the reader: a writer for its open, a byte for its read
            with contextlib.suppress(OSError):
                wfd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
                os.write(wfd, b"\x00\n")
                os.close(wfd)
        th.join(timeout=5)
        tap = info.get("tap")
        if tap is not None:
            tap.stop()
        if "fd" in info:
            with contextlib.suppress(OSError):
                os.close(info["fd"])
        shutil.rmtree(tmp, ignore_errors=True)


def _model_for(model: str | None, demos: Any, K: int | None, robot: Any, say: Callable[[str], None]) -> Any:
    """The run's model: the model file, else one trained on ``demos`` as ``dsmod sim`` trains it."""
    from ...core.model import Model
    from ...core.train import train
    from ...loop.lcmlog import load_demos

    if model is not None:
        return Model.load(model)
    ds = load_demos(demos, robot=robot)
    say(f"training on {demos} ({len(ds)} demonstrations, " + ("K by BIC" if K is None else f"K = {K}") + ") ...")
    m = train(ds, n_components=K, robot=robot)
    say(f"trained: K = {m.n_components}, T = {m.n_steps} ticks")
    return m


def watched(spec: SimSpec) -> SimSpec:
    """The run of ``dsmod sim --view`` (``dsmod sim`` applies this to its spec when the view runs it): a watched
    run ends by its outcome, its tick limit (``--max-ticks``; real time: ticks × the tick) or when it is stopped
    (SIGTERM, Ctrl-C), never by the wall-clock guards of a run nobody watches (120 s of real time, 300 s for a
    whole run): a browser on a loaded machine may take minutes to show what the run does."""
    return spec.replace(wall_limit_s=math.inf, timeout_s=math.inf)


def _by_sigterm(exc: KeyboardInterrupt, svc: Any) -> bool:
    """Whether the interrupt is SIGTERM: the view's own handler (:class:`~.service.Service`), or, while the run
    runs, that of :func:`dsmod.loop.process.signals_raise` (``KeyboardInterrupt("signal 15")``)."""
    return bool(svc.terminated) or str(exc) == f"signal {int(signal.SIGTERM)}"


def _stopped(rec: Recording) -> str:
    """The result line of a run stopped by SIGTERM: the last controller tick and the joint states followed."""
    with rec.lock:
        n = len(rec)
        st = rec.status(n - 1) if n else None
    at = f" at tick {int(st['tick'])}" if st is not None else " before the run started"
    return f"stopped by SIGTERM{at} ({n} joint states followed live): no outcome"


def sim_with_view(args: argparse.Namespace, run: Callable[[argparse.Namespace], int]) -> int:
    """``dsmod sim --view [PORT]``: serve the view, then the run (``run(args)``, the ``dsmod sim`` command
    itself) with the view following it live, then the replay until interrupted (see :mod:`dsmod.apps.view`)."""
    from concurrent.futures import Future, ThreadPoolExecutor

    from ...core.robot import load_robot
    from ...loop.sim import DEFAULT_SCENE_DEMOS, SCENE_ROBOT
    from .service import Service, scene_for
    from .skill import skill_from_blob, skill_from_model

    if args.compare:
        raise ValueError("--view shows one run: leave out --compare")

    def say(msg: str) -> None:
        print(f"dsmod sim: {msg}", file=sys.stderr, flush=True)

    robot = load_robot(SCENE_ROBOT[args.scene])
    rec = Recording(source="dsmod sim (live)")
    pool = ThreadPoolExecutor(max_workers=1)
    model_future: Future[Any] | None = None
    model_file: str | None = args.model  # the run gets the model as a file: the one given, or the one trained here
    demos = args.demos or (None if args.model or args.blob else DEFAULT_SCENE_DEMOS[args.scene])
    if args.blob:
        def skill() -> Any:
            return skill_from_blob(args.blob)
    else:
        model_future = pool.submit(_model_for, args.model, demos, args.components, robot, say)

        def skill() -> Any:
            assert model_future is not None
            m = model_future.result()
            where = f" trained on {demos}" if demos else (f" from {model_file}" if model_file else "")
            return skill_from_model(m, f"K = {m.n_components}, T = {m.n_steps}, {m.modulation} mode{where}",
                                    robot, demos)
    svc = Service(rec, robot, title="dsmod sim, live", port=args.view, open_browser=not args.no_open, skill=skill,
                  live=True, scene=scene_for(robot))
    code: int | None = None
    tmp = tempfile.TemporaryDirectory(prefix="dsmod-view-model-")
    try:
        svc.start()
        if not svc.view.wait_for_client(0.0):
            say(f"the run starts when a browser shows {svc.view.url} (at the latest in {CLIENT_WAIT_S:g} s)")
            svc.view.wait_for_client(CLIENT_WAIT_S)
        if model_future is not None and model_file is None:  # trained once, for the run and the view
            model_file = str(Path(tmp.name) / "model.npz")
            model_future.result().save(model_file)
            args.model = model_file
        args._in_view = True
        with attach_to_sim(rec, say, args.lcm_url) as info:
            code = run(args)
        svc.view.finish_live("the run has ended: replaying it" if "error" not in info else
                             f"the run has ended; the view could not follow it live ({info['error']})")
        say(f"the run has ended; the view replays it at {svc.view.url} until interrupted (Ctrl-C)")
        svc.wait()
        return code
    except KeyboardInterrupt as exc:
        if not _by_sigterm(exc, svc):
            raise  # Ctrl-C: interrupted (130)
        if code is not None:  # the run had ended: the replay is over, with the run's status
            return code
        print(_stopped(rec), flush=True)  # the run's loop is stopped and its log closed by now
        return 1
    finally:
        svc.stop()
        pool.shutdown(wait=False, cancel_futures=True)
        tmp.cleanup()
