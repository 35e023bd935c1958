"""Persistent loop workers: many runs of the LCM loop through processes that stay alive.

A worker is one private network namespace with one orchestrator in it (``python -m dsmod.loop.workers
--serve``), which keeps one joint server (``hoap2_sim``) and one controller node (``dsm_node``) alive from run
to run. Between two runs it resets both over the bus instead of starting them again, and waits for each
reset's acknowledgement (``dsm.reset_ack_t`` on ``DSM_LOOP_ACK``, carrying the run id):

* the node gets a ``dsm.node_reset_t`` with the run's arguments (its blob, modulation, avoidance, ...): it
  re-executes itself in place (firmware/desktop/node_control.h), so the node of every run is exactly a node
  started with that run's command line; a run that needs another node binary (a float blob) starts it;
* the joint server gets a ``dsm.sim_reset_t``: servo mode, the scene's pose, the start posture, the extra
  objects and whether the scene's objects are published (hoap2_sim's lcm_server.hpp); a run whose joint server
  differs in anything else (the plant, the scene, the MuJoCo model with its objects, the rate) starts one.

Then the run is the one :func:`dsmod.loop.sim.simulate` makes in fresh processes: the same goal, the same
lockstep gate, the same outcome rules and the same :class:`~dsmod.loop.sim.SimResult` (the code is shared:
``sim._movement`` and ``sim._result``); tests/test_workers.py checks that runs after resets equal runs in fresh
processes. Which runs a worker takes: :func:`poolable` (lockstep through the gate, in a namespace, with the
joint server, no log, no fault injection, default channels).

A :class:`Pool` holds up to ``jobs`` workers, started as they are needed; :meth:`Pool.run` blocks its thread
until a worker is free, so the threads of an experiment share them. A worker that crashes (its process dies,
it stops answering, a child of it exits) is replaced and the run is made again once on the new worker: every
run gives exactly one result or one error, never none and never two. With :func:`pool` active (a context
manager), :func:`dsmod.loop.sim.simulate` sends every poolable run to it; ``$DSMOD_WORKERS=0`` turns the pools
off (every run in fresh processes, as before).

Protocol (one JSON object per line): the pool writes ``{"id": N, "spec": ..., "plan": ...}`` to the worker's
stdin; the worker answers on stdout with events (``{"id": N, "event": E}``: "node_start" / "sim_start" when it
starts a child for the run, "goal" when the run's goal is sent) and then
``{"id": N, "result": {...}}`` or ``{"id": N, "error": "...", "crash": bool}``. End of stdin ends the worker.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
import queue
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from . import netns
from .channels import CHANNELS
from .process import PARENT_ENV, Children, SimError, die_with_parent, pythonpath, report, signals_raise

__all__ = [
    "NODE_ACK_ENV",
    "NODE_RESET_ENV",
    "WORKERS_ENV",
    "Pool",
    "Unsupported",
    "WorkerCrash",
    "active",
    "enabled",
    "node_resettable",
    "pool",
    "poolable",
    "publish_mode",
    "sim_key",
]

WORKERS_ENV = "DSMOD_WORKERS"  # "0": no pools, every run in fresh processes
NODE_RESET_ENV = "DSM_NODE_RESET_CHANNEL"  # the node subscribes its reset channel when this names it
NODE_ACK_ENV = "DSM_NODE_RESET_ACK"  # a node started with this run id acknowledges it once subscribed
ACK_TIMEOUT_S = 20.0  # a reset not acknowledged in this long: the worker is broken ($DSMOD_WORKER_ACK_TIMEOUT_S)
STOP_GRACE_S = 5.0


class WorkerCrash(SimError):
    """A worker died or stopped answering: the run it had is made again on a new worker (once)."""


class Unsupported(SimError):
    """The controller node takes no resets (a build whose dsm_node.c does not call node_control): the pool
    stops using it, and the run is made in fresh processes."""


def enabled() -> bool:
    """Whether pools are on (``$DSMOD_WORKERS`` is not "0")."""
    return os.environ.get(WORKERS_ENV, "1").strip() != "0"


def poolable(spec: Any) -> bool:
    """Whether a worker can make the run of ``spec`` (a :class:`~dsmod.loop.spec.SimSpec`): lockstep through
    the gate, in a private namespace, with the joint server, nothing logged, no fault injection (the restarts
    are the fresh loop's), the default channels and LCM URL, no extra joint-server arguments (``sim_args``: its
    noise generator, say, would go on from run to run)."""
    return bool(spec.network == "netns" and spec.with_sim and spec.lockstep and spec.gate and spec.log is None
                and spec.restart_sim_at is None and spec.restart_node_at is None and not spec.channels
                and not spec.lcm_url and not spec.sim_args)


_RESETTABLE: dict[tuple[str, int, int], bool] = {}


def node_resettable(node: str | os.PathLike[str]) -> bool:
    """Whether the controller node binary takes resets (it was built with firmware/desktop/node_control.c:
    its text names $DSM_NODE_RESET_CHANNEL); a node that does not is run in fresh processes instead. Cached
    by path, size and modification time."""
    try:
        st = os.stat(node)
    except OSError:
        return False
    key = (os.fspath(node), st.st_size, st.st_mtime_ns)
    if key not in _RESETTABLE:
        try:
            _RESETTABLE[key] = NODE_RESET_ENV.encode() in Path(node).read_bytes()
        except OSError:
            _RESETTABLE[key] = False
    return _RESETTABLE[key]


# ---- what a reset can change -------------------------------------------------------------------------
_RESET_FLAGS = ("--obstacles-publish", "--no-obstacles-publish")


def sim_key(argv: Sequence[str]) -> tuple[str, ...]:
    """The joint server's command line without what :class:`dsm.sim_reset_t` sets (the extra objects of the
    kinematic plant, the publication of the scene's objects), the MuJoCo model's path replaced by a digest of
    its contents (the extra objects of the physics plant are bodies of that model): two runs of one key share
    a joint server."""
    out: list[str] = []
    it = iter(argv)
    physics = "--physics" in argv and "mujoco" in argv
    for a in it:
        if a in _RESET_FLAGS:
            continue
        if a == "--obstacle" and not physics:
            next(it, None)
            continue
        if a == "--mjcf":
            path = next(it, "")
            try:
                digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
            except OSError:
                digest = f"(unreadable {path})"
            out += [a, digest]
            continue
        out.append(a)
    return tuple(out)


def publish_mode(argv: Sequence[str]) -> int:
    """sim_reset_t.PUBLISH_* of a joint-server command line (the last of its two flags wins, as in hoap2_sim)."""
    mode = 0
    for a in argv:
        if a == "--obstacles-publish":
            mode = 1
        elif a == "--no-obstacles-publish":
            mode = 2
    return mode


def _extras(argv: Sequence[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--obstacle"]


# ---- inside the namespace: the worker ----------------------------------------------------------------
class _Server:
    """The worker's side: the children it keeps, the reset of each run, the run itself."""

    def __init__(self, workdir: Path) -> None:
        from types import SimpleNamespace

        from ..msg.node_reset_t import node_reset_t
        from ..msg.reset_ack_t import reset_ack_t
        from ..msg.sim_reset_t import sim_reset_t

        self.dsm = SimpleNamespace(node_reset_t=node_reset_t, reset_ack_t=reset_ack_t, sim_reset_t=sim_reset_t)
        self.workdir = workdir
        self.children = Children(workdir, quiet=True)
        self.sim_key: tuple[str, ...] | None = None
        self.node_exe: str | None = None
        self.run_id = 0
        os.environ[NODE_RESET_ENV] = CHANNELS["node_reset"]

    def close(self) -> None:
        self.children.stop_all()

    # -- acknowledgements
    def _wait_ack(self, lc: Any, acks: dict[tuple[int, int], Any], source: int, what: str,
                  watch: Sequence[str], also: Callable[[], bool] = lambda: True) -> None:
        limit = float(os.environ.get("DSMOD_WORKER_ACK_TIMEOUT_S", ACK_TIMEOUT_S))
        t_end = time.monotonic() + limit
        key = (source, self.run_id)
        while key not in acks or not also():
            if time.monotonic() > t_end:
                raise WorkerCrash(f"{what}: no acknowledgement of run {self.run_id} within {limit:g} s "
                                  f"({'; '.join(f'{n}: {self.children.tail(n)}' for n in watch)})")
            self.children.check(watch)
            lc.handle_timeout(20)
        ack = acks[key]
        if int(ack.status) != 0:
            raise SimError(f"{what} refused the reset of run {self.run_id}: {ack.error}")

    def _ack_handler(self, acks: dict[tuple[int, int], Any]) -> Callable[[str, bytes], None]:
        def on_ack(_channel: str, data: bytes) -> None:
            m = self.dsm.reset_ack_t.decode(data)
            acks[(int(m.source), int(m.run_id))] = m

        return on_ack

    # -- one run
    def run(self, run_id: int, spec: Any, plan: Any, event: Callable[[str], None]) -> dict[str, Any]:
        from . import sim
        from .udpm import Udpm

        dsm = self.dsm
        self.run_id = run_id
        t0 = time.monotonic()
        ch = CHANNELS
        # the node: a reset (it re-executes itself with the run's arguments), or a new one when none runs or
        # the run needs another binary; either acknowledges once subscribed. A socket of this step's own: what
        # the node sent before (its last run) stays out of the run's loop.
        ctl = Udpm("")
        acks: dict[tuple[int, int], Any] = {}
        ctl.subscribe(ch["reset_ack"], self._ack_handler(acks))
        started = False
        try:
            exe = plan.node_argv[0]
            if self.node_exe != exe or not self.children.alive("dsm_node"):
                started = True
                self.children.stop("dsm_node")
                event("node_start")
                os.environ[NODE_ACK_ENV] = str(run_id)
                try:
                    self.children.start("dsm_node", plan.node_argv)
                finally:
                    del os.environ[NODE_ACK_ENV]
                self.node_exe = exe
            else:
                m = dsm.node_reset_t()
                m.utime = int(time.time() * 1e6)
                m.run_id = run_id
                flat = b"".join(str(a).encode() + b"\0" for a in plan.node_argv[1:])
                if len(flat) > 16 * 1024 or len(plan.node_argv) - 1 > 64:
                    raise SimError(f"the node's {len(plan.node_argv) - 1} arguments do not fit a node_reset_t")
                m.argc = len(plan.node_argv) - 1
                m.args_len = len(flat)
                flat = flat.ljust(16 * 1024, b"\0")
                m.args = [flat[1024 * i:1024 * (i + 1)] for i in range(16)]
                ctl.publish(ch["node_reset"], m.encode())
            try:
                self._wait_ack(ctl, acks, dsm.reset_ack_t.SOURCE_NODE, "dsm_node", ["dsm_node"])
            except WorkerCrash as exc:
                if started and self.children.alive("dsm_node"):  # up, but silent: built without resets
                    raise Unsupported(f"{exe} takes no resets ({exc})") from None
                raise
        finally:
            ctl.close()
        # the joint server: reset in place, or a new one for another command line (it is up when its first
        # state arrives: subscribed)
        loop = sim._Loop(spec, plan, self.children, lc=Udpm(""))  # the bus read in this thread (dsmod.loop.udpm)
        try:
            loop.lc.subscribe(ch["reset_ack"], self._ack_handler(acks))
            watch = ["hoap2_sim", "dsm_node"]
            key = sim_key(plan.sim_argv)
            if self.sim_key != key or not self.children.alive("hoap2_sim"):
                self.children.stop("hoap2_sim")
                event("sim_start")
                self.children.start("hoap2_sim", plan.sim_argv)
                self.sim_key = key
                loop.wait_for(lambda: loop.state_msgs > 0, sim.BOOT_TIMEOUT_S, "the first joint state", watch)
            r = dsm.sim_reset_t()
            r.utime = int(time.time() * 1e6)
            r.run_id = run_id
            r.handle = [float(v) for v in spec.handle_or_default]
            r.yaw = float(spec.bucket_yaw)
            post = [float(v) for v in spec.posture]
            r.num_joints = len(post)
            r.posture = post + [0.0] * (16 - len(post))
            r.publish_obstacles = publish_mode(plan.sim_argv)
            extras = [e.encode() for e in _extras(plan.sim_argv)]
            if len(extras) > 16 or any(len(e) > 255 for e in extras):
                raise SimError("the extra objects do not fit a sim_reset_t (16 of at most 255 bytes)")
            r.num_extras = len(extras)
            r.extras = [e.ljust(256, b"\0") for e in extras] + [bytes(256)] * (16 - len(extras))
            n0 = loop.state_msgs
            loop.lc.publish(ch["sim_reset"], r.encode())
            self._wait_ack(loop.lc, acks, dsm.reset_ack_t.SOURCE_SIM, "hoap2_sim", watch,
                           also=sim._reset_done(loop, spec, n0))
            event("goal")
            outcome, grasp_tick, st, task = sim._movement(loop, spec, plan, self.children, watch, t0)
            return sim._result(loop, spec, plan, outcome, grasp_tick, st, task, t0)
        finally:
            loop.lc.close()

    def crashed(self) -> bool:
        return any(not self.children.alive(n) for n in ("hoap2_sim", "dsm_node") if n in self.children.procs)


