"""The benchmark's tick section (bench/bench.py): the C tick beside the baseline, the Python tick, the gmr package."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_tools import (
    BUILD,
    DEMOS,
    TARGET_INSTR_F64,
    TARGET_INSTR_OBSTACLES_F64,
    V3_ARCH,
    _baseline_label,
    _has_avx2,
    baseline_tick_bench,
    build_tick_bench,
    callgrind_per_tick,
    dsmod_cli,
    log,
    tick_breakdown,
    tick_count,
    tick_time,
    trained_model,
    verdict,
)

# ---- section: tick ---------------------------------------------------------------------------------------
BUCKET = {"radius": 0.04, "height": 0.06, "rim_drop": 0.015, "bar_half": 0.025, "bar_radius": 0.004}  # scene.hpp


def bench_obstacles(model_path: Path) -> list[str]:
    """The obstacles of the tick benchmark with obstacles, in the --obstacle grammar: the bucket of hoap2_sim's
    scene (body cylinder of radius 4 cm and height 6 cm whose rim lies 1.5 cm below the handle; the handle bar,
    5 cm long, radius 4 mm, the grasp target) with its handle on the task goal of tick_bench.c (mean end +
    (1, −1, 0.5) cm), and two spheres (radius 1.5 cm) 3.5 cm beside the hand's unobstructed path at 35 % and
    65 % of the movement (the path from the Python reference, same goal)."""
    from dsmod.core.model import Model
    from dsmod.core.reproduce import reproduce

    model = Model.load(model_path)
    h = model.end[: model.m][:3] + np.array([0.01, -0.01, 0.005])
    path = reproduce(model, engine="python", goal_x=h, n_ticks=model.n_steps + 1).x
    b = BUCKET
    base = (h[0], h[1], h[2] - b["rim_drop"] - b["height"])
    f = lambda v: ",".join(f"{x:.6g}" for x in v)  # noqa: E731
    out = [f"cylinder:{f(base)},{b['radius']:g},{b['height']:g}",
           f"capsule:{f(h - [b['bar_half'], 0, 0])},{f(h + [b['bar_half'], 0, 0])},{b['bar_radius']:g}:grasp"]
    for frac, side in ((0.35, np.array([0.0, 0.035, 0.0])), (0.65, np.array([0.0, 0.0, 0.035]))):
        c = path[int(frac * model.n_steps)] + side
        out.append(f"sphere:{f(c)},0.015")
    return out


def python_tick(model_path: Path, reps: int) -> dict[str, Any]:
    """dsmod.Controller.step in closed loop (ideal plant), same goal as tick_bench.c; median ns per tick."""
    from dsmod.core.controller import Controller
    from dsmod.core.model import Model

    model = Model.load(model_path)
    c = Controller(model)
    goal = model.end[: model.m] + np.array([0.01, -0.01, 0.005])
    times: list[float] = []
    theta = None
    for r in range(reps + 1):
        c.reset()
        c.set_goal(x=goal)
        theta = c.last_command.copy()
        for _ in range(model.n_steps + 1):
            t0 = time.perf_counter_ns()
            theta, _ = c.step(theta)
            t1 = time.perf_counter_ns()
            if r:  # the first movement is the warm-up
                times.append(t1 - t0)
    return {"median_ns": statistics.median(times), "p90_ns": float(np.percentile(times, 90)),
            "ticks": len(times), "theta": [float(v) for v in np.asarray(theta)],
            "g2": [float(v) for v in c.g2]}


def gmr_queries(model_path: Path, calls: int) -> dict[str, Any]:
    """One GMR query (input t → mean of the outputs) of the ``gmr`` package on the model's mixture, against
    dsmod's own vectorised GMR (mean and variance) at the same τ; median ns per query."""
    import gmr as gmr_pkg
    from dsmod.core.model import Model

    model = Model.load(model_path)
    g = gmr_pkg.GMM(n_components=model.n_components, priors=model.priors, means=model.means,
                    covariances=model.covs)
    taus = np.linspace(0, model.n_steps, calls)
    idx = np.array([0])
    t_pred, t_cond, t_dsmod, diff = [], [], [], 0.0
    for tau in taus:
        x = np.array([[tau]])
        t0 = time.perf_counter_ns()
        mean = g.predict(idx, x)
        t1 = time.perf_counter_ns()
        g.condition(idx, np.array([tau]))
        t2 = time.perf_counter_ns()
        ours = model.gmr(float(tau))
        t3 = time.perf_counter_ns()
        t_pred.append(t1 - t0)
        t_cond.append(t2 - t1)
        t_dsmod.append(t3 - t2)
        scale = np.max(np.abs(ours.mean[0])) + 1e-300
        diff = max(diff, float(np.max(np.abs(mean[0] - ours.mean[0])) / scale))
    return {"predict_ns": statistics.median(t_pred), "condition_ns": statistics.median(t_cond),
            "dsmod_gmr_ns": statistics.median(t_dsmod), "max_rel_diff_mean": diff, "calls": calls}


