"""The joint server's physics backend (hoap2_sim --physics mujoco) against the kinematic one.

``python bench/physics.py [--rounds 3] [--rt-seconds 10]`` prints a markdown table:

- plant alone: ``hoap2_sim --bench 20000`` (no LCM: the plant stepped 20 000 internal steps holding the rest
  posture, CPU time), median of the rounds;
- lockstep loop: ``dsmod.loop.sim.run_sim`` (dsm_node + hoap2_sim, lockstep, private network namespace; one
  blob trained once), the default scene from rest, to rest or 4 T ticks: internal steps simulated per wall
  second of the whole run (namespace, process start, node, LCM and orchestrator included);
- real-time loop: ``run_sim(lockstep=False)`` at the model's 100 Hz for ``--rt-seconds``: the node's deadline
  misses and the joint server's late internal steps (overruns).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

STEPS = 20000


def plant_rate(sim: Path, args: list[str]) -> float:
    out = subprocess.run([str(sim), *args, "--bench", str(STEPS)], capture_output=True, text=True, check=True,
                         timeout=600).stdout
    m = re.search(r"([0-9.]+) steps/s", out)
    if m is None:
        raise RuntimeError(f"hoap2_sim --bench printed {out!r}")
    return float(m.group(1))


def measure(blob: Path, plant: dict[str, list[float]], rounds: int, rt_seconds: float) -> list[tuple]:
    from dsmod.loop.sim import run_sim

    rows = []
    for physics in ("kinematic", "mujoco"):
        lock = [run_sim(blob, physics=physics) for _ in range(rounds)]
        lock_rate = statistics.median(10 * r.ticks / r.wall_time_s for r in lock)
        rt_ticks = int(rt_seconds * 100)
        rt = run_sim(blob, physics=physics, lockstep=False, max_ticks=rt_ticks, min_ticks=rt_ticks,
                     wall_limit_s=rt_seconds + 10.0, timeout_s=rt_seconds + 120.0)
        rows.append((physics, statistics.median(plant[physics]), lock_rate, lock[0].success, rt.ticks,
                     rt.deadline_misses, rt.sim_overruns, rt.success))
    return rows


def main() -> int:
    from dsmod.loop.mjcf import write_mjcf
    from dsmod.loop.process import find_binary

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--rt-seconds", type=float, default=10.0)
    a = p.parse_args()
    sim = find_binary("hoap2_sim")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        mj = write_mjcf(Path(tmp) / "hoap2.xml", "hoap2")
        plant = {"kinematic": [], "mujoco": []}
        for _ in range(a.rounds):
            plant["kinematic"].append(plant_rate(sim, []))
            plant["mujoco"].append(plant_rate(sim, ["--physics", "mujoco", "--mjcf", str(mj)]))
        # one blob for every loop run (run_sim would train a model per run)
        from dsmod.core.export import to_blob
        from dsmod.core.train import train
        from dsmod.loop.lcmlog import load_demos
        from dsmod.loop.sim import DEFAULT_DEMOS

        blob = Path(tmp) / "params.bin"
        blob.write_bytes(to_blob(train(load_demos(DEFAULT_DEMOS, robot="hoap2"), robot="hoap2"), real="f64"))
        rows = measure(blob, plant, a.rounds, a.rt_seconds)
    print(f"median of {a.rounds} rounds; real time {a.rt_seconds:g} s at 100 Hz (1 kHz internal); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| joint server | plant alone [internal steps/s, CPU] | lockstep loop [internal steps/s, wall] | "
          "lockstep grasp | real-time ticks | node deadline misses | server overruns | real-time grasp |")
    print("|---|---|---|---|---|---|---|---|")
    for name, pr, lr, lok, rtt, dm, ov, rok in rows:
        print(f"| {name} | {pr:,.0f} | {lr:,.0f} | {'yes' if lok else 'no'} | {rtt} | {dm} | {ov} | "
              f"{'yes' if rok else 'no'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
