"""``dsmod demos record``: kinesthetic demonstrations recorded from the joint server, as an LCM log.

The joint server (``hoap2_sim``) is put in passive mode (``dsm.sim_control_t`` CMD_MODE passive): its
joints follow a teacher. The scripted teacher of :mod:`dsmod.loop.teacher` (:func:`~dsmod.loop.teacher.plan_bucket`
and :func:`~dsmod.loop.teacher.bucket_trajectory`: via-points above the handle, natural variability of timing,
path and start posture) publishes its joint trajectory on ``DSM_TEACH`` at the tick rate, one
``dsm.joint_command_t`` per tick; each demonstration is framed by ``dsm.demo_marker_t`` BEGIN / END on
``DSM_DEMO_MARKER``. Before each demonstration the scene is reset (CMD_RESET) to the bucket pose and the
start posture of that demonstration.

``task="tray"`` (``--task tray``): the two-arm tray task on the 9-DOF ``hoap2_bimanual`` instead: the
joint server runs its tray scene (``hoap2_sim --scene tray``), the teacher is
:func:`~dsmod.loop.teacher.teach_tray` (both hands come down onto the tray's two handles from above; made
up front, one IK per sample), and each reset puts the tray at the demonstration's centre, the midpoint of
its two final hand positions (the teacher's hand paths end at the handles).

Lockstep (default): the server advances one tick per teacher command; the recorder sends the next one when
the joint state of the previous has arrived, so the log is the same on every machine for a seed.
``--realtime`` plays the teacher on the wall clock.

Who writes the log (``logger``):

* ``"inprocess"`` (default): the recorder subscribes to ``DSM_JOINT_STATE`` and ``DSM_DEMO_MARKER`` itself
  and writes, with ``lcm.EventLog``, each demonstration as it received it: the BEGIN marker, every joint
  state up to the END marker, the END marker, each event stamped with the message's own ``utime`` (the
  joint server's clock). The server's states between demonstrations (the reset, and in lockstep its start
  guard, which republishes the same state until the first command) are not written. In lockstep nothing
  can be lost: the next teacher sample is sent only after the state answering the previous one (a new
  utime) has been received and stored, and a marker counts only once the recorder has received it back
  from the bus. After each completed demonstration the log so far is written whole to a temporary file
  and renamed over the previous one, so what is on disk is always a complete log of the demonstrations
  completed so far. Lockstep recordings are byte-identical from run to run for a seed.
* ``"lcm-logger"``: an ``lcm-logger`` child records the two channels (as it would next to a real robot).
  The recorder waits until a probe message on ``DSM_RECORD_PROBE`` shows up in the logger's file before
  the first demonstration, and again after the last one before it stops the logger. lcm-logger can drop
  messages when lockstep publishes at thousands of states per second; the read-back check then fails.

Where the output goes: the log is written to a hidden temporary file next to the output
(``.OUT.XXXX.recording``); when the recording is done it is read back (:func:`dsmod.load_demos`:
the number of demonstrations and, in lockstep, the number of samples of each), and only then renamed onto
the output. A failed or interrupted recording never touches the output: the demonstrations completed so
far, if they read back correctly, are kept in ``OUT.partial`` (replacing an older one), otherwise nothing
is kept.

Everything runs in a private network namespace (:mod:`dsmod.loop.netns`), like ``dsmod sim``, and receives
through :class:`dsmod.loop.lcmbus.LCM`, which refuses malformed datagrams (counted in the summary's
``dropped_datagrams``) instead of dying of them. Progress (one
line per completed demonstration: ``demonstration I of N complete: S samples (written)``) goes to the
``progress`` callback (the CLI prints it on stderr as it happens).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import netns
from .channels import CHANNELS, PROBE_CHANNEL
from .process import Children, SimError, find_binary, inside_main, lcm_logger, pythonpath, signals_raise
from .sim import BOOT_TIMEOUT_S, hoap2_sim_options, sim_control
from .spec import DEFAULT_BUCKET_YAW, DEFAULT_RECORD_N, DEFAULT_RECORD_SEED, RecordSpec

__all__ = ["DEFAULT_N", "DEFAULT_SEED", "LOGGERS", "TASKS", "TASK_ROBOT", "check_log", "complete_demonstrations",
           "record_demos"]

DEFAULT_SEED = DEFAULT_RECORD_SEED
DEFAULT_N = DEFAULT_RECORD_N
#: Who writes the log: the recorder itself (lossless in lockstep) or an lcm-logger child.
LOGGERS = ("inprocess", "lcm-logger")
#: The recorded tasks and the robot of each (the joint server's scene has the task's name).
TASK_ROBOT = {"bucket": "hoap2", "tray": "hoap2_bimanual"}
TASKS = tuple(TASK_ROBOT)
LOG_CHANNELS = f"^({CHANNELS['state']}|{CHANNELS['marker']}|{PROBE_CHANNEL})$"

Progress = Callable[[str], None]


def _write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` then rename ``tmp`` onto ``path`` (same folder): readers see the old or the new file."""
    tmp = path.with_name(path.name + ".next")
    write(tmp)
    _fsync(tmp)
    os.replace(tmp, path)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_json(path: Path, obj: Any) -> None:
    _write_atomic(path, lambda p: p.write_text(json.dumps(obj)))


