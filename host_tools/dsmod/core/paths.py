"""The repository checkout the package runs from, for the tools that need one.

``REPO`` is the directory that holds ``host_tools/`` when the package is imported from a checkout (an editable
install or ``PYTHONPATH=host_tools``): the C builds (``build/``), the shipped demonstrations (``data/``) and the
LCM binaries live under it. An installed wheel has no checkout: ``REPO`` is then a directory without those
files and :func:`in_checkout` is False; everything the core needs at run time (the robot descriptions) is
package data and never goes through ``REPO``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["REPO", "in_checkout"]

REPO = Path(__file__).resolve().parents[3]


def in_checkout() -> bool:
    """Whether :data:`REPO` is a checkout of the repository (it holds this package under ``host_tools/``)."""
    return (REPO / "host_tools" / "dsmod" / "core" / "paths.py").is_file()
