"""Load and soak runs of the real-time loop: ``dsmod soak`` / ``scripts/soak.sh``.

The real-time loop (``dsmod.loop.sim.run_sim`` with ``lockstep=False``: the joint server on its own clock, the
controller node on its own timer with absolute deadlines, in a private network namespace) runs at
``rate_hz`` (default 500 Hz: node ``--period-ms 2``, joint server ``--rate 500``) for ``seconds``, with a
CPU-bound process beside it (a busy loop that stops by itself), while the goal alternates between two
handle positions every ``switch_s`` seconds so that the arm keeps moving. The model is trained on the
shipped demonstrations at the loop's tick (``train(tick=1/rate)``: T and the gains scale with it).

Measured (not asserted here; tests/test_load.py asserts only safety): every node command is checked by the
orchestrator as it arrives (finite, within the joint limits with margin, within vmax·tick of the joint
state it answers); the node's deadline misses and timeouts (its status); the intervals between the node's
commands (their utime is the node's clock at the tick) and their jitter |interval − period| (p50, p99,
max); the joint server's overruns (late internal steps). Written as JSON and markdown.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .teacher import HANDLE

__all__ = ["HANDLES", "run_soak", "soak_markdown"]

HANDLES = ((HANDLE[0], HANDLE[1] + 0.03, HANDLE[2]), HANDLE)  # the goal alternates: 3 cm aside, demonstrated
HOG = "import time\nt = time.monotonic() + {s:.3f}\nx = 0\nwhile time.monotonic() < t:\n    x += 1\n"


def run_soak(
    seconds: float = 300.0,
    rate_hz: float = 500.0,
    *,
    hog: bool = True,
    switch_s: float = 2.0,
    timeout_ms: float = 100.0,
    n_components: int = 6,
    demos: str | os.PathLike[str] | None = None,
    blob: str | os.PathLike[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """One long real-time run (see the module docstring); returns its figures as a dict."""
    from ..core.export import to_blob
    from ..core.train import train
    from .lcmlog import load_demos
    from .sim import DEFAULT_DEMOS, Switch, run_sim

    if not seconds > 0 or not rate_hz > 0:
        raise ValueError(f"seconds and rate must be positive, got {seconds} s at {rate_hz} Hz")
    say = progress or (lambda _msg: None)
    period_ms = 1000.0 / rate_hz
    ticks = int(round(seconds * rate_hz))
    every = max(1, int(round(switch_s * rate_hz)))
    switches = [Switch(k, HANDLES[(k // every) % 2]) for k in range(every, ticks, every)]
    with tempfile.TemporaryDirectory(prefix="dsmod-soak-") as tmp:
        if blob is None:
            src = Path(demos) if demos else DEFAULT_DEMOS
            say(f"training on {src} at the loop's tick ({period_ms:g} ms, K = {n_components})")
            model = train(load_demos(src, robot="hoap2"), n_components=n_components, robot="hoap2",
                          tick=period_ms / 1000.0)
            blob = Path(tmp) / "params.bin"
            Path(blob).write_bytes(to_blob(model, real="f64"))
        hog_proc = None
        if hog:
            hog_proc = subprocess.Popen([sys.executable, "-c", HOG.format(s=seconds + 30.0)],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL)
        say(f"running the real-time loop at {rate_hz:g} Hz for {seconds:g} s"
            + (" with a CPU-bound process beside it" if hog else ""))
        t0 = time.monotonic()
        hog_cpu0 = _cpu_seconds(hog_proc.pid) if hog_proc else None
        try:
            res = run_sim(blob, handle=HANDLES[0], lockstep=False, period_ms=period_ms, switch=switches,
                          max_ticks=ticks, min_ticks=ticks, timeout_ms=timeout_ms,
                          wall_limit_s=1.2 * seconds + 5.0, timeout_s=1.5 * seconds + 120.0)
            hog_cpu = _cpu_seconds(hog_proc.pid) if hog_proc else None
        finally:
            if hog_proc is not None:
                hog_proc.kill()
                hog_proc.wait()
        wall = time.monotonic() - t0
    out: dict[str, Any] = {
        "seconds": seconds, "rate_hz": rate_hz, "period_us": 1000.0 * period_ms, "cpu_hog": hog,
        "cpu_hog_cpu_s": (hog_cpu - hog_cpu0) if hog_cpu is not None and hog_cpu0 is not None else None,
        "wall_s": wall, "ticks": res.ticks, "ticks_expected": ticks,
        "deadline_misses": res.deadline_misses, "timeouts": res.timeouts, "holding_ticks": res.holding_ticks,
        "rejected_states": res.rejected_states, "rejected_goals": res.rejected_goals,
        "commands_checked": res.commands_checked, "unsafe_commands": res.unsafe_commands,
        "tick_interval_us": res.tick_interval_us, "tick_jitter_us": res.tick_jitter_us,
        "sim_overruns": res.sim_overruns, "outcome": res.outcome, "contact_ticks": res.contact_ticks,
        "final_error_m": res.final_error, "notes": res.notes, "cpus": os.cpu_count(),
    }
    return out


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process (Linux /proc), None if it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def soak_markdown(r: dict[str, Any]) -> str:
    """The figures of :func:`run_soak` as a markdown table."""
    j, iv = r["tick_jitter_us"], r["tick_interval_us"]

    def us(d: dict[str, float], key: str) -> str:
        return f"{d[key]:.0f}" if key in d else "-"

    rows = [
        ("duration", f"{r['seconds']:g} s ({r['wall_s']:.1f} s wall)"),
        ("rate", f"{r['rate_hz']:g} Hz (period {r['period_us']:.0f} µs)"),
        ("CPU-bound process beside it", "yes" if r["cpu_hog"] else "no"),
        ("CPU time of that process", "-" if r["cpu_hog_cpu_s"] is None else f"{r['cpu_hog_cpu_s']:.1f} s"),
        ("controller ticks", f"{r['ticks']} of {r['ticks_expected']}"),
        ("deadline misses (node)", str(r["deadline_misses"])),
        ("tick interval p50 / p99 / max [µs]", f"{us(iv, 'p50')} / {us(iv, 'p99')} / {us(iv, 'max')}"),
        ("tick jitter p50 / p99 / max [µs]", f"{us(j, 'p50')} / {us(j, 'p99')} / {us(j, 'max')}"),
        ("joint server overruns (late 1 ms steps)", "-" if r["sim_overruns"] is None else str(r["sim_overruns"])),
        ("timeouts / holding ticks", f"{r['timeouts']} / {r['holding_ticks']}"),
        ("rejected states / goals", f"{r['rejected_states']} / {r['rejected_goals']}"),
        ("commands checked / unsafe", f"{r['commands_checked']} / {r['unsafe_commands']}"),
    ]
    lines = ["| figure | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    return ("# Real-time loop under load (dsmod.loop.soak)\n\n" + "\n".join(lines) + "\n\n"
            "Jitter = |interval between two node commands − period|, from the node's own clock stamp of each "
            "command. Unsafe = not finite, outside the joint limits with margin, or farther than vmax·tick from "
            "the joint state it answers.\n")