def _inside(spec: RecordSpec, progress: Progress | None = None) -> dict[str, Any]:
    """The recording itself (inside the namespace). After each completed demonstration the summary so far
    goes to ``spec.result`` and (in-process logger) the log so far to ``spec.log``, both atomically:
    the summary first, so the log on disk never holds more demonstrations than the summary."""
    from .. import msg as dsm  # the message types of the LCM package dsm
    from ..core.robot import load_robot

    say = progress or (lambda _msg: None)
    robot = load_robot(TASK_ROBOT[spec.task])
    result_path = Path(spec.result)
    in_process = spec.logger == "inprocess"
    n = spec.n
    demonstration = _teacher(spec, robot)
    bus = _RecordBus(spec)
    summary: dict[str, Any] = {"demos": [], "n": n, "complete": False, "logger": spec.logger,
                               "dropped_datagrams": 0}
    _write_json(result_path, summary)
    token = f"dsmod-record {os.getpid()} {time.time_ns()}".encode()
    with signals_raise(), Children(Path(spec.workdir)) as children:
        watch: list[str] = []
        if not in_process:
            children.start("lcm-logger", spec.logger_argv)
            watch.append("lcm-logger")
            bus.probe_logged(token + b" start", children, watch)
        children.start("hoap2_sim", spec.sim_argv)
        watch.append("hoap2_sim")
        bus.wait(lambda: bus.latest["n_states"] > 0, "the first joint state", children, watch)
        for i in range(n):
            duration, pose, theta = demonstration(i)
            bus.teach(i, pose, theta, robot.n_joints, children, watch)
            tk = bus.latest["task"]
            # samples: the joint states between this demonstration's markers (lockstep: one per teacher
            # sample; real time: the joint server's ticks, which the wall clock decides); sent: the teacher's
            # samples (commands published), the count a lockstep log is checked against
            written = int(bus.latest["framed_states"])
            summary["demos"].append({
                "index": i, "samples": written, "sent": int(theta.shape[0]), "duration_s": duration,
                "handle": [float(v) for v in pose],
                "contact_ticks": int(tk.contact_ticks) if tk else -1,
                "max_penetration": float(tk.max_penetration) if tk else float("nan"),
                "grasp": bool(tk.grasp) if tk else False,
            })
            summary["complete"] = i == n - 1
            summary["dropped_datagrams"] = bus.lc.dropped  # malformed deliveries refused (dsmod.loop.lcmbus)
            _write_json(result_path, summary)
            if in_process:
                bus.save_log()
                say(f"demonstration {i + 1} of {n} complete: {written} samples (written)")  # counted from 1
            else:
                say(f"demonstration {i + 1} of {n} complete: {written} samples (sent to lcm-logger)")
        bus.control(dsm.sim_control_t.CMD_QUIT)
        children.stop("hoap2_sim")
        if not in_process:
            bus.probe_logged(token + b" end", children, ["lcm-logger"])
            rc = children.stop("lcm-logger", sig=2)  # SIGINT: the logger writes what it holds and closes
            if rc not in (0, -2):
                raise SimError(f"lcm-logger exited with status {rc}: {children.tail('lcm-logger')}")
    return summary


