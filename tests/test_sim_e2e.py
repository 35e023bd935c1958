"""End to end over real LCM between separate processes (hoap2_sim + dsm_node + the orchestrator), in
lockstep, inside a private network namespace (``dsmod.loop.sim.run_sim``): trained on the shipped recorded
demonstrations (data/bucket/demos.lcmlog), the node grasps the bucket at new handle positions with the
modulation, and without it (γ0 = 0) it runs into the bucket (the paper's Fig. 8); its commands equal the Python
reference controller's, tick by tick, on the same joint states; a target switch, a push and a restart of
the joint server mid-movement; the shipped log and its regeneration.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dsmod import load_demos
from dsmod.core.controller import Controller
from dsmod.core.export import parse_blob, to_blob
from dsmod.core.train import train
from dsmod.loop.sim import SimResult, run_sim
from repo import REPO

SHIPPED = REPO / "data" / "bucket" / "demos.lcmlog"

# Handles inside the demonstrated range (x 0.088-0.100, y 0.107-0.123, z -0.031..-0.026 m) but at none of
# the demonstrated ones, and two moved 2-3 cm out of it.
INSIDE = [(0.095, 0.110, -0.029), (0.090, 0.120, -0.027), (0.099, 0.116, -0.030)]
MOVED = [(0.10, 0.15, -0.03), (0.12, 0.12, -0.03)]


@pytest.fixture(scope="module")
def model() -> Any:
    # the model `dsmod sim` trains by default (BIC over K)
    return train(load_demos(SHIPPED, robot="hoap2"), robot="hoap2")


@pytest.fixture(scope="module")
def blob(model: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("e2e") / "params.bin"
    p.write_bytes(to_blob(model, real="f64"))
    return p


def _run(blob: Path, **kw: Any) -> SimResult:
    """A run of the paper's controller: the node's obstacle avoidance off (the joint server still publishes
    the bucket), so that the numbers are those of the controller before the avoidance stage."""
    return run_sim(blob, **{"avoid": False, **kw})


# ---- the shipped demonstrations ----------------------------------------------------------------------
def test_shipped_log_is_read_by_dsmod() -> None:
    assert SHIPPED.stat().st_size < 1_000_000
    demos = load_demos(SHIPPED, robot="hoap2")
    assert len(demos) == 6
    for d in demos:
        assert d.n == 5 and d.m == 3 and 150 < len(d) < 300
        assert np.all(np.diff(d.t) > 0)
    # the teacher's hand ends near the handle it was shown (within the teacher's 1 cm jitter)
    ends = np.array([d.x[-1] for d in demos])
    assert np.all(np.linalg.norm(ends - [0.10, 0.12, -0.03], axis=1) < 0.03)


def test_recording_regenerates_the_shipped_log(loop_binaries: None, tmp_path: Path) -> None:
    from dsmod.loop.record import record_demos

    out = tmp_path / "two.lcmlog"
    summary = record_demos(out, n=2, seed=7)
    assert summary["read_back"] == 2
    again, shipped = load_demos(out), load_demos(SHIPPED)
    for a, b in zip(again, shipped[:2], strict=False):
        assert a.theta.shape == b.theta.shape
        np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)


# ---- Fig. 8: modulated grasp, unmodulated collision -----------------------------------------------------
@pytest.mark.parametrize("handle", INSIDE + MOVED)
def test_modulated_grasps_unmodulated_hits(loop_binaries: None, blob: Path, handle: tuple[float, ...]) -> None:
    # each run goes on to rest after the grasp: the hand rests on the bar it grasps without contact, and the
    # final error is the distance hand-handle at rest
    mod = _run(blob, handle=handle)
    assert mod.success and mod.outcome == "converged", mod.summary()
    assert mod.grasp_tick is not None and mod.grasp_tick < mod.ticks
    assert mod.contact_ticks == 0 and mod.max_penetration == 0.0 and mod.from_above and mod.orientation_ok
    assert mod.final_error < 0.001, mod.summary()
    assert np.linalg.norm(np.array(mod.hand_final) - handle) == pytest.approx(mod.final_error, abs=1e-9)
    assert mod.rejected_states == 0 and mod.timeouts == 0
    assert mod.unsafe_commands == 0 and mod.commands_checked >= mod.ticks  # checked as they arrived
    flat = _run(blob, handle=handle, gamma0=0.0)
    assert not flat.success, flat.summary()
    # the straight path goes through the bucket: contact, centimetres deep
    assert flat.contact_ticks > 50 and flat.max_penetration > 0.01, flat.summary()


# ---- parity with the reference, through the whole loop -------------------------------------------------
def test_node_commands_equal_reference(loop_binaries: None, blob: Path, model: Any) -> None:
    handle, switch_x = (0.10, 0.14, -0.03), (0.105, 0.13, -0.03)
    res = _run(blob, handle=handle, record=True, switch=[f"90:{','.join(map(str, switch_x))}"],
               perturb=["60:1=0.08,4=-0.05"], stop_on_grasp=False, max_ticks=400)
    tr = res.trace
    states, s_ut = np.array(tr["state_position"]), tr["state_utime"]
    cmds, c_ut = np.array(tr["command_position"]), tr["command_state_utime"]
    assert res.timeouts == 0 and res.rejected_states == 0
    assert len(cmds) == len(states) >= 300
    assert c_ut == s_ut, "every command answers the joint state of its tick"
    b = parse_blob(blob.read_bytes())
    ref = Controller(model, alpha=b.alpha, beta=b.beta, gamma0=b.gamma0, t_ref=b.t_ref, ik_iters=b.ik_iters,
                     ik_mu=b.ik_mu, ik_damping=b.ik_damping)
    ref.reset()
    ref.set_goal(x=handle)
    diff = np.empty(len(cmds))
    for k, (th, cmd) in enumerate(zip(states, cmds, strict=True)):
        if k == 90:
            ref.set_goal(x=switch_x)
        diff[k] = np.max(np.abs(ref.step(th)[0] - cmd))
    assert diff.max() <= 1e-9, f"node vs reference: {diff.max():.3g} rad at tick {int(diff.argmax())}"
    # the push reached the plant: the measured shoulder jumped at tick 60 (the servo pulls back within the
    # tick: about half of the 0.08 rad shows)
    jump = np.abs(np.diff(states[:, 1]))
    assert jump[59] > 0.02 and jump[59] > 3 * np.median(jump)


# ---- disturbances ------------------------------------------------------------------------------------------
def test_target_switch_ends_at_new_target(loop_binaries: None, blob: Path) -> None:
    new = (0.095, 0.13, -0.028)
    res = _run(blob, handle=(0.10, 0.15, -0.03), switch=[f"70:{','.join(map(str, new))}"], stop_on_grasp=False)
    assert res.outcome == "converged", res.summary()
    assert res.goal == new
    assert np.linalg.norm(np.array(res.hand_final) - new) < 0.003, res.summary()


def test_push_mid_movement_still_grasps(loop_binaries: None, blob: Path) -> None:
    res = _run(blob, handle=(0.10, 0.15, -0.03), perturb=["60:1=0.1,2=-0.1"])
    assert res.success and res.contact_ticks == 0 and res.final_error < 0.001, res.summary()


def test_stop_on_grasp_stops_at_the_first_grasp_flag(loop_binaries: None, blob: Path) -> None:
    full = _run(blob, handle=(0.10, 0.15, -0.03))
    first = _run(blob, handle=(0.10, 0.15, -0.03), stop_on_grasp=True)
    assert first.success and first.outcome == "grasp", first.summary()
    # lockstep is deterministic: the same first grasp tick, and there the hand is inside the grasp radius
    # (ticks counts the node's: it may have answered a state or two more before the loop stopped)
    assert first.grasp_tick == full.grasp_tick and 0 <= first.ticks - first.grasp_tick <= 2
    assert 0.005 < first.final_error <= 0.015 and full.final_error < first.final_error


def test_joint_server_restart_holds_then_continues(loop_binaries: None, blob: Path, hoap2: Any) -> None:
    res = _run(blob, handle=(0.10, 0.15, -0.03), restart_sim_at=60, timeout_ms=150, record=True)
    assert any("restarted" in n for n in res.notes)
    assert res.timeouts == 1 and res.holding_ticks >= 1, res.summary()
    assert 2 in res.trace["status_state"]  # HOLDING was reported
    assert res.trace["status_state"][-1] == 1  # and RUNNING again
    assert res.success, res.summary()
    # every command, held or not, is finite, within the limits and one velocity step from its state
    states = dict(zip(res.trace["state_utime"], res.trace["state_position"], strict=True))
    lo, hi = hoap2.lower + hoap2.limit_margin, hoap2.upper - hoap2.limit_margin
    step = hoap2.vmax * 0.01 + 1e-12
    for u, cmd in zip(res.trace["command_state_utime"], res.trace["command_position"], strict=True):
        c = np.array(cmd)
        assert np.all(np.isfinite(c)) and np.all(c >= lo - 1e-12) and np.all(c <= hi + 1e-12)
        assert np.all(np.abs(c - states[u]) <= step)


# ---- the command line -------------------------------------------------------------------------------------
def test_dsmod_sim_default_run(loop_binaries: None, blob: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--blob", str(blob), "--avoid", "off", "--json",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["success"] is True and res["handle"] == [0.10, 0.15, -0.03]
    assert res["outcome"] == "converged" and res["contact_ticks"] == 0
    assert "GRASP" in r.stdout


def test_dsmod_sim_compare_default_path(loop_binaries: None, tmp_path: Path) -> None:
    # the README's main command: no options but --compare (and --json here): train on the shipped log,
    # export, run the moved handle with and without modulation, side by side
    out = tmp_path / "cmp.json"
    env = {**os.environ, "DSMOD_CACHE_DIR": str(tmp_path / "cache")}  # an empty model cache: it trains
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--compare", "--avoid", "off", "--json", str(out)],
                       capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    for step in ("training on", "cached the trained model", "exported the parameter blob", "running the loop"):
        assert step in r.stderr, r.stderr
    d = json.loads(out.read_text())
    mod, flat = d["modulated"], d["unmodulated"]
    assert d["handle"] == [0.10, 0.15, -0.03] and d["gamma0"] == mod["gamma0"] > 0 and flat["gamma0"] == 0
    assert mod["success"] is True and mod["contact_ticks"] == 0 and mod["final_error"] < 0.001
    assert flat["success"] is False and flat["contact_ticks"] > 50 and flat["max_penetration"] > 0.01
    table = r.stdout
    for row in ("success (grasp)", "final error [mm]", "contact ticks", "max penetration [mm]", "ticks",
                "deadline misses"):
        assert row in table
    line = next(ln for ln in table.splitlines() if ln.startswith("contact ticks"))
    assert line.split()[-2:] == ["0", str(flat["contact_ticks"])]


def test_realtime_run(loop_binaries: None, blob: Path) -> None:
    # Real time: the node on its own 10 ms timer (absolute deadlines), the joint server on its own clock.
    # A command answers a state up to one tick old; the joint server anchors its reference to the time of
    # that state (hoap2_sim/README.md, "Servo"), so the outcome does not depend on the phase of the two
    # clocks. Measured: 10 of 10 real-time runs grasp and rest at the handle (see the report); asserted
    # here for one run, with a generous bound on the final error.
    res = _run(blob, lockstep=False, max_ticks=800)
    assert res.outcome in ("converged", "tick_limit"), res.summary()
    assert res.ticks >= 300 and res.rejected_states == 0 and res.timeouts == 0, res.summary()
    assert res.success and res.contact_ticks == 0, res.summary()
    assert res.final_error < 0.003, res.summary()


# ---- obstacles -----------------------------------------------------------------------------------------
def _hand_and_links(theta: np.ndarray, robot: Any) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The hand (FK) and the arm's two distal segments (shoulder → elbow, elbow → hand) of a posture."""
    o = robot.frames(theta)[0]
    hand = robot.fk(theta)[:3]
    return hand, [(o[1], o[4]), (o[4], hand)]


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _control_points(theta: np.ndarray, robot: Any) -> list[np.ndarray]:
    """The control points of docs/numerics.md §8 for the Hoap2 arm, from the FK: 1/3, 2/3 and 3/3 along the
    upper arm and along the forearm (the last one the hand)."""
    _, links = _hand_and_links(theta, robot)
    return [a + f * (b - a) for a, b in links for f in (1 / 3, 2 / 3, 1.0)]


