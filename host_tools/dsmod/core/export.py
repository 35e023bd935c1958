"""The parameter blob of docs/blob-format.md (version 2, version 1 still read): writer, checking parser, C
header, description.

``to_blob`` is deterministic (same model and options → same bytes, no timestamps) and checks its own output
with ``parse_blob``. ``parse_blob`` applies every rule of blob-format.md in the same order as the C loader
(``firmware/src/dsm_model.c``): buffer ≥ 64 bytes, magic, version, real size, dimensions, total length, CRC,
the FORMAT header fields (flags, T, ik_iters, reserved bytes), the integer tables and their padding, every
real finite, then the value rules table by table. A broken rule raises :class:`BlobError` whose ``code`` is
the name of the C status (``"DSM_E_CRC"`` ...).

Models without a robot (joint-only, m = 0) are exported with a neutral kinematic description: n joints with
parent −1, zero translations, axis (0, 0, 1), limits ±1e30, velocity limits 1e30 rad/s and limit margin 0.
The Python controller uses ±inf (no clamp at all) in that case; ±1e30 is finite (a blob holds no
infinities), representable in float, and so far outside any state that the clamps of step 7 are the
identity in C as well (1e30 · tick stays finite in float). Limits derived from the data range were
rejected: they would make the C runtime clamp where the Python reference does not.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from . import modulation as modes
from .autonomous import AutonomousField, field_section, field_section_length, parse_field_section
from .controller import (
    CLOCKS,
    DEFAULT_ALPHA,
    DEFAULT_BETA,
    DEFAULT_CLOCK,
    DEFAULT_GAMMA0,
    DEFAULT_IK_DAMPING,
    DEFAULT_IK_ITERS,
    DEFAULT_IK_MU,
    DEFAULT_RHO_FULL,
    DEFAULT_T_REF,
)
from .gmr import gmr_tables
from .limits import MAX_COMPONENTS, MAX_EFFECTORS, MAX_IK_ITERS, MAX_JOINTS, MAX_T, MAX_TICK, MIN_TICK
from .model import Model, ModelError
from .status import LoaderError

__all__ = [
    "Blob",
    "BlobError",
    "to_blob",
    "parse_blob",
    "load_blob",
    "write_header",
    "describe_blob",
    "blob_length",
    "is_blob",
    "MAGIC",
    "VERSION",
    "HEADER_SIZE",
    "UNBOUNDED",
    "HEADER_FIELDS",
    "SCALARS",
    "BlobLayout",
    "layout",
    "reseal",
    "table_counts",
    "mode_code",
    "mode_flags",
]

MAGIC = b"DSMB"
VERSION = 2  # written; the reader takes MIN_VERSION..VERSION
MIN_VERSION = 1  # version 1: no clock flag, no ρ_full (the time clock)
FIELD_VERSION = 3  # version 3: version 2 + the field section of a mode on the state (autonomous) before the CRC
HEADER_SIZE = 64
FLAG_MODE_LOW = 0x1  # bit 0 of the modulation mode's code (0 velocity, 1 acceleration)
FLAG_ACCELERATION = FLAG_MODE_LOW  # the acceleration mode's code, 1, is this bit alone
FLAG_MOMENT = 0x2
FLAG_PHASE = 0x4  # version 2: the phase clock
FLAG_MODE_HIGH = 0xF0  # version 2: bits 1-4 of the mode's code (codes 2..31; no shipped mode has one)
RHO_FULL_SCALE = 1_000_000  # header offset 40 (version 2): ρ_full in millionths
UNBOUNDED = 1e30  # limits and velocity limit of robotless (joint-only) models

Real = Literal["f32", "f64"]
_REAL_SIZE = {"f32": 4, "f64": 8}
_DTYPE: dict[int, np.dtype[np.float32] | np.dtype[np.float64]] = {4: np.dtype("<f4"), 8: np.dtype("<f8")}


def mode_flags(code: int) -> int:
    """The flag bits of modulation mode code ``code`` (0..31): its bit 0 in flag bit 0, its bits 1-4 in flag
    bits 4-7 (docs/blob-format.md)."""
    if not 0 <= code <= modes.MAX_CODE:
        raise ValueError(f"a modulation code is in 0..{modes.MAX_CODE}, got {code}")
    return (code & 0x1) | ((code >> 1) << 4)


def mode_code(flags: int) -> int:
    """The modulation mode code the flags hold (the inverse of :func:`mode_flags`)."""
    return (flags & FLAG_MODE_LOW) | ((flags & FLAG_MODE_HIGH) >> 3)


class BlobError(LoaderError):
    """A blob breaks a rule of docs/blob-format.md; ``code`` names the C status (e.g. ``"DSM_E_CRC"``); the
    message reads ``MESSAGE (CODE)`` as every loader's."""


