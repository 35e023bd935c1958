"""Run processes inside a fresh private network namespace (the repository's LCM rule).

LCM's ``udpm://`` provider needs a multicast route; on these machines every process that opens it runs in a
private network namespace of its own (``unshare -rn``: a user + network namespace, loopback up with
multicast on and a route for 224.0.0.0/4 on lo), so nothing leaves the namespace. Separate ``unshare`` calls
make separate namespaces: processes that must talk to each other have to share ONE. This module gives two
ways to do that:

* :class:`NetNamespace` — a context manager that creates one namespace, kept alive by a holder process,
  and runs any number of commands inside it (``nsenter`` into the holder's namespaces)::

      with NetNamespace() as ns:
          server = ns.popen([SERVER, "--lcm-url", LCM_URL])          # background, stopped on exit
          out = ns.run([sys.executable, "driver.py"], timeout=60)    # talks LCM to the server

  A pytest test cannot open ``udpm`` itself (it runs outside the namespace, and a multi-threaded process
  cannot join a user namespace), so the LCM side of a test is a Python script run with :meth:`run` or
  :meth:`python`, which may spawn further processes itself (they inherit the namespace).
* :func:`run_in_netns` — one command in a one-off namespace (``unshare -rn sh -c 'setup; exec CMD'``),
  e.g. a driver script that spawns everything it needs.

:func:`netns_available` says whether namespaces can be made here (``(ok, reason)``), for ``pytest.skip``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any

from dsmod.loop.netns import SETUP
from repo import REPO

__all__ = ["NetNamespace", "run_in_netns", "netns_available", "stop_process", "module_namespace", "Scenarios",
           "SETUP", "LCM_URL"]

# The URL the tests use inside a namespace: multicast on lo, ttl 0 (never routed).
LCM_URL = "udpm://239.255.76.67:7667?ttl=0"


@lru_cache(maxsize=1)
def netns_available() -> tuple[bool, str]:
    """Whether a private network namespace with a multicast route can be made here, and why not."""
    for tool in ("unshare", "ip", "nsenter"):
        if shutil.which(tool) is None:
            return False, f"{tool} not found (util-linux / iproute2)"
    try:
        with NetNamespace() as ns:
            out = ns.run(["ip", "route"], timeout=10, capture_output=True, text=True)
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        return False, f"cannot make a private network namespace: {exc}"
    if out.returncode != 0 or "224.0.0.0/4" not in out.stdout:
        return False, f"no multicast route inside the namespace: {out.stderr.strip() or out.stdout.strip()}"
    return True, ""


def run_in_netns(argv: Sequence[str | os.PathLike[str]], **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run(argv, **kwargs)`` inside a one-off private network namespace."""
    cmd = ["unshare", "-rn", "sh", "-c", SETUP + ' && exec "$@"', "sh", *map(str, argv)]
    return subprocess.run(cmd, **kwargs)


