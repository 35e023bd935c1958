"""The simulator's kinematics (Eigen, host_tools/hoap2_sim) equals dsmod.core.robot's FK (numpy) for random
postures, both shipped robots; and the --fk mode rejects malformed input with a one-line error."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from dsmod.core.robot import ROBOT_FILE, load_robot
from test_sim_server import find_binary

BINARY = find_binary()
pytestmark = pytest.mark.skipif(BINARY is None, reason="hoap2_sim not built (cmake --build --preset host)")


def sim_fk(robot: str, theta: np.ndarray) -> np.ndarray:
    text = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in theta) + "\n"
    p = subprocess.run([str(BINARY), "--fk", "--robot", robot, "--robot-file", str(ROBOT_FILE)], input=text,
                       capture_output=True, text=True, timeout=60, check=True)
    return np.array([[float(v) for v in line.split()] for line in p.stdout.splitlines()])


@pytest.mark.parametrize("name", ["hoap2", "hoap2_bimanual"])
def test_eigen_fk_equals_python_fk(name: str) -> None:
    rob = load_robot(name)
    rng = np.random.default_rng(20240611)
    span = rob.upper - rob.lower
    # inside the limits, and beyond them (the kinematics itself has no limits)
    theta = np.vstack([rob.lower + span * rng.random((150, rob.n_joints)),
                       rng.uniform(-np.pi, np.pi, (50, rob.n_joints)), rob.rest[None, :]])
    x = sim_fk(name, theta)
    assert x.shape == (len(theta), rob.m)
    np.testing.assert_allclose(x, rob.fk(theta), rtol=0, atol=1e-9)
    assert np.max(np.abs(x - rob.fk(theta))) < 1e-12  # in fact equal to round-off


def test_fk_is_the_documented_composition() -> None:
    """Independent of both implementations: at zero the arm points forward, the hand at shoulder + 0.219 x."""
    x = sim_fk("hoap2", np.zeros((1, 5)))[0]
    np.testing.assert_allclose(x, [-0.034 + 0.101 + 0.118, 0.0995, 0.09], atol=1e-15)


@pytest.mark.parametrize("line,msg", [("1 2 3", "has 5 joints"), ("0 0 x 0 0", "not a number")])
def test_fk_mode_rejects_bad_lines(line: str, msg: str) -> None:
    p = subprocess.run([str(BINARY), "--fk"], input=line + "\n", capture_output=True, text=True, timeout=10)
    assert p.returncode == 1
    assert msg in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_unknown_robot_is_a_one_line_error() -> None:
    p = subprocess.run([str(BINARY), "--fk", "--robot", "nao"], input="", capture_output=True, text=True,
                       timeout=10)
    assert p.returncode == 1 and "unknown robot 'nao'" in p.stderr and "hoap2_bimanual" in p.stderr
