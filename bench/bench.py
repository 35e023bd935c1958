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
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from dsmod.core.paths import REPO

BENCH = Path(__file__).resolve().parent
BUILD = REPO / "build" / "bench"
FIRMWARE = REPO / "firmware"
DEMOS = REPO / "data" / "demos" / "hoap2_reach"
PY = Path(sys.executable)
C_FLAGS = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
           "-Wvla", "-Wpedantic"]
SECTIONS = ("tick", "scaling", "m4", "training", "lcm", "soak", "workers")

# targets (reported, never asserted)
TARGET_INSTR_F64 = 2500
TARGET_INSTR_OBSTACLES_F64 = 3500  # the tick with the 4 obstacles of bench_obstacles
TARGET_RUNTIME_TEXT = 12 * 1024
TARGET_IMAGE_FLASH = 32 * 1024
TARGET_STATIC_RAM = 12 * 1024  # the controller carries the obstacle list, control points and the stage's buffers
TARGET_TICK_STACK = 1024
TARGET_M4_INSTR = 3000
TARGET_TRAIN_RATIO = 0.8  # dsmod wall time / scikit-learn's
TARGET_JITTER_P99_US = 200.0


def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def run(argv: Sequence[str | os.PathLike[str]], timeout: float = 600, env: dict[str, str] | None = None,
        cwd: Path | None = None) -> str:
    """Run a command, return stdout; a failure raises RuntimeError with the command's last stderr line."""
    r = subprocess.run([str(a) for a in argv], capture_output=True, text=True, timeout=timeout, env=env,
                       cwd=cwd, check=False)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or r.stdout.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"{Path(str(argv[0])).name} exited with {r.returncode}: {tail}")
    return r.stdout


def verdict(value: float, target: float, lower_is_better: bool = True) -> str:
    ok = value <= target if lower_is_better else value >= target
    return "met" if ok else "**missed**"