def _teacher(spec: RecordSpec, robot: Any) -> Callable[[int], tuple[float, Any, Any]]:
    """The scripted teacher of ``spec.task``: i → (duration, scene pose — bucket handle or tray centre — and
    joint trajectory) of demonstration i. The bucket's plans are drawn here, their trajectories made one at a
    time when asked; the tray's are made here, one IK per sample."""
    from .teacher import HANDLE, TRAY_CENTER, bucket_trajectory, plan_bucket, teach_tray

    tick, n = spec.tick, spec.n
    rng = np.random.default_rng(spec.seed)
    if spec.task == "tray":
        center = spec.handle if spec.handle else TRAY_CENTER
        # each plan: (duration, the tray's centre, the joint trajectory); made up front (one IK per sample)
        taught = teach_tray(n, seed=spec.seed, center=center, tick=tick, robot=robot)
        trays = [(float(d.t[-1]), np.asarray(d.x if d.x is not None else robot.fk(d.theta))[-1].reshape(2, 3).mean(0),
                  d.theta) for d in taught]

        def tray_demonstration(i: int) -> tuple[float, Any, Any]:
            return trays[i]

        return tray_demonstration
    handle = spec.handle if spec.handle else HANDLE
    plans = [plan_bucket(rng, handle, robot) for _ in range(n)]  # the trajectories are made one at a time

    def bucket_demonstration(i: int) -> tuple[float, Any, Any]:
        _t, th = bucket_trajectory(plans[i], tick, robot)
        return float(plans[i].duration), plans[i].handle, th

    return bucket_demonstration


