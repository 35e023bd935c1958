"""Child processes of the LCM loop: finding the binaries, starting and stopping children, signals.

Shared by :mod:`dsmod.loop.sim` and :mod:`dsmod.loop.record`. Every child runs in its own process group with a
parent-death signal (:class:`Children`); :func:`signals_raise` turns SIGTERM, SIGINT and SIGHUP into
KeyboardInterrupt so that cleanups run. With ``$DSMOD_SIM_REPORT`` set to a file, :func:`report` appends one
line per event (``child NAME PID`` for each child started).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..core.paths import REPO

__all__ = [
    "PARENT_ENV",
    "STOP_SIGNALS",
    "Children",
    "SimError",
    "die_with_parent",
    "find_binary",
    "lcm_logger",
    "pythonpath",
    "report",
    "signals_raise",
]


class SimError(RuntimeError):
    """The loop could not run (a child failed to start or died, nothing answered)."""


# ---- binaries ----------------------------------------------------------------------------------------
_BINARIES = {
    "dsm_node": ("DSMOD_NODE", "firmware/desktop/dsm_node"),
    "hoap2_sim": ("DSMOD_HOAP2_SIM", "host_tools/hoap2_sim/hoap2_sim"),
}


def find_binary(name: str, explicit: str | os.PathLike[str] | None = None) -> Path:
    """Locate ``dsm_node`` or ``hoap2_sim``: the explicit path, $DSMOD_NODE / $DSMOD_HOAP2_SIM,
    $DSM_BUILD_DIR, the double-precision host build (build/host, then other build/* except host-float),
    then PATH."""
    env, rel = _BINARIES[name]
    cands: list[Path] = []
    if explicit:
        cands.append(Path(explicit))
    elif os.environ.get(env):
        cands.append(Path(os.environ[env]))
    else:
        if os.environ.get("DSM_BUILD_DIR"):
            cands.append(Path(os.environ["DSM_BUILD_DIR"]) / rel)
        build = REPO / "build"
        cands.append(build / "host" / rel)
        if build.is_dir():
            cands += sorted(p / rel for p in build.iterdir() if p.name not in ("host", "host-float"))
            cands.append(build / rel)
        found = shutil.which(name)
        if found:
            cands.append(Path(found))
    for c in cands:
        if c.is_file() and os.access(c, os.X_OK):
            return c.resolve()
    raise ValueError(
        f"{name} not found (looked at {', '.join(str(c) for c in cands) or 'nothing'}); build it with "
        f"'cmake --preset host && cmake --build --preset host' or set ${env}"
    )


def lcm_logger() -> str:
    """The lcm-logger executable of the lcm wheel (its own binary, not the Python launcher in the venv's bin/,
    which would run it as a grandchild that signals to the launcher do not reach)."""
    import importlib.util

    spec = importlib.util.find_spec("lcm")
    if spec is not None and spec.origin is not None:
        real = Path(spec.origin).resolve().parent.parent / "bin" / "lcm-logger"
        if real.is_file() and os.access(real, os.X_OK):
            return str(real)
    cand = Path(sys.executable).parent / "lcm-logger"
    if cand.is_file():
        return str(cand)
    found = shutil.which("lcm-logger")
    if not found:
        raise ValueError("lcm-logger not found (it comes with the pip 'lcm' wheel)")
    return found


# ---- children ----------------------------------------------------------------------------------------
PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """SIGTERM to this process when its parent thread dies (prctl PR_SET_PDEATHSIG); if the parent is gone
    already (it died before the call), exit at once."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(143)


def report(line: str) -> None:
    """One line to $DSMOD_SIM_REPORT, if set (see the module docstring); never fails the run."""
    path = os.environ.get("DSMOD_SIM_REPORT")
    if path:
        with contextlib.suppress(OSError), open(path, "a") as fh:
            fh.write(line + "\n")


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
PARENT_ENV = "DSMOD_SIM_PARENT"  # pid of the dsmod sim process that re-executed the orchestrator


def inside_main(argv: Sequence[str] | None, module: str, prog: str, run: Callable[[dict[str, Any]], Any],
                *, say_interrupted: bool = False) -> int:
    """The entry point a process re-executed inside the private namespace runs: ``python -m MODULE --inside
    SPEC.json``. Dies with its parent when $DSMOD_SIM_PARENT names one; ``run(spec)`` does the work, and a result
    other than None is written as JSON to ``spec["out"]``. SimError / ValueError: one line ``PROG: message``,
    exit 1; Ctrl-C: exit 130."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] != ["--inside"] or len(args) != 2:
        print(f"usage: python -m {module} --inside SPEC.json (the command line is {prog})", file=sys.stderr)
        return 2
    if os.environ.get(PARENT_ENV):
        die_with_parent(int(os.environ[PARENT_ENV]))  # the outer process dies: SIGTERM here, children stopped
    spec = json.loads(Path(args[1]).read_text())
    try:
        result = run(spec)
    except KeyboardInterrupt:
        if say_interrupted:
            print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except (SimError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    if result is not None:
        Path(spec["out"]).write_text(json.dumps(result))
    return 0


class Children:
    """Child processes, each in its own process group; :meth:`stop_all` signals every group
    (SIGTERM, then SIGKILL after ``grace`` seconds). A context manager: stops everything on exit."""

    def __init__(self, workdir: Path, grace: float = 3.0, quiet: bool = True) -> None:
        self.workdir = workdir
        self.grace = grace
        self.quiet = quiet
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, Path] = {}

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen:
        if name in self.procs and self.procs[name].poll() is None:
            raise SimError(f"{name} is already running")
        log = self.workdir / f"{name}.log"
        self._logs[name] = log
        parent = os.getpid()
        # no stop signal between the fork and the bookkeeping: a child is either unknown or stopped on exit
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)

        def in_child() -> None:  # between fork and exec: the old signal mask, and die with this process
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            die_with_parent(parent)

        try:
            with open(log, "ab") as fh:
                proc = subprocess.Popen(
                    list(argv),
                    stdin=subprocess.DEVNULL,
                    stdout=fh,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                    preexec_fn=in_child,
                )
            self.procs[name] = proc
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        report(f"child {name} {proc.pid}")
        return proc

    def alive(self, name: str) -> bool:
        p = self.procs.get(name)
        return p is not None and p.poll() is None

    def check(self, names: Sequence[str]) -> None:
        for name in names:
            p = self.procs.get(name)
            if p is not None and p.poll() is not None:
                raise SimError(f"{name} exited with status {p.returncode}: {self.tail(name)}")

    def tail(self, name: str, lines: int = 5) -> str:
        log = self._logs.get(name)
        if log is None or not log.exists():
            return "(no output)"
        text = log.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:]) if text else "(no output)"

    def stop(self, name: str, sig: int = signal.SIGTERM) -> int | None:
        p = self.procs.get(name)
        if p is None:
            return None
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, sig)
            try:
                p.wait(timeout=self.grace)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)  # anything left in the group
        return p.returncode

    def stop_all(self) -> None:
        # signal all first (so they stop in parallel), then wait for each
        for p in self.procs.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, signal.SIGTERM)
        for name in list(self.procs):
            self.stop(name)

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """SIGTERM, SIGINT and SIGHUP raise KeyboardInterrupt, so that try/finally cleans up. Only the first one:
    a signal that arrives while the cleanup runs is ignored, so that the cleanup is never cut short."""
    fired = [False]

    def handler(signum: int, frame: object) -> None:
        if fired[0]:
            return
        fired[0] = True
        raise KeyboardInterrupt(f"signal {signum}")

    old = {}
    for s in STOP_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            old[s] = signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            with contextlib.suppress(ValueError, OSError):
                signal.signal(s, h)


def pythonpath(env: dict[str, str]) -> str:
    """PYTHONPATH for the re-executed orchestrator: this package first."""
    return os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
