"""The LCM loop in real time: hoap2_sim --realtime and dsm_node on their own timers at 500 Hz for 30 s, inside
a private network namespace (dsmod.loop.netns: LCM's udpm never leaves the machine).

``measure()`` (outside) re-runs this file inside a namespace (``python bench/lcm_loop.py --inside ...``). Inside,
it starts the joint server and the node, sends one goal (start = 1: the demonstrated end, moved 1 cm), and
listens for ``duration_s``: every joint command (its utime = the node's clock when the command was computed,
its state_utime = the joint state it answered) and every controller status (deadline misses as the node
counts them). Then it stops both children and prints one JSON line.

Figures: tick jitter = |interval between successive commands − period| (the node publishes one command per
tick right after the tick's computation, so this is the tick-to-tick jitter as the node's clock saw it);
command latency = command.utime − command.state_utime (both wall clock on one machine: the age of the joint
state the command was computed from, which includes up to one period of waiting for the node's tick);
deadline misses = the node's own count (controller_status.deadline_misses) and, independently, command
intervals longer than two periods.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _inside(blob: str, duration_s: float, period_ms: float) -> dict[str, Any]:
    import lcm
    from dsmod.core.export import load_blob
    from dsmod.loop.process import find_binary
    from dsmod.msg import controller_status_t, goal_t, joint_command_t

    node_bin = find_binary("dsm_node")
    sim_bin = find_binary("hoap2_sim")
    rate = round(1000.0 / period_ms)
    b = load_blob(blob)
    children = [
        subprocess.Popen([str(sim_bin), "--realtime", "--rate", str(rate), "--internal-rate", str(2 * rate)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True),
        subprocess.Popen([str(node_bin), "--blob", blob, "--period-ms", f"{period_ms:g}", "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True),
    ]
    lc = lcm.LCM()
    cmds: list[tuple[int, int]] = []
    status: list[Any] = []
    lc.subscribe("DSM_JOINT_COMMAND", lambda ch, data: cmds.append(
        (lambda m: (m.utime, m.state_utime))(joint_command_t.decode(data))))
    lc.subscribe("DSM_CONTROLLER_STATUS", lambda ch, data: status.append(controller_status_t.decode(data)))
    fd = lc.fileno()
    try:
        time.sleep(0.5)  # let both open their sockets
        g = goal_t()
        g.utime = int(time.time() * 1e6)
        g.goal_id = 1
        g.has_x = 1
        g.num_x = b.m
        x = [float(v) for v in b.end[: b.m]]
        x[0] += 0.01
        g.x = x + [0.0] * (6 - b.m)
        g.has_theta = 0
        g.num_joints = 0
        g.theta = [0.0] * 16
        g.start = 1
        t_goal = time.monotonic()
        sent = 0
        t_end = None
        while True:
            now = time.monotonic()
            if t_end is None:
                if cmds:
                    t_end = now + duration_s  # measure from the first command on
                elif now - t_goal > 0.2 * (sent + 1) and sent < 50:
                    lc.publish("DSM_GOAL", g.encode())  # repeat until the node has a state and the goal
                    sent += 1
                elif now - t_goal > 15:
                    raise RuntimeError("no joint command within 15 s of the goal")
            elif now >= t_end:
                break
            r, _, _ = select.select([fd], [], [], 0.05)
            if r:
                lc.handle()
            for c in children:
                if c.poll() is not None:
                    raise RuntimeError(f"{Path(c.args[0]).name} exited early ({c.returncode}): "
                                       f"{(c.stderr.read() if c.stderr else '').strip()[-200:]}")
    finally:
        for c in children:
            if c.poll() is None:
                os.killpg(c.pid, signal.SIGTERM)
        for c in children:
            try:
                c.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(c.pid, signal.SIGKILL)
    cu = np.array([c[0] for c in cmds], dtype=np.int64)
    su = np.array([c[1] for c in cmds], dtype=np.int64)
    period_us = period_ms * 1000.0
    iv = np.diff(cu).astype(float)
    jit = np.abs(iv - period_us)
    lat = (cu - su)[su > 0].astype(float)
    last = status[-1] if status else None
    return {
        "duration_s": duration_s, "period_ms": period_ms, "commands": int(cu.size),
        "expected_commands": int(duration_s * 1000.0 / period_ms),
        "jitter_us": {q: float(np.percentile(jit, p)) for q, p in (("p50", 50), ("p99", 99), ("max", 100))},
        "interval_mean_us": float(iv.mean()),
        "latency_us": {q: float(np.percentile(lat, p)) for q, p in (("p50", 50), ("p99", 99), ("max", 100))},
        "late_intervals": int(np.sum(iv > 2 * period_us)),
        "deadline_misses": None if last is None else int(last.deadline_misses),
        "node_state": None if last is None else int(last.state),
        "node_tick": None if last is None else int(last.tick),
        "timeouts": None if last is None else int(last.timeouts),
        "rejected_states": None if last is None else int(last.rejected_states),
        "load": os.getloadavg(),
    }


def measure(blob: Path, duration_s: float = 30.0, period_ms: float = 2.0,
            log: Callable[[str], None] = print) -> dict[str, Any]:
    from dsmod.loop import netns
    from dsmod.loop.process import find_binary

    for name in ("dsm_node", "hoap2_sim"):
        find_binary(name)  # a clear "not found, build it with ..." before the namespace
    why = netns.reason_unavailable()
    if why is not None:
        raise RuntimeError(f"no private network namespace: {why}")
    log(f"lcm: {duration_s:g} s at {1000 / period_ms:g} Hz in a private network namespace")
    r = netns.run([sys.executable, str(Path(__file__).resolve()), "--inside", str(blob),
                   "--duration", str(duration_s), "--period-ms", str(period_ms)],
                  timeout=duration_s + 90, capture_output=True, text=True)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"the loop harness failed ({r.returncode}): {tail}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def render(r: dict[str, Any], target_p99_us: float, verdict: Callable[..., str]) -> list[str]:
    j, lat = r["jitter_us"], r["latency_us"]
    misses = r["deadline_misses"]
    load = ", ".join(f"{v:.2f}" for v in r["load"])
    return [
        f"hoap2_sim --realtime --rate {1000 / r['period_ms']:g} and dsm_node --period-ms {r['period_ms']:g} (the K = 8 "
        f"f64 blob), each on its own timer, LCM udpm inside a private network namespace, {r['duration_s']:g} s "
        f"measured from the first command; load average at the end {load}.",
        "",
        "| figure | value | target | |",
        "|---|---:|---:|---|",
        f"| commands received / expected | {r['commands']:,} / {r['expected_commands']:,} | | |",
        f"| deadline misses (node's count) | {misses} | 0 on an idle machine | "
        f"{'met' if misses == 0 else '**missed**'} |",
        f"| command intervals > 2 periods (seen by the listener) | {r['late_intervals']} | | |",
        f"| tick jitter p50 / p99 / max [µs] | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} | p99 ≤ "
        f"{target_p99_us:.0f} | {verdict(j['p99'], target_p99_us)} |",
        f"| command latency joint state → joint command p50 / p99 / max [µs] | {lat['p50']:.0f} / "
        f"{lat['p99']:.0f} / {lat['max']:.0f} | | |",
        "",
        "Jitter = |interval between successive command utimes − period|; latency = command.utime − "
        "command.state_utime (includes the wait for the node's next tick, up to one period). Node at the end: "
        f"state {r['node_state']}, tick {r['node_tick']}, timeouts {r['timeouts']}, rejected states "
        f"{r['rejected_states']}. This machine is shared (2 vCPUs, a VM): the run is not on an idle machine.",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="LCM loop benchmark (runs inside a private network namespace)")
    ap.add_argument("--inside", required=True, help="parameter blob")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--period-ms", type=float, default=2.0)
    a = ap.parse_args(argv)
    print(json.dumps(_inside(a.inside, a.duration, a.period_ms)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