def test_default_run_avoids_the_scene(loop_binaries: None, blob: Path) -> None:
    """By default the node's avoidance is on and uses the objects the joint server publishes (the bucket's),
    and the run still grasps at the default handle."""
    res = run_sim(blob)
    assert res.avoid is True and res.obstacles == ()
    assert res.obstacles_used >= 1 and res.min_clearance is not None, res.summary()
    assert res.success and res.contact_ticks == 0 and res.unsafe_commands == 0, res.summary()


def test_obstacle_on_the_hands_path_is_avoided(loop_binaries: None, blob: Path, tmp_path: Path, hoap2: Any) -> None:
    """A sphere (r = 1 cm) centred on the hand's path of the default run, 30 % along it (where neither the
    starting nor the final arm is near it): with --avoid off the hand goes through it (the path is the
    same: the obstacle does not change the controller) and the joint server reports contact; with the
    default avoidance the hand and every control point of the two distal links (numerics.md §8) stay
    outside it (distances from the FK of every measured state, the oracle), and the result reports the
    obstacle, the node's count and its clearance. (The deflected arm may then meet the bucket: what the
    joint server's contact count says with avoidance on is not asserted here.)"""
    plain = _run(blob, record=True)
    states = np.asarray(plain.trace["state_position"])
    hand = np.array([hoap2.fk(t)[:3] for t in states])
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(hand, axis=0), axis=1))]
    c = hand[int(np.argmax(along >= 0.3 * along[-1]))]
    r = 0.01
    for th in (states[0], states[-1]):  # the arm at the start and at the end is clear of it
        _, links = _hand_and_links(th, hoap2)
        assert min(_seg_dist(c, a, b) for a, b in links) > r + 0.02
    ob = f"sphere:{c[0]:.6f},{c[1]:.6f},{c[2]:.6f},{r}"
    out = {}
    for avoid in ("off", "on"):
        js = tmp_path / f"{avoid}.json"
        p = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--blob", str(blob), "--obstacle", ob,
                            "--avoid", avoid, "--record", "--json", str(js)], capture_output=True, text=True,
                           timeout=180)
        assert p.returncode in (0, 1) and "error" not in p.stderr, p.stderr
        out[avoid] = d = json.loads(js.read_text())
        assert d["avoid"] is (avoid == "on") and len(d["obstacles"]) == 1 and "obstacles 1 (avoid" in p.stdout
        th = np.asarray(d["trace"]["state_position"])
        d["hand_clearance"] = min(float(np.linalg.norm(hoap2.fk(t)[:3] - c)) - r for t in th)
        d["point_clearance"] = min(float(np.linalg.norm(q - c)) - r for t in th for q in _control_points(t, hoap2))
    off, on = out["off"], out["on"]
    # through it: the default path (no contact of its own) gets the joint server's contact with the sphere
    assert plain.contact_ticks == 0 and off["contact_ticks"] > 0 and off["hand_clearance"] < 0, off["hand_clearance"]
    assert off["obstacles_used"] == 0 and off["min_clearance"] is None  # avoidance off: the node uses none
    assert on["hand_clearance"] > 0 and on["point_clearance"] > 0, (on["hand_clearance"], on["point_clearance"])
    assert on["obstacles_used"] >= 1 and on["min_clearance"] is not None
    assert on["unsafe_commands"] == 0


