"""README's board-image table (section 6) says what the cortex-m4 build prints: flash, static RAM and the worst
stacks of its report (build/cortex-m4/firmware/board/dsm_board_report.txt, written by every build of the preset)."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
from repo import REPO

REPORT = REPO / "build" / "cortex-m4" / "firmware" / "board" / "dsm_board_report.txt"


def _readme_row(label: str) -> int:
    text = (REPO / "README.md").read_text()
    m = re.search(r"^\| " + re.escape(label) + r"[^|]*\| ([0-9,]+) B \|", text, flags=re.M)
    assert m, f"README: no board-table row {label!r}"
    return int(m.group(1).replace(",", ""))


@pytest.mark.skipif(not REPORT.exists(), reason="the cortex-m4 preset is not built (scripts/setup.sh builds it)")
def test_readme_board_table_is_the_build_report() -> None:
    report = REPORT.read_text()
    flash = int(re.search(r"flash incl\. \.data image (\d+) B", report).group(1))  # type: ignore[union-attr]
    ram = int(re.search(r"static RAM \(data\+bss\) (\d+) B", report).group(1))  # type: ignore[union-attr]
    step = int(re.search(r"worst stack dsm_controller_step: (\d+) B", report).group(1))  # type: ignore[union-attr]
    goal = int(re.search(r"worst stack dsm_controller_set_goal: (\d+) B", report).group(1))  # type: ignore[union-attr]
    assert _readme_row("flash (text + .data), whole image incl. libm and I/O") == flash
    assert _readme_row("static RAM (data + bss) at the default maxima") == ram
    assert _readme_row("worst stack of `dsm_controller_step`") == step
    assert _readme_row("worst stack of `dsm_controller_set_goal`") == goal


MAP = REPORT.parent / "dsm_board.map"
ELF = REPORT.parent / "dsm_board.elf"


@pytest.mark.skipif(not MAP.exists(), reason="the cortex-m4 preset is not built (scripts/setup.sh builds it)")
def test_board_image_links_no_field_code() -> None:
    """The board image never loads a learnt field (dsm_field_load), so the linker pulls no member of dsm_field.c
    from the library: the autonomous entry of the modulation table reaches the field only through the pointer
    dsm_field_load sets in the field. The linker's own record (the map's archive members) and the image's symbols
    say so."""
    members = MAP.read_text().split("\n\n", 2)[1]  # "Archive member included to satisfy reference ..."
    assert "libdsm.a(dsm_modulation.c.obj)" in members  # the table is linked ...
    assert "dsm_field.c" not in members  # ... and nothing of the field with it
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        pytest.skip("arm-none-eabi-nm not installed")
    symbols = subprocess.run([nm, str(ELF)], check=True, capture_output=True, text=True).stdout.split()
    assert "dsm_controller_init" in symbols
    field_code = {"dsm_field_load", "dsm_field_eval", "dsm_field_guard", "dsm_field_step", "dsm_controller_set_field"}
    assert not field_code & set(symbols)
