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


def _scripted_clutter_ok(kw: dict) -> bool:
    """The scripted loop's rule for the clutter part: a run with an extra object grasps only with the node's
    avoidance on."""
    return not kw.get("obstacles") or bool(kw.get("avoid"))


def test_design_and_tables_with_a_scripted_loop() -> None:
    """The bookkeeping against a scripted loop: a run grasps unless it is held for 1 s on the time clock
    or pushed, or has a clutter object and the avoidance off; the joint-space DMP never grasps, the
    obstacle-aware one always; each distinct run is made once; the tables are recounted here from the rule."""
    calls: list[dict] = []
    peer_calls: list[tuple] = []
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")

    def fake(**kw):  # noqa: ANN003, ANN202
        calls.append(kw)
        p = kw["perturb"]
        held = bool(p) and p[0].hold and p[0].duration_s == 1.0 and "phase" not in str(kw["blob"])
        pushed = bool(p) and not p[0].hold
        assert not p or kw["min_ticks"] > p[0].tick
        assert not (p and kw["avoid"])  # the sweep, holds and push are the paper's controller
        return _FakeResult(not (held or pushed) and _scripted_clutter_ok(kw))

    def fake_peer(theta, tick, handle, start, obstacles=(), what=""):  # noqa: ANN001, ANN202
        assert theta.shape == (model.n_steps, 5)
        peer_calls.append((theta, tuple(handle), tuple(o.spec() for o in obstacles)))
        ok = "obstacle" in what
        return {"success": ok, "grasp_tick": None, "ticks": 1, "final_error": 0.0, "contact_ticks": 0 if ok else 3,
                "max_penetration": 0.0, "at_handle": True, "from_above": True, "orientation_ok": True}

    res = E.run_bucket_experiment(grid=(1, 1), n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer,
                                  model=model, clutter_draws=1)
    clocks = res["meta"]["clocks"]
    nc = len(clocks)
    n_cl = sum(len(v) for v in res["meta"]["clutter"].values())  # clutter situations (pairs with room: 1 each)
    assert 1 <= n_cl <= 2
    per_pair = {"rows": 2 * 3 * nc, "tuned": 2 * nc, "peer": 2, "sweep": 12, "obstruction": 2 * nc * 7,
                "push": 2 * nc * 2}
    got = {k: len(v) for k, v in res["runs"].items()}
    assert got.pop("clutter") == n_cl * (2 * 3 * nc + 2)
    assert got == {k: 2 * v for k, v in per_pair.items()}
    distinct = {(tuple(c["handle"]), tuple(c["start_posture"]), c["gamma0"], c["modulation"], str(c["blob"]),
                 str(c["perturb"]), c["avoid"], tuple(o.spec() for o in c["obstacles"])) for c in calls}
    # the tuned rows' first trial (γ0 = 2) is the velocity row's run, made once
    n_peer = 2 * 2 + 2 * n_cl
    assert len(distinct) == len(calls) == res["meta"]["n_runs"] - n_peer - 2 * 2 * nc  # minus peer and tuned specs
    assert len(peer_calls) == n_peer
    assert all(len(r.trials) == 1 and r.trials[0]["gamma0"] == 2.0 for r in res["runs"]["tuned"])
    # the clutter object reached the loop (for the joint server and the node) and both peers
    objs = {o for v in res["meta"]["clutter"].values() for o in v}
    assert {tuple(o.spec() for o in c["obstacles"]) for c in calls} == {()} | {(o,) for o in objs}
    assert {p[2] for p in peer_calls} == {()} | {(o,) for o in objs}
    assert all(not c["obstacles"] for c in calls if c["perturb"])
    md = E.render_markdown(res)
    # the JSON of a run renders the same tables again (--from-json)
    again = E.result_from_json(json.loads(json.dumps(experiment_cli._to_json(res))))
    assert E.render_markdown(again).split("\n", 1)[1] == md.split("\n", 1)[1]  # (the date line aside)
    assert "| DMP (movement_primitives 0.9.1, joint space) | time | 0/1 = 0 % |" in md
    assert "| DMP + obstacle coupling (movement_primitives 0.9.1, task space) | time | 1/1 = 100 % |" in md
    # today's rows with the avoidance off, the new ones with it on: the rule grasps both without clutter
    assert "| velocity (γ0 = 2) | time | 1/1 = 100 % |" in md
    assert "| acceleration + obstacles | time | 1/1 = 100 % |" in md
    # the clutter table, recounted from the rule: avoidance off never grasps, on always (feasible situations)
    head, _, clutter_md = md.partition("### Clutter")
    assert clutter_md
    n_new = sum(len(v) for k, v in res["meta"]["clutter"].items() if not k.endswith("start 0"))
    if n_new:
        assert f"| velocity (γ0 = 2) | time | 0/{n_new} = 0 % |" in clutter_md
        assert f"| velocity (γ0 = 2) + obstacles | time | {n_new}/{n_new} = 100 % |" in clutter_md
        assert (f"| DMP + obstacle coupling (movement_primitives 0.9.1, task space) | time | {n_new}/{n_new} = 100 % |"
                in clutter_md)
    summ = E.summary(res)
    assert summ["velocity/time"] == 1.0 and summ["velocity+obstacles/time"] == 1.0 and summ["dmp"] == 0.0
    if n_new:
        assert summ["clutter velocity/time"] == 0.0 and summ["clutter velocity+obstacles/time"] == 1.0
    # the targets: the obstacle rows at 100 % with no feasible run in contact
    assert "| best dsmod row ≥ 98 % |" in md
    assert "| ... with 0 feasible new-start runs in contact | 0 |" in md
    assert "### Targets" in md
    assert "hold 1 s at tick" in md and "| 2 | " in md  # the sweep's γ0 = 2 row
    if "phase" in clocks:
        assert "| velocity | phase | 1/1 = 100 % | 1/1 = 100 % (kept 100 %) |" in md
    assert "| velocity | time | 1/1 = 100 % | 0/1 = 0 % |" in md  # the push table