class _RecordBus:
    """The recorder's side of the bus (inside the namespace): the newest joint state and task status, the
    markers seen, the in-process log's events, waits on them, the scene's controls, and one demonstration's
    teaching (reset, BEGIN, the teacher's commands, END)."""

    def __init__(self, spec: RecordSpec) -> None:
        from .. import msg as dsm
        from . import lcmbus

        self.spec = spec
        self.lockstep = lockstep = spec.lockstep
        in_process = spec.logger == "inprocess"
        self.log_path = Path(spec.log)
        self.ch = CHANNELS
        self.lc = lcmbus.LCM(spec.lcm_url or "")  # not lcm.LCM: its receiver dies of one malformed datagram
        # n_states: every joint state; n_fresh: those that are not a repeat of the previous one (lockstep: the
        # server's start guard republishes its state, same utime, until the first command after a reset)
        # framed_states: the joint states stored (in-process) or seen by the logger's side of the bus since the
        # last BEGIN marker: what the log holds for the demonstration, the count its progress line reports
        self.latest: dict[str, Any] = {"state": None, "n_states": 0, "n_fresh": 0, "task": None, "n_markers": 0,
                                       "framed": False, "framed_states": 0}
        latest = self.latest
        self.events: list[tuple[int, str, bytes]] = []  # in-process logger: each demonstration's events, in order
        events = self.events

        def on_state(channel: str, data: bytes) -> None:
            s = dsm.joint_state_t.decode(data)
            prev = latest["state"]
            latest["state"] = s
            latest["n_states"] += 1
            if lockstep and prev is not None and s.utime == prev.utime:
                return
            latest["n_fresh"] += 1
            if latest["framed"]:
                latest["framed_states"] += 1
            if in_process and latest["framed"]:
                events.append((int(s.utime), channel, bytes(data)))

        def on_marker(channel: str, data: bytes) -> None:
            mk = dsm.demo_marker_t.decode(data)
            latest["n_markers"] += 1
            if mk.event == dsm.demo_marker_t.EVENT_BEGIN:
                latest["framed"] = True
                latest["framed_states"] = 0
            if in_process and latest["framed"]:
                events.append((int(mk.utime), channel, bytes(data)))
            if mk.event == dsm.demo_marker_t.EVENT_END:
                latest["framed"] = False

        def on_task(channel: str, data: bytes) -> None:
            latest["task"] = dsm.task_status_t.decode(data)

        self.lc.subscribe(self.ch["state"], on_state)
        self.lc.subscribe(self.ch["marker"], on_marker)
        self.lc.subscribe(self.ch["task"], on_task)

    def wait(self, cond: Callable[[], bool], what: str, children: Children, watch: Sequence[str],
             poke: Callable[[], None] | None = None) -> None:
        t_end = time.monotonic() + BOOT_TIMEOUT_S
        t_poke = 0.0
        while not cond():
            now = time.monotonic()
            if now > t_end:
                raise SimError(f"timed out waiting for {what} ("
                               + "; ".join(f"{w}: {children.tail(w)}" for w in watch) + ")")
            children.check(watch)
            if poke is not None and now >= t_poke:
                poke()
                t_poke = now + 0.05
            self.lc.handle_timeout(20)

    def drain(self) -> None:
        # everything already received is handled before anything that is answered is sent: while the
        # recorder computes a trajectory the start guard's repeats pile up, and a full socket buffer would
        # drop the answer (in lockstep, a wait that never ends)
        while self.lc.handle_timeout(0) > 0:
            pass

    def control(self, command: int, **kw: Any) -> None:
        self.drain()
        m = sim_control(command, handle=kw.get("handle"), posture=kw.get("posture"), mode=kw.get("mode", 0),
                        yaw=self.spec.bucket_yaw)
        self.lc.publish(self.ch["control"], m.encode())

    def marker(self, event: int, index: int, children: Children, watch: Sequence[str]) -> None:
        from .. import msg as dsm

        latest = self.latest
        mk = dsm.demo_marker_t()
        mk.utime = int(latest["state"].utime)  # the joint server's clock: the log content is reproducible
        mk.event = event
        mk.index = index
        self.drain()
        m0 = latest["n_markers"]
        self.lc.publish(self.ch["marker"], mk.encode())
        # received back from the bus (and, in-process, stored) before anything else is sent
        self.wait(lambda: latest["n_markers"] > m0, f"demo marker {event} of demonstration {index}", children,
                  watch)

    def logger_has(self, token: bytes) -> bool:
        try:
            return token in self.log_path.read_bytes()
        except OSError:
            return False

    def probe_logged(self, token: bytes, children: Children, watch: Sequence[str]) -> None:
        """lcm-logger mode: publish a probe until it is in the logger's file (flushed every 10 ms): the
        logger is subscribed (first probe) or has written everything received before it (last probe)."""
        self.wait(lambda: self.logger_has(token), "lcm-logger to write its probe message", children, watch,
                  poke=lambda: self.lc.publish(PROBE_CHANNEL, token))

    def save_log(self) -> None:
        import lcm

        events = self.events

        def write(p: Path) -> None:
            log = lcm.EventLog(str(p), "w", overwrite=True)
            try:
                for utime, channel, data in events:
                    log.write_event(utime, channel, data)
            finally:
                log.close()

        _write_atomic(self.log_path, write)

    def teach(self, i: int, pose: Any, theta: Any, n_joints: int, children: Children, watch: Sequence[str]) -> None:
        """Demonstration i: the scene reset to ``pose`` and the start of ``theta`` in passive mode, BEGIN, one
        teacher command per sample (lockstep: each after the state answering the previous; else on the wall
        clock), END."""
        from .. import msg as dsm

        latest, lockstep, tick = self.latest, self.lockstep, self.spec.tick
        start = theta[0]
        n0 = latest["n_states"]

        def reset_done(n0: int = n0, start: Any = start, pose: Any = pose) -> bool:
            s, tk = latest["state"], latest["task"]
            return (latest["n_states"] > n0 and s is not None and tk is not None
                    and s.mode == dsm.joint_state_t.MODE_PASSIVE
                    and float(np.max(np.abs(np.array(s.position[: n_joints]) - start))) < 1e-9
                    and float(np.max(np.abs(np.array(tk.handle_position) - pose))) < 1e-12)

        self.control(dsm.sim_control_t.CMD_RESET, handle=pose, posture=start)
        self.control(dsm.sim_control_t.CMD_MODE, mode=dsm.joint_state_t.MODE_PASSIVE)
        self.wait(reset_done, f"the reset before demonstration {i}", children, watch)
        self.marker(dsm.demo_marker_t.EVENT_BEGIN, i, children, watch)
        vel = np.vstack([np.diff(theta, axis=0), np.zeros((1, theta.shape[1]))]) / tick
        t_next = time.monotonic()
        for j in range(theta.shape[0]):
            cmd = dsm.joint_command_t()
            cmd.utime = int(time.time() * 1e6)
            # lockstep: answer the newest state (the server ignores a command for an older one)
            cmd.state_utime = int(latest["state"].utime) if lockstep else 0
            cmd.num_joints = n_joints
            # the segment of tick j ends at θ_j and has the velocity of the way there
            v = vel[j - 1] if j > 0 else np.zeros(n_joints)
            cmd.position = list(theta[j]) + [0.0] * (16 - n_joints)
            cmd.velocity = list(v) + [0.0] * (16 - n_joints)
            self.drain()
            n_before = latest["n_fresh"]
            self.lc.publish(self.ch["teach"], cmd.encode())
            if lockstep:
                def answered(n_before: int = n_before) -> bool:
                    return bool(latest["n_fresh"] > n_before)

                self.wait(answered, f"the joint state of sample {j} of demonstration {i}", children, watch)
            else:
                t_next += tick
                while time.monotonic() < t_next:
                    self.lc.handle_timeout(max(1, int(1000 * (t_next - time.monotonic()))))
        if not lockstep:
            t_end = time.monotonic() + 3 * tick
            while time.monotonic() < t_end:
                self.lc.handle_timeout(5)
        self.marker(dsm.demo_marker_t.EVENT_END, i, children, watch)


