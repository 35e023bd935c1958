"""The controller node's motor repertoire (firmware/desktop/node_repertoire.c) over real LCM, against a
scripted joint server written here (an ideal plant: the next measured state is the last command), inside a
private network namespace: several skills on one node, a skill switch mid-motion (the commands against the
Python reference controller given the handed-over state of docs/repertoire.md), a sequence the node runs by
itself (each move-on condition, "settled" against its definition evaluated here on the plant's states, the
timeout that fails it), bad input (unknown skills, refused sequences),
and loading within the static limit (NODE_MAX_SKILLS = 4) and refusing one too many or another robot's skill.

This file is also the scenario script (``python tests/test_node_repertoire.py SCENARIO NODE DIR OUT.json``,
DIR holding the blobs), run by pytest through ``dsmod.loop.netns``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from node_peer import Bus, run_scenario, start_node, stop_node

HANDLE = (0.10, 0.15, -0.03)
SWITCH_TICK = 60  # mid-motion: the hand moves fast here
SWITCH_X = (0.12, 0.10, 0.00)
N_TICKS = 140
SEQ_G1 = (0.10, 0.12, -0.03)
SEQ_G2 = (0.12, 0.08, 0.02)
AT_GOAL_TOL = 0.004
STEP2_TICKS = 50
STEP3_TICKS = 30
HOT_GAMMA0 = 100.0  # the largest γ0 a goal may carry: the new skill's first step wants a jump
GRASP_AT = 25  # the plant's task status reports the grasp from this tick of the grasp step on
SETTLE_TOL_WIDE = 0.03  # the hand enters it still moving fast: 'settled' must wait for the stillness
SETTLE_TOL_HELD = 0.08  # the held arm stands within it (5 cm from SEQ_G2): 'settled' holds there
SETTLE_TOL_TIGHT = 0.004  # the held arm stands outside it: 'settled' never holds, the timeout fails the step
SETTLE_TIMEOUT = 60


def _name(s: str) -> list[int]:
    b = s.encode()
    return list(b) + [0] * (16 - len(b))


# ======================================================================================================
# The scenario side (runs inside the namespace; no pytest here)
# ======================================================================================================
class _Plant:
    """The ideal joint server: publishes a state, waits for the node's answer, takes the command as the next
    state; optionally a task status (grasp flag) after each state, as hoap2_sim publishes it."""

    def __init__(self, bus: Bus, start: Any) -> None:
        self.bus, self.pos, self.utime = bus, np.array(start, dtype=float), 1000
        self.states: list[list[float]] = []
        self.grippers: list[dict[str, Any]] = []
        self.grasp = 0
        self.held = False  # the arm held where it is: the next state is the last one, whatever the command
        bus.lc.subscribe("DSM_GRIPPER", self._on_gripper)

    def _on_gripper(self, ch: str, data: bytes) -> None:
        m = self.bus.dsm.gripper_t.decode(data)
        self.grippers.append({"command": m.command, "sequence_id": m.sequence_id, "step": m.step,
                              "tick": len(self.bus.commands)})

    def up(self) -> None:
        def once() -> bool:
            self.bus.state(self.utime, self.pos)
            self.bus.drain(0.02)
            return bool(self.bus.statuses)

        self.bus.pump(once, 20.0, "the node's first status")

    def task(self) -> None:
        t = self.bus.dsm.task_status_t()
        t.utime = self.utime
        t.grasp = self.grasp
        self.bus.lc.publish("DSM_TASK_STATUS", t.encode())

    def tick(self, before: Any = None) -> None:
        """One tick: the state (the last command), then what ``before`` sends, then wait for the answer."""
        n = len(self.bus.commands)
        if n:
            if not self.held:
                self.pos = np.array(self.bus.commands[-1]["position"])
            self.utime += 10000
            self.task()
            if before is not None:
                before()
            self.bus.state(self.utime, self.pos)
        self.states.append(list(self.pos))
        self.bus.pump(lambda: len(self.bus.commands) > n, what=f"the command of tick {n}")
        self.bus.pump(lambda: bool(self.bus.statuses) and self.bus.statuses[-1]["last_state_utime"] == self.utime,
                      what="its status")


class RepBus(Bus):
    """The test's bus, with the repertoire's status fields."""

    def _on_status(self, ch: str, data: bytes) -> None:
        m = self.dsm.controller_status_t.decode(data)
        self.statuses.append({"tick": m.tick, "state": m.state, "last_state_utime": m.last_state_utime,
                             "rejected_goals": m.rejected_goals, "last_status": m.last_status,
                             "max_abs_error": m.max_abs_error, "num_skills": m.num_skills,
                             "skill_index": m.skill_index, "skill_switches": m.skill_switches,
                             "rejected_sequences": m.rejected_sequences, "sequence_id": m.sequence_id,
                             "sequence_state": m.sequence_state, "sequence_step": m.sequence_step,
                             "sequence_steps": m.sequence_steps, "step_tick": m.step_tick, "goal_id": m.goal_id})


def _goal(bus: Bus, x: Any, start: bool, goal_id: int, skill: str = "", gamma0: float | None = None) -> None:
    g = bus.dsm.goal_t()
    if gamma0 is not None:
        g.has_gamma0, g.gamma0 = 1, float(gamma0)
    g.goal_id = goal_id
    g.has_x, g.num_x = 1, 3
    g.x = [float(v) for v in x] + [0.0] * 3
    g.start = 1 if start else 0
    g.skill = _name(skill)
    bus.lc.publish("DSM_GOAL", g.encode())


def sequence_msg(dsm: Any, seq_id: int, steps: list[dict[str, Any]]) -> Any:
    m = dsm.sequence_t()
    m.sequence_id = seq_id
    m.num_steps = len(steps)
    m.num_x = 3
    for k, s in enumerate(steps):
        m.skill[k] = _name(s.get("skill", ""))
        if "x" in s:
            m.has_x[k] = 1
            m.x[k] = [float(v) for v in s["x"]] + [0.0] * 3
        m.until[k] = s["until"]
        m.timeout_ticks[k] = s["timeout"]
        m.tolerance[k] = s.get("tol", 0.0)
        m.gripper[k] = s.get("gripper", 0)
    return m


def _scenario_switch(node: str, folder: str, gamma0: float | None = None) -> dict[str, Any]:
    """Start on 'grasp' toward HANDLE; at SWITCH_TICK a target switch naming 'reach' (toward SWITCH_X, with
    ``gamma0`` if given); bad goals on the way (an unknown skill, a name that is not NUL-padded) change
    nothing."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = RepBus()
    proc = start_node([node, "--blob", f"{folder}/grasp.bin", "--skill-name", "grasp", "--skill",
                       f"reach={folder}/reach.bin", "--lockstep", "--timeout-ms", "5000"])
    plant = _Plant(bus, rob.rest)
    try:
        plant.up()
        out: dict[str, Any] = {"first": bus.statuses[-1]}
        _goal(bus, HANDLE, True, 1, skill="nosuch")  # unknown: rejected, nothing starts
        plant.utime += 1000
        bus.state(plant.utime, plant.pos)
        bus.pump(lambda: bus.statuses[-1]["last_state_utime"] == plant.utime, what="a status")
        out["after_unknown"] = {"commands": len(bus.commands), "status": bus.statuses[-1]}
        _goal(bus, HANDLE, True, 2)  # the skill in use: 'grasp'
        plant.tick()
        for k in range(1, N_TICKS):
            def before(k: int = k) -> None:
                if k == SWITCH_TICK - 10:
                    bad = bus.dsm.goal_t()
                    bad.has_x, bad.num_x, bad.x = 1, 3, [0.1, 0.1, 0.0, 0, 0, 0]
                    bad.skill = [ord("r"), 0, ord("x")] + [0] * 13  # not NUL-padded
                    bus.lc.publish("DSM_GOAL", bad.encode())
                    _goal(bus, SWITCH_X, False, 9, skill="Reach")  # names are exact
                if k == SWITCH_TICK:
                    _goal(bus, SWITCH_X, False, 3, skill="reach", gamma0=gamma0)
            plant.tick(before)
        bus.drain(0.05)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, states=plant.states, statuses=bus.statuses, exit_code=rc, stderr=err)
    return out


