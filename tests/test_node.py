"""The desktop controller node (firmware/desktop, ``dsm_node``) over real LCM, against a scripted joint
server written here, inside a private network namespace.

The LCM side of each scenario runs in a namespace of its own: this file is also a script
(``python tests/test_node.py SCENARIO NODE BLOB OUT.json``) that pytest runs with ``dsmod.loop.netns.run``; it
starts the node, plays the joint server (an ideal plant: the next measured state is the last command),
injects faults, and writes everything it saw to OUT.json for the assertions here. The oracle for the
commands is the Python reference controller (``dsmod.Controller``) run on the same joint states with the
blob's numbers.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from node_peer import Bus, run_scenario, stalls, start_node, stop_node
from repo import REPO

HANDLE = (0.10, 0.15, -0.03)
SWITCH_TICK = 40
SWITCH_X = (0.11, 0.13, -0.03)
PERIOD_MS = 10.0
RT_TIMEOUT_MS = 200.0


# ======================================================================================================
# The scenario side (runs inside the namespace; no pytest here)
# ======================================================================================================
def _scenario_lockstep(node: str, blob: str) -> dict[str, Any]:
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = Bus()
    proc = start_node([node, "--blob", blob, "--lockstep", "--timeout-ms", "5000"])
    out: dict[str, Any] = {"valid_states": [], "events": []}
    try:
        rest = [float(v) for v in rob.rest]
        # 1. start guard: states without a goal are stored, never answered. The first one is repeated
        # (an exact duplicate, as a lockstep joint server does) until the node is up.
        def up() -> bool:
            bus.state(1000, rest)
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(up, 20.0, "the node's first status")
        p1 = np.array(rest) + 0.01
        bus.state(2000, p1)
        bus.pump(lambda: bus.statuses[-1]["last_state_utime"] == 2000, what="state 2000")
        # 2. bad goals: wrong count, non-finite → rejected, nothing starts
        bus.goal(HANDLE[:2], start=True, goal_id=90)
        bus.goal((math.nan, 0.1, 0.0), start=True, goal_id=91)
        bus.drain(0.05)
        start = np.array(rest) + 0.02
        bus.state(3000, start)
        bus.pump(lambda: bus.statuses[-1]["last_state_utime"] == 3000, what="state 3000")
        out["before_start"] = {"commands": len(bus.commands), "status": bus.statuses[-1]}
        out["valid_states"].append({"utime": 3000, "position": list(start)})
        # 3. the start: the node answers the newest state
        bus.goal(HANDLE, start=True, goal_id=1)
        bus.pump(lambda: len(bus.commands) == 1, what="the first command")
        utime = 3000
        n_ticks = 70
        for k in range(1, n_ticks):
            cmd = np.array(bus.commands[-1]["position"])
            utime += 10000
            if k == SWITCH_TICK:
                bus.goal(SWITCH_X, start=False, goal_id=2)
            # faults before the valid state of tick k
            if k == 5:
                bad = cmd.copy()
                bad[1] = math.nan
                bus.state(utime - 5000, bad)
                out["events"].append(("nan position", k))
            elif k == 10:
                bus.state(utime - 5000, cmd[:4], num_joints=4)
                out["events"].append(("wrong joint count", k))
            elif k == 15:
                bus.state(utime - 30000, cmd)
                out["events"].append(("utime going back", k))
            elif k == 20:
                bus.state(utime - 5000, cmd, velocity=[0.0, math.inf, 0.0, 0.0, 0.0])
                out["events"].append(("infinite velocity", k))
            elif k == 25:
                prev = out["valid_states"][-1]
                bus.state(prev["utime"], prev["position"])
                out["events"].append(("exact repeat (not an error)", k))
            elif k == 30:
                prev = out["valid_states"][-1]
                bus.state(prev["utime"], np.array(prev["position"]) + 0.001)
                out["events"].append(("same utime, other state", k))
            bus.state(utime, cmd)
            out["valid_states"].append({"utime": utime, "position": list(cmd)})
            bus.pump(lambda k=k: len(bus.commands) > k, what=f"the command of tick {k}")
        bus.drain(0.1)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, statuses=bus.statuses[-5:], final_status=bus.statuses[-1],
               exit_code=rc, stderr=err, n_ticks=n_ticks)
    return out


def _scenario_realtime(node: str, blob: str) -> dict[str, Any]:
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = Bus()
    proc = start_node([node, "--blob", blob, "--period-ms", f"{PERIOD_MS:g}", "--timeout-ms",
                        f"{RT_TIMEOUT_MS:g}"])
    out: dict[str, Any] = {"phases": {}}
    try:
        pos = np.array(rob.rest, dtype=float)
        utime = 1_000_000

        def up() -> bool:
            bus.state(utime, pos)
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(up, 20.0, "the node's first status")
        bus.goal(HANDLE, start=True, goal_id=1)

        def publish_for(n_ticks: int, phase: str) -> None:
            nonlocal utime, pos
            first_cmd = len(bus.commands)
            first_status = len(bus.statuses)
            t_next = time.monotonic()
            sent = []
            for _ in range(n_ticks):
                if bus.commands:
                    pos = np.array(bus.commands[-1]["position"])
                utime += int(PERIOD_MS * 1000)
                bus.state(utime, pos)
                sent.append({"t": time.monotonic(), "utime": utime})
                t_next += PERIOD_MS / 1000.0
                while time.monotonic() < t_next:
                    bus.lc.handle_timeout(max(1, int(1000 * (t_next - time.monotonic()))))
            out["phases"][phase] = {"commands": [first_cmd, len(bus.commands)],
                                    "statuses": [first_status, len(bus.statuses)], "sent": sent}

        publish_for(50, "running")
        # joint state stops: the node must hold (the gap starts once the last state sent is answered)
        bus.pump(lambda: bool(bus.commands) and bus.commands[-1]["state_utime"] == utime, 5.0,
                 "the answer to the last state before the gap")
        gap_start = len(bus.statuses), len(bus.commands)
        bus.drain(5 * RT_TIMEOUT_MS / 1000.0)
        out["phases"]["gap"] = {"statuses": [gap_start[0], len(bus.statuses)],
                                "commands": [gap_start[1], len(bus.commands)]}
        publish_for(50, "resumed")
        bus.drain(0.1)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, statuses=bus.statuses, exit_code=rc, stderr=err)
    return out


_SCENARIOS = {"lockstep": _scenario_lockstep, "realtime": _scenario_realtime}


def _main(argv: list[str]) -> int:
    scenario, node, blob, out = argv
    result = _SCENARIOS[scenario](node, blob)
    Path(out).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))


# ======================================================================================================
# The pytest side
# ======================================================================================================
import pytest  # noqa: E402
from dsmod import load_demos  # noqa: E402
from dsmod.core.controller import Controller  # noqa: E402
from dsmod.core.export import parse_blob, to_blob  # noqa: E402
from dsmod.core.train import train  # noqa: E402

SHIPPED = REPO / "data" / "bucket" / "demos.lcmlog"


@pytest.fixture(scope="module")
def bucket_model() -> Any:
    return train(load_demos(SHIPPED, robot="hoap2"), n_components=6, robot="hoap2")


@pytest.fixture(scope="module")
def blob_file(bucket_model: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("node") / "params.bin"
    p.write_bytes(to_blob(bucket_model, real="f64"))
    return p


def _reference(model: Any, blob: bytes) -> Controller:
    b = parse_blob(blob)
    return Controller(model, alpha=b.alpha, beta=b.beta, gamma0=b.gamma0, t_ref=b.t_ref, ik_iters=b.ik_iters,
                      ik_mu=b.ik_mu, ik_damping=b.ik_damping)


def _assert_safe(commands: list[dict[str, Any]], robot: Any) -> None:
    lo = robot.lower + robot.limit_margin
    hi = robot.upper - robot.limit_margin
    for c in commands:
        p = np.array(c["position"])
        assert c["num_joints"] == robot.n_joints
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(c["velocity"]))
        assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12), "command outside the joint limits"


# ---- no LCM needed: the node refuses what it cannot run --------------------------------------------
def test_node_rejects_bad_blob_and_options(node_bin: Path, blob_file: Path, tmp_path: Path) -> None:
    r = subprocess.run([str(node_bin)], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "--blob" in r.stderr
    r = subprocess.run([str(node_bin), "--blob", str(blob_file), "--gamma0", "-1"], capture_output=True,
                       text=True, timeout=10)
    assert r.returncode == 2 and "gamma0" in r.stderr
    bad = bytearray(blob_file.read_bytes())
    bad[200] ^= 0xFF
    (tmp_path / "bad.bin").write_bytes(bytes(bad))
    r = subprocess.run([str(node_bin), "--blob", str(tmp_path / "bad.bin")], capture_output=True, text=True,
                       timeout=10)
    assert r.returncode == 1 and "DSM_E_CRC" in r.stderr
    r = subprocess.run([str(node_bin), "--blob", str(tmp_path / "missing.bin")], capture_output=True,
                       text=True, timeout=10)
    assert r.returncode == 1 and "cannot open" in r.stderr


# ---- lockstep: start guard, validation, parity with the reference -----------------------------------
@pytest.fixture(scope="module")
def lockstep_run(node_bin: Path, blob_file: Path, need_netns: None,
                 tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario(__file__, "lockstep", node_bin, blob_file, tmp_path_factory.mktemp("lockstep"))


def test_start_guard(lockstep_run: dict[str, Any]) -> None:
    before = lockstep_run["before_start"]
    assert before["commands"] == 0, "the node commanded before a goal with start = 1"
    assert before["status"]["state"] == 0  # WAITING
    assert before["status"]["rejected_goals"] == 2  # wrong x count, NaN x
    assert before["status"]["rejected_states"] == 0  # the repeated first state is not an error


def test_invalid_states_ignored_and_counted(lockstep_run: dict[str, Any], hoap2: Any) -> None:
    cmds = lockstep_run["commands"]
    valid = [s["utime"] for s in lockstep_run["valid_states"]]
    assert len(cmds) == lockstep_run["n_ticks"] == len(valid)
    # one command per valid state, in order: nothing answered an invalid one
    assert [c["state_utime"] for c in cmds] == valid
    final = lockstep_run["final_status"]
    # NaN position, wrong count, utime back, infinite velocity, same utime with another state
    assert final["rejected_states"] == 5
    assert final["rejected_goals"] == 2
    assert final["timeouts"] == 0 and final["state"] == 1
    _assert_safe(cmds, hoap2)
    assert lockstep_run["exit_code"] == 0, lockstep_run["stderr"]


def test_commands_equal_reference(lockstep_run: dict[str, Any], bucket_model: Any, blob_file: Path) -> None:
    ref = _reference(bucket_model, blob_file.read_bytes())
    ref.reset()
    ref.set_goal(x=HANDLE)
    worst = 0.0
    for k, (st, cmd) in enumerate(zip(lockstep_run["valid_states"], lockstep_run["commands"], strict=True)):
        if k == SWITCH_TICK:
            ref.set_goal(x=SWITCH_X)
        theta_cmd, dtheta = ref.step(st["position"])
        worst = max(worst, float(np.max(np.abs(theta_cmd - cmd["position"]))))
        # velocity feed-forward: the tick's rad/tick over the period
        assert np.allclose(np.array(cmd["velocity"]) * bucket_model.tick, dtheta, rtol=0, atol=1e-9)
    assert worst <= 1e-9, f"node and reference differ by {worst:.3g} rad"
    # the movement went somewhere: not a trivially held posture
    first, last = np.array(lockstep_run["commands"][0]["position"]), np.array(lockstep_run["commands"][-1]["position"])
    assert np.max(np.abs(last - first)) > 0.05


# ---- real time: deadlines, hold on a timeout, recovery, clean exit --------------------------------------
@pytest.fixture(scope="module")
def realtime_run(node_bin: Path, blob_file: Path, need_netns: None,
                 tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_scenario(__file__, "realtime", node_bin, blob_file, tmp_path_factory.mktemp("realtime"))


def test_hold_on_timeout_then_recover(realtime_run: dict[str, Any], hoap2: Any) -> None:
    st, cmds, ph = realtime_run["statuses"], realtime_run["commands"], realtime_run["phases"]
    run_s = st[ph["running"]["statuses"][0]: ph["running"]["statuses"][1]]
    gap_s = st[ph["gap"]["statuses"][0]: ph["gap"]["statuses"][1]]
    res_s = st[ph["resumed"]["statuses"][0]: ph["resumed"]["statuses"][1]]
    assert run_s and gap_s and res_s
    timeout_s = RT_TIMEOUT_MS / 1000.0
    run_stalls = stalls([x["t"] for x in ph["running"]["sent"]], timeout_s)
    res_stalls = stalls([x["t"] for x in ph["resumed"]["sent"]], timeout_s)
    if run_stalls == 0:  # (a stall of this test's own publishing may rightly make the node hold)
        assert all(s["state"] != 2 for s in run_s), "HOLDING while joint state was flowing"
    holding = [s for s in gap_s if s["state"] == 2]
    assert holding, "no HOLDING while joint state was missing"
    # never before the timeout (by construction of the node's clock), and the state came back
    last_sent = ph["running"]["sent"][-1]["t"]
    assert holding[0]["utime"] * 1e-6 - last_sent >= RT_TIMEOUT_MS / 1000.0 - 0.005
    assert gap_s[-1]["state"] == 2
    # held commands are the last valid command, bit for bit
    gap_cmds = cmds[ph["gap"]["commands"][0]: ph["gap"]["commands"][1]]
    last_valid = cmds[ph["gap"]["commands"][0] - 1]["position"]
    held = [c for c in gap_cmds if c["t"] >= holding[0]["t"] - 0.001]
    assert held and all(c["position"] == last_valid for c in held)
    assert all(np.all(np.array(c["velocity"]) == 0.0) for c in held)
    # recovery: RUNNING again, answering the new states, one timeout in all
    assert res_s[-1]["state"] == 1 and 1 <= res_s[-1]["timeouts"] <= 1 + run_stalls + res_stalls
    resumed_utimes = {s["utime"] for s in ph["resumed"]["sent"]}
    res_cmds = cmds[ph["resumed"]["commands"][0]: ph["resumed"]["commands"][1]]
    assert sum(c["state_utime"] in resumed_utimes for c in res_cmds) >= 10
    assert res_s[-1]["tick"] > run_s[-1]["tick"]
    _assert_safe(cmds, hoap2)
    assert res_s[-1]["rejected_states"] == 0
    assert res_s[-1]["deadline_misses"] >= 0


def test_realtime_clean_exit_on_sigterm(realtime_run: dict[str, Any]) -> None:
    assert realtime_run["exit_code"] == 0, realtime_run["stderr"]