@dataclass(frozen=True, eq=False)
class Blob:
    """Every field of a parsed blob (arrays as float64 copies of the stored reals)."""

    version: int
    real_size: int
    flags: int
    K: int
    n: int
    E: int
    T: int
    ik_iters: int
    length: int
    crc: int
    parents: NDArray[np.int64]
    effector_joints: NDArray[np.int64]
    tick: float
    alpha: float
    beta: float
    t_ref: float
    gamma0: float
    ik_mu: float
    ik_damping: float
    limit_margin: float
    rho_full: float  # ρ_full of the phase clock (version 1: the default)
    translations: NDArray[np.float64]  # (n, 3)
    axes: NDArray[np.float64]  # (n, 3) as stored (the loader normalises them)
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    vmax: NDArray[np.float64]
    tips: NDArray[np.float64]  # (E, 3)
    start: NDArray[np.float64]  # (d,)
    end: NDArray[np.float64]
    var_floor: NDArray[np.float64]
    priors: NDArray[np.float64]  # (K,)
    mu_t: NDArray[np.float64]
    var_t: NDArray[np.float64]
    mu_out: NDArray[np.float64]  # (K, d)
    slope: NDArray[np.float64]
    sighat: NDArray[np.float64]
    #: the learnt field of a version-3 blob (the autonomous mode; numbers in double), None otherwise
    field: AutonomousField | None = None

    @property
    def m(self) -> int:
        return 3 * self.E

    @property
    def d(self) -> int:
        return 3 * self.E + self.n

    @property
    def real(self) -> Real:
        return "f32" if self.real_size == 4 else "f64"

    @property
    def modulation(self) -> str:
        """The name of the blob's modulation mode (parse_blob refuses a code no registered mode has)."""
        mode = modes.by_code(mode_code(self.flags))
        return mode.name if mode is not None else f"code {mode_code(self.flags)}"

    @property
    def variance(self) -> str:
        return "moment" if self.flags & FLAG_MOMENT else "paper"

    @property
    def clock(self) -> str:
        return "phase" if self.flags & FLAG_PHASE else "time"


# ---- layout ------------------------------------------------------------------------------------------
HEADER_FIELDS: dict[str, int] = {
    "magic": 0, "version": 4, "real_size": 8, "flags": 12, "K": 16, "n": 20, "E": 24, "T": 28,
    "ik_iters": 32, "length": 36, "rho_full": 40, "reserved": 44,
}
"""Byte offset of each header field (blob-format.md, version 2). ``magic`` is char[4], ``reserved`` u8[20];
every other field is a little-endian u32. In version 1 the reserved bytes start at ``rho_full``'s offset."""

SCALARS = ("tick", "alpha", "beta", "t_ref", "gamma0", "ik_mu", "ik_damping", "limit_margin")
"""The reals of the ``scalars`` table, in blob order."""


def table_counts(k: int, n: int, e: int) -> list[tuple[str, int]]:
    """The real tables in blob order with their element counts (component-major for the K·d tables)."""
    d = 3 * e + n
    return [("scalars", len(SCALARS)), ("translations", 3 * n), ("axes", 3 * n), ("lower", n), ("upper", n),
            ("vmax", n), ("tips", 3 * e), ("start", d), ("end", d), ("var_floor", d), ("priors", k),
            ("mu_t", k), ("var_t", k), ("mu_out", k * d), ("slope", k * d), ("sighat", k * d)]


@dataclass(frozen=True)
class BlobLayout:
    """Where everything of a blob with these dimensions lives (byte offsets from the start of the blob).

    The header fields are at :data:`HEADER_FIELDS`; the integer tables (n parents, then E effector joints,
    i32) start at :attr:`ints`; zero padding up to :attr:`reals`, 8-aligned; then the real tables of
    :func:`table_counts` back to back; the CRC-32 (u32) of every byte before it at :attr:`crc`."""

    K: int
    n: int
    E: int
    real_size: int

    @property
    def d(self) -> int:
        return 3 * self.E + self.n

    @property
    def ints(self) -> int:
        """Offset of the first parent."""
        return HEADER_SIZE

    @property
    def padding(self) -> int:
        """Offset of the padding after the integer tables (equal to :attr:`reals` when there is none)."""
        return HEADER_SIZE + 4 * (self.n + self.E)

    @property
    def reals(self) -> int:
        """Offset of the first real (the tick)."""
        return (self.padding + 7) & ~7

    @property
    def real_count(self) -> int:
        return sum(c for _, c in table_counts(self.K, self.n, self.E))

    @property
    def crc(self) -> int:
        """Offset of the CRC-32."""
        return self.reals + self.real_size * self.real_count

    @property
    def length(self) -> int:
        """Total length in bytes, CRC included."""
        return self.crc + 4

    @property
    def real_format(self) -> str:
        """The struct format of one real."""
        return "<f" if self.real_size == 4 else "<d"

    @property
    def tables(self) -> dict[str, tuple[int, int]]:
        """Each real table: (index of its first real among all reals, element count)."""
        out: dict[str, tuple[int, int]] = {}
        pos = 0
        for name, count in table_counts(self.K, self.n, self.E):
            out[name] = (pos, count)
            pos += count
        return out

    def header(self, field: str) -> int:
        """Offset of a header field (KeyError for an unknown name)."""
        return HEADER_FIELDS[field]

    def parent(self, i: int) -> int:
        """Offset of the parent of joint i."""
        if not 0 <= i < self.n:
            raise IndexError(f"joint {i} of {self.n}")
        return HEADER_SIZE + 4 * i

    def effector(self, j: int) -> int:
        """Offset of the joint end-effector j hangs from."""
        if not 0 <= j < self.E:
            raise IndexError(f"end-effector {j} of {self.E}")
        return HEADER_SIZE + 4 * (self.n + j)

    def real(self, table: str, i: int = 0) -> int:
        """Offset of element i of a real table (``"scalars"`` ... ``"sighat"``; a scalar by its name, e.g.
        ``real("tick")``). KeyError for an unknown table, IndexError past its end."""
        if table in SCALARS:
            table, i = "scalars", SCALARS.index(table) + i
        first, count = self.tables[table]
        if not 0 <= i < count:
            raise IndexError(f"{table}[{i}] of {count}")
        return self.reals + self.real_size * (first + i)


