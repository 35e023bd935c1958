"""Helpers shared by the firmware parity tests (tests/test_firmware_*.py): load the C runtime or skip
with the reason, random models (blob surgery: dsmod.core.export.layout / reseal)."""

from __future__ import annotations

import pytest
from dsmod import cruntime
from dsmod.core.model import random_model  # noqa: F401  (re-exported for the firmware tests)

# float build tolerance: relative to the movement's range (the parity bound of the float build)
F32_REL = 1e-4


def runtime(real: str) -> cruntime.CRuntime:
    """The C runtime of that precision, or a skip that says what to build (never a silent pass)."""
    try:
        return cruntime.load(real)
    except cruntime.CRuntimeError as exc:
        pytest.skip(f"C runtime ({real}) not available: {exc}")

