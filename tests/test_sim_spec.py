"""The typed spec of one loop run (dsmod.loop.spec.SimSpec): it reads back from JSON equal to itself, refuses
what cannot run in one line naming the option (checked against the robot's description, the oracle), keeps
the keyword interface of run_sim, and builds the children's command lines from its fields. No LCM here."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import dsmod
import numpy as np
import pytest
from dsmod.core.obstacles import Obstacle, parse_obstacle
from dsmod.loop.sim import LoopPlan, node_argv, sim_argv
from dsmod.loop.spec import (
    DEFAULT_HANDLE,
    Perturbation,
    RecordSpec,
    SimSpec,
    Switch,
    check_posture,
    scene_robot,
)


def _full() -> SimSpec:
    """A spec with every kind of field set away from its default."""
    return SimSpec.of(
        blob="p.bin", scene="bucket", handle=(0.1, 0.14, -0.03), bucket_yaw=1.2,
        start_posture=(0.0, 1.5, 0.1, -0.1, -0.4),
        gamma0=2.5, modulation="acceleration", clock="phase", rho_full=0.7,
        perturb=["60:1=0.08,4=-0.05", "80:hold@0.5"], switch=["90:0.105,0.13,-0.03"],
        obstacles=["sphere:0.1,0.05,0.0,0.02", "box:0.2,0.0,0.0,0.01,0.02,0.03,0.3"], avoid=False,
        physics="mujoco", lockstep=False, max_ticks=700, min_ticks=10, timeout_ms=150, period_ms=10,
        stop_on_grasp=True, restart_sim_at=40, restart_gap_s=0.2, channels=[("status", "X_STATUS")],
        sim_args=["--tau", "0.02"], log="run.lcmlog", json_path="r.json", record=True, quiet=False)


def test_the_spec_reads_back_equal_from_json() -> None:
    spec = _full()
    back = SimSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert back == spec
    assert isinstance(back.perturb[0], Perturbation) and back.perturb[0].offsets == {1: 0.08, 4: -0.05}
    assert back.perturb[1].hold == (0, 1, 2, 3, 4) and back.perturb[1].duration_s == 0.5
    assert back.switch == (Switch(90, (0.105, 0.13, -0.03)),)
    assert all(isinstance(o, Obstacle) for o in back.obstacles) and back.obstacles[1].yaw == 0.3
    # every float exactly (repr round trip), e.g. a yaw that is no short decimal
    odd = SimSpec(bucket_yaw=math.pi / 3, gamma0=1 / 3)
    assert SimSpec.from_dict(json.loads(json.dumps(odd.to_dict()))).bucket_yaw == math.pi / 3
    rec = RecordSpec(workdir="/w", log="/l", result="/r", handle=(0.1, 0.12, -0.03), sim_argv=("a", "b"))
    assert RecordSpec.from_dict(json.loads(json.dumps(rec.to_dict()))) == rec


def test_a_model_in_memory_is_not_serialised(model_hoap2: dsmod.Model) -> None:
    with pytest.raises(ValueError, match="Model in memory"):
        SimSpec(model=model_hoap2).to_dict()
    assert SimSpec.from_dict(SimSpec(model="m.npz").to_dict()).model == "m.npz"


def test_defaults_live_in_the_spec() -> None:
    s = SimSpec()
    assert s.handle_or_default == DEFAULT_HANDLE and s.goal == DEFAULT_HANDLE
    assert s.posture == tuple(scene_robot("bucket").rest) and s.avoid is True and s.obstacles == ()
    assert s.ticks_limit(250) == 1250 and s.node_timeout_ms() == 1000.0
    assert SimSpec(lockstep=False).node_timeout_ms() == 100.0
    tray = SimSpec(scene="tray", bucket_yaw=0.0)
    c = np.array(tray.handle_or_default)
    g = np.array(tray.goal).reshape(2, 3)
    assert np.allclose(g.mean(axis=0), c) and g[0, 0] > g[1, 0]  # left hand first, on the yaw's axis


@pytest.mark.parametrize(("kw", "message"), [
    ({"scene": "kitchen"}, "--scene must be one of bucket, tray"),
    ({"physics": "ode"}, "--physics must be one of kinematic, mujoco"),
    ({"scene": "tray", "physics": "mujoco"}, "--scene tray: the kinematic joint server only"),
    ({"gamma0": -1.0}, "--gamma0 must be finite and in [0, 100]"),
    ({"gamma0": float("nan")}, "--gamma0 must be finite"),
    ({"max_ticks": 0}, "--max-ticks must be in 1.."),
    ({"handle": (0.1, 0.2)}, "handle needs 3 finite numbers"),
    ({"handle": (1.0, 1.0, 1.0)}, "--handle (1, 1, 1) is 1.73 m from the base of hoap2, out of the arm's reach"),
    ({"switch": ["50:1,1,1"]}, "--switch at tick 50 (1, 1, 1) is 1.73 m"),
    ({"start_posture": (0.0, 1.5)}, "--start-posture: hoap2 has 5 joints, got 2 angles"),
    ({"modulation": "jerk"}, "--modulation must be one of"),
    ({"clock": "moon"}, "--clock must be one of"),
    ({"rho_full": 1.5}, "--rho-full must be in (0, 1]"),
    ({"timeout_ms": 0.0}, "--timeout-ms must be finite and > 0"),
    ({"perturb": [Perturbation(5, {7: 0.1})]}, "joint 7 is not one of hoap2's 5 joints"),
    ({"obstacles": ["sphere:0,0,0,0"]}, "size 0 m is not in (0, 10] m"),
    ({"obstacles": ["sphere:0,0,0.5,0.01"] * 9}, "9 obstacles: the controller takes at most 8"),
    ({"channels": [("nothing", "X")]}, "channels: unknown key 'nothing'"),
])
def test_one_line_refusals(kw: dict, message: str) -> None:
    with pytest.raises(ValueError) as exc:
        SimSpec.of(**kw)
    assert message in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


def test_unknown_keyword_is_a_type_error() -> None:
    with pytest.raises(TypeError, match="unknown keyword 'handel'"):
        SimSpec.of(handel=(0.1, 0.1, 0.0))


def test_start_posture_against_the_joint_limits(hoap2: dsmod.Robot) -> None:
    """Every joint, on each side of each limit, against the robot description's own limits."""
    check_posture(hoap2.rest, hoap2)
    check_posture(hoap2.lower, hoap2)  # the limits themselves are inside
    check_posture(hoap2.upper, hoap2)
    for j in range(hoap2.n_joints):
        for side, lim, sign in (("lower", hoap2.lower[j], -1.0), ("upper", hoap2.upper[j], 1.0)):
            p = np.array(hoap2.rest, dtype=float)
            p[j] = lim + sign * 0.08
            with pytest.raises(ValueError) as exc:
                SimSpec(start_posture=tuple(p))
            msg = str(exc.value)
            assert f"{hoap2.joint_names[j]} (joint {j}) at {p[j]:g} rad is beyond its {side} limit {lim:g} rad" in msg
            assert "by 0.08 rad" in msg and "\n" not in msg


