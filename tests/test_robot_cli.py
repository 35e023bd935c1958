"""``dsmod sim --robot``, ``--bucket-at`` and a blob that names its robot on the command line: the one-line
errors before anything starts (a blob of another robot than asked, a scene out of reach, a physics run of a
robot without masses, an unknown robot, the Hoap2's chain), and the spec the options make."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from repo import REPO
from test_robot_loop import PANDA_JSON, write_blobs


@pytest.fixture(scope="module")
def blobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_blobs(tmp_path_factory.mktemp("blobs"))

def _dsmod(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "dsmod.cli", *args], capture_output=True, text=True, timeout=120,
                          cwd=REPO, env=env)


@pytest.mark.parametrize("args,message", [
    (["--robot", "panda", "--blob", "{hoap2}"], "a --blob for hoap2, but --robot panda was asked for"),
    (["--robot", "panda", "--handle", "0.95,0,0.3"], "out of reach of panda's hand from above"),
    (["--robot", "panda", "--bucket-at", "0.8,0,0.2"], "out of reach of panda's hand from above"),
    (["--robot", "panda", "--physics", "mujoco"], "the MuJoCo model has the Hoap2's masses only"),
    (["--robot", "nao"], "--robot: unknown robot 'nao'"),
    (["--robot", "panda", "--chain"], "--chain: the shipped chain's skills are the Hoap2's"),
])
def test_bad_input_is_one_line_before_anything_starts(args: list[str], message: str, blobs: dict[str, Path],
                                                      tmp_path: Path) -> None:
    import os

    env = dict(os.environ, DSMOD_CACHE_DIR=str(tmp_path / "cache"))
    p = _dsmod("sim", *[a.format(**{k: str(v) for k, v in blobs.items()}) for a in args], env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and lines[0].startswith("dsmod: error: ") and message in lines[0], p.stderr
    assert not (tmp_path / "cache").exists()  # nothing was taught or trained


def test_a_panda_blob_names_its_robot(blobs: dict[str, Path]) -> None:
    from dsmod.cli import build_parser
    from dsmod.cli.sim import spec_of
    from dsmod.loop.sim import sim_argv

    p = build_parser()
    spec = spec_of(p.parse_args(["sim", "--blob", str(blobs["panda"])]))
    assert spec.robot.name == "panda" and spec.robot.n_joints == 7
    argv = sim_argv(spec, "hoap2_sim", 10.0)
    assert argv[argv.index("--robot-file") + 1] == str(PANDA_JSON) and argv[argv.index("--robot") + 1] == "panda"
    # the Hoap2 blob keeps the Hoap2 and the package's description file (the command line as before)
    spec = spec_of(p.parse_args(["sim", "--blob", str(blobs["hoap2"])]))
    assert spec.robot_ref is None and spec.robot.name == "hoap2"
    assert json.loads(json.dumps(spec.to_dict()))["robot_ref"] is None


def test_bucket_at_places_the_handle_by_reach_azimuth_height() -> None:
    from dsmod.cli import build_parser
    from dsmod.cli.sim import spec_of
    from dsmod.core.robot import load_robot

    rob = load_robot(str(PANDA_JSON))
    spec = spec_of(build_parser().parse_args(["sim", "--robot", "panda", "--bucket-at", "0.35,30,0.3"]))
    d = 0.35 * float(rob.reach()[0])
    np.testing.assert_allclose(spec.handle, [d * np.cos(np.pi / 6), d * np.sin(np.pi / 6), 0.3], rtol=0, atol=1e-15)
