"""Persistent loop workers (dsmod.loop.workers): a run after resets over the bus is the run fresh processes make.

The oracle is the loop as it ran before the workers existed: each run in a namespace of its own with a new
joint server and a new controller node (dsmod.loop.sim.simulate with no pool active). The same situations
then go through one worker, in an order where every run follows a different one (another blob, start, handle,
modulation, avoidance, extra object), so that each reset has something to undo; every figure of every
SimResult must be equal (floats bit for bit), the per-tick commands of recorded runs too. A worker killed in
the middle of a run is replaced and the run made again: one result per run, none lost, none twice, each equal
to the fresh one. Waits are on events the code reports (the acknowledgements, the pool's "goal" event), never
on time.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dsmod.core.export import to_blob
from dsmod.core.train import train
from dsmod.loop import netns, workers
from dsmod.loop.lcmlog import load_demos
from dsmod.loop.process import SimError, find_binary
from dsmod.loop.sim import simulate
from dsmod.loop.spec import DEFAULT_DEMOS, SimSpec, scene_robot


def _why_not() -> str | None:
    why = netns.reason_unavailable()
    if why is not None:
        return f"no private network namespace: {why}"
    for name in ("dsm_node", "hoap2_sim"):
        try:
            find_binary(name)
        except ValueError as exc:
            return str(exc)
    return None


pytestmark = pytest.mark.skipif(_why_not() is not None, reason=str(_why_not()))

#: figures that differ between two runs of one situation by their nature: the wall clock
WALL = ("wall_time_s",)
#: trace lists that carry the joint server's utime (its base is the wall clock at its start)
UTIME_KEYS = ("state_utime", "command_state_utime")


@pytest.fixture(scope="module")
def blobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two blobs of two models (K = 4 and K = 6 on the shipped bucket demonstrations) and the first one with the
    phase clock: a worker swaps between them from run to run."""
    d = tmp_path_factory.mktemp("blobs")
    demos = load_demos(DEFAULT_DEMOS, robot="hoap2")
    out = {}
    m4 = train(demos, n_components=4, robot="hoap2")
    m6 = train(demos, n_components=6, robot="hoap2")
    for name, model, kw in (("k4", m4, {}), ("k6", m6, {}), ("k4phase", m4, {"clock": "phase"})):
        out[name] = d / f"{name}.bin"
        out[name].write_bytes(to_blob(model, real="f64", **kw))
    return out


def _starts(n: int) -> list[tuple[float, ...]]:
    """The robot's rest posture and n start postures drawn within the joint limits around it (seeded)."""
    rob = scene_robot("bucket")
    rng = np.random.default_rng(2024)
    lo, hi = rob.lower + 0.2, rob.upper - 0.2
    rest = np.asarray(rob.rest, dtype=float)
    out = [tuple(float(v) for v in rest)]
    for _ in range(n):
        q = np.clip(rest + rng.uniform(-0.25, 0.25, rest.size), lo, hi)
        out.append(tuple(float(v) for v in q))
    return out


def _situations(blobs: dict[str, Path], physics: str = "kinematic") -> list[SimSpec]:
    starts = _starts(3)
    handles = [None, (0.07, 0.13, -0.03), (0.12, 0.15, -0.03), (0.09, 0.17, -0.03)]
    ball = "sphere:0.16,0.05,0.02,0.025"  # beside the way from the rest posture (clutter-like)
    rows: list[dict[str, Any]] = [
        dict(blob=blobs["k4"], avoid=False),
        dict(blob=blobs["k6"], handle=handles[1], start_posture=starts[1], avoid=True),
        dict(blob=blobs["k4"], handle=handles[2], start_posture=starts[2], modulation="acceleration", avoid=False),
        dict(blob=blobs["k4phase"], handle=handles[3], start_posture=starts[3], avoid=True, obstacles=[ball]),
        dict(blob=blobs["k6"], handle=handles[1], gamma0=0.0, avoid=False),
        dict(blob=blobs["k4"], handle=handles[2], start_posture=starts[1], modulation="velocity", avoid=True,
             obstacles=[ball], perturb=["60:0=0.05"]),
        dict(blob=blobs["k4"], start_posture=starts[3], avoid=True, max_ticks=150, record=True),
        dict(blob=blobs["k6"], handle=handles[3], start_posture=starts[2], modulation="acceleration", avoid=True,
             switch=["90:0.1,0.15,-0.03"]),
    ]
    if physics != "kinematic":  # the physics plant: its own extra objects need their own model (a new server)
        rows = [dict(r, obstacles=[]) for r in rows[:5]]
    return [SimSpec.of(physics=physics, **r) for r in rows]


