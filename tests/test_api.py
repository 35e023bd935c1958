"""The notebook-facing API: short reprs of the public result classes (facts, no arrays) and progress
reported through a callback or the ``logging`` logger ``dsmod.train``."""

from __future__ import annotations

import logging
import re
import warnings

import dsmod
import numpy as np
import pytest
from dsmod.core.gmm import choose_k, fit_gmm
from dsmod.core.robot import load_robot
from dsmod.core.train import KRangeWarning, train, training_data

MAX_REPR = 300  # characters: a line or two in a notebook


def short(obj: object, *facts: str) -> str:
    text = repr(obj)
    assert len(text) <= MAX_REPR, text
    assert "array(" not in text and "\n" not in text, text
    for f in facts:
        assert f in text, (f, text)
    return text


def test_model_repr(model_hoap2, model_paper1d):
    short(model_hoap2, "Model(", f"K={model_hoap2.n_components}", f"T={model_hoap2.n_steps}", "m=3", "n=5",
          "robot='hoap2'", "modulation='velocity'", "variance='paper'")
    short(model_paper1d, "K=6", "m=0", "n=1", "robot=None")


def test_trajectory_repr(model_hoap2):
    traj = dsmod.reproduce(model_hoap2, n_ticks=80, perturb=[(10, [0.05] * 5), (20, [0.05] * 5)],
                           goal_switch=(30, {"x": model_hoap2.end[:3]}), hold=(40, 5))
    text = short(traj, "Trajectory(80 ticks", f"T={model_hoap2.n_steps}", "m=3", "n=5", "engine='python'",
                 "modulation='velocity'", "clock='time'", "2 perturbations", "1 goal switch", "5 ticks held")
    err = float(re.search(r"final error (\S+) m", text).group(1))
    assert err == pytest.approx(traj.final_error, rel=1e-2)


def test_other_result_reprs(model_hoap2, hoap2_demos):
    d = hoap2_demos[0]
    short(d, f"Demonstration({len(d)} samples", "n=5", "m=3", repr(d.source))
    short(model_hoap2.gmr(np.arange(7.0)), "GmrResult(N=7", "K=5", "d=8")
    short(model_hoap2.tables, "GmrTables(K=5", "d=8")
    td = training_data(hoap2_demos, n_steps=50, robot="hoap2")
    short(td, f"TrainingData({len(hoap2_demos)} demonstrations", "T=50", f"{51 * len(hoap2_demos)} rows",
          "dimension 9")
    fit = fit_gmm(td.rows, 3)
    short(fit, "GmmFit(K=3", "D=9", f"N={td.rows.shape[0]}", "EM iterations")
    _, sel = choose_k(td.rows, (2, 3))
    short(sel, "KSelection(criterion='bic'", "of 2..3")


def test_progress_callback_per_k(paper1d_demos):
    msgs: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KRangeWarning)
        model = train(paper1d_demos, k_range=(2, 4), n_steps=60, criterion="heldout", progress=msgs.append)
    assert msgs[0].startswith(f"{len(paper1d_demos)} demonstrations, T=60 ticks")
    for k in (2, 3, 4):
        assert any(re.match(rf"K={k}: \d+ EM iterations.*BIC", m) for m in msgs), (k, msgs)
        assert any(m.startswith(f"K={k}: held-out log-likelihood") for m in msgs), (k, msgs)
    assert msgs[-1] == f"held-out likelihood selects K={model.n_components}"


def test_progress_goes_to_logging_without_a_callback(paper1d_demos, caplog):
    caplog.set_level(logging.INFO, logger="dsmod.train")
    train(paper1d_demos, n_components=3, n_steps=60)
    lines = [r.getMessage() for r in caplog.records if r.name == "dsmod.train"]
    assert lines and lines[0].startswith(f"{len(paper1d_demos)} demonstrations")
    assert any(line.startswith("K=3: ") and "BIC" in line for line in lines)


def test_robot_repr():
    rob = load_robot("hoap2")
    text = short(rob, "Robot('hoap2'", "5 joints", "waist_pitch", "1 end-effector(s)", "m=3")
    assert "array" not in text