def test_clocks_and_the_tuned_row_can_be_left_out() -> None:
    """clocks=("time",), tuned=False: every dsmod run on the time-anchored blob, no tuned runs, and the tables
    neither show phase rows nor claim that something is missing."""
    calls: list[dict] = []
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=4, robot="hoap2")

    def fake(**kw):  # noqa: ANN003, ANN202
        calls.append(kw)
        return _FakeResult(True)

    res = E.run_bucket_experiment(grid=(1, 1), n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, model=model,
                                  parts=("rows",), clocks=("time",), tuned=False)
    assert tuple(res["meta"]["clocks"]) == ("time",)
    assert "tuned" not in res["runs"] or not res["runs"]["tuned"]
    assert len(res["runs"]["rows"]) == 2 * 3 * 2  # pairs × conditions × avoidance off/on
    assert calls and all("phase" not in str(c["blob"]) for c in calls)
    md = E.render_markdown(res)
    assert "| phase |" not in md and "missing" not in md
    assert "| acceleration + obstacles | time | 1/1 = 100 % |" in md
    with pytest.raises(ValueError, match="clocks: unknown"):
        E.run_bucket_experiment(grid=(1, 1), n_starts=1, run=fake, model=model, parts=("rows",), clocks=("tick",))


def test_small_grid_through_the_lcm_loop_with_the_peers_and_clutter(tmp_path, capsys) -> None:
    """``--quick --parts rows,peer,clutter`` through the real loop: the demonstrated handle from rest and one
    new start, every condition with the node's avoidance off and on, both DMP peers, one clutter object per
    pair."""
    why = _loop_available()
    if why is not None:
        pytest.skip(why)
    pytest.importorskip("movement_primitives", reason="the DMP peers need the dev extra (movement_primitives)")
    if not E.avoid_available():
        pytest.skip("the LCM loop has no obstacles (run_sim(obstacles=, avoid=))")
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    model_path = tmp_path / "bucket.npz"
    model.save(model_path)
    parser = argparse.ArgumentParser()
    experiment_cli.add_parser(parser.add_subparsers())
    out, js = tmp_path / "t.md", tmp_path / "t.json"
    args = parser.parse_args(["experiment", "bucket", "--quick", "--parts", "rows,peer,clutter", "--model",
                              str(model_path), "-o", str(out), "--json", str(js)])
    assert args.func(args) == 0
    data = json.loads(js.read_text())
    nc = len(data["meta"]["clocks"])
    rows, peer, clutter = data["runs"]["rows"], data["runs"]["peer"], data["runs"]["clutter"]
    assert len(rows) == 2 * 3 * 2 * nc and {r["kind"] for r in peer} == {"dmp", "dmp_obstacle"} and len(peer) == 4
    assert not [r["outcome"] for p in data["runs"].values() for r in p if r["outcome"].startswith("error")]
    # the demonstrated handle from the rest posture: the paper's result, the modulated reproduction grasps
    # without touching the bucket, the straight path runs into it (the avoidance off: the paper's controller)
    rest = [r for r in rows if r["start"] == 0 and not r["avoid"]]
    assert all(r["success"] and r["contact_ticks"] == 0 for r in rest if r["gamma0"] == 2.0)
    assert all(not r["success"] and r["failure"] == "contact" for r in rows if r["gamma0"] == 0.0 and not r["avoid"])
    # the node avoided what the joint server published: the bucket body and the bar (and the clutter object)
    assert all(r["obstacles_used"] == 0 for r in rows + clutter if r["kind"] == "dsmod" and not r["avoid"])
    assert all(r["obstacles_used"] == 2 for r in rows if r["avoid"])
    assert all(r["obstacles_used"] == 3 for r in clutter if r["kind"] == "dsmod" and r["avoid"])
    assert {r["clutter"] for r in clutter} == {o for v in data["meta"]["clutter"].values() for o in v}
    # the peers ran through the scene and were judged by the joint server (a verdict with its numbers)
    assert all(r["ticks"] > model.n_steps and np.isfinite(r["final_error"]) for r in peer + clutter
               if r["kind"].startswith("dmp"))
    assert all(r["deadline_misses"] == 0 for r in rows + clutter)
    md = out.read_text()
    assert "| DMP (movement_primitives 0.9.1, joint space) | time |" in md
    assert "| DMP + obstacle coupling (movement_primitives 0.9.1, task space) | time |" in md
    assert "| acceleration + obstacles | phase |" in md and "### Clutter" in md
    printed = capsys.readouterr().out
    assert f"/{data['meta']['n_runs']} handle" in printed and "dmp_obstacle:" in printed