def _write(out: IO[str], obj: dict[str, Any]) -> None:
    out.write(json.dumps(obj) + "\n")
    out.flush()


def serve(workdir: Path, inp: IO[str] | None = None, out: IO[str] | None = None) -> int:
    """The worker: requests from ``inp`` (stdin), answers to ``out`` (stdout), until end of input."""
    from .sim import LoopPlan
    from .spec import SimSpec

    inp = inp or sys.stdin
    if out is None:  # the answers on a copy of stdout; anything else printed goes to stderr
        out = os.fdopen(os.dup(sys.stdout.fileno()), "w")
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    server = _Server(workdir)
    report(f"worker {os.getpid()}")
    try:
        with signals_raise():
            for line in inp:
                if not line.strip():
                    continue
                req = json.loads(line)
                rid = int(req["id"])
                try:
                    spec = SimSpec.from_dict(req["spec"])
                    plan = LoopPlan.from_dict(req["plan"])
                    def event(ev: str, rid: int = rid) -> None:
                        _write(out, {"id": rid, "event": ev})

                    res = server.run(rid, spec, plan, event)
                except (SimError, ValueError) as exc:
                    crash = isinstance(exc, WorkerCrash) or server.crashed()
                    print(f"dsmod worker: run {rid}{' (crash)' if crash else ''}: {exc}", file=sys.stderr, flush=True)
                    server.close()  # the next run starts from new children
                    server.sim_key, server.node_exe = None, None
                    _write(out, {"id": rid, "error": str(exc), "crash": crash and not isinstance(exc, Unsupported),
                                 "unsupported": isinstance(exc, Unsupported), "node": req["plan"]["node_argv"][0]})
                    continue
                _write(out, {"id": rid, "result": res})
    except KeyboardInterrupt:
        return 130
    finally:
        server.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.workers --serve WORKDIR`` (inside a namespace; started by :class:`Pool`)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2 or args[0] != "--serve":
        print("usage: python -m dsmod.loop.workers --serve WORKDIR (started by dsmod.loop.workers.Pool)",
              file=sys.stderr)
        return 2
    if os.environ.get(PARENT_ENV):
        die_with_parent(int(os.environ[PARENT_ENV]))
    return serve(Path(args[1]))