def test_run_sim_keywords_are_the_spec_fields() -> None:
    """Every keyword today's callers give run_sim (the applications, the soak, the benchmarks, the tests) is a
    field of the spec: run_sim(**kw) builds SimSpec.of(**kw)."""
    import inspect

    from dsmod.loop import sim

    fields = {f.name for f in dataclasses.fields(SimSpec)}
    used = {"blob", "model", "handle", "bucket_yaw", "start_posture", "gamma0", "modulation", "clock", "rho_full",
            "perturb", "switch", "lockstep", "gate", "max_ticks", "timeout_ms", "period_ms", "log", "json_path",
            "network", "with_sim", "lcm_url", "record", "stop_on_grasp", "restart_sim_at", "restart_node_at",
            "restart_gap_s", "node_bin", "sim_bin", "sim_args", "demos", "n_components", "wall_limit_s",
            "timeout_s", "quiet", "min_ticks", "check_goals", "physics", "scene", "obstacles", "avoid"}
    assert used <= fields, sorted(used - fields)
    params = inspect.signature(sim.run_sim).parameters  # callers that look (the experiment) see every field
    assert list(params)[:2] == ["blob", "model"] and "progress" in params and fields <= set(params)
    assert params["avoid"].default is True and params["obstacles"].default == ()
    cmp = inspect.signature(sim.run_compare).parameters
    assert {"gamma0", "parallel", "progress"} | fields <= set(cmp)


def _plan(spec: SimSpec, tmp: Path) -> LoopPlan:
    node = tmp / "dsm_node"
    return LoopPlan(workdir=str(tmp), out=str(tmp / "r.json"), blob=str(tmp / "p.bin"), real="f64", T=250,
                    model_tick=0.01, period_ms=10.0, clock="time", rho_full=0.8,
                    node_argv=tuple(node_argv(spec, node, tmp / "p.bin", 10.0)))


def _flag(argv: list[str], name: str) -> str | None:
    return argv[argv.index(name) + 1] if name in argv else None


def test_command_lines_carry_the_obstacles_and_avoid(tmp_path: Path) -> None:
    obs = ("sphere:0.1,0.13,0.0,0.02", "capsule:0.0,0.1,0.0,0.1,0.1,0.05,0.01")
    on = SimSpec.of(obstacles=obs)
    argv = sim_argv(on, "/x/hoap2_sim", 10.0)
    got = [argv[i + 1] for i, a in enumerate(argv) if a == "--obstacle"]
    assert [parse_obstacle(s) for s in got] == [parse_obstacle(s) for s in obs]  # SPEC = Obstacle.spec()
    assert got == [o.spec() for o in on.obstacles]
    assert _flag(node_argv(on, "/x/dsm_node", tmp_path / "p.bin", 10.0), "--avoid") == "on"
    # with avoidance the joint server publishes the scene's own objects too; without, the node uses none
    assert "--obstacles-publish" in argv and "--obstacles-publish" not in sim_argv(SimSpec(avoid=False), "s", 10.0)
    assert _flag(node_argv(on.replace(avoid=False), "/x/dsm_node", tmp_path / "p.bin", 10.0), "--avoid") == "off"
    assert "--obstacle" not in sim_argv(SimSpec(), "/x/hoap2_sim", 10.0)
    # the plan reads back too
    plan = _plan(on, tmp_path)
    assert LoopPlan.from_dict(json.loads(json.dumps(plan.to_dict()))) == plan