def test_unreachable_handle_says_why(loop_binaries: None, blob: Path, tmp_path: Path) -> None:
    """A handle the arm cannot reach within its joint limits (inside its reach sphere): a warning before the
    run and the IK residual in the result, text and JSON, equal to the C runtime's IK on the same blob
    (dsm_ik, the node's own code: the oracle)."""
    from dsmod.cruntime.binding import load

    handle = (0.3, 0.0, -0.1)
    js = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--blob", str(blob), "--handle",
                        ",".join(map(str, handle)), "--max-ticks", "60", "--json", str(js)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    d = json.loads(js.read_text())
    _, residual = load("f64").model(blob.read_bytes()).ik(handle)
    assert d["ik_residual"] == pytest.approx(residual, rel=1e-9, abs=1e-12) and residual > 0.05
    err = p.stderr.splitlines()
    warn = [i for i, ln in enumerate(err) if ln.startswith("dsmod: warning:")]
    run = [i for i, ln in enumerate(err) if "running the loop" in ln]
    assert len(warn) == 1 and run and warn[0] < run[0], p.stderr  # before the run
    assert "out of reach within the joint limits" in err[warn[0]] and f"{1000 * residual:.1f} mm" in err[warn[0]]
    assert f"IK residual {1000 * residual:.1f} mm" in p.stdout, p.stdout