def layout(data: bytes | bytearray) -> BlobLayout:
    """The layout of a blob from the K, n, E and real size of its header, unchecked (for valid and corrupt
    blobs alike; ValueError if the header is shorter than 28 bytes or the real size is neither 4 nor 8)."""
    if len(data) < HEADER_FIELDS["T"]:
        raise ValueError(f"{len(data)} bytes: no K, n, E in the header")
    rsize = struct.unpack_from("<I", data, HEADER_FIELDS["real_size"])[0]
    if rsize not in (4, 8):
        raise ValueError(f"real size {rsize}, expected 4 or 8")
    k, n, e = struct.unpack_from("<3I", data, HEADER_FIELDS["K"])
    return BlobLayout(K=k, n=n, E=e, real_size=rsize)


def reseal(data: bytes | bytearray) -> bytes:
    """The blob with its CRC-32 recomputed, where the loader looks for it: the 4 bytes before the end its
    length field names. ValueError if that length is under 5 or past the buffer."""
    buf = bytearray(data)
    if len(buf) < HEADER_SIZE:
        raise ValueError(f"{len(buf)} bytes, shorter than the {HEADER_SIZE}-byte header")
    length = struct.unpack_from("<I", buf, HEADER_FIELDS["length"])[0]
    if not HEADER_SIZE < length <= len(buf):
        raise ValueError(f"length field {length} outside {HEADER_SIZE + 1}..{len(buf)}")
    struct.pack_into("<I", buf, length - 4, zlib.crc32(bytes(buf[: length - 4])))
    return bytes(buf)


def blob_length(k: int, n: int, e: int, real_size: int) -> int:
    """Total length in bytes, CRC included."""
    return BlobLayout(K=k, n=n, E=e, real_size=real_size).length


def is_blob(data: bytes) -> bool:
    return data[:4] == MAGIC


# ---- writer ------------------------------------------------------------------------------------------
def _real_arg(real: str) -> int:
    if real not in _REAL_SIZE:
        raise ValueError(f"real must be 'f32' or 'f64', got {real!r}")
    return _REAL_SIZE[real]


