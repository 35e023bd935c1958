"""The benchmark's tools (bench/bench.py): paths, targets, commands, the machine, the C drivers, callgrind, models."""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from collections.abc import Sequence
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


