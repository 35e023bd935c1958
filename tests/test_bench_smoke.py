"""Smoke test of the benchmark drivers (bench/): each runs in a tiny mode and produces sane numbers.

No timing assertion anywhere: a number is only checked to exist and to be plausible (instructions > 0,
ticks counted as asked, two precisions agreeing on the result). The figures themselves live in
bench/RESULTS.md, written by ``bash bench/run.sh``.
"""

from __future__ import annotations

import importlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from repo import REPO

sys.path.insert(0, str(REPO / "bench"))
bench = importlib.import_module("bench")


@pytest.fixture(scope="module")
def blobs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    return bench.trained_model(tmp_path_factory.mktemp("bench"), 4)


@pytest.fixture(scope="module")
def drivers(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not found")
    out = tmp_path_factory.mktemp("tick_bench")
    return {real: bench.build_tick_bench(real, out) for real in ("f64", "f32")}


def test_tick_driver_times_and_counts(blobs: tuple[Path, dict[str, Path]], drivers: dict[str, Path]) -> None:
    _, b = blobs
    res = {}
    for real in ("f64", "f32"):
        t = bench.tick_time(drivers[real], b[real], 2)
        c = bench.tick_count(drivers[real], b[real], 2)
        assert t["real"] == real and t["K"] == 4 and t["n"] == 5 and t["m"] == 3
        assert t["ticks"] == 2 * (t["T"] + 1) == c["ticks"]
        assert 0 < t["min_ns"] <= t["median_ns"] and np.isfinite(t["tick_max_ns"])
        # the same deterministic closed loop: timing mode and counting mode end on the same command
        assert t["theta"] == c["theta"]
        res[real] = np.array(c["theta"])
    # float and double runtimes follow the same movement (to float round-off accumulated over T ticks)
    assert np.max(np.abs(res["f64"] - res["f32"])) < 1e-3
    assert bench.tick_count(drivers["f64"], b["f64"], 1, 0)["ticks"] == 0


def test_callgrind_instructions(blobs: tuple[Path, dict[str, Path]], drivers: dict[str, Path]) -> None:
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not found")
    r = bench.callgrind_per_tick(drivers["f64"], blobs[1]["f64"], 1)
    assert 100 < r["step"] < 1e6
    assert r["step"] <= r["whole"] < 2 * r["step"] + 1000  # the loop adds a little around the step


def test_python_and_gmr_queries(blobs: tuple[Path, dict[str, Path]]) -> None:
    model, _ = blobs
    py = bench.python_tick(model, 1)
    assert py["median_ns"] > 0 and py["ticks"] > 0
    q = bench.gmr_queries(model, 5)
    assert q["predict_ns"] > 0 and q["dsmod_gmr_ns"] > 0
    assert q["max_rel_diff_mean"] < 1e-8  # the gmr package's conditional mean is dsmod's GMR mean


def test_loglik_evaluator_matches_em() -> None:
    from dsmod import load_demos
    from dsmod.core.gmm import fit_gmm
    from dsmod.core.train import training_data

    rows = training_data(load_demos(bench.DEMOS), robot="hoap2").rows[::3]
    fit = fit_gmm(rows, 3)
    assert bench.mean_loglik(rows, fit.priors, fit.means, fit.covs) == pytest.approx(
        fit.log_likelihood / rows.shape[0], rel=1e-9)


def test_scaling_model_and_chain_robot(tmp_path: Path) -> None:
    from dsmod.core.export import parse_blob, to_blob
    from dsmod.core.robot import load_robot

    rob = load_robot("chain16", bench.chain_robot_file(tmp_path / "c.json", 16))
    assert rob.n_joints == 16 and rob.m == 3
    blob = parse_blob(to_blob(bench.synthetic_model(rob, 16, T=50), real="f64"))
    assert blob.K == 16 and blob.n == 16


def test_m4_instruction_count_under_qemu() -> None:
    m4count = importlib.import_module("m4count")
    elf = REPO / "build" / "cortex-m4" / "firmware" / "board" / "dsm_board.elf"
    if not elf.is_file() or shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-nm") is None:
        pytest.skip("board image (cmake --preset cortex-m4), qemu-system-arm or arm-none-eabi-nm missing")
    r = m4count.count_ticks(elf, sample_ticks=(0,), timeout=120)
    (s,) = r["samples"]
    assert 100 < s["instructions"] < 1e6
    assert 0 < s["stack_bytes"] < 64 * 1024


def test_lcm_loop_short(blobs: tuple[Path, dict[str, Path]]) -> None:
    from dsmod.loop import netns
    from dsmod.loop.process import find_binary

    try:
        find_binary("dsm_node")
        find_binary("hoap2_sim")
    except ValueError as exc:
        pytest.skip(str(exc))
    if not netns.available():
        pytest.skip(f"no private network namespace: {netns.reason_unavailable()}")
    lcm_loop = importlib.import_module("lcm_loop")
    r = lcm_loop.measure(blobs[1]["f64"], duration_s=1.0, period_ms=2.0, log=lambda _m: None)
    assert r["commands"] > 100
    assert r["latency_us"]["p50"] > 0 and r["deadline_misses"] is not None


def test_report_merge_keeps_the_sections_not_run(tmp_path: Path) -> None:
    """--merge: a section not run is copied from the existing report under a note naming that report's run;
    a section run replaces the old one; without --merge the old sections are dropped."""
    report = tmp_path / "RESULTS.md"
    report.write_text("# dsmod benchmark results\n\nRun at 2000-01-01 00:00:00 UTC, 9 s in total.\n\n"
                      "## Machine\n\n- old machine\n\n"
                      f"## {bench.RENDER['tick'][0]}\n\nold tick figures\n\n"
                      f"## {bench.RENDER['training'][0]}\n\nold training figures\n\n(5 s)\n")
    mi = bench.machine()
    failed = bench.Outcome("tick", None, "RuntimeError: no driver", 1.0)
    bench.write_report(report, mi, [failed], smoke=False, wall=1.0, merge=True)
    text = report.read_text()
    assert "old tick figures" not in text and "**Not measured**: RuntimeError: no driver" in text
    kept = text.split(f"## {bench.RENDER['training'][0]}")[1]
    assert "Kept from the previous report (run at 2000-01-01 00:00:00 UTC)" in kept
    assert "old training figures" in kept and "(5 s)" in kept
    assert "except the sections marked as kept from the previous report (training)" in text
    # merged again: the kept section keeps its note (the run that measured it), not this run's time
    bench.write_report(report, mi, [failed], smoke=False, wall=1.0, merge=True)
    assert report.read_text().count("Kept from the previous report (run at 2000-01-01 00:00:00 UTC)") == 1
    bench.write_report(report, mi, [failed], smoke=False, wall=1.0)
    assert "old training figures" not in report.read_text()
