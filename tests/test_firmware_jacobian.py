"""dsm_jacobian (the public Jacobian alone, firmware/include/dsm/dsm_kinematics.h) against central finite
differences of the forward kinematics — the C runtime's own dsm_fk and, independently, the Python robot's
FK in double — at random postures of every shipped robot, in both precisions; and its argument errors."""

from __future__ import annotations

import numpy as np
import pytest
from dsmod.core.export import to_blob
from dsmod.core.robot import load_robot
from firmware_util import random_model, runtime
from repo import REPO

ROBOTS = ["hoap2", "hoap2_bimanual", str(REPO / "data" / "robots" / "panda.json")]
# central differences: truncation h²/6·|x'''| plus rounding ε·|x|/h, with the step h of each precision
STEP = {"f64": 1e-6, "f32": 1e-2}
# m per rad, over links below a metre (measured: ≤ 1.7e-10 double; float ≤ 1.6e-5 against its own FK, whose
# rounding the step divides, ≤ 1.7e-7 against the double FK)
TOL = {"f64": 1e-9, "f32": 1e-4}


def c_fk(rt, cm, theta: np.ndarray) -> np.ndarray:
    tp, _t = rt._in(theta, cm.n)
    xp, xa = rt._out(cm.m)
    rt._check(rt.lib.dsm_fk(cm.ptr, tp, xp), "dsm_fk")
    return xa[: cm.m].astype(float)


def c_jacobian(rt, cm, theta: np.ndarray) -> np.ndarray:
    tp, _t = rt._in(theta, cm.n)
    jp, ja = rt._out(cm.m * cm.n)
    rt._check(rt.lib.dsm_jacobian(cm.ptr, tp, jp), "dsm_jacobian")
    return ja[: cm.m * cm.n].astype(float).reshape(cm.m, cm.n)


def central(fk, theta: np.ndarray, h: float) -> np.ndarray:
    cols = []
    for i in range(theta.size):
        e = np.zeros(theta.size)
        e[i] = h
        cols.append((fk(theta + e) - fk(theta - e)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_dsm_jacobian_is_the_derivative_of_the_forward_kinematics(real: str, robot_name: str) -> None:
    rt = runtime(real)
    robot = load_robot(robot_name)
    rng = np.random.default_rng(17)
    cm = rt.model(to_blob(random_model(rng, robot), real=real))
    assert (cm.m, cm.n) == (robot.m, robot.n_joints)
    worst_c = worst_py = 0.0
    for _ in range(30):
        th = rng.uniform(robot.lower + 0.05, robot.upper - 0.05)
        J = c_jacobian(rt, cm, th)
        fd_c = central(lambda t: c_fk(rt, cm, t), th, STEP[real])
        worst_c = max(worst_c, float(np.max(np.abs(J - fd_c))))
        fd_py = central(robot.fk, th, 1e-6)  # double, the Python robot's FK
        worst_py = max(worst_py, float(np.max(np.abs(J - fd_py))))
    assert worst_c <= TOL[real], worst_c
    assert worst_py <= TOL[real] / (100 if real == "f32" else 1), worst_py


def test_dsm_jacobian_argument_errors() -> None:
    rt = runtime("f64")
    robot = load_robot("hoap2")
    cm = rt.model(to_blob(random_model(np.random.default_rng(1), robot), real="f64"))
    tp, _t = rt._in(np.zeros(cm.n), cm.n)
    jp, _j = rt._out(cm.m * cm.n)
    assert rt.lib.dsm_jacobian(rt.ffi.NULL, tp, jp) == 1  # DSM_E_ARG
    assert rt.lib.dsm_jacobian(cm.ptr, rt.ffi.NULL, jp) == 1
    assert rt.lib.dsm_jacobian(cm.ptr, tp, rt.ffi.NULL) == 1
    # a NaN posture is not refused (the tick checks its input first): it gives a NaN Jacobian, never a number
    bad, _b = rt._in(np.full(cm.n, np.nan), cm.n)
    jq, ja = rt._out(cm.m * cm.n)
    assert rt.lib.dsm_jacobian(cm.ptr, bad, jq) == 0
    assert np.all(np.isnan(ja[: cm.m * cm.n].astype(float)))
    xp, _x = rt._out(cm.m)
    assert rt.lib.dsm_fk(cm.ptr, tp, rt.ffi.NULL) == 1
    assert rt.lib.dsm_fk(cm.ptr, tp, xp) == 0 and rt.lib.dsm_jacobian(cm.ptr, tp, jp) == 0
