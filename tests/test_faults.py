"""Fault injection over LCM, inside private network namespaces.

The controller node (``dsm_node``) against a test publisher that plays an ideal plant (the next measured
state is the last command) and injects faults: joint states with NaN, ±inf, huge values (1e300), positions
outside the joint range, wrong joint counts (0, n+1, 17, 100, negative), utime going backwards, same utime
with another state, exact duplicates, bursts at 10× the rate and silence; goals with wrong counts, non-finite
or absurd values, joint goals outside the limits, goals outside the workspace and goals that jump every
tick; the node killed (SIGKILL) and restarted mid-motion; in-limit joint states that jump (rejected during a
movement, a jump that stands taken after the timeout) and a start from a posture outside the joint limits
(moved back at vmax). Then, through the whole loop (``dsmod.loop.sim``), the joint server and the node each
killed and restarted mid-motion.

Every command the node publishes is checked: finite, within the joint limits with the model's margin,
within vmax·tick of the measured state it answers (its ``state_utime``) and, with the ideal plant, of the
previous command. The status must count exactly the rejected states and goals, hold (HOLDING) within the
timeout, and the node must return to normal operation (reach the goal) afterwards.

Like tests/test_node.py this file is also the scenario script (``python tests/test_faults.py SCENARIO NODE
BLOB OUT.json``), run by pytest inside a namespace with ``dsmod.loop.netns.run``. The lockstep scenario is
deterministic; the real-time one asserts only safety, counts and generous outcomes.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from node_peer import Bus, run_scenario, stalls, start_node, stop_node
from repo import REPO

HANDLE = (0.10, 0.15, -0.03)
TICK = 0.01
RT_TIMEOUT_MS = 100.0
OUTSIDE_TIMEOUT_MS = 300.0
NAN, INF = math.nan, math.inf


# ======================================================================================================
# The scenario side (runs inside the namespace; no pytest here)
# ======================================================================================================
def _bad_states(rest: list[float], n: int) -> list[tuple[str, dict[str, Any]]]:
    """(label, keywords of _Bus.state relative to a valid state) of every faulty joint state."""
    def pos(i: int, v: float) -> list[float]:
        p = list(rest)
        p[i] = v
        return p

    return [
        ("nan position", {"position": pos(1, NAN)}),
        ("+inf position", {"position": pos(2, INF)}),
        ("-inf position", {"position": pos(0, -INF)}),
        ("huge position 1e300", {"position": pos(3, 1e300)}),
        ("huge position -1e300", {"position": pos(4, -1e300)}),
        ("position 10 rad outside the limits", {"position": pos(1, 10.0)}),
        ("nan velocity", {"velocity": [0.0, NAN, 0.0, 0.0, 0.0]}),
        ("-inf velocity", {"velocity": [0.0, 0.0, -INF, 0.0, 0.0]}),
        ("huge velocity 1e300", {"velocity": [1e300, 0.0, 0.0, 0.0, 0.0]}),
        ("0 joints", {"num_joints": 0}),
        ("n+1 joints", {"num_joints": n + 1}),
        ("17 joints", {"num_joints": 17}),
        ("100 joints", {"num_joints": 100}),
        ("-1 joints", {"num_joints": -1}),
        ("-32768 joints", {"num_joints": -32768}),
        ("n-1 joints", {"num_joints": n - 1}),
    ]


def _bad_goals(rest: list[float], n: int) -> list[tuple[str, dict[str, Any]]]:
    return [
        ("x with 2 numbers", {"x": HANDLE[:2]}),
        ("x with 0 numbers", {"x": HANDLE, "num_x": 0}),
        ("x with -1 numbers", {"x": HANDLE, "num_x": -1}),
        ("x with 7 numbers", {"x": HANDLE, "num_x": 7}),
        ("nan x", {"x": (NAN, 0.1, 0.0)}),
        ("inf x", {"x": (0.1, INF, 0.0)}),
        ("huge x 1e300", {"x": (1e300, 0.1, 0.0)}),
        ("x 100 m away", {"x": (100.0, 0.0, 0.0)}),
        ("theta with 4 joints", {"theta": rest[:4]}),
        ("theta with 17 joints", {"theta": rest, "num_joints": 17}),
        ("nan theta", {"theta": [NAN] + rest[1:]}),
        ("theta outside the limits", {"theta": [rest[0] + 5.0] + rest[1:]}),
    ]


def _scenario_lockstep(node: str, blob: str) -> dict[str, Any]:
    """Deterministic: the node answers every accepted state with one command (--lockstep)."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    n = rob.n_joints
    rest = [float(v) for v in rob.rest]
    bus = Bus()
    proc = start_node([node, "--blob", blob, "--lockstep", "--timeout-ms", "5000"])
    out: dict[str, Any] = {"valid": [], "bad_states": [], "bad_goals": [], "workspace_goals": 0}
    rng = np.random.default_rng(3)
    try:
        utime = 1000

        def up() -> bool:
            bus.state(utime, rest)  # an exact repeat until the node is up: proof of life, never an error
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(up, 20.0, "the node's first status")
        out["valid"].append({"utime": utime, "position": rest})
        # bad goals before any start: counted, nothing starts
        for label, kw in _bad_goals(rest, n):
            bus.goal(start=True, goal_id=90, **kw)
            out["bad_goals"].append(label)
        bus.drain(0.05)
        utime = 2000  # a new state: a lockstep node publishes its status when a state arrives
        bus.state(utime, rest)
        out["valid"].append({"utime": utime, "position": rest})
        bus.pump(lambda: bus.statuses[-1]["last_state_utime"] == utime, 5.0, "the status after the bad goals")
        out["before_start"] = {"commands": len(bus.commands), "status": bus.statuses[-1]}
        # the start: the node answers the newest state
        bus.goal(x=HANDLE, start=True, goal_id=1)
        bus.pump(lambda: len(bus.commands) == 1, what="the first command")
        bad = _bad_states(rest, n)
        k = 0
        n_ticks = 800
        settle = 0
        while k < n_ticks:
            k += 1
            cmd = bus.commands[-1]["position"]
            utime += 10_000
            if 5 <= k < 5 + 2 * len(bad) and k % 2 == 1:  # a faulty state before the valid one
                label, kw = bad[(k - 5) // 2]
                args = {"position": cmd, **kw}
                bus.state(utime - 5000, **args)
                out["bad_states"].append([label, k])
            elif k == 40:
                bus.state(utime - 30_000, cmd)  # time going back (older than the newest state)
                out["bad_states"].append(["utime going back", k])
            elif k == 42:
                prev = out["valid"][-1]
                bus.state(prev["utime"], np.array(prev["position"]) + 0.001)  # same utime, other state
                out["bad_states"].append(["same utime, other state", k])
            elif k == 44:
                prev = out["valid"][-1]
                bus.state(prev["utime"], prev["position"])  # exact duplicate: not an error, not answered
            elif k in (46, 48):  # states within the limits that jump: 1 rad, and just beyond vmax·tick + 0.2
                j, size = (2, 1.0) if k == 46 else (3, 0.3)
                jumped = np.array(cmd, dtype=float)
                jumped[j] += size if jumped[j] < (rob.lower[j] + rob.upper[j]) / 2 else -size
                bus.state(utime - 5000, jumped)
                out["bad_states"].append([f"joint {j} jumps {size:g} rad", k])
            if 60 <= k < 100:  # a goal that jumps every tick (target switches), some outside the workspace
                if k % 5 == 0:
                    g = (0.25, 0.20, 0.05)  # 0.33 m from the shoulder: out of reach, but a plausible goal
                    out["workspace_goals"] += 1
                else:
                    g = tuple(np.array(HANDLE) + rng.uniform(-0.03, 0.03, 3))
                bus.goal(x=g, start=False, goal_id=100 + k)
            elif k == 100:
                bus.goal(x=HANDLE, start=False, goal_id=2)
            elif k in (110, 111):  # bad goals while running: counted, the goal is kept
                label, kw = _bad_goals(rest, n)[6 if k == 110 else 11]
                bus.goal(start=False, goal_id=91, **kw)
                out["bad_goals"].append(label)
            bus.state(utime, cmd)
            out["valid"].append({"utime": utime, "position": list(cmd)})
            bus.pump(lambda k=k: len(bus.commands) > k, what=f"the command of tick {k}")
            step = np.max(np.abs(np.array(bus.commands[-1]["position"]) - cmd))
            settle = settle + 1 if (k > 300 and step < 1e-6) else 0
            if settle >= 5:
                break
        out["n_ticks"] = k
        bus.drain(0.1)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, final_status=bus.statuses[-1], exit_code=rc, stderr=err)
    return out