class NetNamespace:
    """One private network namespace for several processes (see the module docstring).

    The holder is ``unshare -rn sh -c 'SETUP; exec cat'`` reading a pipe from this process: it dies with
    this process even on a crash, and so does the namespace once its last process has gone. Processes
    started with :meth:`popen` are stopped (SIGTERM, then SIGKILL after ``stop_timeout`` seconds) on exit.
    """

    def __init__(self, stop_timeout: float = 5.0) -> None:
        self.stop_timeout = stop_timeout
        self._holder: subprocess.Popen[str] | None = None
        self._children: list[subprocess.Popen] = []

    # ---- lifetime -------------------------------------------------------------------------------
    def __enter__(self) -> NetNamespace:
        self._holder = subprocess.Popen(
            ["unshare", "-rn", "sh", "-c", SETUP + " && echo ready && exec cat"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self._holder.stdout.readline() if self._holder.stdout else ""
        if line.strip() != "ready":
            err = self._holder.stderr.read() if self._holder.stderr else ""
            self._stop_holder()
            raise RuntimeError(f"unshare -rn failed: {err.strip() or 'no namespace'}")
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop every child started with :meth:`popen`, then the holder."""
        for p in reversed(self._children):
            stop_process(p, self.stop_timeout)
        self._children.clear()
        self._stop_holder()

    def _stop_holder(self) -> None:
        h = self._holder
        self._holder = None
        if h is None:
            return
        if h.stdin:
            h.stdin.close()
        try:
            h.wait(timeout=5)
        except subprocess.TimeoutExpired:
            h.kill()
            h.wait()
        for f in (h.stdout, h.stderr):
            if f:
                f.close()

    @property
    def pid(self) -> int:
        """PID of the holder (its /proc/PID/ns/net is the namespace)."""
        if self._holder is None:
            raise RuntimeError("NetNamespace is not open (use it as a context manager)")
        return self._holder.pid

    # ---- running commands -----------------------------------------------------------------------
    def wrap(self, argv: Sequence[str | os.PathLike[str]]) -> list[str]:
        """The command line that runs ``argv`` inside the namespace."""
        return ["nsenter", "-t", str(self.pid), "-U", "-n", "--preserve-credentials", "--", *map(str, argv)]

    def popen(self, argv: Sequence[str | os.PathLike[str]], **kwargs: Any) -> subprocess.Popen:
        """Start ``argv`` inside the namespace (``subprocess.Popen`` keywords); stopped on close()."""
        p = subprocess.Popen(self.wrap(argv), **kwargs)
        self._children.append(p)
        return p

    def run(self, argv: Sequence[str | os.PathLike[str]], **kwargs: Any) -> subprocess.CompletedProcess:
        """``subprocess.run`` of ``argv`` inside the namespace."""
        return subprocess.run(self.wrap(argv), **kwargs)

    def python(self, script: str | os.PathLike[str], *args: str,
               **kwargs: Any) -> subprocess.CompletedProcess:
        """Run a Python script with this interpreter inside the namespace; the repository's
        ``host_tools`` and the script's directory are on its ``PYTHONPATH``."""
        env = dict(kwargs.pop("env", None) or os.environ)
        repo = REPO
        paths = [str(Path(script).resolve().parent), str(repo / "host_tools")]
        if env.get("PYTHONPATH"):
            paths.append(env["PYTHONPATH"])
        env["PYTHONPATH"] = os.pathsep.join(paths)
        return self.run([sys.executable, str(script), *args], env=env, **kwargs)


def stop_process(p: subprocess.Popen, timeout: float = 5.0) -> int:
    """SIGTERM, wait ``timeout`` s, then SIGKILL; returns the exit status."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return int(p.returncode)


def module_namespace() -> Any:
    """Body of a module-scoped ``ns`` fixture: one namespace for a test module (skipped, or under
    DSM_REQUIRE_ALL failed, where none can be made).
    Use as ``ns = pytest.fixture(scope="module")(module_namespace)``."""
    import pytest

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    with NetNamespace() as n:
        yield n


class Scenarios:
    """A test module's LCM scenarios: ``script`` run as ``python script NAME BINARY`` inside the namespace, its
    last stdout line parsed as JSON, each scenario run once per session and cached."""

    def __init__(self, script: str | os.PathLike[str], binary: str | os.PathLike[str], timeout: float) -> None:
        self.script, self.binary, self.timeout = str(script), str(binary), timeout
        self._cache: dict[str, dict[str, Any]] = {}

    def __call__(self, ns: NetNamespace, name: str) -> dict[str, Any]:
        import json

        if name not in self._cache:
            p = ns.python(self.script, name, self.binary, capture_output=True, text=True, timeout=self.timeout)
            assert p.returncode == 0, f"scenario {name} failed:\n{p.stdout}\n{p.stderr}"
            self._cache[name] = json.loads(p.stdout.strip().splitlines()[-1])
        return self._cache[name]
