"""The committed Python LCM types (host_tools/dsm) are what lcm-gen makes from lcm_types/*.lcm today,
and every message type round-trips and carries a utime."""

from __future__ import annotations

import filecmp
import shutil
import subprocess
import sys
from pathlib import Path

import dsm
import pytest

REPO = Path(__file__).resolve().parents[1]


def test_generated_python_types_are_current(tmp_path: Path) -> None:
    lcm_gen = shutil.which("lcm-gen", path=str(Path(sys.executable).parent))
    if lcm_gen is None:
        pytest.fail("lcm-gen not found beside the Python interpreter: the lcm wheel is not installed")
    subprocess.run([lcm_gen, "-p", "--ppath", str(tmp_path), *sorted(map(str, (REPO / "lcm_types").glob("*.lcm")))],
                   check=True)
    generated = sorted(p.name for p in (tmp_path / "dsm").glob("*.py"))
    committed = sorted(p.name for p in (REPO / "host_tools" / "dsm").glob("*.py"))
    assert generated == committed
    match, mismatch, errors = filecmp.cmpfiles(tmp_path / "dsm", REPO / "host_tools" / "dsm", generated, shallow=False)
    assert not mismatch and not errors, f"regenerate host_tools/dsm with lcm-gen: {mismatch + errors}"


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
            assert dims[0] in (3, 6, 9, 16), f"{name}.{slot}: fixed-size arrays only"