def _scenario_realtime(node: str, blob: str) -> dict[str, Any]:
    """Real time (10 ms ticks, 100 ms timeout): the publisher echoes every command as the next state (an
    ideal plant), in phases of faults; then the node is killed and restarted mid-motion."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    n = rob.n_joints
    rest = [float(v) for v in rob.rest]
    bus = Bus()
    argv = [node, "--blob", blob, "--period-ms", "10", "--timeout-ms", f"{RT_TIMEOUT_MS:g}"]
    proc = start_node(argv)
    out: dict[str, Any] = {"valid": [], "phases": {}, "bad_states": 0, "bad_goals": 0, "restart": {}}
    bad = _bad_states(rest, n)
    bad_g = _bad_goals(rest, n)
    rng = np.random.default_rng(5)
    clock: dict[str, Any] = {"utime": 10_000_000, "pos": rest, "seen": 0, "t_last": 0.0}

    def send_valid(repeat: int = 1) -> None:
        clock["utime"] += 10_000
        for _ in range(repeat):
            bus.state(clock["utime"], clock["pos"])
        clock["t_last"] = time.monotonic()
        out["valid"].append({"utime": clock["utime"], "position": list(clock["pos"]), "t": clock["t_last"]})

    def phase(name: str, seconds: float, per_command: Any = None, echo: bool = True) -> None:
        """Echo each new command as the next state for ``seconds``; ``per_command(i)`` adds faults."""
        t_end = time.monotonic() + seconds
        first = (len(bus.commands), len(bus.statuses))
        i = 0
        while time.monotonic() < t_end:
            bus.lc.handle_timeout(2)
            if echo and len(bus.commands) > clock["seen"]:
                clock["seen"] = len(bus.commands)
                clock["pos"] = bus.commands[-1]["position"]
                if per_command is None:
                    send_valid()
                else:
                    per_command(i)
                i += 1
        out["phases"][name] = {"commands": [first[0], len(bus.commands)],
                               "statuses": [first[1], len(bus.statuses)], "t_end": time.monotonic()}

    try:
        def up() -> bool:
            bus.state(clock["utime"], rest)
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(up, 20.0, "the node's first status")
        out["valid"].append({"utime": clock["utime"], "position": rest})
        bus.goal(x=HANDLE, start=True, goal_id=1)

        def started() -> bool:  # a real-time node starts on a fresh state: the plant keeps publishing
            send_valid()
            bus.drain(0.01)
            return bool(bus.commands)

        bus.pump(started, 10.0, "the first command")
        phase("normal", 0.3)

        def burst(i: int) -> None:  # 10 states per tick, 1 ms apart (the newest is the echo)
            for j in range(9):
                bus.state(clock["utime"] + 1000 * (j + 1), clock["pos"])
                out["valid"].append({"utime": clock["utime"] + 1000 * (j + 1), "position": list(clock["pos"])})
            clock["utime"] += 9000
            send_valid()

        phase("burst", 0.3, burst)
        phase("duplicates", 0.3, lambda i: send_valid(repeat=3))

        def faulty(i: int) -> None:  # a faulty state after each valid one
            send_valid()
            label, kw = bad[i % len(bad)]
            bus.state(clock["utime"] + 1, **{"position": clock["pos"], **kw})
            out["bad_states"] += 1
            if i % 7 == 3:
                bus.state(clock["utime"] - 20_000, clock["pos"])  # time going back
                out["bad_states"] += 1
            if i % 5 == 2:  # within the limits, but 1 rad from the state just before
                jumped = np.array(clock["pos"], dtype=float)
                jumped[2] += 1.0 if jumped[2] < (rob.lower[2] + rob.upper[2]) / 2 else -1.0
                bus.state(clock["utime"] + 2, jumped)
                out["bad_states"] += 1

        phase("faulty states", 0.5, faulty)
        bus.drain(0.05)
        out["last_state_before_gap"] = clock["t_last"]
        phase("silence", 0.5, echo=False)
        clock["utime"] = 1_000_000  # the source comes back with a restarted (smaller) clock: accepted
        phase("resumed", 0.3)

        def jumping(i: int) -> None:  # a new goal with every tick
            send_valid()
            if i % 6 == 5:
                label, kw = bad_g[i % len(bad_g)]
                bus.goal(start=False, goal_id=300 + i, **kw)
                out["bad_goals"] += 1
            else:
                bus.goal(x=np.array(HANDLE) + rng.uniform(-0.04, 0.04, 3), start=False, goal_id=200 + i)

        phase("jumping goals", 0.5, jumping)
        bus.goal(x=HANDLE, start=False, goal_id=2)
        phase("back to the handle", 0.5)
        # the node killed mid-motion; the plant holds where it was; a new node starts from there
        out["restart"]["kill_t"] = time.monotonic()
        stop_node(proc, signal.SIGKILL)
        bus.node = 1
        hold_until = time.monotonic() + 0.2
        while time.monotonic() < hold_until:
            send_valid()
            bus.drain(0.01)
        proc = start_node(argv)
        n_cmd = len(bus.commands)

        def up2() -> bool:
            send_valid()
            bus.drain(0.01)
            return any(s["node"] == 1 for s in bus.statuses)

        bus.pump(up2, 20.0, "the restarted node's first status")
        out["restart"]["commands_before_goal"] = len(bus.commands) - n_cmd
        out["restart"]["first_index"] = len(bus.commands)
        bus.goal(x=HANDLE, start=True, goal_id=3)
        # a joint server publishes at its own rate: states go on until the restarted node answers (the phase
        # below only echoes commands, so a goal that lands after the state timed out would wait forever)
        n_goal = len(bus.commands)

        def answered() -> bool:
            send_valid()
            bus.drain(0.01)
            return len(bus.commands) > n_goal

        bus.pump(answered, 5.0, "the restarted node's first command")
        clock["seen"] = n_goal
        phase("after the restart", 5.0)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, statuses=bus.statuses, exit_code=rc, stderr=err)
    return out


def _scenario_outside(node: str, blob: str) -> dict[str, Any]:
    """Lockstep, ideal plant: the movement starts from a posture outside the joint limits (joint 0 0.1 rad
    outside the box, 0.09 rad beyond its limit; joint 4 0.04 rad outside the box), then a push within the
    jump tolerance (answered), then a jump beyond it that stands (answered only after the timeout)."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    p0 = [float(v) for v in rob.rest]
    p0[0] = float(rob.lower[0]) - 0.09
    p0[4] = float(rob.upper[4]) + 0.03
    bus = Bus()
    proc = start_node([node, "--blob", blob, "--lockstep", "--timeout-ms", f"{OUTSIDE_TIMEOUT_MS:g}"])
    out: dict[str, Any] = {"valid": [], "p0": p0}
    try:
        utime = 1000

        def up() -> bool:
            bus.state(utime, p0)
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(up, 20.0, "the node's first status")
        out["valid"].append({"utime": utime, "position": p0})
        bus.goal(x=HANDLE, start=True, goal_id=1)
        bus.pump(lambda: len(bus.commands) == 1, what="the first command")

        def tick(position: Any, what: str) -> None:
            nonlocal utime
            utime += 10_000
            n0 = len(bus.commands)
            bus.state(utime, position)
            out["valid"].append({"utime": utime, "position": [float(v) for v in position]})
            bus.pump(lambda: len(bus.commands) > n0 and bus.commands[-1]["state_utime"] == utime, what=what)

        for k in range(5):
            tick(bus.commands[-1]["position"], f"the command of tick {k + 1}")
        push = np.array(bus.commands[-1]["position"]) + [0.0, 0.15, 0.0, 0.0, 0.0]
        out["push_utime"] = utime + 10_000
        tick(push, "the answer to a push within the jump tolerance")
        for k in range(3):
            tick(bus.commands[-1]["position"], f"the command after the push, {k + 1}")
        jump = np.array(bus.commands[-1]["position"]) + [0.0, 0.0, 0.0, -0.5, 0.0]
        out["jump_utime"] = utime + 10_000
        out["commands_before_jump"] = len(bus.commands)
        tick(jump, "the answer to a jump that stands (after the timeout)")
        for k in range(10):
            tick(bus.commands[-1]["position"], f"the command after the jump, {k + 1}")
        bus.drain(0.05)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, statuses=bus.statuses, exit_code=rc, stderr=err)
    return out


