"""The physics backend of the joint server (``hoap2_sim --physics mujoco``) over real LCM, in lockstep, inside a
private network namespace.

Like tests/test_sim_server.py (whose client and path helpers this reuses) the file is both the pytest suite and
the driver: each scenario runs as ``python test_mujoco_sim.py SCENARIO BINARY`` inside one shared namespace,
writes the model with dsmod.loop.mjcf, starts its own server, drives it and prints a JSON record. Oracles:
the robot description's FK (dsmod.core.robot), the commanded postures, a noise-free twin run, the cited
thresholds (hoap2_sim/README.md "Physics backend").
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from netns import Scenarios, module_namespace
from test_sim_server import HANDLE, H, SimClient, above_path, find_binary, ik_path, min_jerk, rec

# documented bounds (hoap2_sim/README.md, "Physics backend")
HOLD_ERROR_RAD = 0.01  # servos holding a posture under gravity: |q - q_cmd| after 1 s
AT_REST_RAD = 1e-9  # the default servo (gravity feed-forward) at rest at its command: no sag
BUCKET_REST_M = 1e-4  # a bucket left alone moves less than this over 5 s
GRASP_DISPLACEMENT_M = 0.005  # hoap2_sim's default --grasp-max-displacement
FAR_HANDLE = np.array([0.10, 0.30, -0.03])  # a bucket out of the arm's way
# the servos of the physics backend (hoap2_sim/README.md, "Physics backend"): the default (PD + gravity
# feed-forward + integral action), the PD servo it replaced, gravity feed-forward alone, and a feed-forward
# with half the model's gravity (a mass model error) with and without the integral action
SERVOS = {"default": [], "pd": ["--servo-gravity", "off", "--servo-ki", "0"], "gravity": ["--servo-ki", "0"],
          "model_error": ["--servo-gravity-scale", "0.7"],
          "model_error_pd": ["--servo-gravity-scale", "0.7", "--servo-ki", "0"]}
MODEL_ERROR_SCALE = 0.7  # the feed-forward's gravity in the model_error servos: 30 % short
KP = 200.0  # N·m/rad, dsmod.loop.mjcf.ServoGains
# a posture where the PD servo sags most (waist bent forward, upper arm raised): the static solution of
# kp·(r − q) = G(q) leaves the hand 4.8 mm below FK(r)
SAG_POSTURE = np.array([1.4, -1.2, 0.2, 0.0, -0.3])
WELD_OFFSET = 0.002  # rad: a command off the welded joint by less than the integral's zone (5 mrad)
# an infeasible pair of the experiment's 3 x 3 grid (handle (0.07, 0.12), new start 7 of seed 11): the hand
# starts under the bucket, in its footprint at the table top
UNDER_HANDLE = np.array([0.07, 0.12, -0.03])
UNDER_START = np.array([-0.006585358652345774, 1.4147977515684895, -0.0075, 0.10716101577525725,
                        -0.48903591556651527])


def _mjcf(robot: str = "hoap2") -> str:
    from dsmod.loop.mjcf import write_mjcf

    path = Path(tempfile.mkdtemp(prefix="dsmod-mjcf-")) / f"{robot}.xml"
    return str(write_mjcf(path, robot))


def _client(binary: str, *args: str) -> SimClient:
    return SimClient(binary, "--physics", "mujoco", "--mjcf", _mjcf(), *args)


def _prec(s: Any, t: Any, n: int) -> dict[str, Any]:
    r = rec(s, t, n)
    r.update(disp=t.bucket_displacement, tilt=t.bucket_tilt, force=t.peak_contact_force)
    return r


def _hold(c: SimClient, q: np.ndarray, ticks: int) -> list[dict[str, Any]]:
    return [_prec(c.step(q), c.task(), c.n) for _ in range(ticks)]


def _reset(c: SimClient, handle: np.ndarray, posture: np.ndarray | None = None) -> None:
    ctl = c.dsm.sim_control_t
    c.control(ctl.CMD_RESET, handle=handle, posture=posture)
    c.wait_until(lambda s, t: np.allclose(t.handle_position, handle, atol=0)
                 and (posture is None or np.allclose(s.position[: c.n], posture, atol=1e-12)))


def scenario(name: str, binary: str) -> dict[str, Any]:  # noqa: C901 - a dispatch of small scenarios
    from dsmod import msg as dsm
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    rest = rob.rest.copy()
    out: dict[str, Any] = {}
    if name == "rest":  # hold the rest posture for 5 s beside the bucket
        c = _client(binary)
        out = {"traj": _hold(c, rest, 500), "cmd": list(rest)}
    elif name == "hold_out":  # the arm out forward and down, bucket out of the way
        c = _client(binary)
        q_out = np.array([0.2, 0.6, 0.3, 0.0, -0.5])
        _reset(c, FAR_HANDLE, q_out)
        out = {"traj": _hold(c, q_out, 200), "cmd": list(q_out)}
    elif name in ("grasp", "grasp_again"):  # down onto the handle from above (the kinematic suite's path)
        c = _client(binary)
        path = ik_path(above_path(rob.fk(rest), HANDLE), [60, 60, 70], rest)
        out = {"traj": [_prec(r_s, c.task(r_s), c.n) for r_s in _play_states(c, path, 40)]}
    elif name == "through":  # straight in joint space to the grasp posture: through the bucket wall
        c = _client(binary)
        goal = ik_path(above_path(rob.fk(rest), HANDLE), [60, 60, 70], rest)[-1]
        s = min_jerk(np.arange(0, 151) / 150)[:, None]
        path = rest + (goal - rest) * s
        out = {"traj": [_prec(r_s, c.task(r_s), c.n) for r_s in _play_states(c, path, 60)]}
    elif name == "faults":
        c = _client(binary)
        _reset(c, FAR_HANDLE)
        base = _hold(c, rest, 50)
        c.perturb(dsm.perturbation_t.KIND_OFFSET, offset=np.eye(5)[3] * 0.05)  # an impulse on the arm yaw
        out["impulse"] = _hold(c, rest, 60)
        c.perturb(dsm.perturbation_t.KIND_OFFSET, offset=np.eye(5)[2] * 0.1, duration=0.05)  # a force for 50 ms
        out["force"] = _hold(c, rest, 60)
        here = np.array(out["force"][-1]["q"])
        c.perturb(dsm.perturbation_t.KIND_HOLD, hold=[0, 1, 0, 0, 0], duration=0.2)
        target = rest + np.array([0.0, 0.1, 0.1, 0.0, 0.0])
        out["hold"] = _hold(c, target, 20)
        out["release"] = _hold(c, target, 40)
        out.update(base=base, held_at=list(here), target=list(target), rest=list(rest))
    elif name in ("latency0", "latency3"):
        c = _client(binary, "--command-latency", "0" if name == "latency0" else "3")
        _reset(c, FAR_HANDLE)
        target = rest + np.eye(5)[4] * -0.3
        out = {"traj": _hold(c, target, 40), "start": list(rest), "target": list(target)}
    elif name in ("noise", "noise_free"):
        c = _client(binary, *(["--joint-noise", "0.002", "--seed", "7"] if name == "noise" else []))
        out = {"traj": _hold(c, rest, 300)}
    elif name.startswith("posture_"):  # SAG_POSTURE held 2 s with the servo SERVOS[suffix]
        c = _client(binary, *SERVOS[name.removeprefix("posture_")])
        _reset(c, FAR_HANDLE, SAG_POSTURE)
        out = {"traj": _hold(c, SAG_POSTURE, 200), "cmd": list(SAG_POSTURE)}
    elif name.startswith("weld_"):  # the shoulder welded for 0.6 s while commanded 2 mrad away, then released
        c = _client(binary, *SERVOS[name.removeprefix("weld_")])
        _reset(c, FAR_HANDLE)
        out["before"] = _hold(c, rest, 100)
        target = rest + np.eye(5)[1] * WELD_OFFSET
        c.perturb(dsm.perturbation_t.KIND_HOLD, hold=[0, 1, 0, 0, 0], duration=0.6)
        out["hold"] = _hold(c, target, 60)
        out["release"] = _hold(c, target, 100)
        out.update(target=list(target), rest=list(rest))
    elif name == "ejected":  # a start with the hand under the bucket: the reset's settle throws the bucket off
        c = _client(binary)
        _reset(c, UNDER_HANDLE, UNDER_START)
        out = {"traj": _hold(c, UNDER_START, 300)}
    else:
        raise SystemExit(f"unknown scenario {name}")
    out["rc"], out["stderr"] = c.quit()
    return out


def _play_states(c: SimClient, path: np.ndarray, hold_ticks: int) -> list[Any]:
    """play() of the kinematic suite, keeping the states (their task status is in c.tasks)."""
    states = []
    for k in range(1, len(path)):
        states.append(c.step(path[k], (path[k] - path[k - 1]) / H))
    for _ in range(hold_ticks):
        states.append(c.step(path[-1]))
    return states


# ==== pytest side =======================================================================================
BINARY = find_binary()
pytestmark = pytest.mark.skipif(BINARY is None, reason="hoap2_sim not built (cmake --build --preset host)")


ns = pytest.fixture(scope="module")(module_namespace)
run = Scenarios(__file__, str(BINARY), timeout=300)


def q(traj: list[dict]) -> np.ndarray:
    return np.array([r["q"] for r in traj])


@pytest.mark.parametrize("robot", ["hoap2", "hoap2_bimanual"])
def test_model_fk_in_the_server_equals_the_description(robot: str) -> None:
    from dsmod.core.robot import load_robot

    rob = load_robot(robot)
    rng = np.random.default_rng(3)
    qs = rng.uniform(rob.lower, rob.upper, size=(100, rob.n_joints))
    with tempfile.TemporaryDirectory() as tmp:
        from dsmod.loop.mjcf import write_mjcf

        mj = write_mjcf(Path(tmp) / "m.xml", robot)
        p = subprocess.run([str(BINARY), "--robot", robot, "--physics", "mujoco", "--mjcf", str(mj), "--fk"],
                           input="\n".join(" ".join(repr(float(v)) for v in row) for row in qs), text=True,
                           capture_output=True, timeout=60, check=True)
    got = np.array([[float(v) for v in line.split()] for line in p.stdout.splitlines()])
    assert got.shape == (100, 3 * rob.n_effectors)
    assert np.abs(got - rob.fk(qs)).max() < 1e-9


def test_servos_hold_the_arm_under_gravity_and_a_bucket_left_alone_stays_put(ns: Any) -> None:
    r = run(ns, "rest")
    traj = r["traj"]
    assert len(traj) == 500  # 5 s of lockstep ticks
    err = np.abs(q(traj)[100:] - r["cmd"]).max()
    assert err < AT_REST_RAD  # the gravity feed-forward holds it where it is commanded (the PD servo sagged 5.9 mrad)
    assert max(t["disp"] for t in traj) < BUCKET_REST_M
    assert traj[-1]["contact_ticks"] == 0 and traj[-1]["force"] == 0.0
    assert r["rc"] == 0
    out = run(ns, "hold_out")
    err_out = np.abs(q(out["traj"])[100:] - out["cmd"]).max()
    assert err_out < AT_REST_RAD  # (the PD servo: 1.8 mrad)
    # the published hand is the description's FK of the published joints
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    last = out["traj"][-1]
    assert np.abs(rob.fk(np.array(last["q"])) - last["hand"]).max() < 1e-9


def test_grasp_from_above_is_judged_physically(ns: Any) -> None:
    traj = run(ns, "grasp")["traj"]
    end = traj[-1]
    assert end["grasp"] and end["at"] and end["above"] and end["orient"]
    assert end["disp"] < GRASP_DISPLACEMENT_M
    assert end["dist"] < 0.015


def test_a_path_through_the_bucket_pushes_it_and_is_no_grasp(ns: Any) -> None:
    traj = run(ns, "through")["traj"]
    end = traj[-1]
    assert max(t["disp"] for t in traj) > GRASP_DISPLACEMENT_M  # the arm shoved the bucket
    assert end["contact_ticks"] > 0 and end["force"] > 1.0  # newtons
    assert not end["grasp"]


def test_lockstep_physics_is_deterministic(ns: Any) -> None:
    a, b = run(ns, "grasp")["traj"], run(ns, "grasp_again")["traj"]
    assert a == b  # every published number of every tick (the client fixes --utime-base)
    assert len(a) == 190 + 40


def test_faults_are_forces_and_holds_are_welds(ns: Any) -> None:
    r = run(ns, "faults")
    rest = np.array(r["rest"])
    base = q(r["base"])[-1]
    imp = q(r["impulse"])
    dev = np.abs(imp[:, 3] - base[3])
    assert 0.0005 < dev.max() < 0.05  # the stiff servo resists: far less than the free joint's 0.05 rad per tick
    assert dev[-1] < 0.002  # and pulls it back
    force = q(r["force"])
    assert np.abs(force[:, 2] - base[2]).max() > 0.001  # pushed while the force lasts (5 ticks) ...
    assert np.abs(force[10:, 2] - base[2]).max() < 0.002  # ... then back
    assert np.abs(force[-1] - rest).max() < HOLD_ERROR_RAD
    held = q(r["hold"])
    assert np.abs(held[:, 1] - r["held_at"][1]).max() < 1e-3  # welded while commanded 0.1 rad away
    assert held[-1, 2] - r["held_at"][2] > 0.05  # the other joint follows the command
    rel = q(r["release"])
    assert abs(rel[-1, 1] - r["target"][1]) < HOLD_ERROR_RAD  # released: it goes to the command


def test_command_latency_delays_the_command_by_whole_ticks(ns: Any) -> None:
    a, b = q(run(ns, "latency0")["traj"]), q(run(ns, "latency3")["traj"])
    start = np.array(run(ns, "latency0")["start"])
    assert abs(a[2, 4] - start[4]) > 0.02  # moving by tick 3 without latency
    assert np.abs(b[:3, 4] - start[4]).max() < 0.003  # with 3 ticks of latency only gravity's sag
    # the same motion three ticks later (the initial sag differs by those ticks)
    assert np.abs(b[3 + 5 : 40, 4] - a[5:37, 4]).max() < 0.005


def test_joint_noise_is_on_the_sensed_positions_only(ns: Any) -> None:
    noisy, clean = q(run(ns, "noise")["traj"]), q(run(ns, "noise_free")["traj"])
    d = noisy - clean  # the same physics (commands do not depend on the state): the difference is the noise
    assert abs(float(d.std()) - 0.002) < 0.0003
    assert abs(float(d.mean())) < 0.0003
    hand_noisy = np.array([t["hand"] for t in run(ns, "noise")["traj"]])
    hand_clean = np.array([t["hand"] for t in run(ns, "noise_free")["traj"]])
    assert np.array_equal(hand_noisy, hand_clean)  # the task status is of the true state


def test_fig8_scene_unmodulated_pushes_the_bucket_modulated_grasps_it() -> None:
    """Fig. 8's scene (dsmod figures bucket_scene: the moved handle, the start away from rest, γ0 = 2 vs 0)
    through the whole loop, dsm_node + hoap2_sim --physics mujoco, each in its own namespace."""
    from netns import netns_available

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    from dsmod.apps.figures import DEFAULT_GAMMA0, SCENE_START_OFFSET
    from dsmod.core.robot import load_robot
    from dsmod.loop.sim import run_compare

    rob = load_robot("hoap2")
    start = rob.clamp(rob.rest + np.asarray(SCENE_START_OFFSET))
    cmp = run_compare(gamma0=DEFAULT_GAMMA0, start_posture=start.tolist(), physics="mujoco", sim_bin=BINARY,
                      avoid=False)  # the paper's controller (Fig. 8's numbers: no obstacle avoidance)
    mod, flat = cmp["modulated"], cmp["unmodulated"]
    assert mod.physics == flat.physics == "mujoco"
    # modulated: a physical grasp; the bucket may be brushed on the way (measured: 1 contact tick, 1.3 N,
    # 0.0 mm; with the PD servo, which sags under gravity: 7-8 contact ticks, 2.5 N, 0.2-0.26 mm) but stays put
    assert mod.success and mod.bucket_displacement < 0.001
    assert not flat.success and flat.bucket_displacement > 0.01  # shoved by centimetres (measured 39 mm)
    assert flat.contact_ticks > mod.contact_ticks and flat.bucket_displacement > 10 * mod.bucket_displacement


def test_experiment_passes_the_physics_to_every_loop_run() -> None:
    from dsmod.apps import experiment as E
    from dsmod.core.train import train
    from dsmod.loop.lcmlog import load_demos
    from dsmod.loop.sim import DEFAULT_DEMOS

    seen: list[str] = []
    seen_peer: list[str] = []

    class Res:
        success, outcome, ticks, grasp_tick, final_error = True, "converged", 10, 5, 0.001
        contact_ticks, max_penetration, at_handle, from_above, orientation_ok = 0, 0.0, True, True, True
        deadline_misses, wall_time_s, bucket_displacement = 0, 0.0, 0.0012

    def fake(**kw: Any) -> Res:
        seen.append(kw["physics"])
        return Res()

    def fake_peer(traj: Any, tick: float, handle: Any, start: Any, **kw: Any) -> dict[str, Any]:
        seen_peer.append(kw.get("physics", "kinematic"))
        return {"success": True, "grasp_tick": 5, "ticks": 10, "final_error": 0.001, "contact_ticks": 0,
                "max_penetration": 0.0, "at_handle": True, "from_above": True, "orientation_ok": True,
                "bucket_displacement": 0.0034}

    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    res = E.run_bucket_experiment(grid=(1, 1), n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer,
                                  model=model, parts=("rows", "peer"), physics="mujoco")
    assert seen and set(seen) == {"mujoco"}
    assert seen_peer and set(seen_peer) == {"mujoco"}  # both peers, each start, on the physics plant
    assert res["meta"]["physics"] == "mujoco"
    assert all(r.bucket_displacement == 0.0012 for r in res["runs"]["rows"])
    assert all(r.bucket_displacement == 0.0034 for r in res["runs"]["peer"])
    assert "Joint server: **physics**" in E.render_markdown(res)
    seen_peer.clear()
    E.run_bucket_experiment(grid=(1, 1), n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer,
                            model=model, parts=("peer",))
    assert seen_peer and set(seen_peer) == {"kinematic"}  # the default plant passes nothing new


def test_the_dmp_peer_plays_on_the_physics_plant() -> None:
    """The joint-space DMP peer at the experiment's central handle from rest, played through hoap2_sim
    --physics mujoco: a physical grasp, the hand where FK of the last sample puts it (the servo holds it there),
    and the same trajectory through an extra object (a model body of the MJCF the playback writes) touches it."""
    from netns import netns_available

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    from dsmod.apps.peer import fit_dmp, run_joint_trajectory
    from dsmod.core.controller import ik
    from dsmod.core.obstacles import Obstacle
    from dsmod.core.robot import load_robot
    from dsmod.loop.lcmlog import load_demos
    from dsmod.loop.sim import DEFAULT_DEMOS

    rob = load_robot("hoap2")
    demos = load_demos(DEFAULT_DEMOS, robot="hoap2")
    n_steps, tick = 214, 0.01
    handle = np.array([0.10, 0.12, -0.03])
    goal = ik(rob, handle, np.mean([np.asarray(d.theta[-1], dtype=float) for d in demos], axis=0))
    traj = fit_dmp(demos, n_steps, tick).trajectory(rob.rest, goal)
    r = run_joint_trajectory(traj, tick, handle.tolist(), rob.rest.tolist(), physics="mujoco")
    assert r["success"] and r["contact_ticks"] == 0
    assert r["bucket_displacement"] < GRASP_DISPLACEMENT_M
    oracle = float(np.linalg.norm(rob.fk(traj[-1])[:3] - handle))  # where the last sample puts the hand
    assert abs(r["final_error"] - oracle) < 1e-3, (r["final_error"], oracle)
    mid = rob.fk(traj[n_steps // 2])[:3]  # a ball on the hand's way, half-way through
    ball = Obstacle.sphere((float(mid[0]), float(mid[1]), float(mid[2])), 0.01)
    rb = run_joint_trajectory(traj, tick, handle.tolist(), rob.rest.tolist(), physics="mujoco", obstacles=[ball])
    assert rb["contact_ticks"] > 0 and not rb["success"]


def _static_sag(r: np.ndarray, share: float) -> np.ndarray:
    """The posture where a PD servo commanded to r holds ``share`` of the robot's gravity: the solution of
    kp·(r − q) = share·G(q), G from MuJoCo's own inverse dynamics (qfrc_bias at rest, Python bindings) of the
    model dsmod.loop.mjcf writes, by fixed-point iteration (a contraction: |∂G/∂q|/kp < 0.1)."""
    import mujoco
    from dsmod.core.robot import load_robot
    from dsmod.loop.mjcf import mjcf_xml

    rob = load_robot("hoap2")
    m = mujoco.MjModel.from_xml_string(mjcf_xml("hoap2"))
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(j).id] for j in rob.joint_names]
    dadr = [m.jnt_dofadr[m.joint(j).id] for j in rob.joint_names]
    qq = r.copy()
    for _ in range(60):
        d.qpos[qadr] = qq
        mujoco.mj_forward(m, d)
        qq = r - share * d.qfrc_bias[dadr] / KP
    return qq


def test_a_posture_held_under_gravity_ends_at_its_command_and_the_pd_servo_sags(ns: Any) -> None:
    """SAG_POSTURE (waist bent 1.4 rad forward, the upper arm raised) held 2 s. The default servo and gravity
    feed-forward alone stand at the command; the PD servo (the servo before the feed-forward) stands where
    kp·(r − q) = G(q) (MuJoCo's inverse dynamics in Python, the oracle): 14.1 mrad down at the waist, the hand
    4.8 mm from FK of the command. A feed-forward 30 % short is made up by the integral action; without it the
    joints stand where the PD servo holds the missing 30 %."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    want = rob.fk(SAG_POSTURE)
    hand = {}
    for servo in SERVOS:
        traj = run(ns, f"posture_{servo}")["traj"]
        hand[servo] = float(np.linalg.norm(np.array(traj[-1]["hand"]) - want))
        last = q(traj)[-1]
        if servo in ("default", "gravity"):
            assert np.abs(q(traj)[100:] - SAG_POSTURE).max() < AT_REST_RAD, servo
        elif servo == "model_error":  # the integral has taken up the missing 30 % by the end of 2 s
            assert np.abs(last - SAG_POSTURE).max() < 1e-6
        else:
            share = 1.0 if servo == "pd" else 1.0 - MODEL_ERROR_SCALE
            assert np.abs(last - _static_sag(SAG_POSTURE, share)).max() < 1e-9, servo
    assert max(hand["default"], hand["gravity"], hand["model_error"]) < 1e-5  # m: within 3 mm by far
    assert hand["pd"] > 0.003  # the PD servo does not (measured 4.8 mm)
    assert 0.001 < hand["model_error_pd"] < hand["pd"]


def test_a_weld_does_not_wind_the_integral_up(ns: Any) -> None:
    """The shoulder welded (KIND_HOLD) for 0.6 s while commanded WELD_OFFSET away, inside the integral's zone:
    the integral is frozen on a welded joint, so on release the joint goes to its command as with gravity
    feed-forward alone (overshoot < 1 mrad; an integral wound up to its 1 N·m bound would throw it i_max/kp =
    5 mrad: measured 4.8 mrad with the freeze taken out, 0.24 mrad with it) and comes to rest there; the PD
    servo stands short of it by its sag. The same inputs give the same states, bit for bit."""
    runs = {servo: run(ns, f"weld_{servo}") for servo in ("default", "gravity", "pd")}
    for servo, r in runs.items():
        held, rel = q(r["hold"]), q(r["release"])
        assert np.abs(held[:, 1] - q(r["before"])[-1, 1]).max() < 1e-5, servo  # welded
        target = r["target"][1]
        over = float((rel[:, 1] - target).max())
        if servo == "pd":
            assert 1e-4 < rel[-1, 1] - target < 1e-3  # sags (0.22 mrad)
        else:
            assert over < 1e-3, (servo, over)
            assert abs(rel[-1, 1] - target) < 2e-5, servo
    assert run(ns, "weld_default") == runs["default"]  # deterministic with the integral and the weld


def _loop(**kw: Any) -> Any:
    from netns import netns_available

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    from dsmod.loop.sim import run_sim

    return run_sim(physics="mujoco", sim_bin=BINARY, avoid=False, **kw)


def test_the_loop_ends_at_the_goal_with_the_default_servo_and_short_of_it_with_the_pd_servo() -> None:
    """dsmod sim --physics mujoco, the paper's controller (avoid off): with the default servo the arm ends at
    the handle (within 3 mm; measured 0.06 mm at the default handle and 0.1 mm at (0.13, 0.15)); with the PD
    servo the node holds its goal posture short of the goal against the sag (measured 6.1 mm; 16.5 mm and no
    grasp at (0.13, 0.15)). FK of the last published joints is within 3 mm of the handle too."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    new = _loop(record=True)
    old = _loop(sim_args=SERVOS["pd"])
    far = _loop(handle=(0.13, 0.15, -0.03))
    for res in (new, far):
        assert res.success and res.outcome == "converged", res.summary()
        assert res.final_error < 0.003 and res.goal_error < 0.003, res.summary()
        assert res.unsafe_commands == 0
    hand = rob.fk(np.asarray(new.trace["state_position"][-1]))  # the published joints' FK: at the handle too
    assert float(np.linalg.norm(hand - np.asarray(new.handle))) < 0.003
    assert old.final_error > 0.003, old.summary()


def test_a_hold_in_the_loop_does_not_wind_the_servo_up() -> None:
    """--perturb 100:hold@0.6 (every joint welded for 0.6 s on the way): every command is within the step
    bound of the state it answers, after the release the joints follow the node's commands within 2 mrad
    (measured 1.1 mrad; 3.6 mrad with the integral not frozen during the weld) and the run ends at the goal."""
    res = _loop(perturb=["100:hold@0.6"], record=True)
    assert res.success and res.final_error < 0.003 and res.unsafe_commands == 0, res.summary()
    tr = res.trace
    k_of = {u: k for k, u in enumerate(tr["state_utime"])}
    follow = []
    for su, cmd in zip(tr["command_state_utime"], tr["command_position"], strict=True):
        k = k_of.get(su)
        if k is not None and 160 <= k + 1 < min(200, len(tr["state_position"])):
            follow.append(np.asarray(cmd) - np.asarray(tr["state_position"][k + 1]))  # the command is due there
    assert len(follow) > 30
    assert np.abs(np.array(follow)).max() < 0.002


def test_a_bucket_thrown_off_the_table_comes_to_rest_on_the_floor(ns: Any) -> None:
    """A start with the hand inside the bucket's footprint at the table top (an infeasible pair of the
    experiment): the reset's settle, the robot pinned there, throws the bucket off the table; it lands on the
    floor (dsmod.loop.mjcf: 0.29 m below the waist) and lies still within a metre, where before the floor it fell
    for ever (18 m after 2 s, and the published obstacles soon past the ±100 m the node accepts)."""
    traj = run(ns, "ejected")["traj"]
    disp = np.array([t["disp"] for t in traj])
    assert 0.1 < disp[-1] < 1.0  # off the table, on the floor
    assert np.abs(disp[-100:] - disp[-1]).max() < 1e-3  # at rest over the last second


if __name__ == "__main__":
    print(json.dumps(scenario(sys.argv[1], sys.argv[2])))
