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


def test_grid_regions_and_starts() -> None:
    g = E.bucket_grid(5, 5, 0.03)
    assert g.shape == (25, 3)
    np.testing.assert_allclose(g.mean(axis=0), E.GRID_CENTER, atol=1e-12)
    assert np.ptp(g[:, 0]) == pytest.approx(0.12) and np.all(g[:, 2] == E.GRID_CENTER[2])
    box = (np.array([0.088, 0.107, -0.031]), np.array([0.100, 0.123, -0.026]))
    assert E.region_of(np.array([0.10, 0.12, -0.03]), box) == ("inside", 0.0)
    reg, d = E.region_of(np.array([0.115, 0.09, -0.03]), box)
    assert reg == "near" and d == pytest.approx(0.017)
    assert E.region_of(np.array([0.13, 0.12, -0.03]), box)[0] == "far"
    robot = load_robot("hoap2")
    s = E.start_postures(7, robot)
    np.testing.assert_array_equal(s[0], robot.clamp(robot.rest))
    assert s.shape == (7, 5) and len({tuple(r) for r in s}) == 7
    assert np.all(s >= robot.lower) and np.all(s <= robot.upper)


def test_markdown_is_replaced_between_markers_only(tmp_path) -> None:
    p = tmp_path / "exp.md"
    E.write_markdown(p, "first table\n")
    p.write_text(p.read_text() + "\n## Discussion\n\nhand-written\n")
    E.write_markdown(p, "second table\n")
    text = p.read_text()
    assert "second table" in text and "first table" not in text
    assert text.endswith("## Discussion\n\nhand-written\n") and text.count(E.BEGIN) == 1


def test_tiny_grid_through_the_lcm_loop(tmp_path, capsys) -> None:
    why = _loop_available()
    if why is not None:
        pytest.skip(why)
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), n_components=10, robot="hoap2")
    model_path = tmp_path / "bucket.npz"
    model.save(model_path)
    parser = argparse.ArgumentParser()
    experiment_cli.add_parser(parser.add_subparsers())
    out, js = tmp_path / "t.md", tmp_path / "t.json"
    args = parser.parse_args(["experiment", "bucket", "--grid", "2x1", "--starts", "1", "--model", str(model_path),
                              "--conditions", "modulated,unmodulated", "-o", str(out), "--json", str(js)])
    assert args.func(args) == 0
    runs = json.loads(js.read_text())["runs"]
    assert len(runs) == 4
    mod = [r for r in runs if r["condition"] == "modulated"]
    unmod = [r for r in runs if r["condition"] == "unmodulated"]
    assert [r["handle"][0] for r in mod] == pytest.approx([0.085, 0.115])
    # the seed's result, 1.5 cm either side of the demonstrated handle: the modulated reproduction grasps
    # without touching the bucket, the straight path runs into it
    assert all(r["success"] and r["contact_ticks"] == 0 and r["final_error"] <= 0.0151 for r in mod)
    assert all(not r["success"] and r["contact_ticks"] > 0 and r["failure"] == "contact" for r in unmod)
    assert all(r["deadline_misses"] == 0 for r in runs)
    md = out.read_text()
    assert "| modulated (γ0 = 2) | 2 | 2/2 = 100 % |" in md
    assert "| unmodulated (γ0 = 0) | 2 | 0/2 = 0 % |" in md
    assert "4 runs through the LCM loop" in md
    printed = capsys.readouterr().out
    assert "[experiment]   4/4" in printed and "modulated: 2/2 grasps" in printed