def to_blob(
    model: Model,
    real: Real = "f64",
    alpha: float = DEFAULT_ALPHA,
    beta: float = DEFAULT_BETA,
    t_ref: float = DEFAULT_T_REF,
    gamma0: float = DEFAULT_GAMMA0,
    ik_iters: int = DEFAULT_IK_ITERS,
    ik_mu: float = DEFAULT_IK_MU,
    ik_damping: float = DEFAULT_IK_DAMPING,
    modulation: str | None = None,
    variance: str | None = None,
    check: bool = True,
    clock: str = DEFAULT_CLOCK,
    rho_full: float = DEFAULT_RHO_FULL,
    version: int = VERSION,
) -> bytes:
    """The blob of ``model`` (modulation / variance default to the model's). Raises ValueError (BlobError
    with the loader's code) if the model cannot be represented, e.g. K over DSM_MAX_COMPONENTS, or a value
    that turns to 0 or inf in float: the model is validated first (``Model.validate``), the blob is parsed
    after. ``check=False`` writes the bytes whatever the model holds, unchecked (for tests of the loaders).
    ``clock`` / ``rho_full`` select the clock of the modulation (ρ_full is stored to 1e-6); ``version=1``
    writes the old format, which has neither (time clock only)."""
    rsize = _real_arg(real)
    if check:
        try:
            model.validate()
        except ModelError as exc:
            raise BlobError(exc.code, exc.message) from None
    modulation, variance, mode, version, rho_ppm = _blob_settings(model, modulation, variance, clock, version,
                                                                  rho_full)
    on_state = mode.training_input == "state"
    k, n, m = model.n_components, model.n, model.m
    if m % 3:
        raise ValueError(f"task dimension m={m} is not 3 per end-effector")
    e = m // 3
    if check and not (1 <= k <= MAX_COMPONENTS and 1 <= n <= MAX_JOINTS and 0 <= e <= MAX_EFFECTORS):
        raise BlobError("DSM_E_DIMENSION", f"K={k}, n={n}, E={e} outside 1..{MAX_COMPONENTS}, "
                                           f"1..{MAX_JOINTS}, 0..{MAX_EFFECTORS}")
    if not 0 <= int(ik_iters) <= MAX_IK_ITERS:
        raise ValueError(f"ik_iters must be in 0..{MAX_IK_ITERS}, got {ik_iters}")
    parents, eff, trans, axes, lower, upper, vmax, tips, margin = _robot_tables(model)
    tab = model.tables if check else gmr_tables(model.priors, model.means, model.covs, check=False)
    if version < 2 and mode.code > 1:
        raise ValueError(f"a version-1 blob has codes 0 and 1 only: modulation {modulation!r} has {mode.code}")
    flags = mode_flags(mode.code) | (FLAG_MOMENT if variance == "moment" else 0) | (
        FLAG_PHASE if clock == "phase" else 0)
    fbytes = field_section(model.autonomous, rsize) if on_state and model.autonomous is not None else b""
    length = blob_length(k, n, e, rsize) + len(fbytes)
    header = struct.pack("<4s9I", MAGIC, version, rsize, flags, k, n, e,
                         int(model.n_steps) & 0xFFFFFFFF, int(ik_iters), length)
    header += struct.pack("<I20x", rho_ppm) if version >= 2 else bytes(24)
    ints = np.concatenate([parents, eff]).astype("<i4").tobytes()
    pad = b"\0" * (BlobLayout(K=k, n=n, E=e, real_size=rsize).reals - HEADER_SIZE - len(ints))
    scalars = [model.tick, alpha, beta, t_ref, gamma0, ik_mu, ik_damping, margin]
    parts = [
        np.asarray(scalars, dtype=float), trans, axes, lower, upper, vmax, tips,
        model.start, model.end, model.var_floor,
        tab.prior, tab.mu_t, tab.var_t, tab.mu_out, tab.slope, tab.sighat,
    ]
    flat = np.concatenate([np.asarray(p, dtype=float).reshape(-1) for p in parts])
    if check and not np.all(np.isfinite(flat)):
        raise BlobError("DSM_E_NONFINITE", "the model holds a NaN or infinite number")
    with np.errstate(over="ignore", invalid="ignore"):
        reals = flat.astype(_DTYPE[rsize]).tobytes()
    body = header + ints + pad + reals + fbytes
    out = body + struct.pack("<I", zlib.crc32(body))
    assert len(out) == length
    if check:
        parse_blob(out, real=real)  # the exporter never writes a blob the loader rejects
    return out


def _blob_settings(model: Model, modulation: str | None, variance: str | None, clock: str, version: int,
                   rho_full: float) -> tuple[str, str, modes.ModulationMode, int, int]:
    """The writer's settings checked: (modulation, variance, its mode, the format version — a mode on the state
    writes version 3 —, ρ_full in millionths)."""
    modulation = model.modulation if modulation is None else modulation
    variance = model.variance if variance is None else variance
    mode = modes.get(modulation)
    if variance not in ("paper", "moment"):
        raise ValueError(f"variance must be 'paper' or 'moment', got {variance!r}")
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
    if version not in (MIN_VERSION, VERSION):
        raise ValueError(f"version must be {MIN_VERSION} or {VERSION}, got {version!r}")
    if mode.training_input == "state":
        if model.autonomous is None:
            raise ValueError(f"modulation {modulation!r} runs on the learnt field of the state: the model has none "
                             f"(train with modulation={modulation!r})")
        version = FIELD_VERSION  # the blob carries the field
    if version < 2 and clock != "time":
        raise ValueError("a version-1 blob has no clock field: only the time clock")
    rho_ppm = round(float(rho_full) * RHO_FULL_SCALE) if np.isfinite(rho_full) else 0
    if version >= 2 and not 1 <= rho_ppm <= RHO_FULL_SCALE:
        raise ValueError(f"rho_full must be in (0, 1] (stored to 1e-6), got {rho_full!r}")
    return modulation, variance, mode, version, rho_ppm