def _fresh(specs: list[SimSpec]) -> list[dict[str, Any]]:
    """Each run in fresh processes (no pool active), two at a time."""
    assert workers.active() is None
    with ThreadPoolExecutor(max_workers=2) as ex:
        return [r.to_dict() for r in ex.map(simulate, specs)]


def _same(a: dict[str, Any], b: dict[str, Any], what: str) -> None:
    for key in a:
        if key in WALL:
            continue
        if key == "trace":
            assert set(a["trace"]) == set(b["trace"]), what
            for k, v in a["trace"].items():
                if k in UTIME_KEYS:
                    assert len(v) == len(b["trace"][k]), f"{what}: trace {k}"
                else:
                    assert v == b["trace"][k], f"{what}: trace {k}"
            continue
        assert a[key] == b[key], f"{what}: {key}: fresh {a[key]!r}, after resets {b[key]!r}"


def _after_resets(specs: list[SimSpec]) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """The runs through one worker, and how often it started a joint server and a node for them."""
    starts = {"sim_start": 0, "node_start": 0, "goal": 0}

    def on_event(_pid: int, _rid: int, event: str) -> None:
        starts[event] += 1

    with workers.pool(1, on_event=on_event) as p:
        assert p is not None
        out = [simulate(s).to_dict() for s in specs]
        assert p.runs == len(specs) and p.crashes == 0
    assert starts["goal"] == len(specs)
    return out, starts


def test_runs_after_resets_equal_fresh_runs_kinematic(blobs: dict[str, Path]) -> None:
    specs = _situations(blobs)
    fresh = _fresh(specs)
    # the same situations twice over through one worker: each run follows another situation (and the second
    # pass repeats the first: a reset to the same situation changes nothing either)
    seq = specs + specs[::-1]
    pooled, starts = _after_resets(seq)
    assert starts["sim_start"] == 1 and starts["node_start"] == 1  # one pair of processes, reset 15 times
    expect = fresh + fresh[::-1]
    for i, (a, b) in enumerate(zip(expect, pooled, strict=True)):
        _same(a, b, f"run {i}")
    assert {r["outcome"] for r in fresh} >= {"converged"}  # runs that end by the rules, not by a limit only
    assert any(r["obstacles_used"] > 0 for r in fresh) and any(r["obstacles_used"] == 0 for r in fresh)
    assert len(fresh[6]["trace"]["command_position"]) > 100  # the recorded run: its per-tick commands compared


def _physics_why_not(blob: Path) -> str | None:
    try:
        simulate(SimSpec.of(blob=blob, physics="mujoco", max_ticks=2, avoid=False))
    except (SimError, ValueError) as exc:
        return f"no physics backend: {exc}"
    return None


def test_runs_after_resets_equal_fresh_runs_mujoco(blobs: dict[str, Path]) -> None:
    why = _physics_why_not(blobs["k4"])
    if why is not None:
        pytest.skip(why)
    specs = _situations(blobs, physics="mujoco")
    fresh = _fresh(specs)
    pooled, starts = _after_resets(specs + specs[:2])
    assert starts["sim_start"] == 1 and starts["node_start"] == 1
    for i, (a, b) in enumerate(zip(fresh + fresh[:2], pooled, strict=True)):
        _same(a, b, f"physics run {i}")


