"""Kinematics (docs/numerics.md §4): FK of postures computed by hand from docs/design.md's table, FK against an
independent composition with scipy's rotations, and the Jacobian against central finite differences."""

from __future__ import annotations

import dsmod
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROBOTS = ("hoap2", "hoap2_bimanual")

# docs/design.md table: shoulder at (-0.034, ±0.0995, 0.09), upper arm 0.101, forearm + hand 0.118.
SHOULDER_L = np.array([-0.034, 0.0995, 0.09])
UPPER, FORE = 0.101, 0.118


def random_postures(robot: dsmod.Robot, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower, robot.upper, size=(count, robot.n_joints))


def fk_scipy(robot: dsmod.Robot, theta: np.ndarray) -> np.ndarray:
    """Independent FK: compose scipy Rotation objects joint by joint (rotation vectors, not Rodrigues)."""
    n = robot.n_joints
    rots: list[Rotation] = []
    origins: list[np.ndarray] = []
    for i in range(n):
        p = int(robot.parents[i])
        rp = Rotation.identity() if p < 0 else rots[p]
        op = np.zeros(3) if p < 0 else origins[p]
        origins.append(op + rp.apply(robot.translations[i]))
        rots.append(rp * Rotation.from_rotvec(robot.axes[i] * theta[i]))
    return np.concatenate(
        [origins[j] + rots[j].apply(robot.tips[e]) for e, j in enumerate(robot.effector_joints)]
    )


def ry(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_zero_posture_hand_positions() -> None:
    left = SHOULDER_L + [UPPER + FORE, 0, 0]  # (0.185, 0.0995, 0.09): the arm points forward
    np.testing.assert_allclose(dsmod.load_robot("hoap2").fk(np.zeros(5)), left, atol=1e-15)
    right = left * [1, -1, 1]
    np.testing.assert_allclose(
        dsmod.load_robot("hoap2_bimanual").fk(np.zeros(9)), np.r_[left, right], atol=1e-15
    )


@pytest.mark.parametrize(
    ("theta", "expected"),
    [
        # elbow −π/2 about +y: the forearm points up
        ([0, 0, 0, 0, -np.pi / 2], SHOULDER_L + [UPPER, 0, FORE]),
        # shoulder pitch +π/2 (rest-like, arms down): the whole arm points down
        ([0, np.pi / 2, 0, 0, 0], SHOULDER_L + [0, 0, -(UPPER + FORE)]),
        # shoulder roll +π/2 about +z: the arm points left
        ([0, 0, np.pi / 2, 0, 0], SHOULDER_L + [0, UPPER + FORE, 0]),
        # upper-arm yaw about the arm's own axis (+x) does not move a straight arm
        ([0, 0, 0, 1.2, 0], SHOULDER_L + [UPPER + FORE, 0, 0]),
        # waist pitch φ rotates the whole zero posture about the base y axis
        ([0.7, 0, 0, 0, 0], ry(0.7) @ (SHOULDER_L + [UPPER + FORE, 0, 0])),
        # yaw π/2 then elbow −π/2: R_x(π/2) maps the bent forearm's +z to −y (towards the body midline)
        ([0, 0, 0, np.pi / 2, -np.pi / 2], SHOULDER_L + [UPPER, -FORE, 0]),
    ],
)
def test_known_postures(theta: list[float], expected: np.ndarray) -> None:
    np.testing.assert_allclose(dsmod.load_robot("hoap2").fk(np.array(theta)), expected, atol=1e-15)


@pytest.mark.parametrize("name", ROBOTS)
def test_fk_matches_independent_composition(name: str) -> None:
    robot = dsmod.load_robot(name)
    thetas = random_postures(robot, 20, seed=1)
    batch = robot.fk(thetas)
    for th, x in zip(thetas, batch, strict=True):
        np.testing.assert_allclose(x, fk_scipy(robot, th), atol=1e-14)
        np.testing.assert_allclose(robot.fk(th), x, atol=1e-15)  # batched == one at a time


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobian_matches_central_differences(name: str) -> None:
    robot = dsmod.load_robot(name)
    h = 1e-5
    worst = 0.0
    for th in random_postures(robot, 25, seed=2):
        jac = robot.jacobian(th)
        fd = np.empty_like(jac)
        for i in range(robot.n_joints):
            step = np.zeros(robot.n_joints)
            step[i] = h
            fd[:, i] = (robot.fk(th + step) - robot.fk(th - step)) / (2 * h)
        worst = max(worst, float(np.max(np.abs(jac - fd))))
    assert worst < 1e-7, worst


def test_jacobian_structure_bimanual() -> None:
    """Columns of joints that are not ancestors of an effector are zero; the waist moves both hands."""
    robot = dsmod.load_robot("hoap2_bimanual")
    jac = robot.jacobian(random_postures(robot, 1, seed=3)[0])
    assert jac.shape == (6, 9)
    assert np.all(jac[0:3, 5:9] == 0) and np.all(jac[3:6, 1:5] == 0)
    assert np.linalg.norm(jac[0:3, 0]) > 0.05 and np.linalg.norm(jac[3:6, 0]) > 0.05
    assert np.all(np.linalg.norm(jac[0:3, 1:5], axis=0) > 0) and np.all(
        np.linalg.norm(jac[3:6, 5:9], axis=0) > 0
    )


def test_bimanual_left_arm_equals_single_arm_robot() -> None:
    single, both = dsmod.load_robot("hoap2"), dsmod.load_robot("hoap2_bimanual")
    th = random_postures(both, 10, seed=4)
    np.testing.assert_allclose(both.fk(th)[:, :3], single.fk(th[:, :5]), atol=1e-15)
    np.testing.assert_allclose(both.jacobian(th)[:, :3, :5], single.jacobian(th[:, :5]), atol=1e-15)