# ---- outside: the pool ---------------------------------------------------------------------------------
class _Worker:
    """One worker process (a namespace of its own) and its pipes."""

    def __init__(self, index: int, root: Path) -> None:
        self.index = index
        self.workdir = Path(tempfile.mkdtemp(prefix=f"worker{index}-", dir=root))
        env = dict(os.environ)
        env["PYTHONPATH"] = pythonpath(env)
        env[PARENT_ENV] = str(os.getpid())
        self.err = open(self.workdir / "worker.err", "w")  # noqa: SIM115 - closed in stop()
        self.proc = netns.popen([sys.executable, "-m", "dsmod.loop.workers", "--serve", str(self.workdir)],
                                env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err,
                                text=True, bufsize=1, start_new_session=True)
        self.runs = 0

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def _why(self) -> str:
        with contextlib.suppress(OSError):
            lines = (self.workdir / "worker.err").read_text(errors="replace").strip().splitlines()
            if lines:
                return lines[-1]
        return f"exit {self.proc.poll()}" if self.proc.poll() is not None else "no answer"

    def run(self, rid: int, payload: dict[str, Any], timeout: float,
            on_event: Callable[[int, int, str], None] | None) -> dict[str, Any]:
        """The run's answer; WorkerCrash when the worker dies or stays silent for ``timeout`` seconds."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps({"id": rid, **payload}) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise WorkerCrash(f"worker {self.index} is gone ({self._why()})") from None
        self.runs += 1
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        try:
            t_end = time.monotonic() + timeout
            while True:
                left = t_end - time.monotonic()
                if left <= 0 or not sel.select(left):
                    raise WorkerCrash(f"worker {self.index} gave no answer for run {rid} within {timeout:g} s")
                line = self.proc.stdout.readline()
                if not line:
                    raise WorkerCrash(f"worker {self.index} died during run {rid} ({self._why()})")
                try:
                    msg = json.loads(line)
                except ValueError:
                    raise WorkerCrash(f"worker {self.index}: garbled answer {line[:80]!r}") from None
                if int(msg.get("id", -1)) != rid:
                    raise WorkerCrash(f"worker {self.index}: an answer for run {msg.get('id')} during run {rid}")
                if "event" in msg:
                    if on_event is not None:
                        on_event(self.pid, rid, str(msg["event"]))
                    continue
                return dict(msg)
        finally:
            sel.close()

    def stop(self) -> None:
        """End of input (the worker stops its children and exits), SIGTERM / SIGKILL to its group after the
        grace."""
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass
        netns.stop_group(self.proc)
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        self.err.close()

    def kill(self) -> None:
        """SIGKILL to the worker's whole group (a crash, for tests; the pool replaces it)."""
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)


