"""The benchmark's baseline: the repository at ``BASELINE_REV`` (the runtime and the EM before the work on the
tick's cost and the training speed), measured in the same run, beside the current code.

It is taken from git (``git archive``) into ``build/bench/baseline-<rev>/src``; its runtime is built by its own
CMake presets, its blobs are trained and exported by its own ``dsmod`` (``PYTHONPATH`` = its ``host_tools``),
so that a later blob format never keeps it from running, and its EM is imported from its own ``gmm.py``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from dsmod.core.paths import REPO

#: the last commit before the tick / EM work (own exp and sincos, GMR skip, compiled shapes, blocked EM)
BASELINE_REV = "4986a5b38c788f77a7323ce182b570605c4ae3ee"
PY = Path(sys.executable)


def _run(argv: list[str], env: dict[str, str] | None = None, cwd: Path | None = None, timeout: float = 900,
         stdin: bytes | None = None) -> str:
    r = subprocess.run([str(a) for a in argv], capture_output=True, env=env, cwd=cwd, timeout=timeout,
                       input=stdin, check=False)
    if r.returncode != 0:
        err = r.stderr.decode(errors="replace").strip().splitlines() or ["(no output)"]
        raise RuntimeError(f"{Path(str(argv[0])).name} exited with {r.returncode}: {err[-1]}")
    return r.stdout.decode(errors="replace")


def short(rev: str = BASELINE_REV) -> str:
    return rev[:7]


#: the baseline's name in the reports: the day of BASELINE_REV (the tree before the tick / EM work)
BASELINE_DATE = "2026-12-15"


def label(rev: str = BASELINE_REV) -> str:
    """The baseline as the reports name it: of BASELINE_DATE for BASELINE_REV, else the revision's short form."""
    return f"of {BASELINE_DATE}" if rev == BASELINE_REV else short(rev)


def source(build: Path, rev: str = BASELINE_REV) -> Path:
    """The baseline's tree (extracted once; the marker file names the revision)."""
    src = build / f"baseline-{short(rev)}" / "src"
    marker = src / ".dsmod-baseline-rev"
    if marker.is_file() and marker.read_text().strip() == rev:
        return src
    _run(["git", "-C", str(REPO), "cat-file", "-e", f"{rev}^{{commit}}"])
    src.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev], capture_output=True, check=True).stdout
    _run(["tar", "-x", "-C", str(src)], stdin=archive)
    marker.write_text(rev + "\n")
    return src


def env(src: Path) -> dict[str, str]:
    """The environment in which ``python -m dsmod...`` is the baseline's package."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(src / "host_tools")
    return e


def cli(src: Path, *args: str | os.PathLike[str]) -> str:
    return _run([str(PY), "-m", "dsmod.cli", *map(str, args)], env=env(src), cwd=src)


def trained_blobs(src: Path, work: Path, demos: Path, k: int = 8) -> dict[str, Path]:
    """The Hoap2 reach model with K components, trained and exported (f64, f32) by the baseline's dsmod."""
    model = work / f"baseline_hoap2_K{k}.npz"
    cli(src, "train", demos, "-K", str(k), "--robot", "hoap2", "-o", model, "-q")
    out = {}
    for real in ("f64", "f32"):
        out[real] = work / f"baseline_hoap2_K{k}_{real}.bin"
        cli(src, "export", model, "-o", out[real], "--real", real)
    return out


_SYNTH = r"""
import json, sys
import numpy as np
from dsmod.export import to_blob
from dsmod.model import random_model
from dsmod.robot import load_robot
for s in json.loads(sys.argv[1]):
    rob = load_robot(s["robot"], s.get("path"))
    model = random_model(np.random.default_rng(s["seed"]), rob, K=s["K"], T=s["T"], spread=(0.1, 0.3))
    open(s["out"], "wb").write(to_blob(model, real="f64"))
"""


def synthetic_blobs(src: Path, specs: list[dict[str, Any]]) -> None:
    """Random models (the benchmark's seeds, the baseline's generator and exporter) into the files named in
    ``specs`` (robot, path, K, T, seed, out)."""
    _run([str(PY), "-c", _SYNTH, json.dumps(specs)], env=env(src), cwd=src)


def gmm_module(src: Path) -> ModuleType:
    """The baseline's EM (its gmm.py needs numpy and scipy only)."""
    path = src / "host_tools" / "dsmod" / "gmm.py"
    spec = importlib.util.spec_from_file_location("dsmod_baseline_gmm", path)
    if spec is None or spec.loader is None:
        raise RuntimeError(f"{path}: cannot import")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod
