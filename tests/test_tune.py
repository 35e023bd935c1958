"""dsmod tune-gamma: the update rule (more modulation after contact / not from above, less after short /
overshoot / out of reach, geometric bisection once bracketed), the trial loop against a scripted plant,
--ask from piped answers, and the loop through the simulator (lockstep, private network namespace)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import pytest
from dsmod.apps.tune import GAMMA_MAX, STEP, Trial, ask_outcome, next_gamma0, tune_gamma


def _t(g: float, outcome: str) -> Trial:
    return Trial(g, outcome, "", outcome == "success")


def test_rule_more_less_and_bisect() -> None:
    assert next_gamma0([_t(2.0, "side_contact")], 2.0) == pytest.approx(2.0 * STEP)
    assert next_gamma0([_t(2.0, "overshoot")], 2.0) == pytest.approx(2.0 / STEP)
    tr = [_t(2.0, "not_from_above"), _t(3.0, "short")]
    assert next_gamma0(tr, 2.0) == pytest.approx(math.sqrt(6.0))
    # growing past the maximum turns to below everything tried
    tr = [_t(g, "side_contact") for g in (2.0, 3.0, 4.5, 6.75)]
    assert next_gamma0(tr, 2.0) == pytest.approx(2.0 / STEP)
    assert 6.75 * STEP > GAMMA_MAX


def test_loop_converges_on_a_scripted_plant() -> None:
    """A plant that grasps only for γ0 in [2.6, 2.9]: too little → contact, too much → overshoot."""
    calls: list[float] = []

    def plant(g: float) -> tuple[str, str]:
        calls.append(g)
        return ("success" if 2.6 <= g <= 2.9 else "side_contact" if g < 2.6 else "overshoot"), "scripted"

    res = tune_gamma(plant, 2.0, max_trials=8)
    assert res.success and 2.6 <= res.gamma0 <= 2.9 and len(res.trials) <= 8
    assert calls[0] == 2.0 and [t.gamma0 for t in res.trials] == calls
    assert all(not t.success for t in res.trials[:-1])
    # a plant that never succeeds: exactly max_trials trials
    res = tune_gamma(lambda g: ("side_contact", "x"), 2.0, max_trials=5)
    assert not res.success and len(res.trials) == 5


def test_ask_reads_answers_from_stdin() -> None:
    out = io.StringIO()
    assert ask_outcome(2.0, io.StringIO("bogus\n3\n"), out) == ("short", "operator")
    assert "not an outcome" in out.getvalue() and "gamma0 = 2" in out.getvalue()
    assert ask_outcome(2.0, io.StringIO("side contact\n"), out)[0] == "side_contact"
    with pytest.raises(ValueError):
        ask_outcome(2.0, io.StringIO(""), out)
    answers = io.StringIO("overshoot\nside_contact\nsuccess\n")
    res = tune_gamma(lambda g: ask_outcome(g, answers, out), 2.0)
    assert res.success and [t.outcome for t in res.trials] == ["overshoot", "side_contact", "success"]
    g1 = 2.0 / STEP
    assert res.trials[1].gamma0 == pytest.approx(g1) and res.gamma0 == pytest.approx(math.sqrt(2.0 * g1) * 1.0)


@pytest.mark.usefixtures("loop_binaries")
def test_cli_tunes_through_the_simulator(tmp_path) -> None:
    """Start 2 of the experiment, handle (0.16, 0.12, -0.03), from γ0 = 1 (contact at 1 and 1.5): the tuner
    raises γ0 and the simulator's task status reports a grasp within 8 trials."""
    import json

    from dsmod import load_demos, load_robot
    from dsmod.apps.experiment import start_postures
    from dsmod.cli import main
    from dsmod.core.export import to_blob
    from dsmod.core.train import train

    repo = Path(__file__).resolve().parents[1]
    blob = tmp_path / "params.bin"
    blob.write_bytes(to_blob(train(load_demos(repo / "data/bucket/demos.lcmlog", robot="hoap2"), robot="hoap2")))
    st = start_postures(3, load_robot("hoap2"))[2]
    out = tmp_path / "t.json"
    rc = main(["tune-gamma", "--blob", str(blob), "--handle", "0.16,0.12,-0.03", "--start-posture",
               ",".join(f"{v:.17g}" for v in st), "--gamma0", "1", "--json", str(out)])
    res = json.loads(out.read_text())
    assert rc == 0 and res["gamma0"] is not None and res["gamma0"] > 1.0
    assert [t["outcome"] for t in res["trials"]][-1] == "success"
    assert all(t["outcome"] == "side_contact" for t in res["trials"][:-1]) and len(res["trials"]) >= 2