def test_obstacle_peer_coupling_is_the_packages_term() -> None:
    """The obstacle-aware peer's coupling term, evaluated for all its points at once, against the package's
    own obstacle_avoidance_acceleration_3d point by point; and the points it sees of the bucket scene."""
    mp = pytest.importorskip("movement_primitives.dmp", reason="the DMP peers need the dev extra")
    from dsmod.apps import peer_obstacle as PO

    rng = np.random.default_rng(3)
    for _ in range(300):
        pts = rng.normal(size=(4, 3)) * 0.05
        y, yd = rng.normal(size=3) * 0.05, rng.normal(size=3) * rng.choice([1e-3, 0.1, 2.0])
        g, b = rng.uniform(10.0, 3000.0), rng.uniform(1.0, 20.0)
        term = PO.PointObstacleCoupling(pts, g, b)
        want = [mp.obstacle_avoidance_acceleration_3d(y, yd, p, g, b) for p in pts]
        np.testing.assert_allclose(term.acceleration(y, yd), want, rtol=1e-9, atol=1e-15)
        cd, cdd = term.coupling(y, yd)
        np.testing.assert_array_equal(cd, 0.0)
        np.testing.assert_allclose(cdd, np.sum(want, axis=0), rtol=1e-9, atol=1e-14)
    # the bucket scene as the joint server has it: the rim ring 1.5 cm below the handle, radius 4 cm
    h = np.array(E.GRID_CENTER)
    obs = PO.bucket_obstacles(h)
    rim = PO.obstacle_points(obs, PO.Coupling(points="rim"))
    assert rim.shape == (PO.RING_POINTS, 3)
    np.testing.assert_allclose(np.hypot(rim[:, 0] - h[0], rim[:, 1] - h[1]), 0.04, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rim[:, 2], h[2] - 0.015, rtol=0, atol=1e-15)
    assert PO.obstacle_points(obs, PO.Coupling(points="rim", bar=True)).shape == (PO.RING_POINTS + 3, 3)
    cp = PO.Coupling(300.0, 5.0, "surface", True)
    assert PO.parse_coupling(cp.spec()) == cp
    with pytest.raises(ValueError, match="GAMMA,BETA,POINTS"):
        PO.parse_coupling("300,rim")