_SCENARIOS = {"lockstep": _scenario_lockstep, "realtime": _scenario_realtime, "outside": _scenario_outside}


def _main(argv: list[str]) -> int:
    scenario, node, blob, out = argv
    Path(out).write_text(json.dumps(_SCENARIOS[scenario](node, blob)))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))


# ======================================================================================================
# The pytest side
# ======================================================================================================
import pytest  # noqa: E402
from dsmod import load_demos  # noqa: E402
from dsmod.core.export import to_blob  # noqa: E402
from dsmod.core.train import train  # noqa: E402
from dsmod.loop.sim import run_sim  # noqa: E402

SHIPPED = REPO / "data" / "bucket" / "demos.lcmlog"


@pytest.fixture(scope="module")
def blob_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = train(load_demos(SHIPPED, robot="hoap2"), n_components=6, robot="hoap2")
    p = tmp_path_factory.mktemp("faults") / "params.bin"
    p.write_bytes(to_blob(model, real="f64"))
    return p


def _check_commands(commands: list[dict[str, Any]], states: dict[int, Any], robot: Any,
                    ideal_plant: bool) -> int:
    """Every command: n joints, finite, within the limits with margin, within vmax·tick of the state it
    answers and (ideal plant) of the previous command of the same node. Returns how many were checked."""
    lo, hi = robot.lower + robot.limit_margin, robot.upper - robot.limit_margin
    step = robot.vmax * TICK * (1 + 1e-9) + 1e-12
    prev = None
    for i, c in enumerate(commands):
        p = np.array(c["position"])
        assert c["num_joints"] == robot.n_joints, f"command {i}: {c['num_joints']} joints"
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(c["velocity"])), f"command {i} not finite"
        assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12), f"command {i} outside the limits: {p}"
        assert np.all(np.abs(np.array(c["velocity"])) * TICK <= step), f"command {i}: velocity over vmax"
        s = states.get(c["state_utime"])
        assert s is not None, f"command {i} answers utime {c['state_utime']}, which is no valid state sent"
        assert np.all(np.abs(p - s) <= step), f"command {i}: {np.max(np.abs(p - s)):.3g} rad from its state"
        if ideal_plant and prev is not None:
            assert np.all(np.abs(p - prev) <= step), f"command {i} jumps {np.max(np.abs(p - prev)):.3g} rad"
        prev = p
    return len(commands)


