"""The two-arm tray task on the 9-DOF Hoap2 (hoap2_bimanual: waist + both arms, two hands), offline with the
ideal plant: the shipped demonstrations are the tray teacher's output and bring both hands down onto their
handles from above; train → export → reproduce agrees in both engines and precisions with the tray moved;
every unclamped command is Eq. 21's weighted least-squares solution with two end-effectors and a shared
waist (numpy lstsq on the stacked system from the recorded weights); the figure plots those runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dsmod import load_demos
from dsmod.core.reproduce import reproduce
from dsmod.core.robot import Robot, load_robot
from dsmod.core.train import train
from dsmod.loop.teacher import TRAY_CENTER, teach_tray, tray_handles
from firmware_util import runtime
from repo import REPO
from test_firmware_reproduce import _compare

DEMOS = REPO / "data" / "tray" / "demos"
TEACH_SEED = 3  # dsmod robot teach hoap2_bimanual --task tray -n 6 --seed 3 -o data/tray/demos
MODEL_K = 8
MOVED = np.tile([0.015, 0.02, 0.01], 2)  # the tray moved: both hand goals shifted alike


@pytest.fixture(scope="module")
def bimanual() -> Robot:
    return load_robot("hoap2_bimanual")


@pytest.fixture(scope="module")
def model_tray(bimanual: Robot):
    return train(load_demos(DEMOS), n_components=MODEL_K, robot=bimanual)


def test_shipped_demos_are_the_teacher_output() -> None:
    shipped = load_demos(DEMOS)
    made = teach_tray(len(shipped), seed=TEACH_SEED)
    assert len(shipped) == 6
    for a, b in zip(made, shipped, strict=True):  # the CSV files keep 6 significant digits
        np.testing.assert_allclose(b.theta, a.theta, rtol=6e-6, atol=1e-12)
        np.testing.assert_allclose(b.x, a.x, rtol=6e-6, atol=1e-12)


def test_both_hands_come_down_onto_their_handles() -> None:
    handles = tray_handles(TRAY_CENTER)
    for d in load_demos(DEMOS):
        for h in range(2):
            x = d.x[:, 3 * h:3 * h + 3]
            assert np.linalg.norm(x[-1] - handles[h]) < 0.03  # the tray's place jitters by ~1 cm
            near = np.hypot(x[:, 0] - x[-1, 0], x[:, 1] - x[-1, 1]) < 0.01
            assert np.all(x[near, 2] >= x[-1, 2] - 1e-4)  # never below the handle next to it
            assert x[near, 2].max() > x[-1, 2] + 0.02  # it was above it
        assert np.ptp(d.theta[:, 0]) > 0.02  # the shared waist takes part


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("mod", ["velocity", "acceleration"])
def test_tray_c_runtime_equals_python(model_tray, real: str, mod: str) -> None:
    _compare(model_tray, real, goal_x=model_tray.end[:6] + MOVED, modulation=mod)


def test_tray_reaches_both_handles(model_tray, bimanual: Robot) -> None:
    for shift in (np.zeros(6), MOVED):
        goal = model_tray.end[:6] + shift
        tr = reproduce(model_tray, goal_x=goal)
        assert np.linalg.norm(tr.x[-1, :3] - goal[:3]) < 1e-3 and np.linalg.norm(tr.x[-1, 3:] - goal[3:]) < 1e-3
        assert np.all(tr.theta >= bimanual.lower) and np.all(tr.theta <= bimanual.upper)


def test_two_hands_and_a_shared_waist_by_eq21(model_tray, bimanual: Robot) -> None:
    tr = reproduce(model_tray, goal_x=model_tray.end[:6] + MOVED)
    m = 6
    vlim = bimanual.vmax * model_tray.tick
    lo, hi = bimanual.lower + bimanual.limit_margin, bimanual.upper - bimanual.limit_margin
    checked = 0
    for k in range(tr.n_ticks):
        th, dth = tr.theta[k], tr.dtheta[k]
        # joints the clamps of the step bound and the limits did not touch this tick (a joint resting on its
        # limit is commanded there; the others keep Eq. 21's values)
        free = (np.abs(dth) < vlim - 1e-12) & (th + dth > lo + 1e-12) & (th + dth < hi - 1e-12)
        if not np.all(free):
            assert np.all((np.abs(dth[~free]) >= vlim[~free] - 1e-12) | np.isclose(th + dth, lo)[~free]
                          | np.isclose(th + dth, hi)[~free])
        jac = bimanual.jacobian(th)
        assert np.linalg.norm(jac[:3, 0]) > 0 and np.linalg.norm(jac[3:, 0]) > 0  # the waist moves both hands
        assert np.all(jac[:3, 5:] == 0) and np.all(jac[3:, 1:5] == 0)  # each arm moves only its hand
        wx, wt = tr.W[k, :m], tr.W[k, m:]
        a = np.vstack([np.sqrt(wx)[:, None] * jac, np.diag(np.sqrt(wt))])
        b = np.concatenate([np.sqrt(wx) * tr.xi_dot_d[k, :m], np.sqrt(wt) * tr.xi_dot_d[k, m:]])
        sol = np.linalg.lstsq(a, b, rcond=None)[0]
        np.testing.assert_allclose(dth[free], sol[free], rtol=0, atol=1e-10 * (1 + np.max(np.abs(sol))))
        checked += int(np.all(free))
    assert checked > 0.5 * tr.n_ticks
    assert np.ptp(tr.theta[:, 0]) > 0.02  # the waist is used


def test_figure_is_the_reproductions(tmp_path: Path, model_tray) -> None:
    from dsmod.apps.figures import TRAY_SHIFTS, fig_tray

    runtime("f64")
    res = fig_tray(tmp_path / "tray.png", model_tray, load_demos(DEMOS))
    assert res.path.stat().st_size > 10_000
    for shift, path, path_c, err in zip(TRAY_SHIFTS, res.data["paths"], res.data["paths_c"],
                                        res.data["final_errors"], strict=True):
        tr = reproduce(model_tray, goal_x=model_tray.end[:6] + np.tile(shift, 2))
        np.testing.assert_array_equal(path, tr.x)
        np.testing.assert_allclose(path_c, tr.x, rtol=0, atol=1e-9)
        assert err < 1e-3
    np.testing.assert_array_equal(res.data["W"], reproduce(model_tray, goal_x=model_tray.end[:6]).W)
