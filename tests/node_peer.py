"""The test's LCM peer of the controller node, shared by tests/test_node.py and tests/test_faults.py: a bus
that publishes joint states and goals and collects commands and statuses (with monotonic arrival times),
start/stop of a node process, and running a test file's scenario inside a private network namespace."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from dsmod.loop.channels import CHANNELS
from repo import REPO


class Bus:
    """Joint states and goals out, commands and statuses in. ``node`` tags what arrives (0, then 1 after a
    node restart)."""

    def __init__(self) -> None:
        import lcm
        from dsmod import msg as dsm

        self.dsm = dsm
        self.lc = lcm.LCM()
        self.commands: list[dict[str, Any]] = []
        self.statuses: list[dict[str, Any]] = []
        self.lc.subscribe(CHANNELS["command"], self._on_cmd)
        self.lc.subscribe(CHANNELS["status"], self._on_status)
        self.node = 0

    def _on_cmd(self, ch: str, data: bytes) -> None:
        m = self.dsm.joint_command_t.decode(data)
        nj = max(m.num_joints, 0)
        self.commands.append({"t": time.monotonic(), "utime": m.utime, "state_utime": m.state_utime,
                              "num_joints": m.num_joints, "position": list(m.position[:nj]),
                              "velocity": list(m.velocity[:nj]), "node": self.node})

    def _on_status(self, ch: str, data: bytes) -> None:
        m = self.dsm.controller_status_t.decode(data)
        self.statuses.append({"t": time.monotonic(), "utime": m.utime, "state": m.state, "tick": m.tick,
                              "rejected_states": m.rejected_states, "rejected_goals": m.rejected_goals,
                              "timeouts": m.timeouts, "deadline_misses": m.deadline_misses,
                              "last_state_utime": m.last_state_utime, "last_status": m.last_status,
                              "gamma": m.gamma, "node": self.node})

    def state(self, utime: int, position: Any, num_joints: int | None = None, velocity: Any = None) -> None:
        m = self.dsm.joint_state_t()
        m.utime = int(utime)
        pos = [float(v) for v in position][:16]
        m.num_joints = len(pos) if num_joints is None else int(num_joints)
        m.position = pos + [0.0] * (16 - len(pos))
        vel = [0.0] * len(pos) if velocity is None else [float(v) for v in velocity][:16]
        m.velocity = vel + [0.0] * (16 - len(vel))
        self.lc.publish(CHANNELS["state"], m.encode())

    def goal(self, x: Any = None, theta: Any = None, start: bool = False, goal_id: int = 0,
             num_x: int | None = None, num_joints: int | None = None) -> None:
        g = self.dsm.goal_t()
        g.utime = int(time.time() * 1e6)
        g.goal_id = goal_id
        if x is not None:
            xs = [float(v) for v in x][:6]
            g.has_x = 1
            g.num_x = len(xs) if num_x is None else num_x
            g.x = xs + [0.0] * (6 - len(xs))
        if theta is not None:
            th = [float(v) for v in theta][:16]
            g.has_theta = 1
            g.num_joints = len(th) if num_joints is None else num_joints
            g.theta = th + [0.0] * (16 - len(th))
        g.start = 1 if start else 0
        self.lc.publish(CHANNELS["goal"], g.encode())

    def pump(self, cond: Any, timeout: float = 10.0, what: str = "") -> None:
        t_end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > t_end:
                raise TimeoutError(f"timed out waiting for {what}")
            self.lc.handle_timeout(5)

    def drain(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.lc.handle_timeout(max(1, int(1000 * (t_end - time.monotonic()))))


def stalls(send_times: list[float], timeout_s: float, exclude: tuple[float, ...] = ()) -> int:
    """How many gaps between consecutive sends (monotonic seconds) were long enough that the node may have
    timed out in them: longer than half the timeout (the node measures from its receipt, which can be late
    on a loaded machine). Gaps that start at a time in ``exclude`` (an intended silence) are not counted.
    On a quiet machine this is 0, so a count of timeouts asserted as ``expected <= n <= expected +
    stalls(...)`` is exact there and stays true where the test itself was descheduled."""
    return sum(1 for a, b in zip(send_times, send_times[1:], strict=False)
               if b - a > 0.5 * timeout_s and a not in exclude)


def start_node(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def stop_node(p: subprocess.Popen, sig: int = signal.SIGTERM) -> tuple[int, str]:
    """Signal the node (SIGTERM unless told), kill it after 5 s; its exit code and stderr."""
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    err = p.stderr.read() if p.stderr else ""
    return int(p.returncode), err


def run_scenario(script: str, name: str, node: Path, blob: Path, tmp: Path) -> dict[str, Any]:
    """Run ``python SCRIPT NAME NODE BLOB OUT.json`` inside a private network namespace; its JSON result."""
    from dsmod.loop import netns

    out = tmp / f"{name}.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    r = netns.run([sys.executable, script, name, str(node), str(blob), str(out)], env=env, timeout=120,
                  capture_output=True)
    assert r.returncode == 0, f"scenario {name} failed:\n{r.stdout}\n{r.stderr}"
    return json.loads(out.read_text())