# ---- lockstep: every fault, exact counts, then the goal --------------------------------------------------
@pytest.fixture(scope="module")
def lockstep_run(node_bin: Path, blob_file: Path, need_netns: None,
                 tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario(__file__, "lockstep", node_bin, blob_file, tmp_path_factory.mktemp("lockstep"))


def test_lockstep_nothing_starts_on_bad_goals(lockstep_run: dict[str, Any]) -> None:
    before = lockstep_run["before_start"]
    assert before["commands"] == 0
    assert before["status"]["state"] == 0  # WAITING
    assert before["status"]["rejected_goals"] == len(_bad_goals([0.0] * 5, 5))
    assert before["status"]["rejected_states"] == 0  # the repeated first state is not an error


def test_lockstep_faulty_states_are_rejected_counted_and_never_answered(lockstep_run: dict[str, Any],
                                                                         hoap2: Any) -> None:
    r = lockstep_run
    cmds, valid = r["commands"], r["valid"]
    # one command per valid state after the start, in order: no faulty state and no duplicate was answered
    assert [c["state_utime"] for c in cmds] == [v["utime"] for v in valid[-len(cmds):]]
    assert len(cmds) == r["n_ticks"] + 1
    labels = [b[0] for b in r["bad_states"]]
    assert len(labels) == len(_bad_states([0.0] * 5, 5)) + 4
    final = r["final_status"]
    assert final["rejected_states"] == len(labels), (final, labels)
    assert final["rejected_goals"] == len(r["bad_goals"])
    assert final["timeouts"] == 0 and final["state"] == 1  # RUNNING: never held, never faulted
    states = {v["utime"]: v["position"] for v in valid}
    assert _check_commands(cmds, states, hoap2, ideal_plant=True) > 300
    assert r["exit_code"] == 0, r["stderr"]


def test_lockstep_jumping_and_unreachable_goals_then_reaches_the_goal(lockstep_run: dict[str, Any],
                                                                      hoap2: Any) -> None:
    r = lockstep_run
    assert r["workspace_goals"] == 8  # applied (nearest reachable posture), not rejected
    # back on the handle after the jumping goals: the ideal plant comes to rest there
    assert r["n_ticks"] < 800, "did not come to rest"
    x = hoap2.fk(np.array(r["commands"][-1]["position"]))
    assert np.linalg.norm(x - HANDLE) < 1e-3


# ---- lockstep: a posture outside the limits, a push, a jump that stands ----------------------------------
@pytest.fixture(scope="module")
def outside_run(node_bin: Path, blob_file: Path, need_netns: None,
                tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario(__file__, "outside", node_bin, blob_file, tmp_path_factory.mktemp("outside"))


def _check_step_bound(commands: list[dict[str, Any]], states: dict[int, Any], robot: Any) -> None:
    """The step bound of every command against the state it answers: within vmax·tick of it, inside the
    box (the limits shrunk by the margin) unless the state is farther than vmax·tick outside, and then no
    farther outside than the state's distance − vmax·tick; the velocity is the step commanded."""
    lo, hi = robot.lower + robot.limit_margin, robot.upper - robot.limit_margin
    v = robot.vmax * TICK

    def outside(x: np.ndarray) -> np.ndarray:
        return np.maximum(np.maximum(lo - x, x - hi), 0.0)

    for i, c in enumerate(commands):
        p, s = np.array(c["position"]), np.array(states[c["state_utime"]])
        assert np.all(np.abs(p - s) <= v + 1e-12), f"command {i}: {np.max(np.abs(p - s)):.3g} rad from its state"
        assert np.all(outside(p) <= np.maximum(outside(s) - v, 0.0) + 1e-12), f"command {i} outside: {p}"
        assert np.all(np.abs(np.array(c["velocity"])) * TICK <= v + 1e-12), f"command {i}: velocity over vmax"


def test_outside_posture_is_moved_back_at_vmax(outside_run: dict[str, Any], hoap2: Any) -> None:
    r = outside_run
    states = {v["utime"]: v["position"] for v in r["valid"]}
    cmds = r["commands"]
    _check_step_bound(cmds, states, hoap2)
    lo, hi = hoap2.lower + hoap2.limit_margin, hoap2.upper - hoap2.limit_margin
    v = hoap2.vmax * TICK
    p0, first = np.array(r["p0"]), np.array(cmds[0]["position"])
    assert cmds[0]["state_utime"] == 1000
    assert lo[0] - p0[0] == pytest.approx(0.1) and p0[4] - hi[4] == pytest.approx(0.04)
    assert first[0] - p0[0] == pytest.approx(v[0], abs=1e-12)  # back at vmax, not into the box at once
    assert cmds[0]["velocity"][0] == pytest.approx(hoap2.vmax[0], abs=1e-9)  # the step commanded
    assert lo[4] <= first[4] <= hi[4]  # 0.04 rad outside: inside after one step
    assert all(lo[0] <= c["position"][0] for c in cmds[1:])  # the next step ends inside


def test_push_within_the_jump_tolerance_is_answered_a_standing_jump_after_the_timeout(
        outside_run: dict[str, Any], hoap2: Any) -> None:
    r = outside_run
    cmds, statuses = r["commands"], r["statuses"]
    answered = [c["state_utime"] for c in cmds]
    # the push (0.15 rad in one tick, within vmax·tick + 0.2): answered at once, like any state
    i_push = answered.index(r["push_utime"])
    assert answered[i_push - 1] == r["push_utime"] - 10_000
    # the jump (0.5 rad): not answered until the timeout; meanwhile only the held command
    i0 = r["commands_before_jump"]
    i_jump = answered.index(r["jump_utime"])
    held = cmds[i0:i_jump]
    assert held and all(c["state_utime"] == r["jump_utime"] - 10_000 for c in held)
    assert all(c["position"] == cmds[i0 - 1]["position"] and not any(c["velocity"]) for c in held)
    t_answer = cmds[i_jump]["t"]
    before = [s for s in statuses if s["t"] < t_answer]
    assert before[-1]["state"] == 2 and before[-1]["timeouts"] == 1 and before[-1]["rejected_states"] == 1
    jump = np.array(next(v["position"] for v in r["valid"] if v["utime"] == r["jump_utime"]))
    assert np.all(np.abs(np.array(cmds[i_jump]["position"]) - jump) <= hoap2.vmax * TICK + 1e-12)
    # then normal operation: one command per state, nothing else rejected, RUNNING
    assert len(cmds) == i_jump + 1 + 10
    final = statuses[-1]
    assert final["state"] == 1 and final["timeouts"] == 1 and final["rejected_states"] == 1
    assert r["exit_code"] == 0, r["stderr"]


# ---- real time: bursts, duplicates, faults, silence, jumping goals, node killed and restarted -------------
@pytest.fixture(scope="module")
def realtime_run(node_bin: Path, blob_file: Path, need_netns: None,
                 tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario(__file__, "realtime", node_bin, blob_file, tmp_path_factory.mktemp("realtime"))


def test_realtime_every_command_is_safe(realtime_run: dict[str, Any], hoap2: Any) -> None:
    r = realtime_run
    states = {v["utime"]: v["position"] for v in r["valid"]}
    for node in (0, 1):
        cmds = [c for c in r["commands"] if c["node"] == node]
        assert _check_commands(cmds, states, hoap2, ideal_plant=True) > 50
    assert r["exit_code"] == 0, r["stderr"]


def test_realtime_rejections_are_counted(realtime_run: dict[str, Any]) -> None:
    r = realtime_run
    first = [s for s in r["statuses"] if s["node"] == 0]
    ph = r["phases"]
    before_silence = first[ph["silence"]["statuses"][0] - 1]
    # every faulty state counted (each one, not the latest only), no valid one (bursts, duplicates)
    assert before_silence["rejected_states"] == r["bad_states"] > 50
    end = first[-1]
    assert end["rejected_goals"] == r["bad_goals"] > 5
    # the silence, and only the silence (plus any stall of this test's own publishing, measured)
    t0 = next(c["t"] for c in r["commands"] if c["node"] == 0)  # the node runs from its first command
    sent = [v["t"] for v in r["valid"] if "t" in v and t0 <= v["t"] <= r["restart"]["kill_t"]]
    assert 1 <= end["timeouts"] <= 1 + stalls(sent, RT_TIMEOUT_MS / 1000, (r["last_state_before_gap"],))


def test_realtime_holds_within_the_timeout_and_recovers(realtime_run: dict[str, Any]) -> None:
    r = realtime_run
    st, cmds, ph = r["statuses"], r["commands"], r["phases"]
    gap = st[ph["silence"]["statuses"][0]: ph["silence"]["statuses"][1]]
    holding = [s for s in gap if s["state"] == 2]
    assert holding, "no HOLDING while joint state was missing"
    t_hold = holding[0]["t"] - r["last_state_before_gap"]
    # never before the timeout (the node's hold comes after its receipt of the last state, after its send);
    # how soon after is the node's scheduling, not asserted (a wall-clock bound fails on a loaded machine)
    assert t_hold >= RT_TIMEOUT_MS / 1000, t_hold
    assert gap[-1]["state"] == 2
    held = cmds[ph["silence"]["commands"][0]: ph["silence"]["commands"][1]]
    last_valid = cmds[ph["silence"]["commands"][0] - 1]["position"]
    assert all(c["position"] == last_valid for c in held)
    resumed = st[ph["resumed"]["statuses"][0]: ph["resumed"]["statuses"][1]]
    assert resumed[-1]["state"] == 1 and resumed[-1]["last_state_utime"] < 2_000_000  # the restarted clock


def test_realtime_node_restart_reinitialises_from_the_measured_state(realtime_run: dict[str, Any],
                                                                      hoap2: Any) -> None:
    r = realtime_run
    assert r["restart"]["commands_before_goal"] == 0  # nothing commanded before a goal with start = 1
    i = r["restart"]["first_index"]
    new = r["commands"][i:]
    assert new and all(c["node"] == 1 for c in new)
    states = {v["utime"]: v["position"] for v in r["valid"]}
    first = np.array(new[0]["position"])
    measured = np.array(states[new[0]["state_utime"]])
    last_old = np.array([c for c in r["commands"] if c["node"] == 0][-1]["position"])
    assert np.all(np.abs(first - measured) <= hoap2.vmax * TICK + 1e-12)
    assert np.all(np.abs(first - last_old) <= hoap2.vmax * TICK + 1e-12)  # the plant held there: no jump
    # normal operation again: the restarted movement comes to the handle within its 5 s
    x = hoap2.fk(np.array(new[-1]["position"]))
    assert np.linalg.norm(x - HANDLE) < 0.003


# ---- the whole loop: joint server and node killed and restarted mid-motion --------------------------------
def _check_trace(res: Any, robot: Any) -> None:
    tr = res.trace
    states = dict(zip(tr["state_utime"], tr["state_position"], strict=True))
    cmds = [{"position": p, "velocity": v, "state_utime": u, "num_joints": len(p)}
            for p, v, u in zip(tr["command_position"], tr["command_velocity"], tr["command_state_utime"],
                               strict=True)]
    assert _check_commands(cmds, states, robot, ideal_plant=False) > 100


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_loop_node_killed_and_restarted_mid_motion(loop_binaries: None, blob_file: Path, hoap2: Any,
                                                    lockstep: bool) -> None:
    res = run_sim(blob_file, handle=HANDLE, restart_node_at=60, timeout_ms=150, record=True,
                  lockstep=lockstep, max_ticks=1100)
    assert any("controller node killed" in n for n in res.notes), res.notes
    _check_trace(res, hoap2)
    tr = res.trace
    i = tr["node_restart_command_index"]
    states = dict(zip(tr["state_utime"], tr["state_position"], strict=True))
    first = np.array(tr["command_position"][i])
    assert np.all(np.abs(first - states[tr["command_state_utime"][i]]) <= hoap2.vmax * TICK + 1e-12)
    # the restarted node replays the movement from where the arm stood: it comes to the handle (the grasp
    # is not asserted: its second approach, from a posture no demonstration started at, may touch the bar)
    assert res.outcome in (("converged",) if lockstep else ("converged", "tick_limit")), res.summary()
    assert res.final_error < 0.003, res.summary()
    assert res.rejected_states == 0 and res.unsafe_commands == 0 and res.commands_checked > 300


def test_loop_joint_server_killed_and_restarted_mid_motion(loop_binaries: None, blob_file: Path,
                                                           hoap2: Any) -> None:
    res = run_sim(blob_file, handle=HANDLE, restart_sim_at=60, timeout_ms=150, record=True, max_ticks=700)
    assert any("joint server killed" in n for n in res.notes), res.notes
    assert res.timeouts == 1 and 2 in res.trace["status_state"], res.summary()
    _check_trace(res, hoap2)
    assert res.unsafe_commands == 0
    assert res.success and res.final_error < 0.001, res.summary()


# ---- obstacle lists from a faulty publisher (the scenario "faults" of tests/test_node_obstacles.py) -------------
def test_obstacle_lists_bad_at_a_high_rate_in_real_time(node_bin: Path, blob_file: Path, need_netns: None,
                                                        tmp_path: Path, hoap2: Any) -> None:
    """Real time, the ideal plant with a valid list before every state and, after it, three bad lists of every
    kind and another valid list (the list in use changes at a high rate): every bad list is counted and never
    used, every command is safe, the node never holds and runs on."""
    from test_node_obstacles import STATE_BLIND, check_commands
    from test_node_obstacles import run as run_obstacles

    r = run_obstacles("faults", node_bin, blob_file, tmp_path)
    assert r["exit_code"] == 0, r["stderr"]
    assert check_commands(r["commands"], r["valid"], hoap2) >= 90
    started = [s for s in r["statuses"] if s["commands_before"] >= 1]
    assert r["bad_sent"] >= 150
    assert started[-1]["rejected_obstacles"] == r["bad_sent"]
    assert {s["num_obstacles"] for s in started} <= {1, 3} and started[-1]["num_obstacles"] == 1
    assert all(s["state"] not in (STATE_BLIND, 3) for s in started)  # never BLIND, never FAULT
    assert started[-1]["state"] == 1 and started[-1]["tick"] > r["statuses"][r["burst_end"] - 1]["tick"]  # runs on