# ---- read-back check, keeping what is good ---------------------------------------------------------
def check_log(log: str | os.PathLike[str], recorded: Sequence[dict[str, Any]], lockstep: bool,
              n: int | None = None) -> tuple[int, str | None]:
    """Read ``log`` back (:func:`dsmod.load_demos`) against the summary of what was ``recorded``:
    returns (complete demonstrations read back, None) when they are the first of the recorded ones —
    all ``n`` of them when ``n`` is given — each (in lockstep) with its number of samples; else (count,
    what is wrong)."""
    from .lcmlog import load_demos

    path = Path(log)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            demos = load_demos(path)
        except ValueError as exc:
            return 0, str(exc)
    k = len(demos)
    if n is not None:
        if k != n:
            return k, f"{k} demonstrations read back, {n} recorded"
        if caught:  # a complete recording has no incomplete segment and no truncated tail
            return k, str(caught[0].message)
    if k > len(recorded):
        return k, f"{k} demonstrations read back, {len(recorded)} recorded"
    if lockstep:  # one joint state per teacher sample: a shorter demonstration lost messages on the way
        sent = [int(s.get("sent", s["samples"])) for s in recorded]
        short = [f"demonstration {i}: {len(d)} of {c} samples"
                 for i, (d, c) in enumerate(zip(demos, sent, strict=False)) if len(d) != c]
        if short:
            return k, f"joint states lost ({'; '.join(short)})"
    return k, None


def _as_read_back(summary: dict[str, Any], log: Path) -> None:
    """Each demonstration's ``samples`` and ``duration_s`` as the log holds them (what :func:`dsmod.load_demos`
    and ``dsmod info`` count: the joint states between its markers, last minus first time); the teacher's
    planned duration stays in ``planned_duration_s``."""
    from .lcmlog import load_demos

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_log has already judged the file
        back = load_demos(log)
    for d, demo in zip(summary["demos"], back, strict=False):
        d["planned_duration_s"] = d["duration_s"]
        d["samples"] = len(demo)
        d["duration_s"] = demo.duration


