"""The LCM loop in real time: hoap2_sim --realtime and dsm_node on their own timers at 500 Hz for 30 s, inside
a private network namespace (dsmod.loop.netns: LCM's udpm never leaves the machine); optionally beside a
CPU-bound process (``hog``) and with ``dsm_node --realtime`` (SCHED_FIFO + locked memory; where the system
refuses it, the node's one-line reason is the result).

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
from dsmod.loop.channels import CHANNELS


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a live process (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _inside(blob: str, duration_s: float, period_ms: float, hog: bool = False,
            realtime: bool = False) -> dict[str, Any]:
    import lcm
    from dsmod.core.export import load_blob
    from dsmod.loop.process import find_binary
    from dsmod.msg import controller_status_t, goal_t, joint_command_t

    node_bin = find_binary("dsm_node")
    sim_bin = find_binary("hoap2_sim")
    rate = round(1000.0 / period_ms)
    b = load_blob(blob)
    hog_proc = (subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
                if hog else None)
    node_argv = [str(node_bin), "--blob", blob, "--period-ms", f"{period_ms:g}", "--quiet"]
    if realtime:
        node_argv.append("--realtime")
    children = [
        subprocess.Popen([str(sim_bin), "--realtime", "--rate", str(rate), "--internal-rate", str(2 * rate)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True),
        subprocess.Popen(node_argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         start_new_session=True),
    ]
    hog_cpu = None
    lc = lcm.LCM()
    cmds: list[tuple[int, int]] = []
    status: list[Any] = []
    lc.subscribe(CHANNELS["command"], lambda ch, data: cmds.append(
        (lambda m: (m.utime, m.state_utime))(joint_command_t.decode(data))))
    lc.subscribe(CHANNELS["status"], lambda ch, data: status.append(controller_status_t.decode(data)))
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
                    lc.publish(CHANNELS["goal"], g.encode())  # repeat until the node has a state and the goal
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
                    err = (c.stderr.read() if c.stderr else "").strip()
                    refusal = [ln for ln in err.splitlines() if ln.startswith("dsm_node: --realtime:")]
                    if realtime and c is children[1] and refusal:
                        return {"realtime_refused": refusal[0], "hog": hog, "realtime": True,
                                "duration_s": duration_s, "period_ms": period_ms, "load": os.getloadavg()}
                    raise RuntimeError(f"{Path(c.args[0]).name} exited early ({c.returncode}): {err[-200:]}")
        if hog_proc is not None:
            hog_cpu = _cpu_seconds(hog_proc.pid)
    finally:
        if hog_proc is not None:
            hog_proc.kill()
            hog_proc.wait()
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
        "load": os.getloadavg(), "hog": hog, "hog_cpu_s": hog_cpu, "realtime": realtime,
    }


def measure(blob: Path, duration_s: float = 30.0, period_ms: float = 2.0,
            log: Callable[[str], None] = print, hog: bool = False, realtime: bool = False) -> dict[str, Any]:
    from dsmod.loop import netns
    from dsmod.loop.process import find_binary

    for name in ("dsm_node", "hoap2_sim"):
        find_binary(name)  # a clear "not found, build it with ..." before the namespace
    why = netns.reason_unavailable()
    if why is not None:
        raise RuntimeError(f"no private network namespace: {why}")
    what = ", ".join(w for w, on in (("beside a CPU-bound process", hog), ("dsm_node --realtime", realtime)) if on)
    log(f"lcm: {duration_s:g} s at {1000 / period_ms:g} Hz in a private network namespace{', ' + what if what else ''}")
    flags = (["--hog"] if hog else []) + (["--realtime"] if realtime else [])
    r = netns.run([sys.executable, str(Path(__file__).resolve()), "--inside", str(blob),
                   "--duration", str(duration_s), "--period-ms", str(period_ms), *flags],
                  timeout=duration_s + 90, capture_output=True, text=True)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"the loop harness failed ({r.returncode}): {tail}")
    return json.loads(r.stdout.strip().splitlines()[-1])


SCENARIOS = {"idle": "idle machine", "hog": "beside a CPU-bound process", "realtime": "dsm_node --realtime"}


def render(runs: dict[str, dict[str, Any]], target_p99_us: float, verdict: Callable[..., str]) -> list[str]:
    """One column per scenario of ``runs`` (keys of SCENARIOS); a refused --realtime run shows the refusal."""
    ok = {k: r for k, r in runs.items() if "realtime_refused" not in r}
    if not ok:
        return [f"Not measured: {r['realtime_refused']}" for r in runs.values()]
    first = next(iter(ok.values()))
    names = list(ok)
    out = [
        f"hoap2_sim --realtime --rate {1000 / first['period_ms']:g} and dsm_node --period-ms {first['period_ms']:g} "
        f"(the K = 8 f64 blob), each on its own timer, LCM udpm inside a private network namespace, "
        f"{first['duration_s']:g} s measured from the first command, per scenario: "
        + "; ".join(f"{SCENARIOS[k]} (load average at the end {', '.join(f'{v:.2f}' for v in r['load'])})"
                    for k, r in ok.items()) + ".",
        "",
        "| figure | " + " | ".join(SCENARIOS[k] for k in names) + " | target | |",
        "|---|" + "---:|" * len(names) + "---:|---|",
    ]

    def row(label: str, cell: Callable[[dict[str, Any]], str], target: str = "", judge: str = "") -> None:
        out.append(f"| {label} | " + " | ".join(cell(ok[k]) for k in names) + f" | {target} | {judge} |")

    row("commands received / expected", lambda r: f"{r['commands']:,} / {r['expected_commands']:,}")
    idle = ok.get("idle")
    row("deadline misses (node's count)", lambda r: f"{r['deadline_misses']}", "0 on an idle machine",
        "" if idle is None else ("met" if idle["deadline_misses"] == 0 else "**missed**"))
    row("command intervals > 2 periods (seen by the listener)", lambda r: f"{r['late_intervals']}")
    row("tick jitter p50 / p99 / max [µs]",
        lambda r: f"{r['jitter_us']['p50']:.0f} / {r['jitter_us']['p99']:.0f} / {r['jitter_us']['max']:.0f}",
        f"p99 ≤ {target_p99_us:.0f} (idle)",
        "" if idle is None else verdict(idle["jitter_us"]["p99"], target_p99_us))
    row("command latency joint state → joint command p50 / p99 / max [µs]",
        lambda r: f"{r['latency_us']['p50']:.0f} / {r['latency_us']['p99']:.0f} / {r['latency_us']['max']:.0f}")
    if "hog" in ok:
        row("CPU time of the CPU-bound process [s]",
            lambda r: "–" if r.get("hog_cpu_s") is None else f"{r['hog_cpu_s']:.1f}")
    out += [
        "",
        "Jitter = |interval between successive command utimes − period|; latency = command.utime − "
        "command.state_utime (includes the wait for the node's next tick, up to one period). Node at the end "
        "(state, tick, timeouts, rejected states): "
        + "; ".join(f"{SCENARIOS[k]}: {r['node_state']}, {r['node_tick']}, {r['timeouts']}, {r['rejected_states']}"
                    for k, r in ok.items())
        + ". This machine is shared (2 vCPUs, a VM): no run is on a truly idle machine.",
    ]
    for k, r in runs.items():
        if "realtime_refused" in r:
            out.append(f"{SCENARIOS[k]}: not measured here, the node refused to start: `{r['realtime_refused']}` "
                       "(the benchmark's network namespace is an unprivileged user namespace: no CAP_SYS_NICE / "
                       "CAP_IPC_LOCK there, and RLIMIT_RTPRIO / RLIMIT_MEMLOCK cannot be raised from it).")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="LCM loop benchmark (runs inside a private network namespace)")
    ap.add_argument("--inside", required=True, help="parameter blob")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--period-ms", type=float, default=2.0)
    ap.add_argument("--hog", action="store_true", help="a CPU-bound process beside the loop")
    ap.add_argument("--realtime", action="store_true", help="dsm_node --realtime")
    a = ap.parse_args(argv)
    print(json.dumps(_inside(a.inside, a.duration, a.period_ms, a.hog, a.realtime)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