def _scenario_sequence(node: str, folder: str) -> dict[str, Any]:
    """Refused sequences first (each counted, nothing moves), then one of four steps: 'grasp' to SEQ_G1 until
    at goal; 'reach' to SEQ_G2 for STEP2_TICKS ticks (timeout); 'grasp' to SEQ_G1 until grasped (the plant
    reports the grasp from GRASP_AT ticks into the step); 'reach' until grasped within STEP3_TICKS ticks, which
    never comes: the sequence fails there."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = RepBus()
    proc = start_node([node, "--blob", f"{folder}/grasp.bin", "--skill-name", "grasp", "--skill",
                       f"reach={folder}/reach.bin", "--lockstep", "--timeout-ms", "5000"])
    plant = _Plant(bus, rob.rest)
    S = bus.dsm.sequence_t
    try:
        plant.up()
        bad = [
            [{"skill": "nosuch", "x": SEQ_G1, "until": S.UNTIL_TIMEOUT, "timeout": 10}],  # unknown skill
            [{"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_GRASPED, "timeout": 0}],  # no way to move on
            [{"skill": "grasp", "x": SEQ_G1, "until": 7, "timeout": 10}],  # no such condition
            [{"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_AT_GOAL, "timeout": 10, "tol": 0.0}],  # tol 0
            [{"skill": "grasp", "x": (float("nan"), 0, 0), "until": S.UNTIL_TIMEOUT, "timeout": 10}],
            [{"skill": "grasp", "x": (5.0, 0, 0), "until": S.UNTIL_TIMEOUT, "timeout": 10}],  # beyond reach x2
        ]
        for i, steps in enumerate(bad):
            bus.lc.publish("DSM_SEQUENCE", sequence_msg(bus.dsm, 100 + i, steps).encode())
        empty = sequence_msg(bus.dsm, 110, [{"until": S.UNTIL_TIMEOUT, "timeout": 1}])
        empty.num_steps = 0
        bus.lc.publish("DSM_SEQUENCE", empty.encode())
        bus.lc.publish("DSM_SEQUENCE", b"garbled")
        bus.drain(0.1)
        plant.utime += 1000
        plant.bus.state(plant.utime, plant.pos)  # a status after the refusals
        bus.pump(lambda: bus.statuses[-1]["rejected_sequences"] >= len(bad) + 2, what="the refusals")
        out: dict[str, Any] = {"after_bad": {"commands": len(bus.commands), "status": bus.statuses[-1]}}
        steps = [
            {"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_AT_GOAL, "timeout": 800, "tol": AT_GOAL_TOL,
             "gripper": S.GRIPPER_OPEN},
            {"skill": "reach", "x": SEQ_G2, "until": S.UNTIL_TIMEOUT, "timeout": STEP2_TICKS},
            {"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_GRASPED, "timeout": 400, "gripper": S.GRIPPER_CLOSE},
            {"skill": "reach", "x": SEQ_G2, "until": S.UNTIL_GRASPED, "timeout": STEP3_TICKS,
             "gripper": S.GRIPPER_OPEN},
        ]
        bus.lc.publish("DSM_SEQUENCE", sequence_msg(bus.dsm, 7, steps).encode())
        plant.tick()
        after_end = 0
        for _ in range(2000):
            st = bus.statuses[-1]
            after_end += st["sequence_state"] in (2, 3)
            if after_end > 5:
                break
            # the grasp flag from GRASP_AT ticks into step 3 on (seen by the node on that tick), gone when
            # step 4 starts
            plant.grasp = int(st["sequence_step"] == 2 and st["step_tick"] >= GRASP_AT - 1)
            plant.tick()
        bus.drain(0.05)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, states=plant.states, statuses=bus.statuses, grippers=plant.grippers,
               exit_code=rc, stderr=err)
    return out


def _scenario_settled(node: str, folder: str) -> dict[str, Any]:
    """'settled' steps: a refused one (tolerance 0), then 'grasp' to SEQ_G1 until settled within
    SETTLE_TOL_WIDE; 'reach' to SEQ_G2 until settled within SETTLE_TOL_HELD with the arm held where step 2
    begins (still, 5 cm short: within the tolerance); 'reach' until settled within SETTLE_TOL_TIGHT, the arm
    still held (still but outside it): the step fails after SETTLE_TIMEOUT ticks."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = RepBus()
    proc = start_node([node, "--blob", f"{folder}/grasp.bin", "--skill-name", "grasp", "--skill",
                       f"reach={folder}/reach.bin", "--lockstep", "--timeout-ms", "5000"])
    plant = _Plant(bus, rob.rest)
    S = bus.dsm.sequence_t
    try:
        plant.up()
        bad = sequence_msg(bus.dsm, 200, [{"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_SETTLED, "timeout": 10,
                                           "tol": 0.0}])
        bus.lc.publish("DSM_SEQUENCE", bad.encode())
        bus.drain(0.1)
        plant.utime += 1000
        plant.bus.state(plant.utime, plant.pos)
        bus.pump(lambda: bus.statuses[-1]["rejected_sequences"] >= 1, what="the refusal")
        out: dict[str, Any] = {"after_bad": {"commands": len(bus.commands), "status": bus.statuses[-1]}}
        steps = [
            {"skill": "grasp", "x": SEQ_G1, "until": S.UNTIL_SETTLED, "timeout": 800, "tol": SETTLE_TOL_WIDE},
            {"skill": "reach", "x": SEQ_G2, "until": S.UNTIL_SETTLED, "timeout": SETTLE_TIMEOUT,
             "tol": SETTLE_TOL_HELD},
            {"skill": "reach", "x": SEQ_G2, "until": S.UNTIL_SETTLED, "timeout": SETTLE_TIMEOUT,
             "tol": SETTLE_TOL_TIGHT},
        ]
        bus.lc.publish("DSM_SEQUENCE", sequence_msg(bus.dsm, 8, steps).encode())
        plant.tick()
        after_end = 0
        for _ in range(2000):
            st = bus.statuses[-1]
            after_end += st["sequence_state"] in (2, 3)
            if after_end > 5:
                break
            plant.held = st["sequence_step"] >= 1  # from the first state step 2 answers on
            plant.tick()
        bus.drain(0.05)
    finally:
        rc, err = stop_node(proc)
    out.update(commands=bus.commands, states=plant.states, statuses=bus.statuses, exit_code=rc, stderr=err)
    return out


