"""The repository root of the checkout the tests run from (found from this file, independently of the package's
``dsmod.core.paths.REPO``, which the tests check rather than trust)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
