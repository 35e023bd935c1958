"""An autonomous skill of the controller node's repertoire (firmware/desktop/node_repertoire.c): a version-3 blob
given with ``--skill NAME=PATH`` runs on its own learnt field, whether the movement starts on it or the node
switches to it mid-motion, over real LCM against a scripted ideal plant (the next measured state is the last
command) inside a private network namespace.

Oracle: the Python reference controller of the autonomous model (docs/numerics.md §9, a mode without state:
each tick's command depends only on the measured posture and the goal) on the states the node measured; the
first tick after a switch mid-motion is the reference's step limited as docs/repertoire.md says (within
vmax·tick of the step before the switch, then the safety step); a switch away from the autonomous skill hands
its motion over with its own tick's J(θ*) (the velocity skill's reference given that state); and ``dsmod sim``
end to end, where the joint server measures the hand.

This file is also the scenario script (``python tests/test_autonomous_skill.py SCENARIO NODE DIR OUT.json``,
DIR holding the blobs), run by pytest through ``dsmod.loop.netns``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from node_peer import Bus, run_scenario, start_node, stop_node

HANDLE = (0.10, 0.15, -0.03)
SWITCH_X = (0.12, 0.10, 0.00)
TO_VEL = 30  # the tick whose goal switches to the velocity skill, mid-motion
TO_AUTO = 60  # and back to the autonomous one
N_TICKS = 90


def _name(s: str) -> list[int]:
    b = s.encode()
    return list(b) + [0] * (16 - len(b))


# ======================================================================================================
# The scenario side (runs inside the namespace; no pytest here)
# ======================================================================================================
class _SkillBus(Bus):
    """The test's bus, with the repertoire's status fields."""

    def _on_status(self, ch: str, data: bytes) -> None:
        m = self.dsm.controller_status_t.decode(data)
        self.statuses.append({"tick": m.tick, "state": m.state, "last_state_utime": m.last_state_utime,
                              "rejected_goals": m.rejected_goals, "last_status": m.last_status,
                              "num_skills": m.num_skills, "skill_index": m.skill_index,
                              "skill_switches": m.skill_switches})

    def skill_goal(self, x: Any, start: bool, goal_id: int, skill: str) -> None:
        g = self.dsm.goal_t()
        g.goal_id = goal_id
        g.has_x, g.num_x = 1, 3
        g.x = [float(v) for v in x] + [0.0] * 3
        g.start = 1 if start else 0
        g.skill = _name(skill)
        self.lc.publish("DSM_GOAL", g.encode())


def _scenario(node: str, folder: str, start_skill: str) -> dict[str, Any]:
    """The node with the velocity skill 'vel' (--blob) and the autonomous skill 'auto' (--skill). A start on
    ``start_skill`` toward HANDLE; at TO_VEL a target switch to 'vel' toward SWITCH_X, at TO_AUTO one back to
    'auto' toward HANDLE (each a switch mid-motion, the controller state handed over)."""
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    bus = _SkillBus()
    proc = start_node([node, "--blob", f"{folder}/vel.bin", "--skill-name", "vel", "--skill",
                       f"auto={folder}/auto.bin", "--lockstep", "--timeout-ms", "5000"])
    pos, utime = np.array(rob.rest, dtype=float), 1000
    states: list[list[float]] = []
    try:
        def once() -> bool:
            bus.state(utime, pos)
            bus.drain(0.02)
            return bool(bus.statuses)

        bus.pump(once, 20.0, "the node's first status")
        bus.skill_goal(HANDLE, True, 1, start_skill)
        for k in range(N_TICKS):
            n = len(bus.commands)
            if k:
                pos = np.array(bus.commands[-1]["position"])
                utime += 10000
                if k == TO_VEL:
                    bus.skill_goal(SWITCH_X, False, 2, "vel")
                if k == TO_AUTO:
                    bus.skill_goal(HANDLE, False, 3, "auto")
                bus.state(utime, pos)
            states.append(list(pos))
            bus.pump(lambda n=n: len(bus.commands) > n, what=f"the command of tick {k}")
            bus.pump(lambda u=utime: bool(bus.statuses) and bus.statuses[-1]["last_state_utime"] == u,
                     what="its status")
        bus.drain(0.05)
    finally:
        rc, err = stop_node(proc)
    return {"commands": bus.commands, "states": states, "statuses": bus.statuses, "exit_code": rc, "stderr": err}


_SCENARIOS = {"start_auto": lambda node, folder: _scenario(node, folder, "auto"),
              "start_vel": lambda node, folder: _scenario(node, folder, "vel")}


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


def _quiet(_msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def models(hoap2_demos: list[Any]) -> dict[str, Any]:
    return {"auto": train(hoap2_demos, n_components=3, n_steps=60, robot="hoap2", modulation="autonomous",
                          progress=_quiet),
            "vel": train(load_demos(REPO / "data" / "demos" / "hoap2_reach", robot="hoap2"), n_components=4,
                         robot="hoap2", progress=_quiet)}


@pytest.fixture(scope="module")
def blobs(models: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("auto_skill")
    for name, m in models.items():
        (d / f"{name}.bin").write_bytes(to_blob(m, real="f64"))
    assert parse_blob((d / "auto.bin").read_bytes()).version == 3  # the skill carries its field
    return d


def _reference(model: Any, blob: bytes, goal: Any) -> Controller:
    b = parse_blob(blob)
    ref = Controller(model, alpha=b.alpha, beta=b.beta, gamma0=b.gamma0, t_ref=b.t_ref, ik_iters=b.ik_iters,
                     ik_mu=b.ik_mu, ik_damping=b.ik_damping)
    ref.reset()
    ref.set_goal(x=goal)
    return ref


def _check_auto_ticks(run: dict[str, Any], models: dict[str, Any], blobs: Path, hoap2: Any, ticks: range,
                      limited_first: bool) -> None:
    """The node's commands on the ticks ``ticks`` (the autonomous skill in use, toward HANDLE) against the
    reference's; with ``limited_first`` the first of them follows a switch mid-motion and is the reference's
    step held within vmax·tick of the step before, then the safety step."""
    cmds, states = run["commands"], run["states"]
    tick = models["auto"].tick
    v = hoap2.vmax * tick
    lo, hi = hoap2.lower + hoap2.limit_margin, hoap2.upper - hoap2.limit_margin
    ref = _reference(models["auto"], (blobs / "auto.bin").read_bytes(), HANDLE)
    for k in ticks:
        th = np.array(states[k])
        c, d = ref.step(th)
        step = np.array(cmds[k]["position"]) - th
        if limited_first and k == ticks.start:
            prev = np.array(cmds[k - 1]["position"]) - np.array(states[k - 1])
            want = np.clip(np.clip(th + np.clip(d, prev - v, prev + v), lo, hi), th - v, th + v) - th
            assert np.allclose(step, want, rtol=0, atol=1e-9), k
        else:
            assert np.allclose(cmds[k]["position"], c, rtol=0, atol=1e-9), k


@pytest.fixture(scope="module")
def start_auto(node_bin: Path, blobs: Path, need_netns: None, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run_scenario(__file__, "start_auto", node_bin, blobs, tmp_path_factory.mktemp("start_auto"))


def test_a_movement_started_on_an_autonomous_skill_runs_on_its_field(start_auto: dict[str, Any],
                                                                      models: dict[str, Any], blobs: Path,
                                                                      hoap2: Any) -> None:
    run = start_auto
    assert run["exit_code"] == 0, run["stderr"]
    running = [s for s in run["statuses"] if s["state"] == 1]  # one per command
    assert len(run["commands"]) == len(running) == N_TICKS
    assert all(s["last_status"] == 0 for s in running), sorted({s["last_status"] for s in running})
    assert [s["skill_index"] for s in running[:TO_VEL]] == [1] * TO_VEL  # 'auto', the --skill
    assert running[TO_VEL]["skill_index"] == 0 and running[TO_AUTO]["skill_index"] == 1
    assert run["statuses"][-1]["skill_switches"] == 2 and run["statuses"][-1]["rejected_goals"] == 0
    _check_auto_ticks(run, models, blobs, hoap2, range(0, TO_VEL), limited_first=False)
    _check_auto_ticks(run, models, blobs, hoap2, range(TO_AUTO, N_TICKS), limited_first=True)
    # the switch from the autonomous skill hands its motion over to the velocity skill as from any other
    # (docs/repertoire.md): v^s2 = [J(θ*)·Δθ; Δθ] with the autonomous tick's own J(θ*) and Δθ
    cmds, states = run["commands"], run["states"]
    tick = models["vel"].tick
    v = hoap2.vmax * tick
    lo, hi = hoap2.lower + hoap2.limit_margin, hoap2.upper - hoap2.limit_margin
    ref = _reference(models["vel"], (blobs / "vel.bin").read_bytes(), SWITCH_X)
    th0 = np.array(states[TO_VEL - 1])
    prev = np.array(cmds[TO_VEL - 1]["position"]) - th0
    ref._v_s2 = np.concatenate([hoap2.jacobian(th0) @ prev, prev])
    ref._last_cmd = np.array(cmds[TO_VEL - 1]["position"])
    ref._prev_theta, ref._prev_step = th0.copy(), prev.copy()
    for k in range(TO_VEL, TO_AUTO):
        th = np.array(states[k])
        c, d = ref.step(th)
        if k == TO_VEL:  # the first tick after the switch: held within vmax·tick of the step before
            want = np.clip(np.clip(th + np.clip(d, prev - v, prev + v), lo, hi), th - v, th + v) - th
            assert np.allclose(np.array(cmds[k]["position"]) - th, want, rtol=0, atol=1e-9)
        else:
            assert np.allclose(cmds[k]["position"], c, rtol=0, atol=1e-9), k
    # the field moves the arm (a held command, as after a failed tick, would leave it at rest)
    moved = np.abs(np.array(run["states"][TO_VEL - 1]) - run["states"][0])
    assert float(np.max(moved)) > 0.05, moved


def test_a_switch_to_an_autonomous_skill_runs_on_its_field(node_bin: Path, blobs: Path, models: dict[str, Any],
                                                           need_netns: None, tmp_path: Path, hoap2: Any) -> None:
    """Started on the velocity skill (the --blob's), switched to the autonomous one mid-motion at TO_AUTO."""
    run = run_scenario(__file__, "start_vel", node_bin, blobs, tmp_path)
    assert run["exit_code"] == 0, run["stderr"]
    running = [s for s in run["statuses"] if s["state"] == 1]
    assert len(run["commands"]) == len(running) == N_TICKS
    assert all(s["last_status"] == 0 for s in running), sorted({s["last_status"] for s in running})
    assert running[0]["skill_index"] == 0 and running[TO_AUTO]["skill_index"] == 1
    assert run["statuses"][-1]["skill_switches"] == 1  # the goal at TO_VEL names the skill in use
    _check_auto_ticks(run, models, blobs, hoap2, range(TO_AUTO, N_TICKS), limited_first=True)


def test_dsmod_sim_sequence_on_an_autonomous_skill(loop_binaries: None, blobs: Path, tmp_path: Path) -> None:
    """``dsmod sim --skill auto=AUTO.bin --sequence auto@HANDLE:at_goal...`` (the avoidance stage off: the
    field's straight approach is what is checked here): the node runs the step on the autonomous skill, the
    hand reaches the handle as the joint server measures it, and the step ends by its condition well before its
    timeout (the node's hand error is the autonomous tick's own FK)."""
    out = tmp_path / "r.json"
    env = {**os.environ, "DSMOD_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(REPO / "host_tools")}
    seq = "auto@{:.2f},{:.2f},{:.2f}:at_goal=0.005:600".format(*HANDLE)
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--blob", str(blobs / "vel.bin"), "--skill",
                        f"auto={blobs / 'auto.bin'}", "--sequence", seq, "--avoid", "off", "--json", str(out)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert out.exists(), r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["success"] and res["at_handle"] and res["final_error"] < 1e-3, res
    assert res["ticks"] < 400, res["ticks"]  # at_goal met (the step's timeout is 600 ticks)
    assert res["unsafe_commands"] == 0 and res["rejected_states"] == 0 and res["rejected_goals"] == 0
    assert res["timeouts"] == 0