def test_clutter_draws_follow_their_distribution() -> None:
    """The clutter objects against their documented distribution, recomputed here: the centre decomposed
    along the segment start hand → handle, sideways (horizontal, across it) and up; the rejection rules
    by distances computed here; the same object for a pair whatever the rest of the design."""
    from dsmod.core.controller import ik

    robot = load_robot("hoap2")
    demos = load_demos(DEFAULT_DEMOS, robot="hoap2")
    mean_start = np.mean([d.theta[0] for d in demos], axis=0)
    starts = E.start_postures(8, robot, mean_start)
    h = np.array(E.GRID_CENTER)
    goal = ik(robot, h, np.mean([d.theta[-1] for d in demos], axis=0))
    n_obj = 0
    for s in (0, 1, 4, 8):
        a = robot.fk(starts[s])[:3]
        for draw in range(3):
            ob, _rejected = E.clutter_draw(robot, h, starts[s], goal, draw)
            assert ob is not None
            again, _ = E.clutter_draw(robot, h, starts[s], goal, draw)
            assert again == ob
            n_obj += 1
            d = h - a
            side = np.cross(d, [0.0, 0.0, 1.0])
            side /= np.linalg.norm(side)
            u, sd, up = np.linalg.solve(np.stack([d, side, [0.0, 0.0, 1.0]], axis=1), np.asarray(ob.p) - a)
            assert 0.3 <= u <= 0.7 and abs(sd) <= 0.02 and 0.0 <= up <= 0.03
            if ob.shape == 1:
                assert 0.015 <= ob.size[0] <= 0.03
                gap = lambda x, ob=ob: float(np.linalg.norm(x - np.asarray(ob.p))) - ob.size[0]  # noqa: E731
            else:
                assert all(0.01 <= v <= 0.02 for v in ob.size) and 0.0 <= ob.yaw < np.pi
                c, sn = np.cos(ob.yaw), np.sin(ob.yaw)

                def gap(x, ob=ob, c=c, sn=sn):  # noqa: ANN001, ANN202
                    w = x - np.asarray(ob.p)
                    q = np.abs([c * w[0] + sn * w[1], -sn * w[0] + c * w[1], w[2]]) - np.asarray(ob.size)
                    return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
            # not swallowing the start arm, the goal arm, the handle (points on the arm's axes, 1 mm apart)
            for th, keep in ((starts[s], 0.02), (goal, 0.02)):
                origins, _ax, _rot = robot.frames(th)
                sh, el, tip = origins[3], origins[4], robot.fk(th)[:3]
                f = np.linspace(0.0, 1.0, 200)[:, None]
                pts = np.vstack([sh + f * (el - sh), el + f * (tip - el)])
                assert min(gap(p) for p in pts) >= keep - 2e-3
            assert gap(h) >= 0.03 - 1e-12
            # its centre is not in the bucket body
            cz = ob.p[2]
            assert not (np.hypot(ob.p[0] - h[0], ob.p[1] - h[1]) < 0.04 and h[2] - 0.075 < cz < h[2] - 0.015)
    assert n_obj == 12