_SCENARIOS = {"switch": _scenario_switch, "sequence": _scenario_sequence, "settled": _scenario_settled,
              "switch_hot": lambda node, folder: _scenario_switch(node, folder, gamma0=HOT_GAMMA0)}


def _main(argv: list[str]) -> int:
    scenario, node, folder, out = argv
    Path(out).write_text(json.dumps(_SCENARIOS[scenario](node, folder)))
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
from repo import REPO  # noqa: E402


@pytest.fixture(scope="module")
def models() -> dict[str, Any]:
    return {"grasp": train(load_demos(REPO / "data" / "bucket" / "demos.lcmlog", robot="hoap2"), n_components=6,
                           robot="hoap2"),
            "reach": train(load_demos(REPO / "data" / "demos" / "hoap2_reach", robot="hoap2"), n_components=4,
                           robot="hoap2")}


@pytest.fixture(scope="module")
def blobs(models: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("rep")
    for name, m in models.items():
        (d / f"{name}.bin").write_bytes(to_blob(m, real="f64"))
    return d


def _reference(model: Any, blob: bytes) -> Controller:
    b = parse_blob(blob)
    return Controller(model, alpha=b.alpha, beta=b.beta, gamma0=b.gamma0, t_ref=b.t_ref, ik_iters=b.ik_iters,
                      ik_mu=b.ik_mu, ik_damping=b.ik_damping)


def _handover(ref: Controller, theta: Any, step: Any, held: Any) -> None:
    """docs/repertoire.md, the switch: v^s2 = [J(θ*)·Δθ; Δθ], the held command, the phase clock's previous
    posture and step (the reference controller's state, written here as the node writes the runtime's)."""
    th, dth = np.asarray(theta, dtype=float), np.asarray(step, dtype=float)
    assert ref.robot is not None
    ref._v_s2 = np.concatenate([ref.robot.jacobian(th) @ dth, dth])
    ref._last_cmd = np.asarray(held, dtype=float)
    ref._prev_theta, ref._prev_step = th.copy(), dth.copy()


# ---- loading: within the static limit, one too many, another robot -----------------------------------
def test_load_limit_and_other_robot(node_bin: Path, blobs: Path, tmp_path: Path) -> None:
    base = [str(node_bin), "--blob", str(blobs / "grasp.bin"), "--max-ticks", "1", "--lcm-url", "memq://"]
    # the --blob's and three more: NODE_MAX_SKILLS = 4 skills load (the node then waits: stop it by SIGTERM)
    ok = base + [a for i in range(3) for a in ("--skill", f"s{i}={blobs / 'reach.bin'}")]
    p = start_node(ok)
    try:
        rc = p.wait(timeout=3)
    except subprocess.TimeoutExpired:
        rc = None
    code, err = stop_node(p)
    assert rc is None and code == 0, err  # running, stopped cleanly
    assert "4 skills" in err
    r = subprocess.run(ok + ["--skill", f"s3={blobs / 'reach.bin'}"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "one skill too many" in r.stderr and "NODE_MAX_SKILLS" in r.stderr
    r = subprocess.run(base + ["--skill", f"default={blobs / 'reach.bin'}"], capture_output=True, text=True,
                       timeout=10)
    assert r.returncode == 2 and "loaded already" in r.stderr
    r = subprocess.run(base + ["--skill", "x y=a.bin"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and "name" in r.stderr
    # a skill for another robot: the two-arm Hoap2 (9 joints) beside the one-arm one
    tray = train(load_demos(REPO / "data" / "tray" / "demos.lcmlog", robot="hoap2_bimanual"), n_components=3,
                 robot="hoap2_bimanual")
    (tmp_path / "tray.bin").write_bytes(to_blob(tray, real="f64"))
    r = subprocess.run(base + ["--skill", f"tray={tmp_path / 'tray.bin'}"], capture_output=True, text=True,
                       timeout=10)
    assert r.returncode == 1 and "another robot" in r.stderr
    # a damaged skill blob: refused by the runtime's loader, the node does not start
    bad = bytearray((blobs / "reach.bin").read_bytes())
    bad[100] ^= 0x01
    (tmp_path / "crc.bin").write_bytes(bytes(bad))
    r = subprocess.run(base + ["--skill", f"crc={tmp_path / 'crc.bin'}"], capture_output=True, text=True, timeout=10)
    assert r.returncode == 1 and "DSM_E_CRC" in r.stderr


# ---- the switch mid-motion -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def switch_run(node_bin: Path, blobs: Path, need_netns: None, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run_scenario(__file__, "switch", node_bin, blobs, tmp_path_factory.mktemp("switch"))


def test_unknown_skill_rejected(switch_run: dict[str, Any]) -> None:
    assert switch_run["first"]["num_skills"] == 2 and switch_run["first"]["skill_index"] == 0
    a = switch_run["after_unknown"]
    assert a["commands"] == 0 and a["status"]["rejected_goals"] == 1 and a["status"]["state"] == 0
    # the two bad switches before SWITCH_TICK (a name not NUL-padded, 'Reach') were rejected: no switch there
    running = [s for s in switch_run["statuses"] if s["state"] == 1]  # one per command
    assert len(running) == N_TICKS
    assert running[SWITCH_TICK - 1]["skill_index"] == 0 and running[SWITCH_TICK - 1]["rejected_goals"] == 3
    assert running[SWITCH_TICK]["skill_index"] == 1 and running[SWITCH_TICK]["tick"] == 1  # its own clock
    assert switch_run["statuses"][-1]["skill_switches"] == 1
    assert switch_run["exit_code"] == 0, switch_run["stderr"]


def test_switch_is_continuous_and_matches_the_reference(switch_run: dict[str, Any], models: dict[str, Any],
                                                        blobs: Path, hoap2: Any) -> None:
    cmds = switch_run["commands"]
    states = switch_run["states"]
    assert len(cmds) == len(states) == N_TICKS
    tick = models["grasp"].tick
    steps = [np.array(c["velocity"]) * tick for c in cmds]  # rad per tick
    bound = hoap2.vmax * tick
    # the commanded velocity changes at the switch by no more than the node's step bound (measured: 3.0e-3
    # rad per tick of the bound's 0.05, where the old skill changed it by up to 1.0e-3 per tick before)
    jump = np.abs(steps[SWITCH_TICK] - steps[SWITCH_TICK - 1])
    assert np.all(jump <= bound + 1e-12)
    assert float(np.max(np.abs(steps[SWITCH_TICK - 1]))) > 0.002  # mid-motion: moving (0.2 rad/s), not at rest
    # every command within the step bound of the state it answers (the ideal plant: no position jump)
    for th, c in zip(states, cmds, strict=True):
        assert np.all(np.abs(np.array(c["position"]) - th) <= bound + 1e-12)
    # the oracle: the reference controller of each skill, the second one given the handed-over state
    ref = _reference(models["grasp"], (blobs / "grasp.bin").read_bytes())
    ref.reset()
    ref.set_goal(x=HANDLE)
    worst = 0.0
    for k in range(SWITCH_TICK):
        c, _ = ref.step(states[k])
        worst = max(worst, float(np.max(np.abs(c - cmds[k]["position"]))))
    ref2 = _reference(models["reach"], (blobs / "reach.bin").read_bytes())
    ref2.reset()
    ref2.set_goal(x=SWITCH_X)
    _handover(ref2, states[SWITCH_TICK - 1], steps[SWITCH_TICK - 1], cmds[SWITCH_TICK - 1]["position"])
    for k in range(SWITCH_TICK, N_TICKS):
        c, d = ref2.step(states[k])
        worst = max(worst, float(np.max(np.abs(c - cmds[k]["position"]))))
        assert np.allclose(steps[k], d, rtol=0, atol=1e-9)
    assert worst <= 1e-9, f"node and reference differ by {worst:.3g} rad"
    assert ref2.k == N_TICKS - SWITCH_TICK  # the new skill's clock began at the switch
    # without the handover (a restart on the new skill) the velocity would drop to the DS's first step
    ref3 = _reference(models["reach"], (blobs / "reach.bin").read_bytes())
    ref3.reset()
    ref3.set_goal(x=SWITCH_X)
    _, d3 = ref3.step(states[SWITCH_TICK])
    assert float(np.max(np.abs(d3 - steps[SWITCH_TICK - 1]))) > 2 * float(np.max(jump))


def test_switch_step_limit(node_bin: Path, blobs: Path, models: dict[str, Any], need_netns: None,
                           tmp_path: Path, hoap2: Any) -> None:
    """A switch whose first tick would change the commanded step by more than vmax·tick (the new skill at
    γ0 = 100): the node limits it to within vmax_i·tick of the step before the switch, then the safety step;
    the oracle is the reference controller's step clipped so."""
    run = run_scenario(__file__, "switch_hot", node_bin, blobs, tmp_path)
    cmds, states = run["commands"], run["states"]
    tick = models["grasp"].tick
    steps = [np.array(c["velocity"]) * tick for c in cmds]
    v = hoap2.vmax * tick
    lo, hi = hoap2.lower + hoap2.limit_margin, hoap2.upper - hoap2.limit_margin
    ref = _reference(models["reach"], (blobs / "reach.bin").read_bytes())
    ref.reset()
    ref.set_goal(x=SWITCH_X)
    ref.set_gamma0(HOT_GAMMA0)
    prev = steps[SWITCH_TICK - 1]
    _handover(ref, states[SWITCH_TICK - 1], prev, cmds[SWITCH_TICK - 1]["position"])
    _, d = ref.step(states[SWITCH_TICK])
    assert np.max(np.abs(d - prev) - v) > 1e-3, "the reference's first step is within the bound: nothing to limit"
    th = np.array(states[SWITCH_TICK])
    want = np.clip(np.clip(th + np.clip(d, prev - v, prev + v), lo, hi), th - v, th + v) - th
    assert np.allclose(steps[SWITCH_TICK], want, rtol=0, atol=1e-12)
    assert np.all(np.abs(steps[SWITCH_TICK] - prev) <= v + 1e-12)
    for th_k, c in zip(states, cmds, strict=True):  # and every command within the step bound of its state
        assert np.all(np.abs(np.array(c["position"]) - th_k) <= v + 1e-12)


# ---- a sequence run by the node ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sequence_run(node_bin: Path, blobs: Path, need_netns: None, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run_scenario(__file__, "sequence", node_bin, blobs, tmp_path_factory.mktemp("sequence"))


def test_bad_sequences_refused(sequence_run: dict[str, Any]) -> None:
    a = sequence_run["after_bad"]
    assert a["commands"] == 0 and a["status"]["state"] == 0
    assert a["status"]["rejected_sequences"] == 8 and a["status"]["sequence_state"] == 0
    err = sequence_run["stderr"]
    for why in ("does not hold", "no timeout", "condition", "tolerance", "not finite", "farther", "num_steps",
                "garbled"):
        assert why in err, why


def test_sequence_moves_on_at_each_condition(sequence_run: dict[str, Any], hoap2: Any) -> None:
    _check_sequence(sequence_run, hoap2)


@pytest.fixture(scope="module")
def float_node(node_bin: Path) -> Path:
    p = node_bin.parent / "dsm_node_f32"
    if not p.is_file():
        pytest.skip("dsm_node_f32 not built (a float build: dsm_node is the float node there)")
    return p


def test_sequence_on_the_float_node(float_node: Path, models: dict[str, Any], need_netns: None,
                                    tmp_path: Path, hoap2: Any) -> None:
    """The same sequence on the runtime in float (the board's precision), with float blobs."""
    for name, m in models.items():
        (tmp_path / f"{name}.bin").write_bytes(to_blob(m, real="f32"))
    run = run_scenario(__file__, "sequence", float_node, tmp_path, tmp_path)
    assert run["after_bad"]["status"]["rejected_sequences"] == 8
    _check_sequence(run, hoap2, bound_slack=1e-6)


def _check_sequence(sequence_run: dict[str, Any], hoap2: Any, bound_slack: float = 1e-12) -> None:
    st = sequence_run["statuses"]
    cmds = sequence_run["commands"]
    running = [s for s in st if s["sequence_id"] == 7 and s["state"] == 1]
    # the tick each step began at (controller status of the first tick on it)
    begins: dict[int, int] = {}
    for i, s in enumerate(running):
        begins.setdefault(s["sequence_step"], i)
    assert sorted(begins) == [0, 1, 2, 3]
    # step 1: moves on at the first tick whose error is within the tolerance (the error of that tick, measured
    # independently here: |FK(θ*) - g| of the state it answered; the status of that tick shows the next step)
    k1 = begins[1]
    states = sequence_run["states"]
    err = [float(np.linalg.norm(hoap2.fk(np.array(th)) - SEQ_G1, ord=np.inf)) for th in states[: k1 + 1]]
    assert err[k1] <= AT_GOAL_TOL and all(e > AT_GOAL_TOL for e in err[:k1])
    # step 2: exactly its timeout
    assert begins[2] - begins[1] == STEP2_TICKS
    # step 3: the grasp flag came GRASP_AT ticks in; the node moves on at the tick after it saw it
    assert begins[3] - begins[2] == GRASP_AT
    # step 4: never grasped: failed after its timeout, the robot comes to rest on the step's skill
    last = st[-1]
    assert last["sequence_state"] == 3 and last["sequence_step"] == 3 and last["skill_index"] == 1
    fail = next(i for i, s in enumerate(running) if s["sequence_state"] == 3)
    assert fail - begins[3] == STEP3_TICKS
    assert last["skill_switches"] == 3 and last["rejected_sequences"] == 8
    # gripper actions at the steps' starts, with their step numbers
    g = sequence_run["grippers"]
    assert [(x["command"], x["step"], x["sequence_id"]) for x in g] == [(0, 0, 7), (1, 2, 7), (0, 3, 7)]
    # safety over the whole chain: every command within the step bound of its state, and the velocity changes
    # at each switch within it too
    bound = hoap2.vmax * 0.01
    for th, c in zip(states, cmds, strict=True):
        assert np.all(np.abs(np.array(c["position"]) - th) <= bound + bound_slack)
    for k in (begins[1], begins[2], begins[3]):
        dv = np.abs(np.array(cmds[k]["velocity"]) - np.array(cmds[k - 1]["velocity"])) * 0.01
        assert np.all(dv <= bound + bound_slack)
    assert sequence_run["exit_code"] == 0, sequence_run["stderr"]


# ---- "settled": within the tolerance and still, NODE_SETTLE_TICKS ticks in a row --------------------------
def test_settle_constants_are_the_nodes() -> None:
    """dsmod.loop.repertoire's SETTLE_TICKS and SETTLE_SPEED are node_repertoire.h's."""
    import re

    from dsmod.loop.repertoire import SETTLE_SPEED, SETTLE_TICKS, UNTIL

    h = (REPO / "firmware" / "desktop" / "node_repertoire.h").read_text()
    assert int(re.search(r"#define NODE_SETTLE_TICKS (\d+)", h).group(1)) == SETTLE_TICKS  # type: ignore[union-attr]
    assert float(re.search(r"#define NODE_SETTLE_SPEED ([0-9.e-]+)", h).group(1)) == SETTLE_SPEED  # type: ignore[union-attr]
    from dsmod import msg as dsm

    assert UNTIL["settled"] == dsm.sequence_t.UNTIL_SETTLED


def test_sequence_moves_on_when_settled(node_bin: Path, blobs: Path, need_netns: None, tmp_path: Path,
                                        hoap2: Any) -> None:
    """The oracle: the definition evaluated on the states the plant sent (the hand by the robot's FK): the
    step moves on at the first tick ending NODE_SETTLE_TICKS ticks in a row that are within the tolerance and
    moved at most NODE_SETTLE_SPEED·tick since the tick before (a step's first tick does not count); the
    status of that tick shows the next step, which runs from the tick after."""
    _check_settled(run_scenario(__file__, "settled", node_bin, blobs, tmp_path), hoap2)


def test_settled_on_the_float_node(float_node: Path, models: dict[str, Any], need_netns: None, tmp_path: Path,
                                   hoap2: Any) -> None:
    """The same on the runtime in float: its hand differs from the double FK here by ~1e-7 m, so the move-on
    tick of the decelerating hand may differ by one; the held arm's steps are exact."""
    for name, m in models.items():
        (tmp_path / f"{name}.bin").write_bytes(to_blob(m, real="f32"))
    _check_settled(run_scenario(__file__, "settled", float_node, tmp_path, tmp_path), hoap2, slack=1)


def _check_settled(run: dict[str, Any], hoap2: Any, slack: int = 0) -> None:
    from dsmod.loop.repertoire import SETTLE_SPEED, SETTLE_TICKS

    assert run["after_bad"]["commands"] == 0 and run["after_bad"]["status"]["rejected_sequences"] == 1
    assert "tolerance" in run["stderr"]
    st = [s for s in run["statuses"] if s["sequence_id"] == 8 and s["state"] == 1]
    begins: dict[int, int] = {}
    for i, s in enumerate(st):
        begins.setdefault(s["sequence_step"], i)
    assert sorted(begins) == [0, 1, 2]
    states = run["states"]
    hand = np.array([hoap2.fk(np.array(th)) for th in states])
    tick = 0.01

    def settle_tick(first: int, goal: Any, tol: float, last: int) -> int | None:
        count = 0
        for k in range(first, last):
            still = k > first and float(np.max(np.abs(hand[k] - hand[k - 1]))) <= SETTLE_SPEED * tick
            err = float(np.max(np.abs(hand[k] - np.asarray(goal))))
            count = count + 1 if still and err <= tol else 0
            if count >= SETTLE_TICKS:
                return k
        return None

    # step 1: the hand enters the wide tolerance while moving; the node waits until it is still there
    k1 = settle_tick(0, SEQ_G1, SETTLE_TOL_WIDE, begins[1] + 1 + slack)
    assert k1 is not None and abs(k1 - begins[1]) <= slack, (k1, begins[1])
    enter = next(k for k in range(len(hand)) if np.max(np.abs(hand[k] - SEQ_G1)) <= SETTLE_TOL_WIDE)
    assert k1 - enter > SETTLE_TICKS  # 'at goal' within the tolerance would have moved on at `enter`
    assert float(np.max(np.abs(hand[enter] - hand[enter - 1]))) > 3 * SETTLE_SPEED * tick  # still moving there
    # step 2: the arm held 5 cm short of SEQ_G2, within SETTLE_TOL_HELD: settled after the step's first tick
    # and NODE_SETTLE_TICKS still ones
    assert np.max(np.abs(hand[begins[1]] - SEQ_G2)) > 0.04
    assert settle_tick(begins[1] + 1, SEQ_G2, SETTLE_TOL_HELD, begins[2] + 1) == begins[2]
    assert begins[2] - begins[1] == SETTLE_TICKS + 1
    # step 3: still but outside SETTLE_TOL_TIGHT: never settled, failed at its timeout
    fail = next(i for i, s in enumerate(st) if s["sequence_state"] == 3)
    assert fail - begins[2] == SETTLE_TIMEOUT and st[-1]["sequence_step"] == 2
    assert settle_tick(begins[2] + 1, SEQ_G2, SETTLE_TOL_TIGHT, len(st)) is None
    assert run["exit_code"] == 0, run["stderr"]