class Pool:
    """Up to ``jobs`` workers (default: the cores), started as runs need them. :meth:`run` is safe to call
    from many threads at once. ``on_event(worker_pid, run_id, event)`` hears each run's progress ("goal":
    the run's goal was sent); ``crashes`` counts the workers replaced."""

    def __init__(self, jobs: int | None = None, on_event: Callable[[int, int, str], None] | None = None) -> None:
        self.jobs = max(1, int(jobs if jobs is not None else (os.cpu_count() or 1)))
        self.on_event = on_event
        self._root = Path(tempfile.mkdtemp(prefix="dsmod-workers-"))
        self._idle: queue.LifoQueue[_Worker] = queue.LifoQueue()
        self._all: list[_Worker] = []
        self._lock = threading.Lock()
        self._slots = threading.Semaphore(self.jobs)
        self._ids = itertools.count(1)
        self._index = itertools.count(0)
        self.crashes = 0
        self.runs = 0
        self.closed = False
        self._no_resets: set[str] = set()  # node binaries found to take no resets

    def takes(self, node: str) -> bool:
        """Whether the pool makes runs of this node binary (it takes resets: :func:`node_resettable`, and no
        worker found it silent)."""
        with self._lock:
            if node in self._no_resets:
                return False
        return node_resettable(node)

    def _take(self) -> _Worker:
        self._slots.acquire()
        try:
            w = self._idle.get_nowait()
        except queue.Empty:
            w = self._start()
        if not w.alive():
            self._retire(w)
            w = self._start()
        return w

    def _start(self) -> _Worker:
        with self._lock:
            if self.closed:
                raise SimError("the worker pool is closed")
            w = _Worker(next(self._index), self._root)
            self._all.append(w)
        return w

    def _retire(self, w: _Worker) -> None:
        w.stop()
        with self._lock:
            if w in self._all:
                self._all.remove(w)

    def workers(self) -> list[int]:
        """The PIDs of the workers alive now."""
        with self._lock:
            return [w.pid for w in self._all if w.alive()]

    def kill_worker(self, pid: int) -> None:
        """SIGKILL to the worker with that PID and its children (tests: a crash at a chosen moment)."""
        with self._lock:
            ws = [w for w in self._all if w.pid == pid]
        for w in ws:
            w.kill()

    def run(self, spec: Any, plan: Any) -> dict[str, Any]:
        """The result (SimResult's dict) of the run of ``spec`` with ``plan`` (:func:`dsmod.loop.sim._prepare`'s),
        made by a free worker; SimError as the fresh loop raises it. A worker crash: the run is made again
        once on a new worker; a second crash is a SimError."""
        payload = {"spec": spec.to_dict(), "plan": plan.to_dict()}
        rid = next(self._ids)
        for attempt in (1, 2):
            w = self._take()
            try:
                ans = w.run(rid, payload, float(spec.timeout_s), self.on_event)
            except WorkerCrash as exc:
                ans = {"error": str(exc), "crash": True}
            if ans.get("unsupported"):
                with self._lock:
                    self._no_resets.add(str(ans.get("node", "")))
                self._retire(w)
                self._slots.release()
                raise Unsupported(str(ans.get("error", "")))
            if ans.get("crash") or not w.alive():
                self.crashes += 1
                self._retire(w)
                self._slots.release()
                if attempt == 1:
                    continue
                raise SimError(f"the run crashed its worker twice: {ans.get('error', '')}")
            self._idle.put(w)
            self._slots.release()
            if "error" in ans:  # as the fresh loop reports it (the orchestrator's last line)
                raise SimError(f"the simulation loop failed (exit 1): dsmod sim: {ans['error']}")
            with self._lock:
                self.runs += 1
            result: dict[str, Any] = ans["result"]
            return result
        raise AssertionError("unreachable")

    def close(self) -> None:
        with self._lock:
            self.closed = True
            ws = list(self._all)
            self._all.clear()
        for w in ws:
            w.stop()
        with contextlib.suppress(OSError):
            for p in sorted(self._root.rglob("*"), reverse=True):
                if p.is_file():
                    p.unlink()
                else:
                    p.rmdir()
            self._root.rmdir()

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_active: list[Pool] = []
_active_lock = threading.Lock()


def active() -> Pool | None:
    """The pool :func:`pool` made active (the innermost), or None."""
    with _active_lock:
        return _active[-1] if _active else None


@contextlib.contextmanager
def pool(jobs: int | None = None, on_event: Callable[[int, int, str], None] | None = None) -> Iterator[Pool | None]:
    """A :class:`Pool` of ``jobs`` workers that :func:`dsmod.loop.sim.simulate` uses for every poolable run
    made inside the block (from any thread); closed at its end. Inside an active pool it is that pool; with
    ``$DSMOD_WORKERS=0`` or without private namespaces it yields None and runs are made in fresh processes."""
    outer = active()
    if outer is not None:
        yield outer
        return
    if not enabled() or netns.inside() or netns.reason_unavailable() is not None:
        yield None
        return
    p = Pool(jobs, on_event)
    with _active_lock:
        _active.append(p)
    try:
        yield p
    finally:
        with _active_lock:
            _active.remove(p)
        p.close()


if __name__ == "__main__":
    sys.exit(main())
