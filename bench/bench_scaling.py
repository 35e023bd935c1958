"""The benchmark's scaling section (bench/bench.py): instructions per tick against K and the joints."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from bench_tools import (
    BUILD,
    _baseline_label,
    baseline_tick_bench,
    build_tick_bench,
    callgrind_per_tick,
    chain_robot_file,
    log,
    synthetic_model,
    verdict,
)


# ---- section: scaling ------------------------------------------------------------------------------------
def section_scaling(work: Path, smoke: bool) -> dict[str, Any]:
    import baseline
    from dsmod.core.export import to_blob
    from dsmod.core.robot import load_robot

    exe = build_tick_bench("f64")
    bsrc = baseline.source(BUILD)
    bexe = baseline_tick_bench("f64")
    chain = chain_robot_file(work / "chain16.json", 16)
    robots = {5: load_robot("hoap2"), 9: load_robot("hoap2_bimanual"), 16: load_robot("chain16", chain)}
    names = {5: ("hoap2", None), 9: ("hoap2_bimanual", None), 16: ("chain16", str(chain))}
    ks = (2, 8) if smoke else (2, 4, 8, 16)
    joints = (5,) if smoke else (5, 9, 16)
    T = 40 if smoke else 230
    table: dict[int, dict[int, float]] = {}
    base: dict[int, dict[int, float]] = {}
    m_of: dict[int, int] = {}
    specs = []
    for n in joints:
        for k in ks:
            specs.append({"robot": names[n][0], "path": names[n][1], "K": k, "T": T, "seed": k * 100 + n,
                          "out": str(work / f"base_scale_n{n}_K{k}.bin")})
    baseline.synthetic_blobs(bsrc, specs)  # the same models by the baseline's generator and exporter
    for n in joints:
        rob = robots[n]
        m_of[n] = rob.m
        table[n], base[n] = {}, {}
        for k in ks:
            blob = work / f"scale_n{n}_K{k}.bin"
            blob.write_bytes(to_blob(synthetic_model(rob, k, T=T, seed=k * 100 + n), real="f64"))
            log(f"scaling: n={n} K={k}")
            table[n][k] = callgrind_per_tick(exe, blob, 1)["whole"]
            base[n][k] = callgrind_per_tick(bexe, work / f"base_scale_n{n}_K{k}.bin", 1)["whole"]
    fits = {}
    for n in joints:
        x = np.array(ks, dtype=float)
        y = np.array([table[n][k] for k in ks])
        slope, icpt = np.polyfit(x, y, 1)
        pred = slope * x + icpt
        ss_res = float(np.sum((y - pred) ** 2))
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        fits[n] = {"slope": float(slope), "intercept": float(icpt),
                   "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0}
    return {"ks": list(ks), "joints": list(joints), "m": m_of, "instr": table, "baseline_instr": base,
            "fit": fits, "T": T, "baseline": baseline.BASELINE_REV}


def render_scaling(r: dict[str, Any]) -> list[str]:
    ks, joints = r["ks"], r["joints"]
    bl = _baseline_label(r["baseline"])
    out = [
        "C double, callgrind instructions per whole tick (difference method above), synthetic models with T = "
        f"{r['T']}: n = 5 is hoap2 (m = 3), n = 9 hoap2_bimanual (two arms, m = 6), n = 16 a 16-joint chain "
        "(one end-effector, m = 3) written to a temporary robot file. Each cell: now / baseline "
        f"{bl} (the same models from the baseline's generator and exporter).",
        "",
        "| joints n (m) | " + " | ".join(f"K = {k}" for k in ks) + " | slope instr / component | "
        "intercept | R² of the linear fit |",
        "|---|" + "---:|" * (len(ks) + 3),
    ]
    for n in joints:
        f = r["fit"][n]
        cells = " | ".join(f"{r['instr'][n][k]:,.0f} / {r['baseline_instr'][n][k]:,.0f}" for k in ks)
        out.append(f"| {n} ({r['m'][n]}) | {cells} | {f['slope']:,.0f} | {f['intercept']:,.0f} | "
                   f"{f['r2']:.5f} |")
    worst = min(f["r2"] for f in r["fit"].values())
    ratio = max(r["instr"][n][k] / r["baseline_instr"][n][k] for n in joints for k in ks)
    out += ["", f"Linear in K: the lowest R² of the fits is {worst:.5f}"
                + (" (linear)." if worst >= 0.99 else " — **not linear**."),
            f"General shapes at the baseline's speed or better: the highest now / baseline ratio over the "
            f"table is {ratio:.2f} — {verdict(ratio, 1.0)}."]
    if len(joints) > 1:
        k = ks[-1]
        base = r["instr"][joints[0]][k]
        out.append(f"Joints at K = {k}: " + ", ".join(
            f"n = {n}: {r['instr'][n][k] / base:.2f}× n = {joints[0]}" for n in joints[1:]) + ".")
    return out


