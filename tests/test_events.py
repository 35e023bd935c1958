"""The one grammar of scheduled events (dsmod.core.events): every spelling ``dsmod reproduce`` and ``dsmod sim``
took before still parses to the same event, the new ones mean what the grammar says, bad input is one
ValueError line naming the option, and both commands go through it (their --help shows the grammar)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from dsmod import cli
from dsmod.core import events
from dsmod.core.events import PerturbEvent, parse_hold, parse_perturb, parse_switch, split_tick
from dsmod.core.model import Model
from dsmod.loop import sim
from repo import REPO

NAMES = ("hip", "knee", "ankle")


@pytest.mark.parametrize("text,want", [
    ("60:0.1", PerturbEvent(60, {0: 0.1})),  # dsmod reproduce's spelling
    ("0:0.1,-0.2,0.3", PerturbEvent(0, {0: 0.1, 1: -0.2, 2: 0.3})),
    ("60:0.1,", PerturbEvent(60, {0: 0.1})),  # an empty item is ignored, as reproduce did
    ("60:1=0.1", PerturbEvent(60, {1: 0.1})),  # dsmod sim's spelling
    ("60:1=0.1,knee=-0.05", PerturbEvent(60, {1: -0.05})),  # the name and the index of one joint: the last
    ("60:hip=0.2,2=0.3@0.5", PerturbEvent(60, {0: 0.2, 2: 0.3}, 0.5)),
    ("60:0.1,0.2@0", PerturbEvent(60, {0: 0.1, 1: 0.2}, 0.0)),
    ("64:hold@0.6", PerturbEvent(64, {}, 0.6, hold=True)),
    (" 7 : 2 = 1e-3", PerturbEvent(7, {2: 1e-3})),
])
def test_perturb_spellings(text: str, want: PerturbEvent) -> None:
    assert parse_perturb(text, joint_names=NAMES, n_joints=3) == want


def test_perturb_vector_puts_each_offset_on_its_joint() -> None:
    assert parse_perturb("5:2=0.3,0=-1").vector(4) == [-1.0, 0.0, 0.3, 0.0]
    assert parse_perturb("5:0.5,0.25").vector(3) == [0.5, 0.25, 0.0]


@pytest.mark.parametrize("text,needle", [
    ("60", "expected TICK:"), ("60:", "expected TICK:"), ("x:0.1", "tick must be an integer"),
    ("-1:0.1", "tick must be >= 0"), ("60:abc", "comma-separated numbers"), ("60:0.1,nan", "finite"),
    ("60:0=inf", "finite"), ("60:0=x", "delta must be a number"), ("60:0=0.1,0.2", "expected joint=delta"),
    ("60:elbow=0.1", "unknown joint 'elbow'"), ("60:3=0.1", "out of range 0..2"), ("60:-1=0.1", "out of range"),
    ("60:0.1,0.2,0.3,0.4", "4 offsets for 3 joints"), ("60:0=0.1@x", "@SECONDS"), ("60:0=0.1@-1", ">= 0"),
    ("60:0=0.1@inf", "finite"), ("60:hold", "hold needs @SECONDS"), ("60:hold@0", "> 0"), ("60:,", "no numbers"),
])
def test_perturb_errors_are_one_line_naming_the_option(text: str, needle: str) -> None:
    with pytest.raises(ValueError) as exc:
        parse_perturb(text, joint_names=NAMES, n_joints=3)
    msg = str(exc.value)
    assert msg.startswith("--perturb") and needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize("text,want", [
    ("80:theta=1.2", (80, {"theta": (1.2,)})),  # reproduce's spellings
    ("80:x=0.1,0.2,0.3", (80, {"x": (0.1, 0.2, 0.3)})),
    ("80:x=0.1,0.2,0.3:theta=1,2", (80, {"x": (0.1, 0.2, 0.3), "theta": (1.0, 2.0)})),
    ("60:0.10,0.13,-0.03", (60, {"x": (0.10, 0.13, -0.03)})),  # sim's spelling: x by default
])
def test_switch_spellings(text: str, want: tuple) -> None:
    assert parse_switch(text) == want


@pytest.mark.parametrize("text,needle", [
    ("80:y=1", "expected TICK:x=a,b,c"), ("80:x=1:x=2", "x given twice"), ("80:theta=a", "comma-separated"),
    ("80:x=", "no numbers"), ("80", "expected TICK:"),
])
def test_switch_errors(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match="^--switch") as exc:
        parse_switch(text)
    assert needle in str(exc.value)


def test_hold_and_tick() -> None:
    assert parse_hold("64:60") == (64, 60) and parse_hold("0:0") == (0, 0)
    for text, needle in (("64:-1", ">= 0"), ("64:1.5", "TICK:COUNT"), ("64", "TICK:")):
        with pytest.raises(ValueError, match="^--hold") as exc:
            parse_hold(text)
        assert needle in str(exc.value)
    assert split_tick("12:rest:more", "--x") == (12, "rest:more")
    with pytest.raises(ValueError, match="tick must be >= 1"):
        split_tick("0:1", "--x", first=1)


def test_sim_adapters_use_the_grammar(hoap2) -> None:
    """dsmod sim: TICK >= 1, joint names of the robot, x only, 3 numbers; the old spellings unchanged."""
    p = sim.parse_perturb("60:1=0.1", hoap2)
    assert (p.tick, p.offsets, p.duration_s, p.hold) == (60, {1: 0.1}, 0.0, ())
    name = hoap2.joint_names[2]
    assert sim.parse_perturb(f"60:{name}=-0.1@0.2", hoap2).offsets == {2: -0.1}
    assert sim.parse_perturb("60:0.1,0.2", hoap2).offsets == {0: 0.1, 1: 0.2}  # joint order: new in sim
    assert sim.parse_perturb("64:hold@0.6", hoap2).hold == tuple(range(hoap2.n_joints))
    assert sim.parse_switch("60:0.10,0.13,-0.03") == sim.Switch(60, (0.10, 0.13, -0.03))
    assert sim.parse_switch("60:x=0.10,0.13,-0.03") == sim.Switch(60, (0.10, 0.13, -0.03))
    for bad, needle in (("0:0=0.1", ">= 1"), (f"60:{hoap2.n_joints}=0.1", "out of range")):
        with pytest.raises(ValueError, match=needle):
            sim.parse_perturb(bad, hoap2)
    for bad, needle in (("60:theta=1", "x"), ("60:0.1,0.2", "3 numbers")):
        with pytest.raises(ValueError, match=needle):
            sim.parse_switch(bad)


def test_reproduce_runs_both_spellings_the_same(model_hoap2: Model, tmp_path: Path) -> None:
    """dsmod reproduce with the positional, the indexed and the named spelling of one push writes the same
    trajectory (and differs from the unpushed run: the push is applied)."""
    model_file = tmp_path / "m.npz"
    model_hoap2.save(model_file)
    name = model_hoap2.robot.joint_names[1]
    outs = {}
    for key, spec in (("none", None), ("order", "30:0,0.1"), ("index", "30:1=0.1"), ("name", f"30:{name}=0.1")):
        out = tmp_path / f"{key}.csv"
        argv = ["reproduce", str(model_file), "--ticks", "60", "-o", str(out)]
        argv += ["--perturb", spec] if spec else []
        assert cli.main(argv) == 0
        outs[key] = out.read_text()
    assert outs["order"] == outs["index"] == outs["name"] != outs["none"]


def test_reproduce_refuses_what_only_the_loop_does(model_hoap2: Model, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    model_file = tmp_path / "m.npz"
    model_hoap2.save(model_file)
    for spec in ("30:1=0.1@0.5", "30:hold@0.5"):
        rc = cli.main(["reproduce", str(model_file), "--perturb", spec, "-o", str(tmp_path / "t.csv")])
        err = capsys.readouterr().err
        assert rc != 0 and err.count("\n") == 1 and "ideal plant takes joint offsets only" in err, err


def test_help_and_readme_show_the_grammar() -> None:
    for cmd in ("reproduce", "sim"):
        code = "import sys; from dsmod import cli; sys.exit(cli.main(sys.argv[1:]))"
        out = subprocess.run([sys.executable, "-c", code, cmd, "--help"], capture_output=True, text=True,
                             check=True).stdout
        flat = " ".join(out.split())
        assert "TICK:J=D" in flat and "joint order" in flat, cmd
    readme = (REPO / "README.md").read_text()
    assert "TICK:J=D" in readme and "TICK:hold@SECONDS" in readme and "x=X,Y,Z" in readme
    assert events.__doc__ is not None and "TICK:BODY" in events.__doc__
