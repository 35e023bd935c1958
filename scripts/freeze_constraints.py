"""Print constraints.txt: the installed version of every package pyproject.toml names (dependencies and every
extra), in pyproject's order, after the header comment. Usage (Python >= 3.11: tomllib):
``.venv/bin/python scripts/freeze_constraints.py > constraints.txt``."""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[1]
HEADER = """\
# The exact versions of every package pyproject.toml names (dependencies and the dev extra), as installed in
# the .venv with which the figures (docs/figures) and the benchmarks (bench/RESULTS.md: Python 3.11.7, the
# same numpy, scipy, scikit-learn and gmr) were made. Reproduce that environment with
#   .venv/bin/pip install -e ".[dev]" -c constraints.txt
# (scripts/setup.sh installs the newest versions pyproject.toml allows). Regenerated from the .venv by
#   .venv/bin/python scripts/freeze_constraints.py > constraints.txt
"""


def names() -> list[str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"]) + [r for extra in project["optional-dependencies"].values() for r in extra]
    return list(dict.fromkeys(re.split(r"[<>=!~ \[;]", r, maxsplit=1)[0] for r in reqs))


def main() -> int:
    lines = []
    for name in names():
        try:
            lines.append(f"{name}=={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            print(f"freeze_constraints.py: {name} is not installed (pip install -e .[dev])", file=sys.stderr)
            return 1
    sys.stdout.write(HEADER + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
