"""γ0 set at run time (Controller.set_gamma0 / dsm_controller_set_gamma0): the following ticks are those of a
controller built with that γ0, in both engines; out-of-range values are refused and leave γ0 unchanged; the
bound is the firmware's DSM_GAMMA0_MAX."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from dsmod.core import limits
from dsmod.core.controller import Controller, ControllerError, gamma
from dsmod.core.export import to_blob
from dsmod.cruntime import CController
from firmware_util import F32_REL, runtime

BAD = [-0.1, math.nan, math.inf, limits.MAX_GAMMA0 * 1.01]


def test_bound_matches_the_firmware_header(repo) -> None:
    text = (repo / "firmware/include/dsm/dsm_controller.h").read_text()
    m = re.search(r"#define DSM_GAMMA0_MAX DSM_R\(([0-9.eE+-]+)\)", text)
    assert m is not None and float(m.group(1)) == limits.MAX_GAMMA0


def _run(c, th0: np.ndarray, ticks: int) -> tuple[np.ndarray, list[float]]:
    th, out, gam = th0.copy(), [], []
    for _ in range(ticks):
        th, _ = c.step(th)
        out.append(th.copy())
        gam.append(float(c.last.gamma))
    return np.array(out), gam


def test_python_set_gamma0_equals_constructed(model_hoap2) -> None:
    a, b = Controller(model_hoap2), Controller(model_hoap2, gamma0=3.5)
    for g in BAD:
        with pytest.raises(ControllerError) as err:
            a.set_gamma0(g)
        assert err.value.status == 1 and a.gamma0 == 2.0
    a.set_gamma0(limits.MAX_GAMMA0)
    a.set_gamma0(3.5)
    th0 = model_hoap2.start[3:]
    ta, ga = _run(a, th0, 80)
    tb, gb = _run(b, th0, 80)
    np.testing.assert_array_equal(ta, tb)
    assert ga == gb and ga[40] == gamma(40, model_hoap2.n_steps, 3.5) > 0


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_c_set_gamma0_matches_reference(model_hoap2, real: str) -> None:
    runtime(real)
    cc, pc = CController(to_blob(model_hoap2, real=real), real=real), Controller(model_hoap2)
    for g in BAD:
        with pytest.raises(ControllerError) as err:
            cc.set_gamma0(g)
        assert err.value.status == 1
    g0 = 0.75
    cc.set_gamma0(g0)
    pc.set_gamma0(g0)
    th0 = model_hoap2.start[3:]
    tc, gc = _run(cc, th0, 120)
    tp, gp = _run(pc, th0, 120)
    span = float(np.max(np.ptp(tp, axis=0)))
    tol = 1e-9 if real == "f64" else F32_REL * span
    assert float(np.max(np.abs(tc - tp))) <= tol
    np.testing.assert_allclose(gc, gp, rtol=1e-6 if real == "f32" else 1e-12)
    # a different γ0 gives a different movement (the setter is not a no-op)
    other = Controller(model_hoap2)
    to, _ = _run(other, th0, 120)
    assert float(np.max(np.abs(to - tp))) > 100 * tol
