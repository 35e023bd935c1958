"""Every rejection path of the C loader (dsm_model_load) against the blob rules, each with its own status,
and agreement with the Python parser (dsmod.core.export.parse_blob, the oracle) on the same bytes. The C side
gets each blob in a buffer of exactly its length (run under the asan build by test_firmware_asan.py)."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
from dsmod import load_robot
from dsmod.core.export import (
    HEADER_FIELDS,
    HEADER_SIZE,
    SCALARS,
    BlobError,
    blob_length,
    layout,
    parse_blob,
    reseal,
    table_counts,
    to_blob,
)
from dsmod.core.status import Status
from firmware_util import random_model, runtime
from repo import REPO

S = Status
REALS = ["f64", "f32"]


def _py_status(blob: bytes, real: str) -> int:
    try:
        parse_blob(blob, real=real)
    except BlobError as exc:
        return exc.status
    return 0


class Blob:
    def __init__(self, data: bytes, real: str) -> None:
        self.data = bytes(data)
        self.real = real
        self.lay = layout(self.data)
        self.rsize, self.K, self.n, self.E = self.lay.real_size, self.lay.K, self.lay.n, self.lay.E

    def with_real(self, table: str, i: int, value: float) -> bytes:
        b = bytearray(self.data)
        struct.pack_into(self.lay.real_format, b, self.lay.real(table, i), value)
        return reseal(b)

    def with_u32(self, off: int | str, value: int, crc: bool = True) -> bytes:
        """``off`` a byte offset or a header field name."""
        b = bytearray(self.data)
        struct.pack_into("<I", b, HEADER_FIELDS[off] if isinstance(off, str) else off, value & 0xFFFFFFFF)
        return reseal(b) if crc else bytes(b)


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
        assert b.lay.length == len(b.data) and b.lay.crc == len(b.data) - 4


def _doc_tables() -> tuple[list[tuple[int, str]], list[str]]:
    """The header table of docs/blob-format.md as (offset, type) rows and the count column of its real-table
    table, read from the document (an oracle independent of dsmod.core.export)."""
    text = (REPO / "docs" / "blob-format.md").read_text()
    header = [(int(m.group(1)), m.group(2)) for m in re.finditer(r"^\| (\d+) \| (char\[4\]|u32|u8\[20\]) \|", text,
                                                                re.M)]
    counts = re.findall(r"^\| (8|n|3n|3E|d|K|K·d) \| (?:scalars|joint|lower|upper|velocity|tip|mean|variance|priors|"
                        r"mu_t|var_t|mu_out|slope|sighat)", text, re.M)
    return header, counts


def test_layout_matches_the_format_document() -> None:
    """The layout helpers against docs/blob-format.md: header offsets and field sizes, the order and counts of
    the real tables, the padding and the CRC position, for a few dimensions."""
    header, counts = _doc_tables()
    assert [o for o, _ in header] == list(HEADER_FIELDS.values())
    size = {"char[4]": 4, "u32": 4, "u8[20]": 20}
    assert [o + size[t] for o, t in header] == [o for o, _ in header[1:]] + [HEADER_SIZE]
    assert len(SCALARS) == 8
    for k, n, e in ((1, 1, 0), (3, 5, 1), (16, 9, 2), (2, 2, 3)):
        d = 3 * e + n
        want = [eval(c.replace("·", "*").replace("3n", "3*n").replace("3E", "3*E"),  # noqa: S307
                     {"n": n, "E": e, "K": k, "d": d}) for c in counts]
        assert [c for _, c in table_counts(k, n, e)] == want
        for rsize in (4, 8):
            data = bytearray(HEADER_SIZE)
            struct.pack_into("<5I", data, 8, rsize, 0, k, n, e)
            lay = layout(data)
            ints_end = 64 + 4 * (n + e)
            reals = ints_end + (-ints_end) % 8
            assert (lay.ints, lay.padding, lay.reals) == (64, ints_end, reals)
            assert lay.crc == reals + rsize * sum(want) and lay.length == lay.crc + 4
            assert lay.real("sighat", k * d - 1) == lay.crc - rsize
            assert lay.real("limit_margin") == reals + 7 * rsize
            with pytest.raises(IndexError):
                lay.real("priors", k)


def _c_tables(p, n: int, e: int, k: int, d: int) -> dict[str, list[float]]:
    """The real tables of a loaded dsm_model, flattened in blob order (axes as the loader normalised them)."""
    def rows(arr, count: int, width: int) -> list[float]:
        return [float(arr[i][j]) for i in range(count) for j in range(width)]

    return {
        "scalars": [float(getattr(p, name)) for name in SCALARS], "translations": rows(p.trans, n, 3),
        "axes": rows(p.axis, n, 3), "lower": list(p.lower)[:n], "upper": list(p.upper)[:n],
        "vmax": list(p.vmax)[:n], "tips": rows(p.tip, e, 3), "start": list(p.start)[:d], "end": list(p.end)[:d],
        "var_floor": list(p.var_floor)[:d], "priors": list(p.prior)[:k], "mu_t": list(p.mu_t)[:k],
        "var_t": list(p.var_t)[:k], "mu_out": rows(p.mu_out, k, d), "slope": rows(p.slope, k, d),
        "sighat": rows(p.sighat, k, d),
    }


def test_layout_reads_what_the_c_loader_reads(blobs) -> None:
    """Every header field, integer and real the layout helpers address, read from the bytes, equals what
    dsm_model_load stored in the dsm_model (axes: before the loader normalises them, within 1e-3)."""
    rt, real, bs = blobs
    for b in bs:
        p, lay, data = rt.model(b.data).ptr, b.lay, b.data
        u32 = {f: struct.unpack_from("<I", data, lay.header(f))[0] for f in HEADER_FIELDS if f not in
               ("magic", "reserved")}
        assert data[lay.header("magic"): lay.header("magic") + 4] == b"DSMB"
        assert (u32["K"], u32["n"], u32["E"], u32["T"], u32["ik_iters"], u32["flags"]) == (
            p.K, p.n, p.E, p.T, p.ik_iters, p.flags)
        assert u32["real_size"] == rt.dtype.itemsize and u32["length"] == len(data)
        assert u32["rho_full"] == round(float(p.rho_full) * 1_000_000)
        assert [struct.unpack_from("<i", data, lay.parent(i))[0] for i in range(b.n)] == list(p.parent)[: b.n]
        assert [struct.unpack_from("<i", data, lay.effector(j))[0] for j in range(b.E)] == \
            list(p.eff_joint)[: b.E]
        c = _c_tables(p, b.n, b.E, b.K, lay.d)
        assert list(c) == list(lay.tables)
        for table, (_, count) in lay.tables.items():
            got = [struct.unpack_from(lay.real_format, data, lay.real(table, i))[0] for i in range(count)]
            assert len(c[table]) == count
            if table == "axes":
                assert np.allclose(got, c[table], atol=1e-3), table
            else:
                assert got == c[table], table
        assert [struct.unpack_from(lay.real_format, data, lay.real(name))[0] for name in SCALARS] == c["scalars"]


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
    _check(rt, b.with_u32("version", 4, crc=False), real, "DSM_E_VERSION")
    _check(rt, b.with_u32("version", 4), real, "DSM_E_VERSION")
    _check(rt, b.with_u32("version", 3), real, "DSM_E_SIZE")  # version 3: a field section after the tables
    _check(rt, b.with_u32("version", 0), real, "DSM_E_VERSION")
    other = "f32" if real == "f64" else "f64"
    assert rt.load_status(b.with_u32("real_size", 12 - b.rsize)) == S["DSM_E_REAL"]
    assert _py_status(b.data, other) == S["DSM_E_REAL"]
    for field, value in (("K", 17), ("K", 0), ("n", 17), ("n", 0), ("E", 3), ("E", 0xFFFFFFFF)):
        _check(rt, b.with_u32(field, value), real, "DSM_E_DIMENSION")
    _check(rt, b.with_u32("length", len(b.data) + 8, crc=False), real, "DSM_E_SIZE")
    _check(rt, b.with_u32("length", len(b.data) - 8, crc=False), real, "DSM_E_SIZE")
    for field, value in (("flags", 8), ("flags", 0x80000000), ("T", 0), ("ik_iters", 1001), ("rho_full", 0),
                         ("rho_full", 1_000_001)):
        _check(rt, b.with_u32(field, value), real, "DSM_E_FORMAT")
    reserved = bytearray(b.data)
    reserved[HEADER_FIELDS["reserved"] + 3] = 1
    _check(rt, reseal(reserved), real, "DSM_E_FORMAT")


def test_integer_table_rules(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        _check(rt, b.with_u32(b.lay.parent(1), 1), real, "DSM_E_FORMAT")  # own parent
        _check(rt, b.with_u32(b.lay.parent(0), 0xFFFFFFFE), real, "DSM_E_FORMAT")  # parent -2
        _check(rt, b.with_u32(b.lay.effector(0), b.n), real, "DSM_E_FORMAT")  # effector on a missing joint
    bi = bs[1]  # n + E = 11: 4 bytes of padding
    assert bi.lay.reals > bi.lay.padding
    pad = bytearray(bi.data)
    pad[bi.lay.padding] = 1
    _check(rt, reseal(pad), real, "DSM_E_FORMAT")


def test_nan_in_every_table(blobs) -> None:
    rt, real, bs = blobs
    for b in bs:
        for name, (_, count) in b.lay.tables.items():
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
    struct.pack_into("<I", longer, HEADER_FIELDS["K"], 17)
    struct.pack_into("<I", longer, HEADER_FIELDS["length"], len(longer) + 4)
    longer += b"\0\0\0\0"
    _check(rt, reseal(longer), real, "DSM_E_DIMENSION")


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
                data = bytearray(reseal(data))
            except ValueError:  # the length field names no CRC position inside the buffer
                pass
        blob = bytes(data)
        got, want = rt.load_status(blob), _py_status(blob, real)
        assert got == want, f"trial {trial}: C {rt.status_name(got)}, Python {rt.status_name(want)}"
        seen.add(got)
    assert len(seen) >= 4  # the fuzz reached several distinct rules
