"""``dsmod experiment bucket``: a tiny 2 × 1 grid through the real LCM loop (skipped, with the reason, when
the loop cannot run here), and the design / table bookkeeping."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from dsmod import load_demos
from dsmod.apps import experiment as E
from dsmod.cli import experiment as experiment_cli
from dsmod.core.robot import load_robot
from dsmod.core.train import train
from dsmod.loop.process import find_binary
from dsmod.loop.sim import DEFAULT_DEMOS


def _loop_available() -> str | None:
    from dsmod.loop import netns

    for name in ("dsm_node", "hoap2_sim"):
        try:
            find_binary(name)
        except ValueError as exc:
            return f"{name} not built: {exc}"
    why = netns.reason_unavailable()
    if why is not None:
        return f"no private network namespace ({why}): the LCM loop needs one"
    return None


def test_grid_starts_and_feasibility() -> None:
    g = E.bucket_grid(5, 5, 0.03)
    assert g.shape == (25, 3)
    np.testing.assert_allclose(g.mean(axis=0), E.GRID_CENTER, atol=1e-12)
    assert np.ptp(g[:, 0]) == pytest.approx(0.12) and np.all(g[:, 2] == E.GRID_CENTER[2])
    # an odd sub-grid is the grid's centre: its runs are shared
    sub = {tuple(h) for h in E.bucket_grid(3, 3, 0.03)}
    assert sub <= {tuple(h) for h in g}
    box = (np.array([0.088, 0.107, -0.031]), np.array([0.100, 0.123, -0.026]))
    assert E.region_of(np.array([0.10, 0.12, -0.03]), box) == ("inside", 0.0)
    reg, d = E.region_of(np.array([0.115, 0.09, -0.03]), box)
    assert reg == "near" and d == pytest.approx(0.017)
    robot = load_robot("hoap2")
    demos = load_demos(DEFAULT_DEMOS, robot="hoap2")
    mean_start = np.mean([d.theta[0] for d in demos], axis=0)
    s = E.start_postures(8, robot, mean_start)
    np.testing.assert_array_equal(s[0], robot.clamp(robot.rest))
    assert s.shape == (9, 5) and len({tuple(r) for r in s}) == 9
    assert np.all(s >= robot.lower) and np.all(s <= robot.upper)
    # none of the new starts is the mean demonstrated start; the draw is fixed by the seed
    assert np.all(np.max(np.abs(s[1:] - mean_start), axis=1) >= E.START_MIN_DIST)
    np.testing.assert_array_equal(s, E.start_postures(8, robot, mean_start))
    # another seed (a tuning set): the same rest posture, other new starts from the same rule
    t = E.start_postures(8, robot, mean_start, seed=E.START_SEED + 12)
    np.testing.assert_array_equal(t[0], s[0])
    assert not {tuple(r) for r in t[1:]} & {tuple(r) for r in s[1:]}
    assert np.all(np.max(np.abs(t[1:] - mean_start), axis=1) >= E.START_MIN_DIST)
    # feasibility: a start hand below the rim inside the bucket footprint is infeasible, one beside it is not
    hand = robot.fk(robot.rest)[:3]
    under = (float(hand[0]), float(hand[1]), float(hand[2]) + 0.03)
    assert E.feasible_pair(robot, under, robot.rest, 0.0) == "start under the bucket"
    beside = (float(hand[0]) + 0.06, float(hand[1]), float(hand[2]) + 0.03)
    assert E.feasible_pair(robot, beside, robot.rest, 0.0) == ""
    assert E.feasible_pair(robot, beside, robot.rest, 0.006) == "unreachable"


def test_markdown_is_replaced_between_markers_only(tmp_path) -> None:
    p = tmp_path / "exp.md"
    E.write_markdown(p, "first table\n")
    p.write_text(p.read_text() + "\n## Discussion\n\nhand-written\n")
    E.write_markdown(p, "second table\n")
    text = p.read_text()
    assert "second table" in text and "first table" not in text
    assert text.endswith("## Discussion\n\nhand-written\n") and text.count(E.BEGIN) == 1


class _FakeResult:
    def __init__(self, success: bool) -> None:
        self.success, self.outcome, self.ticks, self.grasp_tick = success, "converged", 300, 200 if success else None
        self.final_error, self.contact_ticks, self.max_penetration = 0.0, 0 if success else 7, 0.0
        self.at_handle = self.from_above = self.orientation_ok = True
        self.deadline_misses, self.wall_time_s = 0, 0.0
        self.goal_error, self.hand_final, self.handle = 0.0, (), (0.1, 0.12, -0.03)


def test_design_and_tables_with_a_scripted_loop() -> None:
    """The bookkeeping against a scripted loop: a run grasps unless it is held for 1 s on the time clock
    or pushed; each distinct run is made once."""
    calls: list[dict] = []

    def fake(**kw):  # noqa: ANN003, ANN202
        calls.append(kw)
        p = kw["perturb"]
        held = bool(p) and p[0].hold and p[0].duration_s == 1.0 and "phase" not in str(kw["blob"])
        pushed = bool(p) and not p[0].hold
        assert not p or kw["min_ticks"] > p[0].tick
        return _FakeResult(not (held or pushed))

    def fake_peer(theta, tick, handle, start):  # noqa: ANN001, ANN202
        assert theta.shape[1] == 5
        return {"success": False, "grasp_tick": None, "ticks": 1, "final_error": 0.0, "contact_ticks": 3,
                "max_penetration": 0.0, "at_handle": True, "from_above": True, "orientation_ok": True}

    res = E.run_bucket_experiment(grid=(1, 1), n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer,
                                  model=train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10,
                                              robot="hoap2"))
    clocks = res["meta"]["clocks"]
    nc = len(clocks)
    per_pair = {"rows": 3 * nc, "tuned": nc, "peer": 1, "sweep": 12, "obstruction": 2 * nc * 7, "push": 2 * nc * 2}
    assert {k: len(v) for k, v in res["runs"].items()} == {k: 2 * v for k, v in per_pair.items()}
    distinct = {(tuple(c["handle"]), tuple(c["start_posture"]), c["gamma0"], c["modulation"], str(c["blob"]),
                 str(c["perturb"])) for c in calls}
    # the tuned rows' first trial (γ0 = 2) is the velocity row's run, made once
    assert len(distinct) == len(calls) == res["meta"]["n_runs"] - 2 - 2 * nc  # minus the peer and tuned specs
    assert all(len(r.trials) == 1 and r.trials[0]["gamma0"] == 2.0 for r in res["runs"]["tuned"])
    md = E.render_markdown(res)
    # the JSON of a run renders the same tables again (--from-json)
    again = E.result_from_json(json.loads(json.dumps(experiment_cli._to_json(res))))
    assert E.render_markdown(again).split("\n", 1)[1] == md.split("\n", 1)[1]  # (the date line aside)
    assert "| DMP (movement_primitives 0.9.1, joint space) | time | 0/1 = 0 % |" in md
    assert "### Targets" in md
    assert "hold 1 s at tick" in md and "| 2 | " in md  # the sweep's γ0 = 2 row
    if "phase" in clocks:
        assert "| velocity | phase | 1/1 = 100 % | 1/1 = 100 % (kept 100 %) |" in md
    assert "| velocity | time | 1/1 = 100 % | 0/1 = 0 % |" in md  # the push table


def test_small_grid_through_the_lcm_loop_with_the_peer(tmp_path, capsys) -> None:
    why = _loop_available()
    if why is not None:
        pytest.skip(why)
    pytest.importorskip("movement_primitives", reason="the DMP peer needs the dev extra (movement_primitives)")
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    model_path = tmp_path / "bucket.npz"
    model.save(model_path)
    parser = argparse.ArgumentParser()
    experiment_cli.add_parser(parser.add_subparsers())
    out, js = tmp_path / "t.md", tmp_path / "t.json"
    args = parser.parse_args(["experiment", "bucket", "--quick", "--parts", "rows,peer", "--model",
                              str(model_path), "-o", str(out), "--json", str(js)])
    assert args.func(args) == 0
    data = json.loads(js.read_text())
    rows, peer = data["runs"]["rows"], data["runs"]["peer"]
    assert len(peer) == 2 and len(rows) == 2 * 3 * len(data["meta"]["clocks"])
    # the demonstrated handle from the rest posture: the paper's result, the modulated reproduction grasps
    # without touching the bucket, the straight path runs into it
    rest = [r for r in rows if r["start"] == 0]
    assert all(r["success"] and r["contact_ticks"] == 0 for r in rest if r["gamma0"] == 2.0)
    assert all(not r["success"] and r["failure"] == "contact" for r in rows if r["gamma0"] == 0.0)
    # the peer ran through the scene and was judged by the joint server (a verdict with its numbers)
    assert all(r["kind"] == "dmp" and r["ticks"] > model.n_steps and np.isfinite(r["final_error"]) for r in peer)
    assert all(r["deadline_misses"] == 0 for r in rows)
    md = out.read_text()
    assert "| DMP (movement_primitives 0.9.1, joint space) | time |" in md
    printed = capsys.readouterr().out
    assert f"/{data['meta']['n_runs']} handle" in printed and "dmp:" in printed
