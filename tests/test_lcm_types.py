"""The committed Python LCM types (host_tools/dsmod/msg) are what lcm-gen makes from lcm_types/*.lcm today,
and every message type round-trips and carries a utime."""

from __future__ import annotations

import filecmp
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from dsmod import msg as dsm
from dsmod.loop.channels import CHANNELS
from repo import REPO


def test_generated_python_types_are_current(tmp_path: Path) -> None:
    if shutil.which("lcm-gen", path=str(Path(sys.executable).parent)) is None:
        pytest.fail("lcm-gen not found beside the Python interpreter: the lcm wheel is not installed")
    subprocess.run(["bash", str(REPO / "scripts" / "gen_lcm_types.sh"), str(tmp_path)], check=True,
                   env={**os.environ, "PYTHON": sys.executable})
    generated = sorted(p.name for p in tmp_path.glob("*.py"))
    committed = sorted(p.name for p in (REPO / "host_tools" / "dsmod" / "msg").glob("*.py"))
    assert generated == committed
    assert "joint_state_t.py" in generated
    match, mismatch, errors = filecmp.cmpfiles(tmp_path, REPO / "host_tools" / "dsmod" / "msg", generated,
                                               shallow=False)
    assert not mismatch and not errors, f"run scripts/gen_lcm_types.sh: {mismatch + errors} differ"


@pytest.mark.parametrize("name", [n for n in dir(dsm) if n.endswith("_t")])
def test_every_message_has_utime_and_round_trips(name: str) -> None:
    cls = getattr(dsm, name)
    msg = cls()
    assert "utime" in cls.__slots__
    msg.utime = 1_234_567_890_123
    back = cls.decode(msg.encode())
    assert back.utime == msg.utime
    for slot, dims in zip(cls.__slots__, cls.__dimensions__, strict=True):
        if dims:
            assert isinstance(dims[0], int) and dims[0] in (2, 3, 6, 9, 16), f"{name}.{slot}: fixed-size arrays only"


def test_channel_names_are_those_of_the_node_and_the_joint_server() -> None:
    """dsmod.loop.channels.CHANNELS against the defaults in dsm_node.c (``.ch_<role> = "..."``) and hoap2_sim's
    options.hpp (``std::string <role> = "..."``): every channel either binary uses has that name in Python."""
    node = re.findall(r'\.ch_(\w+) = "(DSM_\w+)"', (REPO / "firmware" / "desktop" / "dsm_node.c").read_text())
    options = (REPO / "host_tools" / "hoap2_sim" / "options.hpp").read_text()
    sim = re.findall(r'std::string (\w+) = "(DSM_\w+)"', options)
    assert {r for r, _ in node} == {"state", "goal", "command", "status", "obstacles", "sequence", "task", "gripper"}
    assert {r for r, _ in sim} == {"state", "command", "teach", "control", "perturbation", "task", "obstacles",
                                   "gripper"}
    for role, name in node + sim:
        assert CHANNELS[role] == name, role
    assert len(set(CHANNELS.values())) == len(CHANNELS)
