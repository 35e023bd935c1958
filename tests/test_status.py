"""dsmod.core.status.Status is the C library's dsm_status: the same enumerators with the same values as the
header's enum (read from the header text, and as the C compiler sees it through the cffi module), and the
same names as the built library's dsm_status_name, in both precisions."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from dsmod.core.status import Status, status_name
from firmware_util import runtime


def header_enum(repo: Path) -> dict[str, int]:
    header = repo / "firmware" / "include" / "dsm" / "dsm_types.h"
    text = re.sub(r"/\*.*?\*/", "", header.read_text(), flags=re.S)
    body = re.search(r"typedef\s+enum\s+dsm_status\s*\{(.*?)\}\s*dsm_status\s*;", text, re.S)
    assert body is not None, f"{header}: no typedef enum dsm_status"
    out: dict[str, int] = {}
    for item in body.group(1).split(","):
        m = re.fullmatch(r"\s*(DSM_\w+)\s*=\s*(\d+)\s*", item)
        assert m is not None, f"{header}: enumerator {item.strip()!r} has no explicit value"
        out[m.group(1)] = int(m.group(2))
    return out


def test_status_is_the_header_enum(repo: Path) -> None:
    assert {s.name: int(s) for s in Status} == header_enum(repo)


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_status_is_the_library_enum(real: str) -> None:
    rt = runtime(real)
    assert dict(rt.ffi.typeof("dsm_status").relements) == {s.name: int(s) for s in Status}
    for s in Status:
        assert rt.ffi.string(rt.lib.dsm_status_name(s)).decode() == s.name
    beyond = max(Status) + 1
    assert rt.ffi.string(rt.lib.dsm_status_name(beyond)).decode() == "DSM_E_UNKNOWN"


def test_status_name() -> None:
    assert status_name(6) == "DSM_E_CRC" and status_name(Status.DSM_OK) == "DSM_OK"
    assert status_name(99) == "status 99"