def _robot_tables(model: Model) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray,
                                         float]:
    """(parents, effector joints, translations, axes, lower, upper, vmax, tips, limit margin) of the model's
    robot; a joint-only model without one gets base joints about z with unbounded limits."""
    n, m = model.n, model.m
    rob = model.robot
    if rob is None:
        if m:
            raise ValueError("a model with task dimensions (m > 0) needs its robot to be exported")
        parents = np.full(n, -1, dtype=np.int64)
        eff = np.zeros(0, dtype=np.int64)
        trans = np.zeros((n, 3))
        axes = np.tile([0.0, 0.0, 1.0], (n, 1))
        lower, upper, vmax = np.full(n, -UNBOUNDED), np.full(n, UNBOUNDED), np.full(n, UNBOUNDED)
        tips = np.zeros((0, 3))
        margin = 0.0
    else:
        parents, eff = rob.parents, rob.effector_joints
        trans, axes, tips = rob.translations, rob.axes, rob.tips
        lower, upper, vmax = rob.lower, rob.upper, rob.vmax
        margin = rob.limit_margin
    return parents, eff, trans, axes, lower, upper, vmax, tips, margin


# ---- parser ------------------------------------------------------------------------------------------
def parse_blob(data: bytes, real: Real | None = None, max_components: int = MAX_COMPONENTS,
               max_joints: int = MAX_JOINTS, max_effectors: int = MAX_EFFECTORS) -> Blob:
    """Check every rule of blob-format.md in the loader's order and return the fields.

    ``real`` is the runtime's dsm_real (``"f32"``/``"f64"``); None accepts either size. The maxima default
    to the firmware's compile-time maxima."""
    buf = bytes(data)
    h = _parse_header(buf, real, max_components, max_joints, max_effectors)
    k, n, e, rsize, lay = h.k, h.n, h.e, h.rsize, h.lay
    rho_ppm = _check_header_fields(buf, h)
    parents, eff = _int_tables(buf, h)
    tables = _real_tables(buf, h)
    d = lay.d
    tick, alpha, beta, t_ref, gamma0, ik_mu, ik_damping, margin = (float(v) for v in tables["scalars"])

    def f64(name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
        return tables[name].astype(float).reshape(shape)

    fld: AutonomousField | None = None
    if h.flen:
        at = lay.length - 4
        raw = buf[at : at + h.flen]
        if not np.all(np.isfinite(np.frombuffer(raw, dtype=_DTYPE[rsize]))):
            raise BlobError("DSM_E_NONFINITE", "non-finite real in the field section")
        try:
            fld = parse_field_section(raw, k, 3 * e, n, rsize)
        except ValueError as exc:
            raise BlobError("DSM_E_FORMAT", f"field section: {exc}") from None

    return Blob(
        version=h.version, real_size=rsize, flags=h.flags, K=k, n=n, E=e, T=h.t_steps, ik_iters=h.ik_iters,
        length=h.length, crc=h.stored, parents=parents.copy(), effector_joints=eff.copy(),
        tick=tick, alpha=alpha, beta=beta, t_ref=t_ref, gamma0=gamma0, ik_mu=ik_mu, ik_damping=ik_damping,
        limit_margin=margin, rho_full=rho_ppm / RHO_FULL_SCALE,
        translations=f64("translations", (n, 3)), axes=f64("axes", (n, 3)), lower=f64("lower", (n,)),
        upper=f64("upper", (n,)), vmax=f64("vmax", (n,)), tips=f64("tips", (e, 3)),
        start=f64("start", (d,)), end=f64("end", (d,)), var_floor=f64("var_floor", (d,)),
        priors=f64("priors", (k,)), mu_t=f64("mu_t", (k,)), var_t=f64("var_t", (k,)),
        mu_out=f64("mu_out", (k, d)), slope=f64("slope", (k, d)), sighat=f64("sighat", (k, d)), field=fld,
    )


@dataclass(frozen=True)
class _Header:
    """The header fields of a blob whose size, magic, version, real size, dimensions, length and CRC checked."""

    version: int
    rsize: int
    flags: int
    k: int
    n: int
    e: int
    t_steps: int
    ik_iters: int
    lay: BlobLayout
    flen: int
    length: int
    stored: int


def _parse_header(buf: bytes, real: Real | None, max_components: int, max_joints: int,
                  max_effectors: int) -> _Header:
    """The loader's first checks, in its order: size, magic, version, real size, dimensions, length, CRC."""
    if len(buf) < HEADER_SIZE:
        raise BlobError("DSM_E_SIZE", f"{len(buf)} bytes, shorter than the 64-byte header")
    if buf[:4] != MAGIC:
        raise BlobError("DSM_E_MAGIC", f"magic {buf[:4]!r}, expected {MAGIC!r}")
    version, rsize, flags, k, n, e, t_steps, ik_iters, total = struct.unpack_from("<9I", buf, 4)
    if not MIN_VERSION <= version <= FIELD_VERSION:
        raise BlobError("DSM_E_VERSION",
                        f"format version {version}, this reader knows {MIN_VERSION}..{FIELD_VERSION}")
    want_size = None if real is None else _real_arg(real)
    if rsize not in (4, 8) or (want_size is not None and rsize != want_size):
        expected = "4 or 8" if want_size is None else str(want_size)
        raise BlobError("DSM_E_REAL", f"real size {rsize}, expected {expected}")
    if not (1 <= k <= max_components and 1 <= n <= max_joints and e <= max_effectors):
        raise BlobError("DSM_E_DIMENSION", f"K={k}, n={n}, E={e} outside 1..{max_components}, "
                                           f"1..{max_joints}, 0..{max_effectors}")
    lay = BlobLayout(K=k, n=n, E=e, real_size=rsize)
    flen = field_section_length(k, 3 * e, n, rsize) if version >= FIELD_VERSION else 0
    length = lay.length + flen
    if total != length or length > len(buf):
        raise BlobError("DSM_E_SIZE", f"length field {total}, dimensions need {length}, "
                                      f"buffer holds {len(buf)}")
    stored = struct.unpack_from("<I", buf, length - 4)[0]
    computed = zlib.crc32(buf[: length - 4])
    if stored != computed:
        raise BlobError("DSM_E_CRC", f"CRC-32 mismatch (stored 0x{stored:08x}, computed 0x{computed:08x})")
    return _Header(version=version, rsize=rsize, flags=flags, k=k, n=n, e=e, t_steps=t_steps, ik_iters=ik_iters,
                   lay=lay, flen=flen, length=length, stored=stored)


def _check_header_fields(buf: bytes, h: _Header) -> int:
    """The flags, the mode, T, ik_iters, ρ_full and the reserved bytes; returns ρ_full in millionths."""
    version, flags, t_steps, ik_iters = h.version, h.flags, h.t_steps, h.ik_iters
    v2 = version >= 2
    if flags & ~(FLAG_MODE_LOW | FLAG_MOMENT | (FLAG_PHASE | FLAG_MODE_HIGH if v2 else 0)):
        raise BlobError("DSM_E_FORMAT", f"unknown flag bits 0x{flags:08x}")
    blob_mode = modes.by_code(mode_code(flags))
    if blob_mode is None:
        raise BlobError("DSM_E_FORMAT", f"modulation code {mode_code(flags)}: no such mode")
    if (version >= FIELD_VERSION) != (blob_mode.training_input == "state"):
        raise BlobError("DSM_E_FORMAT", f"modulation {blob_mode.name!r} in a version-{version} blob (the field "
                                        f"section, version {FIELD_VERSION}, is there exactly for a mode on the state)")
    if not 1 <= t_steps <= MAX_T:
        raise BlobError("DSM_E_FORMAT", f"T={t_steps} ticks (must be 1..{MAX_T})")
    if ik_iters > MAX_IK_ITERS:
        raise BlobError("DSM_E_FORMAT", f"ik_iters={ik_iters} over {MAX_IK_ITERS}")
    rho_ppm = (struct.unpack_from("<I", buf, HEADER_FIELDS["rho_full"])[0] if v2
               else round(DEFAULT_RHO_FULL * RHO_FULL_SCALE))
    if not 1 <= rho_ppm <= RHO_FULL_SCALE:
        raise BlobError("DSM_E_FORMAT", f"rho_full {rho_ppm} millionths (must be 1..{RHO_FULL_SCALE})")
    if any(buf[HEADER_FIELDS["reserved" if v2 else "rho_full"] : HEADER_SIZE]):
        raise BlobError("DSM_E_FORMAT", "reserved header bytes are not zero")
    return int(rho_ppm)


def _int_tables(buf: bytes, h: _Header) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The parents and effector joints, checked (a tree in index order), and the zero padding after them."""
    n, e, lay = h.n, h.e, h.lay
    ints = np.frombuffer(buf, dtype="<i4", count=n + e, offset=HEADER_SIZE).astype(np.int64)
    parents, eff = ints[:n], ints[n:]
    for i, p in enumerate(parents):
        if not -1 <= p < i:
            raise BlobError("DSM_E_FORMAT", f"joint {i} has parent {p} (must be -1 <= parent < {i})")
    for j, q in enumerate(eff):
        if not 0 <= q < n:
            raise BlobError("DSM_E_FORMAT", f"end-effector {j} hangs from joint {q} (n={n})")
    if any(buf[lay.padding : lay.reals]):
        raise BlobError("DSM_E_FORMAT", "padding after the integer tables is not zero")
    return parents, eff


def _real_tables(buf: bytes, h: _Header) -> dict[str, NDArray]:
    """The real tables by name (in the blob's real type), every rule on them checked in the loader's order:
    finite, the scalars' ranges, unit axes, the limits, positive floors, priors and variances."""
    n, rsize, lay = h.n, h.rsize, h.lay
    vals = np.frombuffer(buf, dtype=_DTYPE[rsize], count=lay.real_count, offset=lay.reals)
    if not np.all(np.isfinite(vals)):
        bad = int(np.flatnonzero(~np.isfinite(vals))[0])
        raise BlobError("DSM_E_NONFINITE", f"non-finite real at index {bad} of the real tables")
    d = lay.d
    tables: dict[str, NDArray] = {name: vals[first : first + count] for name, (first, count) in lay.tables.items()}
    sc = tables["scalars"]
    rt = _DTYPE[rsize].type
    if not (rt(MIN_TICK) <= sc[0] <= rt(MAX_TICK) and sc[1] > 0 and sc[2] > 0 and sc[3] > 0 and sc[4] >= 0
            and sc[5] >= 0 and sc[6] > 0 and sc[7] >= 0):
        raise BlobError("DSM_E_FORMAT", f"scalar out of range (need tick in {MIN_TICK:g}..{MAX_TICK:g} s; "
                                        "alpha, beta, t_ref, ik_damping > 0; gamma0, ik_mu, limit_margin >= 0)")
    axes = tables["axes"].reshape(n, 3)
    norms = np.sqrt(np.sum(axes * axes, axis=1, dtype=_DTYPE[rsize]), dtype=_DTYPE[rsize])
    for i, nv in enumerate(norms):
        if not abs(nv - 1) <= 1e-3:
            raise BlobError("DSM_E_FORMAT", f"axis of joint {i} has length {float(nv):.6g}, not 1")
    lower, upper, vmax = tables["lower"], tables["upper"], tables["vmax"]
    for i in range(n):
        if not (upper[i] - lower[i] > 2 * sc[7]) or not vmax[i] > 0:
            raise BlobError("DSM_E_FORMAT", f"joint {i}: limits [{float(lower[i]):g}, {float(upper[i]):g}] "
                                            f"with margin {float(sc[7]):g}, vmax {float(vmax[i]):g}")
    floor = tables["var_floor"]
    if not np.all(floor > 0):
        raise BlobError("DSM_E_VARIANCE", f"variance floor of output {int(np.flatnonzero(~(floor > 0))[0])} "
                                          "is not positive")
    priors = tables["priors"]
    if not np.all(priors > 0):
        raise BlobError("DSM_E_WEIGHTS", f"prior of component {int(np.flatnonzero(~(priors > 0))[0])} "
                                         "is not positive")
    psum = math.fsum(float(p) for p in priors)
    tol = 1e-4 if rsize == 4 else 1e-9
    if not abs(psum - 1.0) <= tol:
        raise BlobError("DSM_E_WEIGHTS", f"priors sum to {psum:.12g}, not 1 (tolerance {tol:g})")
    var_t = tables["var_t"]
    if not np.all(var_t > 0):
        raise BlobError("DSM_E_VARIANCE", f"var_t of component {int(np.flatnonzero(~(var_t > 0))[0])} "
                                          "is not positive")
    sighat = tables["sighat"]
    if not np.all(sighat >= 0):
        bad = int(np.flatnonzero(~(sighat >= 0))[0])
        raise BlobError("DSM_E_VARIANCE", f"sighat of component {bad // d}, output {bad % d} is negative")
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        dt = _DTYPE[rsize].type
        lw0 = np.log(priors) - dt(0.5) * np.log(dt(2.0 * np.pi) * var_t)
    if not np.all(np.isfinite(lw0)):
        raise BlobError("DSM_E_VARIANCE", "log(prior) - log(2 pi var_t)/2 overflows")
    return tables


def load_blob(path: str | Path, real: Real | None = None) -> Blob:
    """Read and parse a blob file (BlobError messages gain the file name)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    try:
        return parse_blob(data, real=real)
    except BlobError as exc:
        raise BlobError(exc.code, f"{p}: {exc.message}") from None


# ---- C header ----------------------------------------------------------------------------------------
def _c_real(v: float, rsize: int) -> str:
    s = f"{v:.9g}" if rsize == 4 else f"{v:.17g}"
    if not any(c in s for c in ".e"):
        s += ".0"
    return s + ("f" if rsize == 4 else "")


def _c_array(ctype: str, name: str, values: list[str], per_line: int) -> list[str]:
    lines = [f"static const {ctype} {name}[{len(values)}] DSM_PARAMS_UNUSED = {{"]
    for i in range(0, len(values), per_line):
        lines.append("    " + ", ".join(values[i : i + per_line]) + ",")
    lines.append("};")
    return lines


def write_header(blob_bytes: bytes, path: str | Path, real: Real | None = None) -> None:
    """Write the C header of blob-format.md: the blob as ``dsm_params_blob[]`` (aligned to 8) with
    ``DSM_PARAMS_BLOB_LEN``, and the tables as ``static const`` arrays of the blob's real type for reading.
    Deterministic: the output depends only on the bytes (and the file name, for the include guard)."""
    blob = parse_blob(blob_bytes, real=real)
    rsize = blob.real_size
    ctype = "float" if rsize == 4 else "double"
    p = Path(path)
    guard = "".join(c if c.isalnum() else "_" for c in p.name.upper())
    guard = guard if guard[0].isalpha() else "DSM_" + guard
    out = [
        f"/* {p.name} - dsmod parameter blob (docs/blob-format.md, format version {blob.version}), generated",
        " * by `dsmod export`: do not edit. The loader parses dsm_params_blob exactly as it parses a file;",
        " * the tables below repeat its numbers for reading. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#if defined(__cplusplus)",
        "#define DSM_PARAMS_ALIGN alignas(8)",
        "#else",
        "#define DSM_PARAMS_ALIGN _Alignas(8)",
        "#endif",
        "#if defined(__GNUC__) || defined(__clang__)",
        "#define DSM_PARAMS_UNUSED __attribute__((unused))",
        "#else",
        "#define DSM_PARAMS_UNUSED",
        "#endif",
        "",
        f"#define DSM_PARAMS_BLOB_LEN {blob.length}u",
        f"#define DSM_PARAMS_REAL_SIZE {rsize}u",
        f"#define DSM_PARAMS_K {blob.K}",
        f"#define DSM_PARAMS_N {blob.n}",
        f"#define DSM_PARAMS_E {blob.E}",
        f"#define DSM_PARAMS_D {blob.d}",
        f"#define DSM_PARAMS_T {blob.T}",
        f"#define DSM_PARAMS_FLAGS {blob.flags}u",
        f"#define DSM_PARAMS_CRC32 0x{blob.crc:08x}u",
        "",
        "DSM_PARAMS_ALIGN static const unsigned char dsm_params_blob[DSM_PARAMS_BLOB_LEN] DSM_PARAMS_UNUSED",
        "= {",
    ]
    data = bytes(blob_bytes[: blob.length])
    for i in range(0, len(data), 16):
        out.append("    " + ", ".join(f"0x{b:02x}" for b in data[i : i + 16]) + ",")
    out.append("};")
    out.append("")
    out += _c_array("int", "dsm_params_parent", [str(int(v)) for v in blob.parents], 16)
    if blob.E:
        out += _c_array("int", "dsm_params_eff_joint", [str(int(v)) for v in blob.effector_joints], 16)
    scalars = [blob.tick, blob.alpha, blob.beta, blob.t_ref, blob.gamma0, blob.ik_mu, blob.ik_damping,
               blob.limit_margin]
    out.append("/* tick, alpha, beta, t_ref, gamma0, ik_mu, ik_damping, limit_margin */")
    tables: list[tuple[str, NDArray[np.float64] | list[float]]] = [
        ("scalars", scalars), ("trans", blob.translations), ("axis", blob.axes), ("lower", blob.lower),
        ("upper", blob.upper), ("vmax", blob.vmax), ("tip", blob.tips), ("start", blob.start),
        ("end", blob.end), ("var_floor", blob.var_floor), ("prior", blob.priors), ("mu_t", blob.mu_t),
        ("var_t", blob.var_t), ("mu_out", blob.mu_out), ("slope", blob.slope), ("sighat", blob.sighat),
    ]
    for name, arr in tables:
        flat = np.asarray(arr, dtype=float).reshape(-1)
        if flat.size == 0:
            continue
        out += _c_array(ctype, f"dsm_params_{name}", [_c_real(float(v), rsize) for v in flat], 4)
    out += ["", f"#endif /* {guard} */", ""]
    p.write_text("\n".join(out))


# ---- description -------------------------------------------------------------------------------------
def describe_blob(blob: Blob) -> str:
    """A few human-readable lines about a parsed blob."""
    kind = "joint-only" if blob.E == 0 else f"{blob.E} end-effector(s)"
    unbounded = blob.E == 0 and bool(np.all(blob.upper >= UNBOUNDED))
    lines = [
        f"dsmod parameter blob v{blob.version}: {blob.length} bytes, {blob.real} reals, "
        f"CRC-32 0x{blob.crc:08x}",
        f"  K={blob.K} components, n={blob.n} joints, E={blob.E} ({kind}, m={blob.m}), T={blob.T} ticks of "
        f"{blob.tick * 1e3:g} ms",
        f"  modulation: {blob.modulation}; variance: {blob.variance}; clock: {blob.clock}"
        + (f" (rho_full={blob.rho_full:g})" if blob.clock == "phase" else ""),
        f"  gains: alpha={blob.alpha:g}, beta={blob.beta:g} at t_ref={blob.t_ref:g}, gamma0={blob.gamma0:g}; "
        f"IK: {blob.ik_iters} iterations, mu={blob.ik_mu:g}, damping={blob.ik_damping:g}",
        "  joints: unbounded (no robot)" if unbounded else
        f"  joints: parents {blob.parents.tolist()}, limit margin {blob.limit_margin:g} rad",
        f"  priors: {np.array2string(blob.priors, precision=4, separator=', ')}",
    ]
    return "\n".join(lines)
