"""dsmod benchmarks: one run, every comparison side by side, written to RESULTS.md.

Run it with ``bash bench/run.sh`` (which unsets OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE for this command only and
calls ``python bench/bench.py``). Sections:

- ``tick``: the controller tick of a Hoap2 5-DOF model with K = 8 trained from data/demos/hoap2_reach: the C
  runtime (double and float, libdsm.a of the host presets, bench/tick_bench.c linked against it) in median ns
  per tick and callgrind instructions per tick, beside the same figures of the baseline (bench/baseline.py:
  the repository at BASELINE_REV, built by its own presets, its blobs from its own dsmod); the Python
  reference tick (dsmod.Controller.step); one GMR query of the ``gmr`` package on the same mixture; the ratios;
  and the same closed loop with 4 obstacles (bench_obstacles: the bucket's body and handle bar on the task
  goal, two spheres beside the hand's path), callgrind instructions per tick of the tick with the avoidance
  stage (docs/numerics.md §8), how often it modulated, the smallest clearance.
- ``scaling``: callgrind instructions per tick against K = 2, 4, 8, 16 and n = 5, 9, 16 joints (synthetic
  models; a 16-joint chain robot written to a temporary description file), now and at the baseline, with a
  linear fit in K.
- ``m4``: the Cortex-M4F build (cmake preset cortex-m4, built into build/bench/cortex-m4): flash and static
  RAM of the board image, text of the runtime's objects, worst tick stack from -fstack-usage and the call
  graph, and the instructions of one dsm_controller_step counted under QEMU by single-stepping it through
  QEMU's gdb stub (bench/m4count.py, a minimal gdb remote-protocol client); the baseline's image beside it.
- ``training``: dsmod's MAP-EM against scikit-learn's GaussianMixture, the gmr package's EM and the
  baseline's dsmod EM on the same rows, same K, same initialisation, equivalent tolerance: wall time (runs
  interleaved), final mean log-likelihood, peak memory (tracemalloc); and the scaling from 1 k to 100 k rows.
- ``lcm``: the LCM loop (hoap2_sim --realtime + dsm_node) at 500 Hz for 30 s in a private network namespace
  (bench/lcm_loop.py), idle, beside a CPU-bound process, and with ``dsm_node --realtime``: deadline misses,
  tick jitter, command latency.
- ``workers``: loop runs per second, every run in fresh processes vs through the persistent workers of
  dsmod.loop.workers (the experiment's rows, kinematic and MuJoCo), and the lockstep tick rate through LCM
  of one worker, with each process's CPU time per tick (bench/loop_rate.py).

``--smoke`` runs everything tiny (for tests/test_bench_smoke.py); ``--only a,b`` runs some sections.
No number here is asserted against a target by a test: targets are only reported (met / missed).

The sections live in files by concern: bench_tools.py (paths, targets, the machine, the C drivers, callgrind,
the models), bench_tick.py, bench_scaling.py, bench_training.py; this file has the small sections (m4, lcm,
soak, workers), the report and ``main``, and re-exports every name of the others (``bench.tick_count`` ...).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench_scaling import render_scaling, section_scaling
from bench_tick import BUCKET as BUCKET
from bench_tick import _x86_reason as _x86_reason
from bench_tick import bench_obstacles as bench_obstacles
from bench_tick import gmr_queries as gmr_queries
from bench_tick import python_tick as python_tick
from bench_tick import render_tick, section_tick
from bench_tools import (
    BENCH,
    BUILD,
    PY,
    SECTIONS,
    TARGET_IMAGE_FLASH,
    TARGET_JITTER_P99_US,
    TARGET_M4_INSTR,
    TARGET_RUNTIME_TEXT,
    TARGET_STATIC_RAM,
    TARGET_TICK_STACK,
    _baseline_label,
    log,
    machine,
    trained_model,
    verdict,
)
from bench_tools import C_FLAGS as C_FLAGS
from bench_tools import DEMOS as DEMOS
from bench_tools import FIRMWARE as FIRMWARE
from bench_tools import TARGET_INSTR_F64 as TARGET_INSTR_F64
from bench_tools import TARGET_INSTR_OBSTACLES_F64 as TARGET_INSTR_OBSTACLES_F64
from bench_tools import TARGET_TRAIN_RATIO as TARGET_TRAIN_RATIO
from bench_tools import TICK_PARTS as TICK_PARTS
from bench_tools import V3_ARCH as V3_ARCH
from bench_tools import _callgrind_self as _callgrind_self
from bench_tools import _callgrind_total as _callgrind_total
from bench_tools import _has_avx2 as _has_avx2
from bench_tools import _json_line as _json_line
from bench_tools import baseline_tick_bench as baseline_tick_bench
from bench_tools import build_runtime as build_runtime
from bench_tools import build_tick_bench as build_tick_bench
from bench_tools import callgrind_per_tick as callgrind_per_tick
from bench_tools import chain_robot_file as chain_robot_file
from bench_tools import dsmod_cli as dsmod_cli
from bench_tools import synthetic_model as synthetic_model
from bench_tools import tick_breakdown as tick_breakdown
from bench_tools import tick_count as tick_count
from bench_tools import tick_time as tick_time
from bench_training import _interleaved as _interleaved
from bench_training import _peak_bytes as _peak_bytes
from bench_training import _slice_init as _slice_init
from bench_training import _timed as _timed
from bench_training import _training as _training
from bench_training import mean_loglik as mean_loglik
from bench_training import render_training, section_training
from dsmod.core.paths import REPO


# ---- section: m4 -----------------------------------------------------------------------------------------
def section_m4(work: Path, smoke: bool) -> dict[str, Any]:
    import baseline
    import m4count  # bench/m4count.py

    res = m4count.measure(REPO, BUILD / "cortex-m4", work, smoke=smoke, log=log)
    bsrc = baseline.source(BUILD)
    try:
        res["baseline"] = m4count.measure(bsrc, BUILD / f"cortex-m4-baseline-{baseline.short()}", work, smoke=smoke,
                                          log=log, env=baseline.env(bsrc), python=PY)
    except RuntimeError as exc:  # the current figures stand without it
        res["baseline_error"] = str(exc)
    res["baseline_rev"] = baseline.BASELINE_REV
    return res


def render_m4(r: dict[str, Any]) -> list[str]:
    import m4count

    out = m4count.render(r, {
        "runtime_text": TARGET_RUNTIME_TEXT, "image_flash": TARGET_IMAGE_FLASH, "static_ram": TARGET_STATIC_RAM,
        "tick_stack": TARGET_TICK_STACK, "instr": TARGET_M4_INSTR}, verdict, r.get("baseline"),
        f"baseline {_baseline_label(r['baseline_rev'])}")
    if "baseline_error" in r:
        out.append(f"Baseline image not measured: {r['baseline_error']}")
    if r["runtime_text"] > TARGET_RUNTIME_TEXT:
        objs = r["runtime_objects"]
        base = r.get("baseline", {}).get("runtime_objects", {})
        grown = ", ".join(f"{k.split('.')[0]} {objs[k] - base.get(k, 0):+,} B" for k in objs
                          if objs[k] - base.get(k, 0) > 200)
        out.append(f"The runtime's code misses its {TARGET_RUNTIME_TEXT // 1024} KiB: the compiled-in copies for "
                   "the shipped shape (unrolled GMR sums, straight-line FK, Eq. 21 for m = 3, n = 5, the "
                   f"controller's tick) and the own "
                   f"exp / sincos trade code for instructions ({grown}); the whole image stays within its "
                   f"{TARGET_IMAGE_FLASH // 1024} KiB (libm's expf is gone from it; sinf / cosf remain for angles "
                   "beyond the own reduction's ±4096 rad).")
    return out


# ---- section: lcm ----------------------------------------------------------------------------------------
def section_lcm(work: Path, smoke: bool) -> dict[str, Any]:
    import lcm_loop  # bench/lcm_loop.py

    _, blobs = trained_model(work, 8)
    dur = 2.0 if smoke else 30.0
    runs = {}
    for name, hog, rt in (("idle", False, False), ("hog", True, False), ("realtime", False, True)):
        runs[name] = lcm_loop.measure(blobs["f64"], duration_s=dur, period_ms=2.0, log=log, hog=hog, realtime=rt)
    return runs


def render_lcm(r: dict[str, Any]) -> list[str]:
    import lcm_loop

    return lcm_loop.render(r, TARGET_JITTER_P99_US, verdict)


# ---- section: soak ----------------------------------------------------------------------------------------
def section_soak(work: Path, smoke: bool) -> dict[str, Any]:
    from dsmod.loop.soak import run_soak

    _, blobs = trained_model(work, 8)
    return run_soak(5.0 if smoke else 300.0, 500.0, hog=True, blob=blobs["f64"], progress=log)


def render_soak(r: dict[str, Any]) -> list[str]:
    from dsmod.loop.soak import soak_markdown

    return ["The same loop for 5 minutes with a CPU-bound process beside it and the goal alternating between two "
            "handles every 2 s (`dsmod.loop.soak`, as `scripts/soak.sh`); the load test (tests/test_load.py) asserts "
            "only safety.", "", *soak_markdown(r).split("\n", 2)[2].splitlines()]


# ---- section: workers -------------------------------------------------------------------------------------
def section_workers(work: Path, smoke: bool) -> dict[str, Any]:
    import loop_rate  # bench/loop_rate.py

    result: dict[str, Any] = loop_rate.measure(work / "loop_rate", smoke, say=log)
    return result


def render_workers(r: dict[str, Any]) -> list[str]:
    import loop_rate

    lines: list[str] = loop_rate.render(r)
    return lines


# ---- report ----------------------------------------------------------------------------------------------
def render_machine(mi: dict[str, Any]) -> list[str]:
    load = ", ".join(f"{v:.2f}" for v in mi["load"])
    out = [
        f"- CPU: {mi['cpu']} ({mi['mhz']:.0f} MHz reported), {mi['cores']} cores, virtual machine: "
        f"{mi['hypervisor']}; Linux {mi['kernel']}; load average at start {load}",
        f"- Compilers: {mi['gcc']}; {mi['arm-none-eabi-gcc']}",
        f"- Tools: {mi['valgrind']}; {mi['qemu']}",
        f"- Python {mi['python']}, numpy {mi['numpy']}, scipy {mi['scipy']}, scikit-learn {mi['sklearn']}, "
        f"gmr {mi['gmr']}; BLAS: {'; '.join(mi['blas']) or 'unknown'}; OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE "
        f"in the benchmark's environment: {mi['openblas_env'] or 'unset'}",
    ]
    return out


RENDER = {"tick": ("Controller tick (Hoap2 5-DOF, K = 8)", render_tick),
          "scaling": ("Scaling of the C tick", render_scaling),
          "m4": ("Cortex-M4F image", render_m4),
          "training": ("Training (EM)", render_training),
          "lcm": ("LCM loop in real time (500 Hz, 30 s per scenario)", render_lcm),
          "soak": ("LCM loop under load (500 Hz, 5 minutes, CPU hog)", render_soak),
          "workers": ("Loop runs per second: fresh processes vs persistent workers", render_workers)}
RUNNERS: dict[str, Callable[[Path, bool], dict[str, Any]]] = {
    "tick": section_tick, "scaling": section_scaling, "m4": section_m4, "training": section_training,
    "lcm": section_lcm, "soak": section_soak, "workers": section_workers}


@dataclass
class Outcome:
    name: str
    data: dict[str, Any] | None
    error: str | None
    seconds: float


KEPT_NOTE = "*Kept from the previous report (run at {run}): not measured in this run.*"


def previous_sections(path: Path) -> tuple[str, dict[str, list[str]]]:
    """The run time and the sections (title → body lines) of an existing report; sections it had kept from an
    earlier report keep their note."""
    if not path.exists():
        return "?", {}
    run, title, sections = "?", None, {}
    for line in path.read_text().splitlines():
        m = re.match(r"Run at (.+?), \d+ s in total", line)
        if m and title is None:
            run = m.group(1)
        if line.startswith("## "):
            title = line[3:]
            sections[title] = []
        elif title is not None:
            sections[title].append(line)
    for body in sections.values():
        while body and not body[0].strip():
            body.pop(0)
        while body and not body[-1].strip():
            body.pop()
    return run, sections


def write_report(path: Path, mi: dict[str, Any], outcomes: list[Outcome], smoke: bool, wall: float,
                 merge: bool = False) -> None:
    """The report of this run; with ``merge``, the sections not run are kept from the existing report at
    ``path`` (marked as such, in the order of SECTIONS)."""
    prev_run, prev = previous_sections(path) if merge else ("?", {})
    ran = {o.name: o for o in outcomes}
    kept = [n for n in SECTIONS if n not in ran and RENDER[n][0] in prev]
    lines = ["# dsmod benchmark results", "",
             "Written by `bash bench/run.sh` (bench/bench.py) — do not edit by hand; every number below comes "
             "from that one run" + (" (**smoke mode: tiny sizes, not representative**)" if smoke else "")
             + (f", except the sections marked as kept from the previous report ({', '.join(kept)})" if kept else "")
             + ".",
             f"Run at {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {wall:.0f} s in total.", "",
             "## Machine", ""]
    lines += render_machine(mi)
    for name in SECTIONS:
        title, render = RENDER[name]
        if name in kept:
            body = prev[title]
            note = [] if body and body[0].startswith("*Kept from") else [KEPT_NOTE.format(run=prev_run), ""]
            lines += ["", f"## {title}", "", *note, *body]
            continue
        o = ran.get(name)
        if o is None:
            continue
        lines += ["", f"## {title}", ""]
        if o.data is None:
            lines.append(f"**Not measured**: {o.error}")
            continue
        try:
            lines += render(o.data)
        except Exception as exc:  # noqa: BLE001 - a render bug must not lose the other sections
            lines.append(f"**Not rendered** ({type(exc).__name__}: {exc}); raw: `{json.dumps(o.data)[:2000]}`")
        lines.append(f"\n({o.seconds:.0f} s)")
    path.write_text("\n".join(lines) + "\n")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="dsmod benchmarks → bench/RESULTS.md")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes: prove that every driver works")
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections of {SECTIONS}")
    ap.add_argument("-o", "--output", default=None, help="report file (default bench/RESULTS.md; smoke: none)")
    ap.add_argument("--json", default=None, help="also write the raw numbers as JSON")
    ap.add_argument("--merge", action="store_true",
                    help="keep the sections not run (--only) from the existing report, marked as kept")
    args = ap.parse_args(argv)
    names = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = [s for s in names if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {bad}; choose from {SECTIONS}")
    sys.path.insert(0, str(BENCH))
    t0 = time.monotonic()
    mi = machine()
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="dsmod-bench-") as tmp:
        for name in names:
            s0 = time.monotonic()
            log(f"== {name}")
            try:
                data, err = RUNNERS[name](Path(tmp), args.smoke), None
            except Exception as exc:  # noqa: BLE001 - a section that cannot run is reported as such
                data, err = None, f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                log(f"{name}: not measured: {err}")
            outcomes.append(Outcome(name, data, err, time.monotonic() - s0))
    wall = time.monotonic() - t0
    out = Path(args.output) if args.output else (None if args.smoke else BENCH / "RESULTS.md")
    if out is not None:
        write_report(out, mi, outcomes, args.smoke, wall, merge=args.merge)
        log(f"wrote {out} ({wall:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": mi, "sections": {
            o.name: {"data": o.data, "error": o.error, "seconds": o.seconds} for o in outcomes}}, indent=1,
            default=float))
    return 0 if all(o.data is not None for o in outcomes) else 1


if __name__ == "__main__":
    raise SystemExit(main())

