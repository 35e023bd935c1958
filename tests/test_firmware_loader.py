"""Every rejection path of the C loader (dsm_model_load) against the blob rules, each with its own status,
and agreement with the Python parser (dsmod.core.export.parse_blob, the oracle) on the same bytes. The C side
gets each blob in a buffer of exactly its length (run under the asan build by test_firmware_asan.py)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from dsmod import load_robot
from dsmod.core.export import BlobError, blob_length, parse_blob, to_blob
from dsmod.core.status import Status
from firmware_util import fix_crc, random_model, runtime

S = Status
REALS = ["f64", "f32"]


def _py_status(blob: bytes, real: str) -> int:
    try:
        parse_blob(blob, real=real)
    except BlobError as exc:
        return exc.status
    return 0


def _table_index(n: int, e: int, k: int) -> dict[str, int]:
    d = 3 * e + n
    sizes = [("scalars", 8), ("translations", 3 * n), ("axes", 3 * n), ("lower", n), ("upper", n),
             ("vmax", n), ("tips", 3 * e), ("start", d), ("end", d), ("var_floor", d), ("priors", k),
             ("mu_t", k), ("var_t", k), ("mu_out", k * d), ("slope", k * d), ("sighat", k * d), ("stop", 0)]
    out, pos = {}, 0
    for name, count in sizes:
        out[name] = pos
        pos += count
    return out


class Blob:
    def __init__(self, data: bytes, real: str) -> None:
        self.data = bytes(data)
        self.real = real
        self.rsize = 4 if real == "f32" else 8
        _, _, _, _, self.K, self.n, self.E = struct.unpack_from("<4s6I", self.data, 0)
        self.roff = (64 + 4 * (self.n + self.E) + 7) & ~7
        self.idx = _table_index(self.n, self.E, self.K)

    def with_real(self, table: str, i: int, value: float) -> bytes:
        b = bytearray(self.data)
        fmt = "<f" if self.rsize == 4 else "<d"
        struct.pack_into(fmt, b, self.roff + (self.idx[table] + i) * self.rsize, value)
        return bytes(fix_crc(b))

    def with_u32(self, off: int, value: int, crc: bool = True) -> bytes:
        b = bytearray(self.data)
        struct.pack_into("<I", b, off, value & 0xFFFFFFFF)
        return bytes(fix_crc(b)) if crc else bytes(b)


@pytest.fixture(scope="module", params=REALS)
def blobs(request: pytest.FixtureRequest, model_hoap2) -> tuple:
    real = request.param
    rt = runtime(real)
    rng = np.random.default_rng(99)
    bi = random_model(rng, load_robot("hoap2_bimanual"), K=3, T=80)
    return rt, real, [Blob(to_blob(model_hoap2, real=real), real), Blob(to_blob(bi, real=real), real)]


def _check(rt, blob: bytes, real: str, want: str) -> None:
    got = rt.load_status(blob)
    py = _py_status(blob, real)
    assert got == S[want], f"C loader: {rt.status_name(got)}, expected {want}"
    assert py == S[want], f"Python parser: {rt.status_name(py)}, expected {want}"


def test_valid_blobs_load(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        assert rt.load_status(b.data) == 0
        assert rt.load_status(b.data + b"\0" * 13) == 0  # a longer buffer is fine
        assert len(b.data) == blob_length(b.K, b.n, b.E, b.rsize)
        assert rt.crc32(b.data[:-4]) == struct.unpack_from("<I", b.data, len(b.data) - 4)[0]


def test_truncated_at_every_length(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        for n in range(len(b.data)):
            assert rt.load_status(b.data[:n]) == S["DSM_E_SIZE"], n


def test_bit_flips_are_crc_errors(blobs) -> None:
    rt, real, bs = blobs
    rng = np.random.default_rng(1)
    for b in bs:
        for pos in range(40, len(b.data)):
            flipped = bytearray(b.data)
            flipped[pos] ^= 1 << int(rng.integers(8))
            assert rt.load_status(bytes(flipped)) == S["DSM_E_CRC"], pos


def test_header_rules(blobs) -> None:
    rt, real, bs = blobs
    b = bs[0]
    _check(rt, b"XSMB" + b.data[4:], real, "DSM_E_MAGIC")
    _check(rt, b.with_u32(4, 3, crc=False), real, "DSM_E_VERSION")
    _check(rt, b.with_u32(4, 3), real, "DSM_E_VERSION")
    _check(rt, b.with_u32(4, 0), real, "DSM_E_VERSION")
    other = "f32" if real == "f64" else "f64"
    assert rt.load_status(b.with_u32(8, 12 - b.rsize)) == S["DSM_E_REAL"]
    assert _py_status(b.data, other) == S["DSM_E_REAL"]
    for off, value in ((16, 17), (16, 0), (20, 17), (20, 0), (24, 3), (24, 0xFFFFFFFF)):
        _check(rt, b.with_u32(off, value), real, "DSM_E_DIMENSION")
    _check(rt, b.with_u32(36, len(b.data) + 8, crc=False), real, "DSM_E_SIZE")
    _check(rt, b.with_u32(36, len(b.data) - 8, crc=False), real, "DSM_E_SIZE")
    for off, value in ((12, 8), (12, 0x80000000), (28, 0), (32, 1001), (40, 0), (40, 1_000_001)):
        _check(rt, b.with_u32(off, value), real, "DSM_E_FORMAT")
    reserved = bytearray(b.data)
    reserved[47] = 1
    _check(rt, bytes(fix_crc(reserved)), real, "DSM_E_FORMAT")


def test_integer_table_rules(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        _check(rt, b.with_u32(64 + 4 * 1, 1), real, "DSM_E_FORMAT")  # own parent
        _check(rt, b.with_u32(64, 0xFFFFFFFE), real, "DSM_E_FORMAT")  # parent -2
        _check(rt, b.with_u32(64 + 4 * b.n, b.n), real, "DSM_E_FORMAT")  # effector on a missing joint
    bi = bs[1]  # n + E = 11: 4 bytes of padding
    assert bi.roff > 64 + 4 * (bi.n + bi.E)
    pad = bytearray(bi.data)
    pad[64 + 4 * (bi.n + bi.E)] = 1
    _check(rt, bytes(fix_crc(pad)), real, "DSM_E_FORMAT")


def test_nan_in_every_table(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        names = [k for k in b.idx if k != "stop"]
        for name in names:
            count = b.idx[names[names.index(name) + 1]] - b.idx[name] if name != names[-1] else \
                b.idx["stop"] - b.idx[name]
            if count == 0:
                continue
            for i in sorted({0, count - 1}):
                _check(rt, b.with_real(name, i, float("nan")), real, "DSM_E_NONFINITE")
            _check(rt, b.with_real(name, count // 2, float("inf")), real, "DSM_E_NONFINITE")


def test_value_rules(blobs) -> None:
    rt, real, bs = blobs
    b = bs[0]
    cases = [
        ("scalars", 0, 0.0, "DSM_E_FORMAT"), ("scalars", 1, -0.1, "DSM_E_FORMAT"),
        ("scalars", 4, -1.0, "DSM_E_FORMAT"), ("scalars", 6, 0.0, "DSM_E_FORMAT"),
        ("scalars", 7, -0.01, "DSM_E_FORMAT"), ("axes", 4, 1.5, "DSM_E_FORMAT"),
        ("upper", 2, -0.0175, "DSM_E_FORMAT"), ("vmax", 0, 0.0, "DSM_E_FORMAT"),
        ("var_floor", 3, 0.0, "DSM_E_VARIANCE"), ("var_floor", 0, -1e-9, "DSM_E_VARIANCE"),
        ("priors", 0, -0.1, "DSM_E_WEIGHTS"), ("priors", 1, 0.9, "DSM_E_WEIGHTS"),
        ("var_t", 1, 0.0, "DSM_E_VARIANCE"), ("var_t", 0, -3.0, "DSM_E_VARIANCE"),
        ("sighat", 5, -1e-12, "DSM_E_VARIANCE"),
    ]
    for table, i, value, want in cases:
        _check(rt, b.with_real(table, i, value), real, want)


def test_dimensions_over_the_maxima_with_consistent_length(blobs) -> None:
    """K = 17 with a blob of the matching length and CRC: the dimension rule, not the size rule, fires."""
    rt, real, bs = blobs
    b = bs[0]
    longer = bytearray(b.data[:-4]) + bytearray(blob_length(17, b.n, b.E, b.rsize) - len(b.data))
    struct.pack_into("<I", longer, 16, 17)
    struct.pack_into("<I", longer, 36, len(longer) + 4)
    longer += b"\0\0\0\0"
    _check(rt, bytes(fix_crc(longer)), real, "DSM_E_DIMENSION")


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the Python parser's float overflow on junk axes
def test_random_mutations_agree_with_the_python_parser(blobs) -> None:
    """Seeded fuzz: random bytes overwritten, CRC recomputed; C and Python give the same status."""
    rt, real, bs = blobs
    rng = np.random.default_rng(2024)
    seen = set()
    for trial in range(400):
        b = bs[trial % 2]
        data = bytearray(b.data)
        for _ in range(int(rng.integers(1, 4))):
            pos = int(rng.integers(0, len(data) - 4))
            data[pos] = int(rng.integers(256))
        if rng.random() < 0.9:
            try:
                fix_crc(data)
            except struct.error:
                pass
        blob = bytes(data)
        got, want = rt.load_status(blob), _py_status(blob, real)
        assert got == want, f"trial {trial}: C {rt.status_name(got)}, Python {rt.status_name(want)}"
        seen.add(got)
    assert len(seen) >= 4  # the fuzz reached several distinct rules