def section_tick(work: Path, smoke: bool) -> dict[str, Any]:
    import baseline

    model, blobs = trained_model(work, 8)
    log(f"tick: the baseline ({baseline.short()}): tree, blobs")
    bsrc = baseline.source(BUILD)
    bblobs = baseline.trained_blobs(bsrc, work, DEMOS, 8)
    res: dict[str, Any] = {"model": "hoap2 5-DOF (m = 3), K = 8, trained from data/demos/hoap2_reach",
                           "baseline": baseline.BASELINE_REV}
    for real in ("f64", "f32"):
        exe = build_tick_bench(real)
        bexe = baseline_tick_bench(real)
        log(f"tick: C {real} timing (now, baseline)")
        res[f"c_{real}_time"] = tick_time(exe, blobs[real], 3 if smoke else 300)
        res[f"base_{real}_time"] = tick_time(bexe, bblobs[real], 3 if smoke else 300)
        log(f"tick: C {real} callgrind (now, baseline)")
        res[f"c_{real}_instr"] = callgrind_per_tick(exe, blobs[real], 1 if smoke else 2)
        res[f"base_{real}_instr"] = callgrind_per_tick(bexe, bblobs[real], 1 if smoke else 2)
        res[f"c_{real}_parts"] = tick_breakdown(exe, blobs[real])
        res[f"base_{real}_parts"] = tick_breakdown(bexe, bblobs[real])
        if _has_avx2():
            log(f"tick: C {real} callgrind, -DDSM_TICK_ARCH={V3_ARCH}")
            vexe = build_tick_bench(real, tag="x86-64-v3", cmake_args=[f"-DDSM_TICK_ARCH={V3_ARCH}"])
            res[f"v3_{real}_instr"] = callgrind_per_tick(vexe, blobs[real], 1 if smoke else 2)
            res[f"v3_{real}_same"] = (tick_count(vexe, blobs[real], 1)["theta"]
                                     == tick_count(exe, blobs[real], 1)["theta"])
        log(f"tick: C {real} callgrind, 4 obstacles")
        obs = bench_obstacles(model)
        res["obstacles"] = obs
        res[f"c_{real}_obst_instr"] = callgrind_per_tick(exe, blobs[real], 1 if smoke else 2, obstacles=obs)
        res[f"c_{real}_obst_run"] = tick_count(exe, blobs[real], 1, None, obs)
        log(f"tick: C {real} callgrind, phase clock")
        phase_blob = work / f"hoap2_K8_{real}_phase.bin"
        dsmod_cli("export", model, "-o", phase_blob, "--real", real, "--clock", "phase")
        res[f"c_{real}_phase_instr"] = callgrind_per_tick(exe, phase_blob, 1 if smoke else 2)
    log("tick: Python reference")
    res["python"] = python_tick(model, 1 if smoke else 10)
    log("tick: gmr package")
    res["gmr"] = gmr_queries(model, 20 if smoke else 2000)
    res["T"] = res["c_f64_time"]["T"]
    # the C driver and the Python reference ran the same closed loop: their last commands agree
    c64 = res["c_f64_time"]
    res["c_vs_python_max_abs"] = float(np.max(np.abs(np.asarray(c64["theta"]) - np.asarray(res["python"]["theta"]))))
    res["c_vs_python_g2"] = float(np.max(np.abs(np.asarray(c64["g2"]) - np.asarray(res["python"]["g2"]))))
    return res


def _x86_reason(r: dict[str, Any]) -> str:
    parts = r.get("c_f64_parts")
    why = " (the default build targets the x86-64 baseline ISA, SSE2: two-operand instructions, no FMA"
    if parts:
        top = sorted(parts.items(), key=lambda kv: -kv[1])[:3]
        why += "; the largest stages: " + ", ".join(f"{k} {v:,.0f}" for k, v in top)
    return why + ")"


