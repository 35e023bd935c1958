"""constraints.txt pins exactly the packages pyproject.toml names (no more, no fewer), each to one version,
and scripts/freeze_constraints.py reads the same list."""

from __future__ import annotations

import re
import sys

from repo import REPO


def _pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            m = re.fullmatch(r"([A-Za-z0-9_.-]+)==([A-Za-z0-9_.+-]+)", line.strip())
            assert m, f"constraints.txt: not NAME==VERSION: {line!r}"
            pins[m.group(1).lower().replace("_", "-")] = m.group(2)
    return pins


def test_constraints_pin_what_pyproject_names() -> None:
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import freeze_constraints
    finally:
        sys.path.pop(0)
    named = {n.lower().replace("_", "-") for n in freeze_constraints.names()}
    assert set(_pins()) == named
