"""The two-arm tray task over LCM: recording, the joint server's tray scene, the loop.

* Recording: ``dsmod demos record --task tray`` (lockstep, seed 3) gives the first demonstrations of the
  shipped data/tray/demos.lcmlog sample for sample, event for event, the joint angles within
  tests/cpu_kinds.POSITION_TOL (the shipped log was made on another kind of CPU); the scene judged each a grasp.
* The scene's judgement against an independent geometric check: one lockstep ``dsmod sim --scene tray
  --compare`` (the model trained here on the shipped log); from the trace's joint states the test computes
  both limbs with the Python kinematics and tests, with its own geometry (the tray box and the two bars
  written out here from the scene's documented dimensions), whether any hand or forearm sphere entered the
  tray or a bar other than by a hand coming down onto it, and whether both hands end at their handles having
  come down from above. The modulated run grasps (the scene says so, the check finds no contact and both
  hands at their handles from above); the unmodulated one does not, and the check finds the contact the
  scene counted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cpu_kinds import POSITION_TOL, assert_recording_matches
from dsmod import load_demos
from dsmod.core.robot import load_robot
from dsmod.loop.record import record_demos
from dsmod.loop.sim import run_compare, run_sim
from dsmod.loop.teacher import TRAY_CENTER, TRAY_HALF_WIDTH
from repo import REPO

SHIPPED = REPO / "data" / "tray" / "demos.lcmlog"
ROBOT = "hoap2_bimanual"
K = 7  # the BIC's choice on the shipped log (dsmod sim --scene tray without -K): fixed here to save the search

# the scene's dimensions (hoap2_sim/tray_scene.hpp, bucket_scene.hpp SceneParams defaults)
HAND_R, FOREARM_R, HANDLE_R, HANDLE_LEN, HAND_LEN = 0.01, 0.01, 0.004, 0.05, 0.03
GRASP_R, APPROACH_LEN, APPROACH_DESCENT, APPROACH_ZTOL = 0.015, 0.03, 0.01, 0.005
TRAY_GAP, TRAY_DEPTH, TRAY_DROP, THICKNESS = 0.035, 0.10, 0.015, 0.02
SAMPLES = 10
TOP_COS = np.cos(np.radians(45.0))


def test_recording_gives_the_shipped_demonstrations(loop_binaries: None, tmp_path: Path) -> None:
    n = 2
    out = tmp_path / "tray.lcmlog"
    summary = record_demos(out, n=n, seed=3, task="tray")
    assert summary["read_back"] == n
    assert all(d["grasp"] and d["contact_ticks"] == 0 for d in summary["demos"]), summary["demos"]
    shipped = load_demos(SHIPPED)[:n]
    again = load_demos(out)
    for a, b in zip(again, shipped, strict=True):
        assert a.theta.shape == b.theta.shape == (len(b), 9)
        np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=POSITION_TOL)
    assert out.stat().st_size < SHIPPED.stat().st_size
    assert_recording_matches(out, SHIPPED)
    # the recorded joint states follow the teacher's postures (the CSVs, 6 significant digits)
    csv = load_demos(REPO / "data" / "tray" / "demos")[:n]
    for a, c in zip(again, csv, strict=True):
        assert float(np.max(np.abs(a.theta - c.theta))) < 1e-5


# ---- the independent geometry ---------------------------------------------------------------------------
def _box_distance(p: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Signed distance of points p (..., 3) to the tray box (bars along y: yaw pi/2)."""
    mid = center - np.array([0.0, 0.0, TRAY_DROP + THICKNESS / 2])
    half = np.array([TRAY_DEPTH / 2, TRAY_HALF_WIDTH - TRAY_GAP, THICKNESS / 2])
    q = np.abs(p - mid) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def _bar_offset(p: np.ndarray, handle: np.ndarray) -> np.ndarray:
    """p (3,) minus its closest point on the bar through handle along y."""
    k = handle.copy()
    k[1] = np.clip(p[1], handle[1] - HANDLE_LEN / 2, handle[1] + HANDLE_LEN / 2)
    return p - k


def _came_down(path: np.ndarray, handle: np.ndarray) -> np.ndarray:
    """Per tick: the tip is within GRASP_R of the handle and, when it entered that sphere, its last
    APPROACH_LEN of path stayed above handle z - APPROACH_ZTOL and came down at least APPROACH_DESCENT
    (1 mm of slack for the tick sampling)."""
    inside = np.linalg.norm(path - handle, axis=-1) <= GRASP_R
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))])
    out = np.zeros(len(path), dtype=bool)
    for k in range(len(path)):
        if not inside[k]:
            continue
        if k > 0 and inside[k - 1]:
            out[k] = out[k - 1]
            continue
        back = np.nonzero(s[k] - s[: k + 1] >= APPROACH_LEN)[0]
        if back.size:
            first = int(back[-1])
            out[k] = bool(np.all(path[first: k + 1, 2] >= handle[2] - APPROACH_ZTOL - 1e-3)
                          and path[first, 2] - path[k, 2] >= APPROACH_DESCENT - 1e-3)
    return out