# ---- outcome on the physics plant, progress of --compare, the float node ---------------------------------
@pytest.mark.parametrize("servo", ["default", "sagging"])
def test_physics_run_at_rest_is_converged(loop_binaries: None, blob: Path, servo: str) -> None:
    """On MuJoCo a grasp that has come to rest is "converged", before the tick limit, judged by the measured
    motion: with the default servo (gravity feed-forward, integral action) and with the PD servo that sags
    under gravity (--servo-gravity off --servo-ki 0), where the node keeps commanding against the sag while
    the arm stands still (measured: 3.4e-3 rad per tick to the tick limit, reported as tick_limit before);
    the measured joint states of its last ticks (the trace, the oracle) move less than CONVERGED_DTHETA."""
    from dsmod.loop.sim import CONVERGED_DTHETA, CONVERGED_TICKS

    sag = ["--servo-gravity", "off", "--servo-ki", "0"] if servo == "sagging" else []
    try:
        res = _run(blob, physics="mujoco", record=True, sim_args=sag)
    except ValueError as exc:  # hoap2_sim built without MuJoCo
        pytest.skip(f"no physics backend: {exc}")
    assert res.success and res.outcome == "converged", res.summary()
    assert res.ticks < 4 * res.T
    states = np.asarray(res.trace["state_position"])
    steps = np.abs(np.diff(states[-CONVERGED_TICKS - 1:], axis=0)).max(axis=1)
    assert np.all(steps < CONVERGED_DTHETA), steps
    if servo == "sagging":  # the node still commands against the sag: its step never came down to the bound
        assert np.abs(np.asarray(res.trace["command_velocity"])[-1]).max() * 0.01 > 100 * CONVERGED_DTHETA