def render_tick(r: dict[str, Any]) -> list[str]:
    f64t, f32t = r["c_f64_time"], r["c_f32_time"]
    f64i, f32i = r["c_f64_instr"], r["c_f32_instr"]
    c64 = f64t["median_ns"]
    py, gq = r["python"], r["gmr"]
    b64t, b32t, b64i, b32i = r["base_f64_time"], r["base_f32_time"], r["base_f64_instr"], r["base_f32_instr"]
    bl = _baseline_label(r["baseline"])
    rows = [
        ("C double, dsm_controller_step", c64, f64i["whole"], f64i["step"]),
        ("C float, dsm_controller_step", f32t["median_ns"], f32i["whole"], f32i["step"]),
        (f"baseline {bl}: C double", b64t["median_ns"], b64i["whole"], b64i["step"]),
        (f"baseline {bl}: C float", b32t["median_ns"], b32i["whole"], b32i["step"]),
        ("Python reference, dsmod.Controller.step", py["median_ns"], None, None),
        ("gmr package: one GMM.predict query (mean only)", gq["predict_ns"], None, None),
        ("gmr package: one GMM.condition (conditional GMM)", gq["condition_ns"], None, None),
        ("dsmod.gmr at one τ (Python, mean + variance)", gq["dsmod_gmr_ns"], None, None),
    ]
    out = [
        f"Model: {r['model']}; T = {r['T']} ticks; closed loop with the ideal plant (θ*ₖ₊₁ = θ_cmd,k), task "
        "goal = mean demonstrated end + (1, −1, 0.5) cm (goal IK at each reset, outside the tick).",
        "",
        "| what | median ns / tick (or query) | × C double | callgrind instr / whole tick | "
        "instr / dsm_controller_step |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, ns, whole, step in rows:
        w = f"{whole:,.0f}" if whole is not None else "–"
        s = f"{step:,.0f}" if step is not None else "–"
        out.append(f"| {name} | {ns:,.0f} | {ns / c64:,.2f} | {w} | {s} |")
    if "c_f64_parts" in r:
        out += ["", "Where the instructions of a whole tick go (callgrind, exclusive per function, the 0-tick run "
                "subtracted), now / baseline:", "", "| stage | C double | C float |", "|---|---:|---:|"]
        for label in r["c_f64_parts"]:
            cells = " | ".join(f"{r[f'c_{x}_parts'][label]:,.0f} / {r[f'base_{x}_parts'].get(label, 0):,.0f}"
                               for x in ("f64", "f32"))
            out.append(f"| {label} | {cells} |")
        out.append("")
    for real, name in (("f64", "double"), ("f32", "float")):
        ph, ta = r.get(f"c_{real}_phase_instr"), r[f"c_{real}_instr"]
        if ph is not None:
            out.append(
                f"- Phase clock (`dsmod export --clock phase`), C {name}: {ph['step']:,.0f} vs {ta['step']:,.0f} "
                f"instr / dsm_controller_step of the time-anchored tick, {100 * (ph['step'] / ta['step'] - 1):+.1f} % "
                "(target ≤ +5 %; same loop, the ideal plant: Δs = 1 every tick, the projection is computed every "
                "tick)")
    if "c_f64_obst_instr" in r:
        oi, oi32, run64 = r["c_f64_obst_instr"], r["c_f32_obst_instr"], r["c_f64_obst_run"]
        cmd = f"tick_bench BLOB count REPS TICKS {' '.join(r['obstacles'])}"
        out += ["", f"With obstacles (docs/numerics.md §8; `{cmd}`: "
                "the bucket's body and handle bar, the grasp target, on the task goal; two spheres 3.5 cm beside the "
                "hand's path at 35 % and 65 % of the movement; set once after init):", "",
                "| what | callgrind instr / whole tick | instr / dsm_controller_step | vs no obstacles |",
                "|---|---:|---:|---:|",
                f"| C double, 4 obstacles | {oi['whole']:,.0f} | {oi['step']:,.0f} | "
                f"{oi['whole'] / f64i['whole']:.2f}× |",
                f"| C float, 4 obstacles | {oi32['whole']:,.0f} | {oi32['step']:,.0f} | "
                f"{oi32['whole'] / f32i['whole']:.2f}× |", "",
                f"- The stage modulated some control point on {run64['active_ticks']} of {run64['ticks']} ticks; the "
                "smallest clearance of a control point to an inflated obstacle was "
                f"{1e3 * run64['min_clearance']:.1f} mm.",
                f"- Target C double ≤ {TARGET_INSTR_OBSTACLES_F64:,} instructions per whole tick with the 4 obstacles: "
                f"{oi['whole']:,.0f} — {verdict(oi['whole'], TARGET_INSTR_OBSTACLES_F64)}"
                + ("" if oi["whole"] <= TARGET_INSTR_OBSTACLES_F64 else
                   " (the bucket keeps the hand and forearm within the 5 cm influence distance for the whole movement, "
                   "so the stage's exact distances, Jacobians, modulation and second solve run on "
                   f"{100 * run64['active_ticks'] / max(run64['ticks'], 1):.0f} % of the ticks)") + "."]
    out += [
        "",
        f"- C timing: median over {f64t['reps']} movements of the mean ns per tick (no clock read inside a "
        f"movement); p10–p90 double {f64t['p10_ns']:.0f}–{f64t['p90_ns']:.0f} ns, float "
        f"{f32t['p10_ns']:.0f}–{f32t['p90_ns']:.0f} ns. Single ticks (clock read of ≈{f64t['clock_ns']:.0f} ns "
        f"included): double p50 {f64t['tick_p50_ns']:.0f} / p99 {f64t['tick_p99_ns']:.0f} / max "
        f"{f64t['tick_max_ns']:.0f} ns.",
        f"- Instructions: *whole tick* = (callgrind total of {f64i['reps']} movements − the "
        "same run with 0 ticks) / ticks, i.e. the tick plus the driver's plant copy, without start-up, "
        "blob load, reset and goal IK; *dsm_controller_step* = callgrind `--toggle-collect=dsm_controller_step` "
        "(callees, libm included) / ticks.",
        f"- Build: libdsm.a of the host presets (CMake Release, -O2, the tick's sources at -O3, "
        "firmware/CMakeLists.txt), the driver at -O2; the baseline is the repository "
        f"{_baseline_label(r['baseline'])} (before the tick and EM work) built by its own presets (all at -O2), "
        "its blobs trained and exported by its own dsmod.",
        f"- Target C double ≤ {TARGET_INSTR_F64:,} instructions per whole tick: {f64i['whole']:,.0f} (baseline "
        f"{b64i['whole']:,.0f}, {f64i['whole'] / b64i['whole']:.2f}×) — {verdict(f64i['whole'], TARGET_INSTR_F64)}"
        + ("" if f64i["whole"] <= TARGET_INSTR_F64 else _x86_reason(r)) + ".",
        *([f"- Opt-in `-DDSM_TICK_ARCH={V3_ARCH}` (AVX2; the library then needs such a CPU): C double "
           f"{r['v3_f64_instr']['whole']:,.0f}, C float {r['v3_f32_instr']['whole']:,.0f} instructions per whole tick "
           f"— {verdict(r['v3_f64_instr']['whole'], TARGET_INSTR_F64)} for double; the same commands bit for bit as "
           f"the default build: {'yes' if r['v3_f64_same'] and r['v3_f32_same'] else '**no**'}."]
          if "v3_f64_instr" in r else []),
        f"- Target float tick no slower than double on x86: {f32t['median_ns']:.0f} vs {c64:.0f} ns "
        f"({f32t['median_ns'] / c64:.2f}×; baseline {b32t['median_ns']:.0f} vs {b64t['median_ns']:.0f} ns, "
        f"{b32t['median_ns'] / b64t['median_ns']:.2f}×) — {verdict(f32t['median_ns'], c64)}; the tick produces no "
        "subnormal number (numerics.md §3), no FTZ/DAZ mode is set.",
        f"- Ratios: Python reference / C double = {py['median_ns'] / c64:,.0f}×; one gmr-package query / one "
        f"whole C double tick = {gq['predict_ns'] / c64:,.0f}×; C float / C double time = "
        f"{f32t['median_ns'] / c64:.2f}, instructions {f32i['whole'] / f64i['whole']:.2f}.",
        f"- Cross-checks: the gmr package's conditional mean agrees with dsmod's GMR to "
        f"{gq['max_rel_diff_mean']:.1e} (relative, {gq['calls']} τ); after the same closed-loop movement "
        f"the C double driver's last command differs from the Python reference's by "
        f"{r['c_vs_python_max_abs']:.1e} rad, and the goal g2 = [x; IK(x)] that each computed at reset by "
        f"{r['c_vs_python_g2']:.1e}"
        + (" (a difference of the goal IK, dsm_ik against dsmod.core.controller.ik, carries into the command)."
           if r["c_vs_python_g2"] > 1e-9 else "."),
    ]
    return out