# ---- machine ---------------------------------------------------------------------------------------------
def machine() -> dict[str, Any]:
    cpu = "unknown"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    mhz = None
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("cpu MHz"):
                mhz = float(line.split(":", 1)[1])
                break

    def version(argv: list[str]) -> str:
        try:
            out = subprocess.run(argv, capture_output=True, text=True, timeout=30, check=False)
            return (out.stdout or out.stderr).strip().splitlines()[0]
        except (OSError, IndexError, subprocess.TimeoutExpired):
            return "not found"

    info: dict[str, Any] = {
        "cpu": cpu, "mhz": mhz, "cores": os.cpu_count(), "kernel": platform.release(),
        "hypervisor": "yes" if "hypervisor" in Path("/proc/cpuinfo").read_text() else "no",
        "gcc": version(["gcc", "--version"]),
        "arm-none-eabi-gcc": version(["arm-none-eabi-gcc", "--version"]),
        "valgrind": version(["valgrind", "--version"]),
        "qemu": version(["qemu-system-arm", "--version"]),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load": os.getloadavg(),
        "openblas_env": {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if k in os.environ},
    }
    for mod in ("scipy", "sklearn", "gmr"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing peer is reported, not fatal
            info[mod] = "not installed"
    try:
        from threadpoolctl import threadpool_info

        info["blas"] = [f"{p.get('internal_api')} {p.get('version')} {p.get('architecture')} "
                        f"({p.get('num_threads')} threads)" for p in threadpool_info()
                        if p.get("user_api") == "blas"]
    except Exception:  # noqa: BLE001
        info["blas"] = []
    return info


# ---- C drivers -------------------------------------------------------------------------------------------
def build_runtime(src_root: Path, real: str, bdir: Path, cmake_args: Sequence[str] = ()) -> tuple[Path, Path]:
    """libdsm.a of ``src_root`` (this repository or the baseline's tree) by its own host preset (f64: host,
    f32: host-float, without the LCM pieces) into ``bdir``; returns (library, include directory)."""
    if real not in ("f64", "f32"):
        raise ValueError(f"real must be f64 or f32, got {real!r}")
    preset = "host" if real == "f64" else "host-float"
    run(["cmake", "--preset", preset, "-B", bdir, "-DDSM_BUILD_SIM=OFF", f"-DDSM_PYTHON={PY}", *cmake_args],
        cwd=src_root)
    run(["cmake", "--build", bdir, "--target", "dsm"], timeout=900)
    return bdir / "firmware" / "libdsm.a", src_root / "firmware" / "include"


def build_tick_bench(real: str, out_dir: Path = BUILD, src_root: Path = REPO, tag: str = "current",
                     cmake_args: Sequence[str] = ()) -> Path:
    """bench/tick_bench.c (-O2) linked against the libdsm.a of ``src_root``'s host preset in that precision
    (built into ``out_dir``/TAG-REAL)."""
    bdir = out_dir / f"{tag}-{real}"
    lib, inc = build_runtime(src_root, real, bdir, cmake_args)
    exe = bdir / "tick_bench"
    defs = ["-DDSM_REAL_FLOAT=1"] if real == "f32" else []
    run(["gcc", *C_FLAGS, *defs, f"-I{inc}", BENCH / "tick_bench.c", lib, "-lm", "-o", exe])
    return exe


V3_ARCH = "-march=x86-64-v3"


def _has_avx2() -> bool:
    """This CPU runs x86-64-v3 code (AVX2, FMA, BMI2)."""
    try:
        flags = next(ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags"))
    except (OSError, StopIteration):
        return False
    return all(f in flags.split() for f in ("avx2", "fma", "bmi2", "movbe"))


def baseline_tick_bench(real: str) -> Path:
    import baseline  # bench/baseline.py

    return build_tick_bench(real, BUILD, baseline.source(BUILD), f"baseline-{baseline.short()}")


def _baseline_label(rev: str) -> str:
    """The baseline's name in the tables (bench/baseline.py: its date, not its revision)."""
    import baseline  # bench/baseline.py

    return baseline.label(rev)


def _json_line(out: str) -> dict[str, Any]:
    return json.loads(out.strip().splitlines()[-1])


def tick_time(exe: Path, blob: Path, reps: int) -> dict[str, Any]:
    return _json_line(run([exe, blob, "time", str(reps)]))


def tick_count(exe: Path, blob: Path, reps: int, ticks: int | None = None,
               obstacles: Sequence[str] = ()) -> dict[str, Any]:
    argv = [exe, blob, "count", str(reps)] + ([] if ticks is None else [str(ticks)]) + list(obstacles)
    return _json_line(run(argv))


def _callgrind_total(argv: Sequence[str | os.PathLike[str]], toggle: str | None = None) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        if toggle:
            cmd.append(f"--toggle-collect={toggle}")
        run([*cmd, *argv])
        m = re.search(r"^summary:\s*(\d+)", out.read_text(), re.M)
        if not m:
            raise RuntimeError("callgrind wrote no summary line")
        return int(m.group(1))


def _callgrind_self(argv: Sequence[str | os.PathLike[str]]) -> dict[str, int]:
    """Exclusive instructions per function (callgrind_annotate --inclusive=no)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *argv])
        text = run(["callgrind_annotate", "--inclusive=no", "--threshold=100", str(out)])
    costs: dict[str, int] = {}
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?\S*?:([A-Za-z_][\w.]*)", line)
        if m:
            name = m.group(2).split(".")[0]  # dsm_fk_jacobian.part.0 → dsm_fk_jacobian
            costs[name] = costs.get(name, 0) + int(m.group(1).replace(",", ""))
    return costs


# the tick's stages, by the functions that carry their own instructions
TICK_PARTS = {"GMR (dsm_gmr)": ("dsm_gmr",), "weights (dsm_gmr_weights)": ("dsm_gmr_weights", "dsm_gmr_weights_fixed"),
              "FK + Jacobian (dsm_fk_jacobian)": ("dsm_fk_jacobian",),
              "Eq. 21 (dsm_eq21_solve, Cholesky)": ("dsm_eq21_solve", "dsm_eq21_fixed", "dsm_chol_factor_packed",
                                                    "dsm_chol_solve_packed"),
              "dsm_controller_step's own code": ("dsm_controller_step", "tick_fixed", "tick_general", "dsm_gamma"),
              "commit_states": ("commit_states",)}


def tick_breakdown(exe: Path, blob: Path, reps: int = 1) -> dict[str, float]:
    """Instructions per tick of each stage (TICK_PARTS; libm where called, e.g. by the baseline, under
    'libm'): exclusive costs of a run minus those of the same run with 0 ticks, per tick."""
    per = int(tick_count(exe, blob, 1)["ticks_per_movement"])
    full = _callgrind_self([exe, blob, "count", str(reps)])
    none = _callgrind_self([exe, blob, "count", str(reps), "0"])
    diff = {k: full.get(k, 0) - none.get(k, 0) for k in set(full) | set(none)}
    ticks = reps * per
    out: dict[str, float] = {}
    used: set[str] = set()
    for label, fns in TICK_PARTS.items():
        out[label] = sum(diff.get(f, 0) for f in fns) / ticks
        used.update(fns)
    libm = [k for k in diff if k.startswith(("__sin", "__cos", "__ieee754", "__kernel", "sin", "cos", "exp",
                                             "__exp", "__sincos")) and k not in used]
    out["libm (sin, cos, exp)"] = sum(diff[k] for k in libm) / ticks
    out["the rest (driver loop, copies)"] = (sum(diff.values()) - sum(diff.get(f, 0) for f in used)
                                             - sum(diff[k] for k in libm)) / ticks
    return out


def callgrind_per_tick(exe: Path, blob: Path, reps: int = 2, obstacles: Sequence[str] = ()) -> dict[str, Any]:
    """Instructions per tick: (a) the whole loop iteration, from the difference of two runs (REPS movements
    of T+1 ticks, and the same with 0 ticks: start-up, load, reset and goal IK cancel) / ΔN; (b) inside
    dsm_controller_step only (callgrind --toggle-collect, callees included). ``obstacles`` (the --obstacle
    grammar) are set once after init in both runs."""
    info = tick_count(exe, blob, 1)
    per = int(info["ticks_per_movement"])
    obs = list(obstacles)
    full = _callgrind_total([exe, blob, "count", str(reps), str(per), *obs])
    none = _callgrind_total([exe, blob, "count", str(reps), "0", *obs])
    step = _callgrind_total([exe, blob, "count", str(reps), str(per), *obs], toggle="dsm_controller_step")
    ticks = reps * per
    return {"whole": (full - none) / ticks, "step": step / ticks, "ticks": ticks, "reps": reps, "K": info["K"],
            "n": info["n"], "m": info["m"]}


# ---- models ----------------------------------------------------------------------------------------------
def dsmod_cli(*args: str | os.PathLike[str]) -> str:
    return run([PY, "-m", "dsmod.cli", *map(str, args)])


def trained_model(work: Path, k: int = 8) -> tuple[Path, dict[str, Path]]:
    """Train K components from data/demos/hoap2_reach and export f64/f32 blobs with ``dsmod export``."""
    model = work / f"hoap2_K{k}.npz"
    dsmod_cli("train", DEMOS, "-K", str(k), "--robot", "hoap2", "-o", model, "-q")
    blobs = {}
    for real in ("f64", "f32"):
        blobs[real] = work / f"hoap2_K{k}_{real}.bin"
        dsmod_cli("export", model, "-o", blobs[real], "--real", real)
    return model, blobs


def chain_robot_file(path: Path, n: int = 16) -> Path:
    """An n-joint serial chain (axes y, z, x in turn, 5 cm links, one end-effector)."""
    axes = ([0, 1, 0], [0, 0, 1], [1, 0, 0])
    joints = [{"name": f"j{i}", "parent": i - 1, "translation": [0.05 if i else 0.0, 0.0, 0.0],
               "axis": axes[i % 3], "lower": -2.0, "upper": 2.0, "vmax": 5.0} for i in range(n)]
    rest = [0.3 * (-1) ** i for i in range(n)]
    doc = {"format": "dsmod-robot-1", "source": "bench: synthetic chain",
           "robots": {f"chain{n}": {"description": f"{n}-joint chain (benchmark)", "joints": joints,
                                    "effectors": [{"name": "tip", "joint": n - 1, "tip": [0.05, 0, 0]}],
                                    "rest": rest}}}
    path.write_text(json.dumps(doc, indent=1))
    return path


def synthetic_model(robot: Any, k: int, T: int = 230, seed: int = 0) -> Any:
    """A well-formed random model on [t, ẋ, θ̇] (dsmod.core.model.random_model): K components spread over t,
    start and end postures near the rest posture (the tick's cost depends only on K, n, m)."""
    from dsmod.core.model import random_model

    return random_model(np.random.default_rng(seed), robot, K=k, T=T, spread=(0.1, 0.3))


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


# ---- section: training -----------------------------------------------------------------------------------
def _slice_init(x: np.ndarray, k: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dsmod's default initialisation (numerics.md §2): K equal time slices of column 0, the last closed;
    priors equal, μ and (scatter + Ψ)/N_k of each slice."""
    t = x[:, 0]
    T = t.max()
    lab = np.minimum((t * k / T).astype(int), k - 1)
    means = np.stack([x[lab == i].mean(axis=0) for i in range(k)])
    covs = np.stack([((x[lab == i] - means[i]).T @ (x[lab == i] - means[i]) + np.diag(psi)) / np.sum(lab == i)
                     for i in range(k)])
    return np.full(k, 1.0 / k), means, covs


def mean_loglik(x: np.ndarray, priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> float:
    """Bare mean log-likelihood of a full-covariance GMM, by Cholesky (one evaluator for every fit; the
    covariances are far from isotropic, so no eigenvalue-relative singularity test)."""
    from scipy.linalg import cholesky, solve_triangular
    from scipy.special import logsumexp

    dim = x.shape[1]
    cols = []
    for p, mu, c in zip(priors, means, covs, strict=True):
        low = cholesky(c, lower=True)
        z = solve_triangular(low, (x - mu).T, lower=True)
        logdet = 2.0 * np.sum(np.log(np.diag(low)))
        cols.append(np.log(p) - 0.5 * (dim * np.log(2 * np.pi) + logdet + np.sum(z * z, axis=0)))
    return float(np.mean(logsumexp(np.stack(cols, axis=1), axis=1)))


def _timed(fn: Callable[[], Any], runs: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def section_training(work: Path, smoke: bool) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    # one BLAS thread for all: on a 2-core machine shared with other work, threaded BLAS mostly measures
    # contention
    with threadpool_limits(limits=1):
        return _training(smoke)


def _peak_bytes(fn: Callable[[], Any]) -> int:
    """Peak of the memory allocated during ``fn()`` (tracemalloc: numpy's buffers included)."""
    import tracemalloc

    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        fn()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def _interleaved(fns: dict[str, Callable[[], Any]], runs: int) -> tuple[dict[str, list[float]], dict[str, list[float]],
                                                                        dict[str, Any]]:
    """Run every function ``runs`` times, round by round (so that a slow phase of a shared machine hits all
    alike); wall and CPU seconds of each run, and the last result of each."""
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    last: dict[str, Any] = {}
    for _ in range(runs):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            last[name] = fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    return wall, cpu, last


def _training(smoke: bool) -> dict[str, Any]:
    import warnings

    import baseline
    import gmr as gmr_pkg
    from dsmod import load_demos
    from dsmod.core.gmm import fit_gmm, prior_psi
    from dsmod.core.train import training_data
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    old = baseline.gmm_module(baseline.source(BUILD))
    k = 8
    tol = 1e-8
    max_iter = 500
    runs = 1 if smoke else 7
    demos = load_demos(DEMOS)
    rows = training_data(demos, robot="hoap2").rows
    if smoke:
        rows = rows[::4]
    n, dim = rows.shape
    res: dict[str, Any] = {"N": n, "D": dim, "K": k, "tol": tol, "runs": runs, "baseline_rev": baseline.BASELINE_REV}

    # sklearn and gmr fit the standardised rows (their covariance floor is absolute, the columns differ by
    # ~10 orders of magnitude); their models are mapped back to the raw units and scored like dsmod's.
    mu, sd = rows.mean(axis=0), rows.std(axis=0)
    z = (rows - mu) / sd
    psi = prior_psi(rows)
    w0, m0, c0 = _slice_init(rows, k, psi)
    m0z = (m0 - mu) / sd
    c0z = c0 / np.outer(sd, sd)

    def back(priors: np.ndarray, means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, ...]:
        return priors, means * sd + mu, covs * np.outer(sd, sd)[None]

    # dsmod stops at |ΔL| ≤ tol·|L| (L summed over rows); sklearn at |Δ mean lower bound| < tol_sk: equal when
    # tol_sk = tol·|L/N| (evaluated at dsmod's optimum, in the standardised units sklearn sees)
    ref = fit_gmm(rows, k, tol=tol, max_iter=max_iter)
    tol_sk = tol * abs(mean_loglik(rows, ref.priors, ref.means, ref.covs) + float(np.sum(np.log(sd))))
    res["tol_sklearn"] = tol_sk
    r_diff = 1e-6

    def sk(data: np.ndarray = z, iters: int = max_iter, t: float = tol_sk,
           init: tuple[np.ndarray, np.ndarray, np.ndarray] = (w0, m0z, c0z)) -> Any:
        g = GaussianMixture(n_components=k, covariance_type="full", tol=t, max_iter=iters, reg_covar=1e-6,
                            random_state=0, weights_init=init[0], means_init=init[1],
                            precisions_init=np.linalg.inv(init[2]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return g.fit(data)

    def gm() -> Any:
        g2 = gmr_pkg.GMM(n_components=k, priors=w0.copy(), means=m0z.copy(), covariances=c0z.copy(),
                         random_state=0)
        return g2.from_samples(z, R_diff=r_diff, n_iter=max_iter)

    fns = {"dsmod": lambda: fit_gmm(rows, k, tol=tol, max_iter=max_iter), "sklearn": sk,
           "baseline": lambda: old.fit_gmm(rows, k, tol=tol, max_iter=max_iter), "gmr": gm}
    log(f"training: {runs} interleaved rounds of dsmod, scikit-learn, the baseline's dsmod, gmr")
    wall, cpu, last = _interleaved(fns, runs)
    log("training: peak memory (tracemalloc)")
    peak = {name: _peak_bytes(fn) for name, fn in fns.items() if name != "gmr"}
    fit, g, bfit, g2 = last["dsmod"], last["sklearn"], last["baseline"], last["gmr"]
    for name, f in (("dsmod", fit), ("baseline", bfit)):
        res[name] = {"mean_ll": mean_loglik(rows, f.priors, f.means, f.covs), "iters": f.n_iter,
                     "converged": bool(f.converged)}
    res["sklearn"] = {"mean_ll": mean_loglik(rows, *back(g.weights_, g.means_, g.covariances_)),
                      "iters": int(g.n_iter_), "converged": bool(g.converged_), "reg_covar": 1e-6}
    try:
        ll_g = mean_loglik(rows, *back(g2.priors, g2.means, g2.covariances))
    except (ValueError, np.linalg.LinAlgError) as exc:
        ll_g = float("nan")
        res["gmr_error"] = str(exc).splitlines()[0]
    res["gmr"] = {"mean_ll": ll_g, "iters": None, "R_diff": r_diff}
    for name in fns:
        res[name].update(time_s=statistics.median(wall[name]), cpu_s=statistics.median(cpu[name]),
                         times_s=wall[name], peak_bytes=peak.get(name))

    # scaling: the same demonstrations resampled finer (N = 6 (T + 1) rows), a fixed number of iterations
    n_steps = (165, 499) if smoke else (165, 499, 1665, 4999, 16665)
    iters = 5 if smoke else 20
    log(f"training: scaling, N = {', '.join(str(6 * (t + 1)) for t in n_steps)} rows, {iters} iterations each")
    scale = []
    for t_steps in n_steps:
        x = training_data(demos, n_steps=t_steps, robot="hoap2").rows
        xm, xs = x.mean(axis=0), x.std(axis=0)
        xz = (x - xm) / xs
        wi, mi, ci = _slice_init(x, k, prior_psi(x))
        ini = (wi, (mi - xm) / xs, ci / np.outer(xs, xs))
        row: dict[str, Any] = {"N": int(x.shape[0])}
        w, c, out = _interleaved({"dsmod": lambda x=x: fit_gmm(x, k, tol=0.0, max_iter=iters),
                                  "sklearn": lambda xz=xz, ini=ini: sk(xz, iters, 0.0, ini)}, 1 if smoke else 3)
        row["dsmod_iter_ms"] = 1e3 * statistics.median(c["dsmod"]) / (out["dsmod"].n_iter + 1)
        row["sklearn_iter_ms"] = 1e3 * statistics.median(c["sklearn"]) / out["sklearn"].n_iter_
        row["dsmod_iter_wall_ms"] = 1e3 * statistics.median(w["dsmod"]) / (out["dsmod"].n_iter + 1)
        row["dsmod_peak"] = _peak_bytes(lambda x=x: fit_gmm(x, k, tol=0.0, max_iter=2))
        row["sklearn_peak"] = _peak_bytes(lambda xz=xz, ini=ini: sk(xz, 2, 0.0, ini))
        scale.append(row)
    ns = np.array([r["N"] for r in scale], dtype=float)
    ts = np.array([r["dsmod_iter_ms"] for r in scale])
    slope, icpt = np.polyfit(ns, ts, 1)
    pred = slope * ns + icpt
    r2 = 1.0 - float(np.sum((ts - pred) ** 2)) / float(np.sum((ts - ts.mean()) ** 2))
    res["scaling"] = {"rows": scale, "iters": iters, "slope_us_per_row": 1e3 * float(slope),
                      "intercept_ms": float(icpt), "r2": r2}
    res["load"] = os.getloadavg()
    return res


def render_training(r: dict[str, Any]) -> list[str]:
    d, s, g, b = r["dsmod"], r["sklearn"], r["gmr"], r["baseline"]
    bl = _baseline_label(r["baseline_rev"])
    n = r["N"]

    def mem(x: dict[str, Any]) -> str:
        return "–" if x.get("peak_bytes") is None else f"{x['peak_bytes'] / n:,.0f}"

    out = [
        f"Rows of data/demos/hoap2_reach via dsmod.core.train.training_data (N = {n}, D = {r['D']}: t and 8 "
        f"velocities), K = {r['K']}, at most 500 iterations, the same initialisation for all (dsmod's "
        f"default: {r['K']} equal time slices). Wall and CPU time = medians of {r['runs']} fits each, the "
        "implementations interleaved round by round; log-likelihood = the bare mean log-likelihood per row of the "
        "final mixture on the raw rows, by one evaluator (scipy); peak memory = tracemalloc's peak during one "
        "fit, per row. BLAS limited to one thread for all (threadpoolctl).",
        "",
        "| implementation | wall time [ms] | CPU time [ms] | wall × dsmod | mean log-likelihood per row | "
        "iterations | peak memory [B / row] | stopping rule |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
        f"| dsmod.core.gmm.fit_gmm (MAP-EM, log-domain) | {d['time_s'] * 1e3:,.1f} | {d['cpu_s'] * 1e3:,.1f} | 1.00 | "
        f"{d['mean_ll']:.4f} | {d['iters']} | {mem(d)} | \\|ΔL\\| ≤ {r['tol']:g}·\\|L\\|"
        f"{'' if d['converged'] else ' (not converged)'} |",
        f"| scikit-learn GaussianMixture (full) | {s['time_s'] * 1e3:,.1f} | {s['cpu_s'] * 1e3:,.1f} | "
        f"{s['time_s'] / d['time_s']:.2f} | {s['mean_ll']:.4f} | {s['iters']} | {mem(s)} | \\|Δ mean bound\\| < "
        f"{r['tol_sklearn']:.2g} (= tol·\\|L/N\\|), reg_covar {s['reg_covar']:g}"
        f"{'' if s['converged'] else ' (not converged)'} |",
        f"| baseline {bl}: dsmod.gmm.fit_gmm | {b['time_s'] * 1e3:,.1f} | {b['cpu_s'] * 1e3:,.1f} | "
        f"{b['time_s'] / d['time_s']:.2f} | {b['mean_ll']:.4f} | {b['iters']} | {mem(b)} | as dsmod |",
        f"| gmr package GMM.from_samples | {g['time_s'] * 1e3:,.1f} | {g['cpu_s'] * 1e3:,.1f} | "
        f"{g['time_s'] / d['time_s']:.2f} | {g['mean_ll']:.4f} | – | – | ‖ΔR‖_F < {g['R_diff']:g} "
        "(responsibilities; gmr has no likelihood rule) |",
        "",
        "sklearn and gmr fit the z-scored rows (their covariance floor is absolute and the columns differ by "
        "about ten orders of magnitude; dsmod's prior Ψ is relative to each column's variance, so it needs no "
        "scaling) and their mixtures are mapped back to the raw units before scoring.",
    ]
    if "gmr_error" in r:
        out.append(f"gmr's final mixture could not be scored: {r['gmr_error']}.")
    ratio = d["time_s"] / s["time_s"]
    out.append(f"- Target wall time ≤ {TARGET_TRAIN_RATIO:g}× scikit-learn's: {d['time_s'] * 1e3:.1f} vs "
               f"{s['time_s'] * 1e3:.1f} ms = {ratio:.2f}× (CPU {d['cpu_s'] / s['cpu_s']:.2f}×; per run: dsmod "
               + ", ".join(f"{t * 1e3:.0f}" for t in d["times_s"]) + " ms, scikit-learn "
               + ", ".join(f"{t * 1e3:.0f}" for t in s["times_s"]) + f" ms) — {verdict(ratio, TARGET_TRAIN_RATIO)}.")
    out.append(f"- Target log-likelihood per row ≥ scikit-learn's: {d['mean_ll']:.4f} vs {s['mean_ll']:.4f} — "
               f"{verdict(d['mean_ll'], s['mean_ll'] - 1e-9, lower_is_better=False)}.")
    if d.get("peak_bytes") is not None and s.get("peak_bytes") is not None:
        out.append(f"- Target peak memory ≤ scikit-learn's: {d['peak_bytes'] / n:,.0f} vs {s['peak_bytes'] / n:,.0f} "
                   f"B / row — {verdict(d['peak_bytes'], s['peak_bytes'])}.")
    sc = r.get("scaling")
    if sc:
        out += ["", f"Scaling: the same demonstrations resampled finer (N = 6·(T + 1) rows), {sc['iters']} EM "
                "iterations each (tol = 0), both from the equal-time-slice initialisation; time per iteration = "
                "median CPU time of the fit (3 interleaved rounds) / iterations (CPU time: on this shared machine "
                "the wall time of one fit mostly measures the other work).", "",
                "| rows N | dsmod ms / iteration | dsmod µs / row / iteration | scikit-learn ms / iteration | "
                "dsmod / sklearn | dsmod peak [B / row] | scikit-learn peak [B / row] |",
                "|---:|---:|---:|---:|---:|---:|---:|"]
        for row in sc["rows"]:
            out.append(f"| {row['N']:,} | {row['dsmod_iter_ms']:,.2f} | {1e3 * row['dsmod_iter_ms'] / row['N']:.2f} | "
                       f"{row['sklearn_iter_ms']:,.2f} | "
                       f"{row['dsmod_iter_ms'] / row['sklearn_iter_ms']:.2f} | {row['dsmod_peak'] / row['N']:,.0f} | "
                       f"{row['sklearn_peak'] / row['N']:,.0f} |")
        out.append(f"Linear in N: dsmod's time per iteration = {sc['slope_us_per_row']:.2f} µs per row "
                   f"{'+' if sc['intercept_ms'] >= 0 else '−'} {abs(sc['intercept_ms']):.2f} ms (least squares), "
                   f"R² = {sc['r2']:.4f}" + (" (linear)." if sc["r2"] >= 0.99 else " — **not linear**."))
    load = r.get("load")
    if load:
        out.append(f"Load average at the end of the section: {', '.join(f'{v:.2f}' for v in load)}.")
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

