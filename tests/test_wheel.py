"""The package as a user installs it: a wheel built from pyproject.toml, installed into a fresh virtual
environment outside the checkout, runs train → export → reproduce on a shipped demonstration set from a
folder outside the checkout, and gives the numbers the checkout gives.

Offline: the wheel is built with the checkout venv's setuptools (``--no-build-isolation``, no index) and
installed with ``--no-deps --no-index``; the fresh venv has no site packages of its own and reaches the
dependencies (numpy, scipy, ...) through a ``.pth`` file naming the checkout venv's site-packages. A line
of a ``.pth`` file only appends a folder to ``sys.path``: the ``.pth`` files in that folder (the editable
install of the checkout) are not run, so nothing of ``host_tools/`` can be imported there; the test checks
that ``dsmod`` and its robot descriptions come from the fresh venv.

The sources are copied to a temporary folder before the build so that setuptools' ``build/`` and
``*.egg-info`` do not land in the checkout (``build/`` is CMake's).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from dsmod.core.export import to_blob
from dsmod.core.model import Model
from dsmod.core.reproduce import reproduce
from repo import REPO

MIN_SETUPTOOLS = (77, 0, 1)  # the build-system requirement of pyproject.toml (PEP 639 license fields)
PACKAGES = ("dsmod",)  # host_tools/<name>: what [tool.setuptools.packages.find] picks up
ROBOT_DATA = "dsmod/core/robots/hoap2.json"


def _run(argv: list[str | Path], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    p = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{' '.join(map(str, argv))} exited {p.returncode}:\n{p.stdout}\n{p.stderr}"
    return p


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.split(".")[:3] if part.isdigit())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    have = metadata.version("setuptools")
    assert _version(have) >= MIN_SETUPTOOLS, (
        f"setuptools {have} in {sys.prefix} cannot build the wheel (needs >= "
        f"{'.'.join(map(str, MIN_SETUPTOOLS))}: pip install -e '.[dev]')")
    src = tmp_path_factory.mktemp("wheel-src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    for pkg in PACKAGES:
        shutil.copytree(REPO / "host_tools" / pkg, src / "host_tools" / pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp_path_factory.mktemp("wheel-dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", dist, src], cwd=src)
    (whl,) = dist.glob("dsmod-*.whl")
    return whl


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv (no system site packages) with the wheel installed; the bin folder is returned."""
    root = tmp_path_factory.mktemp("wheel-venv") / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", root], cwd=root.parent)
    py = root / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=root.parent).stdout.strip())
    deps = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (site / "checkout_venv_dependencies.pth").write_text("".join(f"{d}\n" for d in deps))
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "-q", wheel],
         cwd=root.parent)
    return root / "bin"


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    env["MPLBACKEND"] = "Agg"
    return env


def test_wheel_ships_the_robot_descriptions_and_license(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        robots = z.read(ROBOT_DATA) if ROBOT_DATA in names else b""
    assert robots == (REPO / "host_tools" / ROBOT_DATA).read_bytes()
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "License-Expression: MIT" in meta.splitlines()
    assert not any(n.startswith(("data/", "tests/", "host_tools/")) for n in names)


def test_installed_package_trains_exports_and_reproduces_outside_the_checkout(
        venv: Path, tmp_path: Path, demos_dir: Path, model_hoap2: Model) -> None:
    work = tmp_path / "work"
    work.mkdir()
    env = _env()
    # dsmod, its robot descriptions and the console script are the venv's, not the checkout's
    where = _run([venv / "python", "-c",
                  "import sys, dsmod, dsmod.core.robot as r, dsmod.core.paths as p; print(dsmod.__file__); "
                  "print(r.ROBOT_FILE); "
                  "print(r.load_robot('hoap2').n_joints, r.load_robot('hoap2_bimanual').n_joints, p.in_checkout()); "
                  "print('\\n'.join(sys.path))"], cwd=work, env=env).stdout.splitlines()
    prefix = str(venv.parent.resolve())
    assert where[0].startswith(prefix) and where[1].startswith(prefix), where[:2]
    assert where[2] == "5 9 False"  # no checkout around an installed package
    assert not any(p.startswith(str(REPO / "host_tools")) for p in where[3:])
    dsmod_cli = venv / "dsmod"

    # train on a shipped set (the repository's data, given by path; the wheel does not carry it)
    _run([dsmod_cli, "train", demos_dir / "hoap2_reach", "-o", "model.npz", "-K", str(model_hoap2.n_components),
          "--robot", "hoap2", "-q"], cwd=work, env=env)
    trained = Model.load(work / "model.npz")
    np.testing.assert_array_equal(trained.means, model_hoap2.means)
    np.testing.assert_array_equal(trained.covs, model_hoap2.covs)

    _run([dsmod_cli, "export", "model.npz", "-o", "params.bin"], cwd=work, env=env)
    assert (work / "params.bin").read_bytes() == to_blob(model_hoap2)

    goal = model_hoap2.end[:3] + [0.02, -0.02, 0.01]
    out = _run([dsmod_cli, "reproduce", "model.npz", "--goal-x", ",".join(f"{v:.17g}" for v in goal),
                "-o", "traj.csv"], cwd=work, env=env).stdout
    assert "reproduced" in out
    ref = reproduce(model_hoap2, goal_x=goal)
    assert ref.final_error < 1e-3
    ref.save(tmp_path / "ref.csv")
    assert (work / "traj.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    assert sorted(p.name for p in work.iterdir()) == ["model.npz", "params.bin", "traj.csv"]
