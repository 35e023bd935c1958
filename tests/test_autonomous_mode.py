"""The autonomous modulation as a mode of both engines (docs/numerics.md §9): trained by ``dsmod.train`` /
``dsmod train --modulation autonomous``, kept by the model file, exported as a version-3 blob with its field
section, run by the Python controller and by the C runtime through ``dsmod.reproduce`` (double ≤ 1e-9 rad on
every tick, float ≤ 1e-4 of the range), and end to end by ``dsmod sim --lockstep``.

Oracles: the C runtime against the Python reference; the Lyapunov function V_θ = ‖L_θᵀ(θ − g_θ)‖² evaluated
directly from the field's factor along the Python reproduction (the bound the guard guarantees,
½(1 + e^{−2ε}) per tick, or e^{−2ε} for m = 0); the goal reached from moved starts; the blob's field read back
equal to the model's; the loaders' status rules.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import dsmod
import numpy as np
import pytest
from dsmod.core.controller import Controller, ControllerError
from dsmod.core.export import BlobError, parse_blob, reseal, to_blob
from dsmod.core.model import Model, ModelError
from dsmod.core.obstacles import Obstacle
from dsmod.core.reproduce import reproduce
from dsmod.core.status import Status
from dsmod.cruntime import reproduce_c
from firmware_util import F32_REL, runtime
from repo import REPO

K = 3


def _quiet(_msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def auto_hoap2(hoap2_demos: list[Any]) -> Model:
    return dsmod.train(hoap2_demos, n_components=K, n_steps=60, robot="hoap2", modulation="autonomous",
                       progress=_quiet)


@pytest.fixture(scope="module")
def auto_shape(shape_s_demos: list[Any]) -> Model:
    return dsmod.train(shape_s_demos, n_components=K, n_steps=80, modulation="autonomous", progress=_quiet)


def test_training_saves_and_validates_the_field(auto_hoap2: Model, tmp_path: Path) -> None:
    f = auto_hoap2.autonomous
    assert auto_hoap2.modulation == "autonomous" and f is not None
    assert (f.n_components, f.m, f.n) == (K, 3, 5) and f.rho < 1.0
    p = tmp_path / "m.npz"
    auto_hoap2.save(p)
    back = Model.load(p)
    assert back.autonomous is not None
    for key, v in f.arrays().items():
        assert np.array_equal(back.autonomous.arrays()[key], v), key
    # a model of the mode without its field is refused by validation and by the controller
    bare = Model(**{**{k: getattr(auto_hoap2, k) for k in (
        "priors", "means", "covs", "n_steps", "m", "n", "start", "end", "var_data", "robot")},
        "modulation": "autonomous"})
    with pytest.raises(ModelError, match="learnt field"):
        bare.validate()
    with pytest.raises(ControllerError, match="learnt field"):
        Controller(bare)


def test_blob_version_3_carries_the_field(auto_hoap2: Model) -> None:
    b64 = to_blob(auto_hoap2)
    pb = parse_blob(b64)
    assert pb.version == 3 and pb.modulation == "autonomous" and pb.field is not None
    for key, v in auto_hoap2.autonomous.arrays().items():  # type: ignore[union-attr]
        if key != "L_x":  # not stored (the tick needs L_θ only)
            assert np.array_equal(pb.field.arrays()[key], v), key
    # the same model exported for a time-indexed mode: a version-2 blob without the section, as before
    bv = to_blob(auto_hoap2, modulation="velocity")
    assert parse_blob(bv).version == 2 and parse_blob(bv).field is None
    # both loaders: version 3 only with the mode's code, and the section's reals checked
    for real in ("f64", "f32"):
        rt = runtime(real)
        blob = to_blob(auto_hoap2, real=real)
        assert rt.load_status(blob) == 0
        v2 = bytearray(blob)
        struct.pack_into("<I", v2, 4, 2)
        bad = reseal(v2)
        with pytest.raises(BlobError) as exc:
            parse_blob(bad)
        assert rt.load_status(bad) == exc.value.status  # DSM_E_SIZE: a version-2 length
        nan = bytearray(blob)
        at = len(blob) - 4 - 2 * (8 if real == "f64" else 4)  # ε, the section's second-to-last real
        struct.pack_into("<d" if real == "f64" else "<f", nan, at, float("nan"))
        nan_b = reseal(nan)
        with pytest.raises(BlobError, match="NONFINITE"):
            parse_blob(nan_b)
        ffi, lib = rt.ffi, rt.lib
        fld = ffi.new("dsm_field *")
        assert lib.dsm_field_load(fld, nan_b, len(nan_b)) == Status.DSM_E_NONFINITE


def test_model_loader_refuses_a_non_finite_field_section(auto_hoap2: Model) -> None:
    """dsm_model_load (not only dsm_field_load) refuses a version-3 blob with a NaN or an infinity anywhere in
    the field section, with DSM_E_NONFINITE as parse_blob does; the same blob with a finite change at that real
    still loads in dsm_model_load (whose only rule on the section's values is finiteness)."""
    for real in ("f64", "f32"):
        rt = runtime(real)
        size, fmt = (8, "<d") if real == "f64" else (4, "<f")
        blob = to_blob(auto_hoap2, real=real)
        section = len(blob) - 4  # the section ends where the CRC starts ...
        v2_len = len(to_blob(auto_hoap2, real=real, modulation="velocity")) - 4  # ... after version 2's tables
        n_reals = (section - v2_len) // size
        assert n_reals * size == section - v2_len and n_reals > 10
        for index in (0, n_reals // 2, n_reals - 1):  # the first gate mean, one inside, ρ
            at = v2_len + index * size
            for value in (float("nan"), float("inf"), -float("inf")):
                bad = bytearray(blob)
                struct.pack_into(fmt, bad, at, value)
                bad_b = reseal(bad)
                with pytest.raises(BlobError) as exc:
                    parse_blob(bad_b)
                assert exc.value.status == Status.DSM_E_NONFINITE
                assert rt.load_status(bad_b) == Status.DSM_E_NONFINITE, (real, index, value)
            near = bytearray(blob)
            (old,) = struct.unpack_from(fmt, blob, at)
            struct.pack_into(fmt, near, at, old * 0.5)  # finite (ρ halved stays in (0, 1))
            assert rt.load_status(reseal(near)) == 0, (real, index)


def test_both_readers_refuse_a_gating_factor_without_a_positive_diagonal(auto_hoap2: Model) -> None:
    """A gating factor Λ_k whose diagonal entry is 0 or negative (Σ_k⁻¹ = Λ_kᵀΛ_k would not come from a
    Cholesky factor): dsm_field_load refuses it with DSM_E_FORMAT and parse_blob with DSM_E_FORMAT too;
    dsm_model_load, whose only rule on the section is finiteness, loads the blob. The entry is located from the
    documented layout (docs/blob-format.md): after the K·p gate means, Λ_0's packed (1, 1) entry is its third."""
    f = auto_hoap2.autonomous
    assert f is not None
    k, p = f.n_components, f.p
    for real in ("f64", "f32"):
        rt = runtime(real)
        size, fmt = (8, "<d") if real == "f64" else (4, "<f")
        blob = to_blob(auto_hoap2, real=real)
        start = len(to_blob(auto_hoap2, real=real, modulation="velocity")) - 4  # the section's first byte
        at = start + (k * p + 2) * size  # Λ_0 (1, 1): packed index 1·2/2 + 1 = 2
        (orig,) = struct.unpack_from(fmt, blob, at)
        assert orig == pytest.approx(f.gate_linv[0, 1, 1], rel=1e-6)
        for value in (0.0, -orig):
            bad = bytearray(blob)
            struct.pack_into(fmt, bad, at, value)
            bad_b = reseal(bad)
            with pytest.raises(BlobError) as exc:
                parse_blob(bad_b)
            assert exc.value.status == Status.DSM_E_FORMAT and "gate_linv" in str(exc.value)
            fld = rt.ffi.new("dsm_field *")
            assert rt.lib.dsm_field_load(fld, bad_b, len(bad_b)) == Status.DSM_E_FORMAT
            assert rt.load_status(bad_b) == 0
        assert rt.lib.dsm_field_load(rt.ffi.new("dsm_field *"), blob, len(blob)) == 0


@pytest.mark.parametrize("which", ["hoap2", "shape"])
def test_python_reproduction_descends_and_converges(which: str, auto_hoap2: Model, auto_shape: Model) -> None:
    """Along the controller's own closed loop (ideal plant θ ← θ_cmd), on every tick whose step no clamp
    changed (the step bound and the joint limits are a projection that may raise V, numerics.md §9), V_θ =
    ‖L_θᵀ(θ − g_θ)‖² falls by the guaranteed factor; every start reaches the goal."""
    model = auto_hoap2 if which == "hoap2" else auto_shape
    f = model.autonomous
    assert f is not None
    m = model.m
    factor = 0.5 * (1 + np.exp(-2 * f.eps)) if m > 0 else np.exp(-2 * f.eps)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(3):
        start = model.start[m:] + rng.normal(0, 0.1, model.n)
        goal = model.end[m:] + rng.normal(0, 0.03, model.n)
        if model.robot is not None:
            start, goal = model.robot.clamp(start), model.robot.clamp(goal)
        c = Controller(model)
        c.set_goal(theta=goal)
        th = start
        for _k in range(20 * model.n_steps):
            cmd, _ = c.step(th)
            r = c.last
            assert r is not None and r.gamma == 0.0 and not np.any(r.e)
            y0, y1 = (th - goal) @ f.L_theta, (cmd - goal) @ f.L_theta
            if np.array_equal(cmd, th + r.dtheta_raw):  # no clamp changed the step
                assert y1 @ y1 <= factor * (y0 @ y0) * (1 + 1e-12) + 1e-30
                checked += 1
            th = cmd
        assert np.max(np.abs(th - goal)) < 1e-6
    assert checked > 20 * model.n_steps  # most ticks are unclamped: the check is not vacuous


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("which", ["hoap2", "shape"])
def test_c_runtime_equals_reference(real: str, which: str, auto_hoap2: Model, auto_shape: Model) -> None:
    runtime(real)
    model = auto_hoap2 if which == "hoap2" else auto_shape
    m = model.m
    rng = np.random.default_rng(11)
    start = model.start[m:] + rng.normal(0, 0.1, model.n)
    goal = model.end[m:] + rng.normal(0, 0.03, model.n)
    if model.robot is not None:
        start, goal = model.robot.clamp(start), model.robot.clamp(goal)
    kw: dict[str, Any] = dict(start_theta=start, goal_theta=goal, modulation="autonomous",
                              n_ticks=3 * model.n_steps, perturb=(model.n_steps // 2, 0.05 * np.ones(model.n)))
    ref = reproduce(model, engine="python", **kw)
    got = reproduce_c(model, real=real, **kw)
    assert got.theta.shape == ref.theta.shape
    err = float(np.max(np.abs(got.theta - ref.theta)))
    span = float(np.max(np.ptp(ref.theta, axis=0)))
    assert span > 1e-3
    if real == "f64":
        assert err <= 1e-9, err
        for name in ("W", "xi_dot_d", "dtheta"):
            a, b = getattr(got, name), getattr(ref, name)
            assert np.max(np.abs(a - b)) <= 1e-8 * (np.max(np.abs(b)) + 1e-300) + 1e-12, name
    else:
        assert err <= F32_REL * span, (err, span)


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_c_tick_records_the_measured_hand_and_jacobian(real: str, auto_hoap2: Model) -> None:
    """An autonomous tick of the C runtime leaves x = FK(θ*) and J(θ*) in its intermediates (dsm_controller's
    xi_meas and jac, which a node reads for the hand error and a skill switch), as every mode's tick does;
    oracle: the robot description's FK and Jacobian in Python at the same postures (f64 1e-12, f32 1e-5)."""
    from dsmod.cruntime import CController

    rob = auto_hoap2.robot
    assert rob is not None
    c = CController(to_blob(auto_hoap2, real=real), real=real)
    c.set_goal(x=auto_hoap2.end[:3] + np.array([0.01, -0.01, 0.0]))
    rng = np.random.default_rng(5)
    tol = 1e-12 if real == "f64" else 1e-5
    for _ in range(20):
        th = rob.clamp(auto_hoap2.start[3:] + rng.normal(0, 0.3, auto_hoap2.n))
        c.step(th)
        assert c.last is not None
        np.testing.assert_allclose(c.last.x, rob.fk(th), rtol=0, atol=tol)
        np.testing.assert_allclose(c.last.J, rob.jacobian(th), rtol=0, atol=tol)


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_the_avoidance_stage_composes_with_the_field(auto_hoap2: Model, real: str) -> None:
    """Step 6b on the field's step (numerics.md §9, step 5), the bucket of hoap2_sim about the handle: both
    engines agree (double ≤ 1e-9 rad, float ≤ 1e-4 of the range) over runs from the model's start and from a
    start behind and below the handle where the stage acts; with the stage the hand sphere keeps out of the
    bucket body, which the field alone (avoidance off) drives it through."""
    import warnings

    from dsmod.core.obstacles import ObstacleGoalWarning, distance
    from test_obstacle_parity import HANDLE, START_BEHIND, bucket

    runtime(real)
    h = HANDLE.copy()
    obs = bucket(h, np.pi / 2)
    for start in (None, START_BEHIND):
        kw: dict[str, Any] = dict(goal_x=h, obstacles=obs, n_ticks=2 * auto_hoap2.n_steps)
        if start is not None:
            kw["start_theta"] = start
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ObstacleGoalWarning)
            ref = reproduce(auto_hoap2, engine="python", **kw)
            got = reproduce_c(auto_hoap2, real=real, **kw)
            bare = reproduce(auto_hoap2, engine="python", avoid=False, **kw)
        err = float(np.max(np.abs(got.theta - ref.theta)))
        span = float(np.max(np.ptp(ref.theta, axis=0)))
        assert err <= (1e-9 if real == "f64" else F32_REL * span), err
        assert np.any(ref.avoid_active > 0)
        if real == "f64":
            np.testing.assert_array_equal(got.avoid_active, ref.avoid_active)
        clear = [min(distance(obs[0], x[:3]) for x in t.x) - 0.01 for t in (ref, bare)]
        assert clear[0] > -1e-3 and clear[1] < -0.005, clear


def test_a_far_obstacle_leaves_the_field_step_bit_for_bit(auto_hoap2: Model) -> None:
    """With obstacles set but no control point within their influence, the stage returns the field's guarded
    step unchanged: the commands equal those of no obstacles bit for bit, in both engines."""
    from dsmod.cruntime import CController

    ob = Obstacle.sphere((0.3, 0.3, 0.3), 0.02)
    th = auto_hoap2.start[3:]
    for make in (lambda: Controller(auto_hoap2), lambda: CController(to_blob(auto_hoap2), real="f64")):
        with_ob, plain = make(), make()
        with_ob.set_obstacles([ob])
        a, b = th.copy(), th.copy()
        for _ in range(40):
            ca, _da = with_ob.step(a)
            cb, _db = plain.step(b)
            assert np.array_equal(ca, cb)
            a, b = ca, cb
        assert with_ob.last.avoid_active == 0 and np.isfinite(with_ob.last.min_clearance)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO / "host_tools")}
    return subprocess.run([sys.executable, "-m", "dsmod.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


def test_cli_train_export_reproduce(tmp_path: Path) -> None:
    demos = REPO / "data" / "demos" / "hoap2_reach"
    r = _cli("train", str(demos), "--robot", "hoap2", "-K", "2", "--modulation", "autonomous", "-o",
             str(tmp_path / "m.npz"), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    model = Model.load(tmp_path / "m.npz")
    assert model.modulation == "autonomous" and model.autonomous is not None
    r = _cli("export", str(tmp_path / "m.npz"), "-o", str(tmp_path / "p.bin"), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    pb = parse_blob((tmp_path / "p.bin").read_bytes())
    assert pb.version == 3 and pb.modulation == "autonomous"


def test_sim_lockstep_converges(loop_binaries: None, tmp_path: Path) -> None:
    """dsmod sim --modulation autonomous --lockstep: trained on the shipped bucket log at K = 3 (the field
    fitted with it), exported as version 3, run by dsm_node against the kinematic joint server: the hand
    converges to the handle; every command safe, no state or goal refused. (The run is made with the
    avoidance off: the field's straight approach goes through the bucket; with it on, see README.)"""
    out = tmp_path / "r.json"
    env = {**os.environ, "DSMOD_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(REPO / "host_tools")}
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--modulation", "autonomous", "-K", "3",
                        "--lockstep", "--avoid", "off", "--json", str(out)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert out.exists(), r.stdout + r.stderr
    assert "autonomous field" in r.stdout + r.stderr  # the model trained here, with its field
    res = json.loads(out.read_text())
    assert res["final_error"] < 1e-3 and res["at_handle"], res
    assert res["unsafe_commands"] == 0 and res["rejected_states"] == 0 and res["rejected_goals"] == 0
    assert res["timeouts"] == 0 and res["commands_checked"] >= res["ticks"]