@pytest.mark.parametrize("victim", ["worker", "hoap2_sim"])
def test_a_crashed_worker_is_replaced_and_its_run_made_again(blobs: dict[str, Path], victim: str) -> None:
    """Two workers, six runs from six threads; when run 3's goal has been sent its worker is killed (the whole
    worker with SIGKILL, or only its joint server): the pool replaces it and makes that run again once. Every
    run gives one result, each equal to the fresh run."""
    import os
    import signal

    specs = _situations(blobs)[:6]
    fresh = _fresh(specs)
    killed: list[int] = []
    lock = threading.Lock()
    holder: list[workers.Pool] = []

    def on_event(pid: int, rid: int, event: str) -> None:
        if event != "goal" or rid != 3:
            return
        with lock:
            if killed:
                return  # the run made again is left alone
            killed.append(pid)
        if victim == "worker":
            holder[0].kill_worker(pid)
        else:  # only the joint server of that worker (found among its descendants in /proc)
            for child in _descendants(pid)[1:]:
                if Path(f"/proc/{child}/comm").read_text().strip() == "hoap2_sim":
                    os.kill(child, signal.SIGKILL)

    with workers.pool(2, on_event=on_event) as p:
        assert p is not None
        holder.append(p)
        with ThreadPoolExecutor(max_workers=6) as ex:
            pooled = [r.to_dict() for r in ex.map(simulate, specs)]
        assert killed and p.crashes == 1
        assert p.runs == len(specs)  # one result per run: none lost, none twice
    for i, (a, b) in enumerate(zip(fresh, pooled, strict=True)):
        _same(a, b, f"run {i}")


def _descendants(pid: int) -> list[int]:
    out = [pid]
    for tid in Path(f"/proc/{pid}/task").iterdir():
        with open(tid / "children") as fh:
            for c in fh.read().split():
                out += _descendants(int(c))
    return out


def test_poolable_and_the_reset_keys() -> None:
    base = SimSpec.of()
    assert workers.poolable(base)
    for change in (dict(lockstep=False), dict(network="real"), dict(log="/tmp/x.lcmlog"), dict(restart_sim_at=5),
                   dict(restart_node_at=5), dict(gate=False), dict(sim_args=("--joint-noise", "0.001"))):
        assert not workers.poolable(base.replace(**change)), change
    a = ["hoap2_sim", "--rate", "100", "--obstacle", "sphere:0,0,0,0.1", "--obstacles-publish"]
    b = ["hoap2_sim", "--rate", "100"]
    assert workers.sim_key(a) == workers.sim_key(b)  # the reset sets extras and publication (kinematic)
    assert workers.sim_key(b) != workers.sim_key(["hoap2_sim", "--rate", "500"])
    assert workers.publish_mode(a) == 1 and workers.publish_mode(b) == 0
    assert workers.publish_mode(["--no-obstacles-publish"]) == 2
    # the node built here takes resets; a binary without node_control (the joint server's) is run fresh
    assert workers.node_resettable(find_binary("dsm_node"))
    assert not workers.node_resettable(find_binary("hoap2_sim"))