def test_compare_progress_lines_are_whole(loop_binaries: None, blob: Path) -> None:
    """--compare's progress: every stderr line is one message of its own (``dsmod sim: ...``), and each run
    says which it is."""
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--compare", "--blob", str(blob), "--avoid", "off"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines and all(ln.startswith(("dsmod sim: ", "dsmod: warning: ")) for ln in lines), lines
    assert all(ln.count("dsmod") == 1 for ln in lines), lines
    running = [ln for ln in lines if "running the loop" in ln]
    assert len(running) == 2 and "(modulated)" in running[0] and "(unmodulated)" in running[1], running


def test_float_blob_runs_on_the_float_node(loop_binaries: None, model: Any, blob: Path, tmp_path: Path) -> None:
    """An f32 blob (the board's precision) runs on dsm_node_f32, picked by the blob's real type, and grasps
    like the f64 one at the default handle: same outcome, final error within a millimetre, first grasp flag
    within a few ticks."""
    f32 = tmp_path / "params_f32.bin"
    f32.write_bytes(to_blob(model, real="f32"))
    a, b = _run(blob), _run(f32)
    assert (a.node, a.real, b.node, b.real) == ("dsm_node", "f64", "dsm_node_f32", "f32")
    assert b.success and b.outcome == a.outcome == "converged" and b.contact_ticks == 0, b.summary()
    assert abs(b.final_error - a.final_error) < 1e-3 and b.unsafe_commands == 0
    assert a.grasp_tick is not None and b.grasp_tick is not None and abs(b.grasp_tick - a.grasp_tick) <= 3