def _check(trace: dict[str, Any], center: np.ndarray) -> dict[str, Any]:
    """Both limbs from the joint states: contacts, at the handles, from above (this test's geometry). A touch
    of a bar is classified when it begins: a hand-region sphere (within HAND_LEN of the tip) touching with
    the normal within 45 degrees of +z, or touching its own bar with its tip at that handle, is the hand
    closing on it; every other touch, and any sphere in the tray box, is a contact."""
    rob = load_robot(ROBOT)
    q = np.array(trace["state_position"], dtype=float)
    origins, _, _ = rob.frames(q)
    tips, _ = rob.tool_poses(q)  # (L, 2, 3)
    handles = np.array([center + [0, TRAY_HALF_WIDTH, 0], center - [0, TRAY_HALF_WIDTH, 0]])
    contact = np.zeros(len(q), dtype=bool)
    for e, j in enumerate(rob.effector_joints):
        elbow, tip = origins[:, j, :], tips[:, e, :]
        at_own = _came_down(tip, handles[e])  # at its own handle, having come down onto it
        for s in range(SAMPLES + 1):
            c = elbow + (s / SAMPLES) * (tip - elbow)
            proper = np.linalg.norm(tip - c, axis=-1) >= HAND_LEN
            r = HAND_R if s == SAMPLES else FOREARM_R
            contact |= _box_distance(c, center) < r
            for b, h in enumerate(handles):
                grasping: bool | None = None  # None: not touching
                for k in range(len(q)):
                    off = _bar_offset(c[k], h)
                    dist = float(np.linalg.norm(off))
                    if dist >= r + HANDLE_R:
                        grasping = None
                        continue
                    if grasping is None:
                        top = dist > 1e-12 and off[2] / dist >= TOP_COS
                        grasping = bool(not proper[k] and (top or (b == e and at_own[k])))
                    if not grasping:
                        contact[k] = True
    at = [bool(np.linalg.norm(tips[-1, e] - handles[e]) <= GRASP_R) for e in range(2)]
    above = [bool(_came_down(tips[:, e], handles[e])[-1]) for e in range(2)]
    return {"contact_ticks": int(contact.sum()), "at": at, "above": above, "tips": tips}


@pytest.fixture(scope="module")
def tray_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dsmod.core.train import train

    path = tmp_path_factory.mktemp("tray") / "tray.npz"
    train(load_demos(SHIPPED, robot=ROBOT), n_components=K, robot=ROBOT).save(path)
    return path


def test_lockstep_tray_grasps_modulated_and_the_scene_agrees_with_geometry(loop_binaries: None,
                                                                           tray_model: Path) -> None:
    center = np.array(TRAY_CENTER) + [0.0, 0.0, 0.0]
    cmp = run_compare(model=str(tray_model), scene="tray", handle=list(center), record=True)
    mod, flat = cmp["modulated"], cmp["unmodulated"]
    assert mod.scene == flat.scene == "tray"
    # the scene's judgement: modulated, both hands at their handles from above, no contact
    assert mod.success and mod.at_handle and mod.from_above and mod.contact_ticks == 0, mod.summary()
    assert len(mod.hands_error) == 2 and max(mod.hands_error) <= GRASP_R
    assert mod.unsafe_commands == 0 and mod.commands_checked > 0
    # unmodulated: the avoidance keeps the arms off the tray, but the straight approach from below does not
    # reach the handles from above
    assert not flat.success, flat.summary()
    # unmodulated without the avoidance stage: straight to the handles, through the tray's edge or a bar
    bare = run_sim(model=str(tray_model), scene="tray", handle=list(center), gamma0=0.0, avoid=False, record=True)
    assert not bare.success and bare.contact_ticks > 0, bare.summary()
    for res in (mod, flat, bare):
        chk = _check(res.trace, center)
        # the task status's per-hand tips are the Python FK of the published joint states
        hands = np.array(res.trace["hands"], dtype=float).reshape(-1, 2, 3)
        n = min(len(hands), len(chk["tips"]) - 1)
        np.testing.assert_allclose(hands[-n:], chk["tips"][-n:], atol=1e-9)
        if res is mod:
            assert chk["contact_ticks"] == 0
            assert chk["at"] == [True, True] and chk["above"] == [True, True]
        else:
            assert (chk["contact_ticks"] > 0) == (res.contact_ticks > 0), res.summary()