def test_the_centre_of_a_bigger_run_renders_as_the_smaller_run() -> None:
    """``--from-json --centre``: the central position of a 3 × 1 run, against a run of that one position."""

    def fake(**kw):  # noqa: ANN003, ANN202
        # grasps only with the bucket in the middle column or further out, and only with the avoidance on
        return _FakeResult(kw["handle"][0] >= 0.1 and bool(kw["avoid"]))

    def fake_peer(theta, tick, handle, start, obstacles=(), what=""):  # noqa: ANN001, ANN202
        ok = handle[0] > 0.1
        return {"success": ok, "grasp_tick": None, "ticks": 1, "final_error": 0.0, "contact_ticks": 0 if ok else 2,
                "max_penetration": 0.0, "at_handle": True, "from_above": True, "orientation_ok": True}

    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    kw = dict(n_starts=2, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer, model=model, parts=("rows", "peer"))
    big = E.run_bucket_experiment(grid=(3, 1), **kw)
    small = E.run_bucket_experiment(grid=(1, 1), **kw)
    again = E.result_from_json(json.loads(json.dumps(experiment_cli._to_json(big))))
    centre = E.subset_grid(again, (1, 1))
    assert centre["meta"]["n_runs"] == small["meta"]["n_runs"]
    assert E.render_markdown(centre).split("\n", 1)[1] == E.render_markdown(small).split("\n", 1)[1]
    assert E.summary(centre) == E.summary(small)
    with pytest.raises(ValueError, match="not inside"):
        E.subset_grid(again, (5, 1))


def test_reuse_makes_only_the_runs_an_earlier_run_lacks() -> None:
    """``--reuse``: a 3 × 1 run after a 1 × 1 run of the same design makes only the outer positions' runs,
    and its tables are those of a 3 × 1 run made whole."""
    calls: list[tuple] = []

    def fake(**kw):  # noqa: ANN003, ANN202
        calls.append(tuple(kw["handle"]))
        return _FakeResult(kw["handle"][1] >= 0.12 and not kw["obstacles"])

    def fake_peer(theta, tick, handle, start, obstacles=(), what=""):  # noqa: ANN001, ANN202
        calls.append(tuple(handle))
        return {"success": True, "grasp_tick": None, "ticks": 1, "final_error": 0.0, "contact_ticks": 0,
                "max_penetration": 0.0, "at_handle": True, "from_above": True, "orientation_ok": True}

    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    kw = dict(n_starts=1, sub_grid=(1, 1), jobs=1, run=fake, run_peer=fake_peer, model=model,
              parts=("rows", "peer", "clutter"), clutter_draws=1)
    small = E.run_bucket_experiment(grid=(1, 1), **kw)
    calls.clear()
    whole = E.run_bucket_experiment(grid=(1, 3), **kw)
    centre = tuple(float(v) for v in E.GRID_CENTER)
    n_centre, n_whole = sum(c == centre for c in calls), len(calls)
    assert 0 < n_centre < n_whole
    calls.clear()
    prev = E.result_from_json(json.loads(json.dumps(experiment_cli._to_json(small))))
    again = E.run_bucket_experiment(grid=(1, 3), reuse=[prev], **kw)
    # every run at the centre (rows, peers, the clutter part on the 1 x 1 sub-grid) came from the earlier run
    assert centre not in calls and len(calls) == n_whole - n_centre
    assert again["meta"]["reused"] == small["meta"]["n_runs"]
    note = f"; {again['meta']['reused']} table entries taken from the earlier run of the same design (--reuse)"

    def body(md: str) -> str:  # the tables, without the header line's run counts and times
        return md.split("\n", 1)[1]

    assert body(E.render_markdown(again)) == body(E.render_markdown(whole))
    assert note.lstrip("; ") in E.render_markdown(again).split("\n", 1)[0]
    assert E.summary(again) == E.summary(whole)
    # another design is refused
    other = E.result_from_json(json.loads(json.dumps(experiment_cli._to_json(small))))
    other["meta"]["K"] = 3
    with pytest.raises(ValueError, match="design differs"):
        E.run_bucket_experiment(grid=(1, 3), reuse=[other], **kw)