def test_the_orchestrators_safety_check_against_numpy(tmp_path: Path) -> None:
    """The check of every node command (SimResult.commands_checked / unsafe_commands), per joint in doubles,
    against the rule evaluated with numpy arrays: finite, within the joint limits shrunk by the margin (1e-9
    slack), |v|·tick and |p − state| within vmax·tick (1e-9 slack). 2,000 commands around the limits and the
    step bound, a quarter of them broken in one way or another; the in-process LCM provider (memq), no network."""
    from dsmod.loop.process import Children
    from dsmod.loop.sim import LoopPlan, _Loop
    from dsmod.msg.joint_command_t import joint_command_t

    spec = SimSpec.of(lcm_url="memq://")
    plan = LoopPlan(workdir=str(tmp_path), out=str(tmp_path / "r.json"), blob="", real="f64", T=10,
                    model_tick=0.01, period_ms=10.0, clock="time", rho_full=1.0, node_argv=("dsm_node",))
    rob = spec.robot
    loop = _Loop(spec, plan, Children(tmp_path))
    try:
        lo, hi = rob.lower + rob.limit_margin, rob.upper - rob.limit_margin
        step = rob.vmax * plan.model_tick
        rng = np.random.default_rng(7)
        expected = 0
        for k in range(2000):
            state = rng.uniform(lo, hi)
            p = state + rng.uniform(-1.0, 1.0, rob.n_joints) * step
            v = rng.uniform(-1.0, 1.0, rob.n_joints) * rob.vmax
            kind = k % 8
            j = int(rng.integers(rob.n_joints))
            if kind == 1:
                p[j] = hi[j] + rng.choice([-2e-9, 2e-9, 1e-3])
            elif kind == 2:
                v[j] = rob.vmax[j] * (1.0 + rng.choice([-1e-12, 1e-6]))
            elif kind == 3:
                p[j] = state[j] + step[j] * (1.0 + rng.choice([-1e-12, 1e-6]))
            elif kind == 4 and k % 16 == 4:
                p[j] = float("nan")
            utime = 1000 + k
            loop.recent_states[utime] = tuple(float(x) for x in state)
            msg = joint_command_t()
            msg.utime, msg.state_utime, msg.num_joints = utime, utime, rob.n_joints
            msg.position = [float(x) for x in p] + [0.0] * (16 - rob.n_joints)
            msg.velocity = [float(x) for x in v] + [0.0] * (16 - rob.n_joints)
            unsafe = (not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)))
                      or np.any(p < lo - 1e-9) or np.any(p > hi + 1e-9)
                      or np.any(np.abs(v) * plan.model_tick > step + 1e-9)
                      or np.any(np.abs(p - state) > step + 1e-9))
            expected += int(bool(unsafe))
            loop._check_command(msg)
        assert loop.checked == 2000
        assert 300 < expected < 1000
        assert loop.unsafe == expected
    finally:
        loop.lc.close()


@pytest.mark.filterwarnings("ignore:--handle")  # the goal out of reach: what the test is about
def test_a_failed_run_fails_as_in_fresh_processes(blobs: dict[str, Path]) -> None:
    """A goal the node rejects (3 m away: no goal for this robot; it never starts the movement) fails the run
    with the message the fresh loop gives; the worker is not counted as crashed and makes the next run as fresh
    processes do."""
    bad = SimSpec.of(blob=blobs["k4"], handle=(3.0, 0.0, 0.0), check_goals=False, avoid=False)
    good = SimSpec.of(blob=blobs["k4"], avoid=False)
    with pytest.raises(SimError) as fresh_err:
        simulate(bad)
    (fresh_good,) = _fresh([good])
    with workers.pool(1) as p:
        assert p is not None
        with pytest.raises(SimError) as pooled_err:
            simulate(bad)
        pooled_good = simulate(good).to_dict()
        assert p.crashes == 0
    assert "did not start the movement: goal 1 (x = 3, 0, 0)" in str(fresh_err.value)
    assert str(pooled_err.value) == str(fresh_err.value)
    _same(fresh_good, pooled_good, "the run after the failed one")


def test_a_node_without_resets_runs_in_fresh_processes(blobs: dict[str, Path], tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A node that never acknowledges a reset (here the real node started without the variables that turn its
    resets on, as a build without node_control's calls would be): the worker gives up on it after the
    acknowledgement's bound, the pool stops using that binary, and the run is made in fresh processes: the
    same result."""
    node = tmp_path / "dsm_node_without_resets"
    real = find_binary("dsm_node")
    node.write_text(f"#!/bin/sh\nexec env -u DSM_NODE_RESET_CHANNEL -u DSM_NODE_RESET_ACK {real} \"$@\"\n")
    node.chmod(0o755)
    spec = SimSpec.of(blob=blobs["k4"], avoid=False, node_bin=str(node))
    (fresh,) = _fresh([spec])
    monkeypatch.setenv("DSMOD_WORKER_ACK_TIMEOUT_S", "3")
    with workers.pool(1) as p:
        assert p is not None and p.takes(str(node))
        pooled = simulate(spec).to_dict()
        assert not p.takes(str(node)) and p.runs == 0 and p.crashes == 0
    _same(fresh, pooled, "the run of a node without resets")
