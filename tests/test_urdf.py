"""URDF import (dsmod.core.urdf, ``dsmod robot import``) and general joint frames (dsmod.core.robot).

The oracle is independent of the parser and of the kinematics: the URDF XML read here with xml.etree and
the tip pose computed as the product of homogeneous matrices along the link path (origins via scipy's
extrinsic xyz Euler angles, joint rotations via scipy's rotation vectors). Checked on the shipped Panda
and on random trees with general origins (any rpy), non-coordinate axes, fixed joints between movable
ones, continuous joints and two tips on a shared trunk."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from dsmod.core.limits import MAX_EFFECTORS, MAX_JOINTS
from dsmod.core.robot import load_robot, rpy_matrix
from dsmod.core.urdf import CONTINUOUS_LIMIT, import_urdf, matrix_rpy, urdf_description
from repo import REPO
from scipy.spatial.transform import Rotation

PANDA = REPO / "data" / "robots" / "panda.urdf"


# ---- the oracle ---------------------------------------------------------------------------------------
def _floats(text: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (text if text is not None else default).split()])


def oracle_pose(xml: str, root: str, tip: str, q: dict[str, float]) -> np.ndarray:
    """4×4 pose of link ``tip`` in link ``root``, movable joints at the angles ``q`` (by joint name)."""
    by_child = {j.find("child").get("link"): j for j in ET.fromstring(xml).iter("joint")}
    chain = []
    link = tip
    while link != root:
        j = by_child[link]
        chain.append(j)
        link = j.find("parent").get("link")
    t = np.eye(4)
    for j in reversed(chain):
        o = j.find("origin")
        xyz = _floats(None if o is None else o.get("xyz"), "0 0 0")
        rpy = _floats(None if o is None else o.get("rpy"), "0 0 0")
        step = np.eye(4)
        step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        step[:3, 3] = xyz
        t = t @ step
        if j.get("type") != "fixed":
            ax = j.find("axis")
            axis = _floats(None if ax is None else ax.get("xyz"), "1 0 0")
            rot = np.eye(4)
            rot[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * q[j.get("name")]).as_matrix()
            t = t @ rot
    return t


def random_tree_urdf(rng: np.random.Generator, n_trunk: int = 2, n_branch: int = 3) -> str:
    """A trunk of revolute joints, then two branches; general origins and axes, a fixed joint between movable
    ones in each branch, a continuous joint, fixed tool frames at the tips."""
    lines = ['<robot name="tree">', '  <link name="base"/>']
    count = [0]

    def joint(parent: str, kind: str = "revolute", child: str | None = None) -> str:
        count[0] += 1
        c = child or f"l{count[0]}"
        xyz = " ".join(f"{v:.17g}" for v in rng.uniform(-0.2, 0.2, 3))
        rpy = " ".join(f"{v:.17g}" for v in rng.uniform(-np.pi, np.pi, 3))
        lines.append(f'  <link name="{c}"/>')
        lines.append(f'  <joint name="j{count[0]}" type="{kind}"><parent link="{parent}"/><child link="{c}"/>'
                     f'<origin xyz="{xyz}" rpy="{rpy}"/>')
        if kind != "fixed":
            axis = " ".join(f"{v:.17g}" for v in rng.normal(size=3))
            vel = f"{rng.uniform(1, 3):.3f}"
            lines.append(f'    <axis xyz="{axis}"/><limit lower="-2" upper="2.5" velocity="{vel}" effort="1"/>')
        lines.append("  </joint>")
        return c

    link = "base"
    for _ in range(n_trunk):
        link = joint(link)
    trunk = link
    for side in ("a", "b"):
        link = trunk
        for k in range(n_branch):
            link = joint(link, "continuous" if (side, k) == ("b", 0) else "revolute")
            if k == 0:
                link = joint(link, "fixed")
        joint(link, "fixed", child=f"tip_{side}")
    lines.append("</robot>")
    return "\n".join(lines)


def check_against_oracle(xml: str, rob, root: str, tips: list[str], rng: np.random.Generator, n: int = 40) -> None:
    span = rob.upper - rob.lower
    for _ in range(n):
        th = rob.lower + span * rng.random(rob.n_joints)
        q = dict(zip(rob.joint_names, th, strict=True))
        x = rob.fk(th)
        pos, rot = rob.tool_poses(th)
        for e, tip in enumerate(tips):
            t = oracle_pose(xml, root, tip, q)
            np.testing.assert_allclose(x[3 * e:3 * e + 3], t[:3, 3], rtol=0, atol=1e-12)
            np.testing.assert_allclose(pos[e], t[:3, 3], rtol=0, atol=1e-12)
            np.testing.assert_allclose(rot[e], t[:3, :3], rtol=0, atol=1e-12)


def check_jacobian(rob, rng: np.random.Generator, n: int = 10) -> None:
    h = 1e-6
    for _ in range(n):
        th = rng.uniform(rob.lower, rob.upper)
        jac = rob.jacobian(th)
        fd = np.empty_like(jac)
        for i in range(rob.n_joints):
            d = np.zeros(rob.n_joints)
            d[i] = h
            fd[:, i] = (rob.fk(th + d) - rob.fk(th - d)) / (2 * h)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


# ---- the Panda ------------------------------------------------------------------------------------------
def test_panda_fk_equals_the_urdf_product_of_transforms() -> None:
    rob = import_urdf(PANDA, "panda_link0", ["panda_hand_tcp"])
    assert rob.n_joints == 7 and rob.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    check_against_oracle(PANDA.read_text(), rob, "panda_link0", ["panda_hand_tcp"], np.random.default_rng(5), 200)
    # flange 0.107 m + TCP 0.1034 m below the arm's top (0.333 + 0.316 + 0.384 m), 0.088 m forward
    np.testing.assert_allclose(rob.fk(np.zeros(7)), [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107 - 0.1034],
                               rtol=0, atol=1e-15)
    check_jacobian(rob, np.random.default_rng(6))


def test_panda_limits_and_folded_axes() -> None:
    rob = import_urdf(PANDA, "panda_link0", ["panda_hand_tcp"])
    np.testing.assert_array_equal(rob.lower, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    np.testing.assert_array_equal(rob.upper, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    np.testing.assert_array_equal(rob.vmax, [2.175] * 4 + [2.61] * 3)
    # rpy of ±π/2 fold into exact coordinate axes: the firmware's coordinate-axis paths apply
    assert set(np.unique(rob.axes)) <= {-1.0, 0.0, 1.0}
    assert np.all(np.sum(rob.axes != 0, axis=1) == 1)
    assert np.all(rob.lower < rob.rest) and np.all(rob.rest < rob.upper)  # 0 clipped into joint 4's range


# ---- random trees ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_random_tree_fk_and_jacobian(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    xml = random_tree_urdf(rng)
    desc = urdf_description(xml, "base", ["tip_a", "tip_b"])
    from dsmod.core.robot import Robot

    rob = Robot.from_dict("tree", desc)
    assert rob.n_joints == 2 + 3 + 3 and rob.n_effectors == 2
    assert list(rob.parents) == [-1, 0, 1, 2, 3, 1, 5, 6]  # shared trunk once, parents first
    assert rob.lower[5] == -CONTINUOUS_LIMIT and rob.upper[5] == CONTINUOUS_LIMIT
    check_against_oracle(xml, rob, "base", ["tip_a", "tip_b"], rng)
    check_jacobian(rob, rng)
    # the link orientations too (joint_rotations): joint frame of j2 (the trunk's end) against the oracle
    th = rng.uniform(rob.lower, rob.upper)
    t = oracle_pose(xml, "base", "l2", dict(zip(rob.joint_names, th, strict=True)))
    np.testing.assert_allclose(rob.joint_rotations(th)[1], t[:3, :3], rtol=0, atol=1e-12)


def test_matrix_rpy_inverts_rpy_matrix() -> None:
    rng = np.random.default_rng(9)
    for rpy in [*rng.uniform(-np.pi, np.pi, (50, 3)), [0.3, np.pi / 2, -0.2], [0.3, -np.pi / 2, 1.1]]:
        r = rpy_matrix(rpy)
        np.testing.assert_allclose(rpy_matrix(matrix_rpy(r)), r, rtol=0, atol=1e-14)
        np.testing.assert_allclose(r, Rotation.from_euler("xyz", rpy).as_matrix(), rtol=0, atol=1e-15)


def test_quarter_turns_are_exact() -> None:
    r = rpy_matrix([np.pi / 2, -np.pi, 3 * np.pi / 2])
    assert set(np.unique(r)) <= {-1.0, 0.0, 1.0}
    assert rpy_matrix([0.5 * np.pi + 1e-9, 0, 0])[1, 1] != 0.0  # beyond the tolerance: not snapped


# ---- what it rejects ------------------------------------------------------------------------------------
def chain_urdf(n: int, kind: str = "revolute", mimic: bool = False) -> str:
    out = ['<robot name="chain">', '<link name="l0"/>']
    for i in range(1, n + 1):
        extra = '<mimic joint="j1"/>' if mimic and i == 2 else ""
        out += [f'<link name="l{i}"/>', f'<joint name="j{i}" type="{kind if i == n else "revolute"}">'
                f'<parent link="l{i - 1}"/><child link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
                f'<limit lower="-1" upper="1" velocity="2" effort="1"/>{extra}</joint>']
    return "\n".join(out + ["</robot>"])


@pytest.mark.parametrize(("xml", "root", "tips", "message"), [
    (chain_urdf(3, "prismatic"), "l0", ["l3"], "joint 'j3' is prismatic"),
    (chain_urdf(3, "floating"), "l0", ["l3"], "joint 'j3' is floating"),
    (chain_urdf(3, mimic=True), "l0", ["l3"], "joint 'j2' mimics 'j1'"),
    (chain_urdf(MAX_JOINTS + 1), "l0", [f"l{MAX_JOINTS + 1}"], f"at most {MAX_JOINTS} (DSM_MAX_JOINTS)"),
    (chain_urdf(3), "l0", ["l1", "l2", "l3"], f"at most {MAX_EFFECTORS} end-effectors (DSM_MAX_EFFECTORS)"),
    (chain_urdf(3), "l2", ["l1"], "link 'l1' does not hang from 'l2'"),
    (chain_urdf(3), "l0", ["hand"], "no link 'hand'"),
    (chain_urdf(3), "l0", ["l0"], "no revolute joint between 'l0' and 'l0'"),
    ("<robot name='x'><link name='a'/>", "a", ["a"], "not a readable URDF"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/></joint></robot>', "a", ["b"], "revolute joint 'j' has no <limit lower upper>"),
])
def test_rejects_with_one_line(xml: str, root: str, tips: list[str], message: str) -> None:
    with pytest.raises(ValueError) as exc:
        urdf_description(xml, root, tips, source="r.urdf")
    text = str(exc.value)
    assert message in text and text.startswith("r.urdf: ") and "\n" not in text


def test_sixteen_joints_and_two_tips_are_accepted() -> None:
    desc = urdf_description(chain_urdf(MAX_JOINTS), "l0", [f"l{MAX_JOINTS - 1}", f"l{MAX_JOINTS}"])
    assert len(desc["joints"]) == MAX_JOINTS and len(desc["effectors"]) == 2


# ---- the command line -----------------------------------------------------------------------------------
def test_cli_import_writes_a_description_that_loads(tmp_path: Path) -> None:
    out = tmp_path / "panda.json"
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "robot", "import", str(PANDA), "--root", "panda_link0",
                        "--tips", "panda_hand_tcp", "--rest", "0,-0.785,0,-2.356,0,1.571,0.785", "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "robot panda: 7 joints" in r.stdout
    doc = json.loads(out.read_text())
    assert doc["format"] == "dsmod-robot-1" and list(doc["robots"]) == ["panda"]
    rob = load_robot(str(out))
    named = load_robot(f"{out}:panda")
    assert rob.name == named.name == "panda" and named.description == rob.description
    np.testing.assert_array_equal(rob.rest, [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    api = import_urdf(PANDA, "panda_link0", ["panda_hand_tcp"])
    th = np.random.default_rng(1).uniform(rob.lower, rob.upper, (20, 7))
    np.testing.assert_array_equal(rob.fk(th), api.fk(th))  # the file holds the same description


def test_cli_import_error_is_one_line(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "robot", "import", str(PANDA), "--root", "panda_link0",
                        "--tips", "panda_leftfinger", "-o", str(tmp_path / "x.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ("dsmod: error: panda.urdf: joint 'panda_finger_joint1' is prismatic; dsmod takes "
                                "revolute and continuous joints (fixed ones are folded in)")
    assert not (tmp_path / "x.json").exists()
