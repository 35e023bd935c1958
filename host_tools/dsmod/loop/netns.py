"""Run a process tree inside a private network namespace, so that LCM's ``udpm://`` stays on the machine.

``unshare -rn`` makes a user namespace (the caller becomes root inside it) with a network namespace of its
own; loopback is brought up with multicast on and a route for 224.0.0.0/4, so that every LCM participant
inside the namespace sees every other one, and nothing leaves it. A process started through :func:`wrap` is
the namespace: when it and its children exit, the namespace is gone.

Used by ``dsmod sim`` (which re-executes itself inside a namespace) and by the tests; ``python -m
dsmod.loop.netns CMD [ARG ...]`` runs any command (an LCM tool) in a namespace of its own.
"""

from __future__ import annotations

import functools
import os
import shutil
import signal
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "ENV_MARK",
    "SETUP",
    "NetnsUnavailable",
    "available",
    "inside",
    "popen",
    "reason_unavailable",
    "run",
    "stop_group",
    "wrap",
]

#: Shell commands that make loopback usable for LCM multicast inside the namespace.
SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
#: Environment variable set inside a namespace made by this module.
ENV_MARK = "DSMOD_NETNS"


class NetnsUnavailable(RuntimeError):
    """A private network namespace cannot be made on this machine."""


def _tools_missing() -> str | None:
    for tool in ("unshare", "ip", "sh"):
        if shutil.which(tool) is None:
            return f"'{tool}' not found on PATH"
    return None


@functools.lru_cache(maxsize=1)
def reason_unavailable() -> str | None:
    """None when ``unshare -rn`` with the loopback set-up works here, else why not (one line)."""
    missing = _tools_missing()
    if missing:
        return missing
    try:
        r = subprocess.run(
            ["unshare", "-rn", "sh", "-c", SETUP], capture_output=True, text=True, timeout=20, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare -rn failed: {exc}"
    if r.returncode != 0:
        msg = (r.stderr or r.stdout).strip().splitlines()
        return "unshare -rn failed: " + (msg[-1] if msg else f"exit status {r.returncode}")
    return None


def available() -> bool:
    """True when a private network namespace with LCM multicast on loopback can be made."""
    return reason_unavailable() is None


def inside() -> bool:
    """True when this process runs in a namespace made by this module (or one with loopback only)."""
    if os.environ.get(ENV_MARK) == "1":
        return True
    try:
        return sorted(p.name for p in Path("/sys/class/net").iterdir()) == ["lo"]
    except OSError:
        return False


def wrap(argv: Sequence[str | os.PathLike[str]]) -> list[str]:
    """The command line that runs ``argv`` inside a fresh private network namespace.

    ``argv`` is passed through ``"$@"``: no quoting problem whatever the arguments. ``exec`` makes the
    command the namespace's first process, so its pid is the one ``Popen`` sees and signals reach it.
    """
    if not argv:
        raise ValueError("netns.wrap: empty command")
    script = f'{SETUP} && export {ENV_MARK}=1 && exec "$@"'
    return ["unshare", "-rn", "sh", "-c", script, "dsmod-netns", *(os.fspath(a) for a in argv)]


def _check() -> None:
    why = reason_unavailable()
    if why is not None:
        raise NetnsUnavailable(f"cannot make a private network namespace: {why}")


def popen(
    argv: Sequence[str | os.PathLike[str]], *, env: Mapping[str, str] | None = None, **kwargs: Any
) -> subprocess.Popen:
    """``subprocess.Popen`` of ``argv`` inside a fresh private network namespace."""
    _check()
    return subprocess.Popen(wrap(argv), env=dict(env) if env is not None else None, **kwargs)


def run(
    argv: Sequence[str | os.PathLike[str]],
    *,
    env: Mapping[str, str] | None = None,
    timeout: float | None = None,
    capture_output: bool = False,
    text: bool = True,
    check: bool = False,
    cwd: str | os.PathLike[str] | None = None,
) -> subprocess.CompletedProcess:
    """``subprocess.run`` of ``argv`` inside a fresh private network namespace.

    The command runs in a session (process group) of its own. On a timeout or an exception (Ctrl-C) the
    whole group is signalled: SIGTERM, then SIGKILL after a grace period.
    """
    _check()
    pipe = subprocess.PIPE if capture_output else None
    with subprocess.Popen(
        wrap(argv),
        env=dict(env) if env is not None else None,
        stdout=pipe,
        stderr=pipe,
        text=text,
        cwd=cwd,
        start_new_session=True,
    ) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop_group(proc)
            out, err = proc.communicate()
            raise subprocess.TimeoutExpired(proc.args, timeout or 0.0, output=out, stderr=err) from None
        except BaseException:
            stop_group(proc)
            raise
        cp = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    if check:
        cp.check_returncode()
    return cp


def stop_group(proc: subprocess.Popen, grace: float = 3.0) -> None:
    """SIGTERM the process group of ``proc`` (made with start_new_session), SIGKILL after ``grace``."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, grace)):
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    # children left behind in the group (the namespace dies with its processes)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.netns CMD [ARG ...]``: run CMD inside a fresh private network namespace (for
    LCM tools such as lcm-spy, lcm-logplayer, lcm-logger on the loopback multicast route)."""
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: python -m dsmod.loop.netns CMD [ARG ...]: run CMD in a private network namespace "
              "(loopback with a multicast route; no LCM traffic leaves it)", file=sys.stderr)
        return 0 if args else 2
    why = reason_unavailable()
    if why is not None:
        print(f"dsmod.loop.netns: cannot make a private network namespace: {why}", file=sys.stderr)
        return 2
    cmd = wrap(args)
    os.execvp(cmd[0], cmd)


if __name__ == "__main__":
    raise SystemExit(main())
