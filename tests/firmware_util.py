"""Helpers shared by the firmware parity tests (tests/test_firmware_*.py): load the C runtime or skip
with the reason, random models, blob surgery."""

from __future__ import annotations

import struct
import zlib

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




def fix_crc(blob: bytearray) -> bytearray:
    length = struct.unpack_from("<I", blob, 36)[0]
    struct.pack_into("<I", blob, length - 4, zlib.crc32(bytes(blob[: length - 4])))
    return blob