def _partial_path(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _keep_partial(tmp_log: Path, out: Path, result: Path, lockstep: bool) -> str:
    """After a failed or interrupted recording: the demonstrations completed so far go to OUT.partial
    if they read back correctly; OUT itself is never touched. Says what happened."""
    unchanged = f"; {out} unchanged" if out.exists() else ""
    try:
        recorded = json.loads(result.read_text())["demos"]
    except (OSError, ValueError, KeyError):
        recorded = []
    if not recorded or not tmp_log.exists() or tmp_log.stat().st_size == 0:
        return f"no demonstration was complete, nothing kept{unchanged}"
    k, problem = check_log(tmp_log, recorded, lockstep)
    if problem is not None or k == 0:
        return f"nothing kept ({problem or 'no complete demonstration in the log'}){unchanged}"
    partial = _partial_path(out)
    _fsync(tmp_log)
    os.replace(tmp_log, partial)
    return f"the {k} complete demonstration{'s' if k != 1 else ''} recorded so far kept in {partial}{unchanged}"


def _run_child(spec_path: Path, work: Path, say: Progress, timeout_s: float) -> None:
    """Run the recorder in a fresh namespace; its progress lines are passed on as they come."""
    env = dict(os.environ)
    env["PYTHONPATH"] = pythonpath(env)
    err_path = work / "recorder.err"
    with open(err_path, "w") as err:
        proc = netns.popen([sys.executable, "-m", "dsmod.loop.record", "--inside", str(spec_path)], env=env,
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, text=True,
                           start_new_session=True)
    timed_out = threading.Event()

    def on_timeout() -> None:
        timed_out.set()
        netns.stop_group(proc)

    timer = threading.Timer(timeout_s, on_timeout)
    timer.daemon = True
    timer.start()
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            say(line.rstrip("\n"))
        proc.wait()
    except BaseException:
        netns.stop_group(proc)
        raise
    finally:
        timer.cancel()
        if proc.stdout is not None:
            proc.stdout.close()
    if timed_out.is_set():
        raise SimError(f"recording did not finish within {timeout_s:g} s")
    rc = proc.returncode
    if rc != 0:
        lines = err_path.read_text(errors="replace").strip().splitlines()
        why = lines[-1].removeprefix("dsmod demos record: ") if lines else "no message"
        how = f"killed by signal {-rc}" if rc < 0 else ("interrupted" if rc == 130 else f"exit {rc}")
        raise SimError(f"the recorder failed ({how}): {why}")


def record_demos(
    out: str | os.PathLike[str],
    n: int = DEFAULT_N,
    seed: int = DEFAULT_SEED,
    *,
    task: str = "bucket",
    handle: Sequence[float] | None = None,
    bucket_yaw: float = DEFAULT_BUCKET_YAW,
    lockstep: bool = True,
    tick: float = 0.01,
    logger: str = "inprocess",
    sim_bin: str | os.PathLike[str] | None = None,
    lcm_url: str | None = None,
    timeout_s: float | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Record ``n`` scripted demonstrations of ``task`` (:data:`TASKS`: the bucket, or the two-arm tray with
    ``handle`` the tray's centre) with seed ``seed`` into the LCM log ``out``; returns a summary (per
    demonstration: samples, duration, handle or tray centre, contact ticks and the grasp flag of the joint
    server's scene at its end).

    ``out`` is replaced only by a complete recording that reads back correctly; a failure or an
    interruption (KeyboardInterrupt, SIGTERM) leaves it as it was and keeps the demonstrations completed so
    far in ``out.partial`` (see the module docstring). ``logger``: one of :data:`LOGGERS`. ``progress``
    receives one line per completed demonstration as it happens. ``timeout_s``: for the whole recording
    (default 120 s + 10 s per demonstration)."""
    _check_record_args(n, task, logger)
    say = progress or (lambda _msg: None)
    out_path = Path(out).resolve()
    if out_path.is_dir():
        raise ValueError(f"{out_path}: is a folder, expected the LCM log to write")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    from ..core.robot import load_robot

    robot = load_robot(TASK_ROBOT[task])
    tmp_log = _temporary_log(out_path)
    try:
        with tempfile.TemporaryDirectory(prefix="dsmod-record-") as tmp:
            work = Path(tmp)
            res_path = work / "result.json"
            spec = _record_spec(work, tmp_log, res_path, robot, task=task, n=n, seed=seed, tick=tick,
                                lockstep=lockstep, handle=handle, bucket_yaw=bucket_yaw, lcm_url=lcm_url,
                                logger=logger, sim_bin=sim_bin)
            spec_path = work / "spec.json"
            spec_path.write_text(json.dumps(spec.to_dict()))
            try:
                with signals_raise():  # SIGTERM too: the partial recording is dealt with below
                    if netns.inside():
                        _inside(spec, say)
                    else:
                        _run_child(spec_path, work, say,
                                   timeout_s if timeout_s is not None else 120.0 + 10.0 * n)
                summary = json.loads(res_path.read_text())
                if not summary.get("complete"):
                    raise SimError(f"the recorder stopped after {len(summary['demos'])} of {n} demonstrations")
                k, problem = check_log(tmp_log, summary["demos"], lockstep, n)
                if problem is not None:
                    raise SimError(f"{out_path}: the recording did not read back ({problem})")
                _as_read_back(summary, tmp_log)
            except KeyboardInterrupt:
                kept = _keep_partial(tmp_log, out_path, res_path, lockstep)
                print(f"dsmod demos record: interrupted: {kept}", file=sys.stderr, flush=True)
                raise
            except SimError as exc:
                raise SimError(f"{exc}; {_keep_partial(tmp_log, out_path, res_path, lockstep)}") from None
        _fsync(tmp_log)
        os.replace(tmp_log, out_path)
    finally:
        for p in (tmp_log, tmp_log.with_name(tmp_log.name + ".next")):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    summary["read_back"] = k
    summary["bytes"] = out_path.stat().st_size
    summary["log"] = str(out_path)
    return summary


def _check_record_args(n: int, task: str, logger: str) -> None:
    if n < 1:
        raise ValueError(f"-n must be at least 1, got {n}")
    if task not in TASKS:
        raise ValueError(f"--task must be one of {', '.join(TASKS)}, got {task!r}")
    if logger not in LOGGERS:
        raise ValueError(f"--logger must be one of {', '.join(LOGGERS)}, got {logger!r}")


def _temporary_log(out_path: Path) -> Path:
    """A new hidden file next to the output for the log being recorded, with a new file's usual mode."""
    fd, tmp_name = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".recording")
    os.close(fd)
    tmp_log = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_log, 0o666 & ~umask)  # the output gets a new file's usual mode, not mkstemp's 0600
    return tmp_log


def _record_spec(work: Path, tmp_log: Path, res_path: Path, robot: Any, *, task: str, n: int, seed: int,
                 tick: float, lockstep: bool, handle: Sequence[float] | None, bucket_yaw: float,
                 lcm_url: str | None, logger: str, sim_bin: str | os.PathLike[str] | None) -> RecordSpec:
    """The recorder's :class:`RecordSpec`: the joint server's and (lcm-logger) the logger's command lines."""
    sim = [str(find_binary("hoap2_sim", sim_bin)), *hoap2_sim_options(robot, 1000.0 * tick, lockstep, lcm_url),
           *(["--utime-base", "0"] if lockstep else []), *(["--scene", "tray"] if task == "tray" else [])]
    logger_argv: list[str] = []
    if logger == "lcm-logger":
        logger_argv = ([lcm_logger(), "-f", "-q", "--flush-interval", "10", "-c", LOG_CHANNELS, str(tmp_log)]
                       + (["-l", lcm_url] if lcm_url else []))
    return RecordSpec(workdir=str(work), log=str(tmp_log), result=str(res_path), task=task, n=int(n),
                      seed=int(seed), tick=float(tick), lockstep=lockstep,
                      handle=None if handle is None else tuple(float(v) for v in handle),
                      bucket_yaw=float(bucket_yaw), lcm_url=lcm_url, logger=logger, sim_argv=tuple(sim),
                      logger_argv=tuple(logger_argv))


def complete_demonstrations(log: str | os.PathLike[str]) -> int:
    """How many complete demonstrations (BEGIN ... END markers, whole events) an LCM log holds."""
    from .lcmlog import load_demos

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the incomplete last one and a truncated tail are expected here
        try:
            return len(load_demos(log))
        except ValueError:
            return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.record --inside SPEC.json``: the recorder inside the namespace (the command
    line is :mod:`dsmod.cli.demos`)."""

    def say(msg: str) -> None:  # the outer process passes these lines on
        print(msg, flush=True)

    def run(spec: dict[str, Any]) -> None:
        _inside(RecordSpec.from_dict(spec), say)

    return inside_main(argv, "dsmod.loop.record", "dsmod demos record", run)

if __name__ == "__main__":
    sys.exit(main())
