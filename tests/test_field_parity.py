"""The C field and guard (firmware/src/dsm_field.c) against the Python reference (dsmod.core.autonomous), both
precisions: the field's step, variance and gating weights at random states, the guard's step and λ.

The functions are compiled here with cffi from the runtime's sources (firmware/src, its own exp included), so
the check holds for the file as written, in the build's warnings (-Werror -Wconversion -Wdouble-promotion).
Bounds: double 1e-12 relative to the largest value (the runtime's exp differs from numpy's by ≤ 2 ulp, its
skipped components weigh < 2^-53.8), float 1e-4 of the range (docs/numerics.md: parity).
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dsmod.core.autonomous import (
    AutonomousField,
    field_eval,
    field_section,
    field_section_length,
    fit_field,
    lyapunov_guard,
    parse_field_section,
)
from dsmod.core.dataset import training_data
from dsmod.core.demos import read_demos
from repo import REPO

cffi = pytest.importorskip("cffi")

CDEF = """
typedef {real} dsm_real;
typedef struct dsm_field {{
    uint32_t loaded; int32_t K, m, n, p;
    dsm_real gate_mean[16][16]; dsm_real gate_linv[16][136]; dsm_real gate_lw0[16];
    dsm_real a_x[16][36]; dsm_real a_theta[16][256]; dsm_real l_theta[136]; dsm_real sighat[16][22];
    ...;
}} dsm_field;
int dsm_field_eval(const dsm_field *f, const dsm_real *rel, dsm_real *xi_dot, dsm_real *var, dsm_real *h);
int dsm_field_guard(const dsm_field *f, const dsm_real *theta_rel, const dsm_real *f_theta, dsm_real *step,
                    dsm_real *lambda);
int dsm_field_load(dsm_field *f, const uint8_t *blob, size_t len);
size_t dsm_field_section_length(int32_t K, int32_t m, int32_t n);
"""
FLAGS = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
         "-Wvla", "-fno-fast-math"]
SOURCES = sorted((REPO / "firmware/src").glob("*.c"))  # dsm_field.c and the runtime it calls


def _module(real: str, tmp: Path) -> Any:
    key = hashlib.sha256(b"".join(p.read_bytes() for p in [*SOURCES, *sorted((REPO / "firmware").rglob("*.h"))])
                         + real.encode())
    name = f"_dsm_field_{real}_{key.hexdigest()[:12]}"
    ffi = cffi.FFI()
    ffi.cdef(CDEF.format(real=real))
    defs = '#include "dsm/dsm_field.h"\n'
    macros = [("DSM_REAL_FLOAT", None)] if real == "float" else []
    ffi.set_source(name, defs, sources=[str(p) for p in SOURCES], include_dirs=[str(REPO / "firmware/include"),
                   str(REPO / "firmware/src")], extra_compile_args=FLAGS, define_macros=macros)
    lib_path = ffi.compile(tmpdir=str(tmp), verbose=False)
    spec = importlib.util.spec_from_file_location(name, lib_path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module", params=["double", "float"])
def cmod(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Any]:
    return request.param, _module(request.param, tmp_path_factory.mktemp(f"field_{request.param}"))


def _fields() -> list[AutonomousField]:
    s = training_data(read_demos(REPO / "data/demos/shapes2d/s"))
    out = [fit_field(s.positions, s.velocities, 0, 4, max_nfev=15)]
    rng = np.random.default_rng(4)  # task + joint blocks (m = 3, n = 5): smooth random movements to their ends
    t = np.linspace(0, 1, 61)[None, :, None]
    start = rng.normal(0, 0.3, (4, 1, 8))
    bend = rng.normal(0, 0.1, (4, 1, 8))
    pos = start * (1 - t) ** 2 + bend * np.sin(np.pi * t)
    vel = np.zeros_like(pos)
    vel[:, :-1] = np.diff(pos, axis=1)
    out.append(fit_field(pos, vel, 3, 3, max_nfev=15))
    return out


FIELDS = _fields()


def _cfield(mod: Any, f: AutonomousField) -> Any:
    ffi, lib = mod.ffi, mod.lib
    cf = ffi.new("dsm_field *")
    cf.loaded, cf.K, cf.m, cf.n, cf.p = 0x46494C44, f.n_components, f.m, f.n, f.p
    for k in range(f.n_components):
        for i in range(f.p):
            cf.gate_mean[k][i] = f.gate_mean[k, i]
            for j in range(i + 1):
                cf.gate_linv[k][i * (i + 1) // 2 + j] = f.gate_linv[k, i, j]
        cf.gate_lw0[k] = f.gate_lw0[k]
        for i, v in enumerate(f.A_x[k].reshape(-1)):
            cf.a_x[k][i] = v
        for i, v in enumerate(f.A_theta[k].reshape(-1)):
            cf.a_theta[k][i] = v
        for i, v in enumerate(f.sighat[k]):
            cf.sighat[k][i] = v
    for i in range(f.n):
        for j in range(i + 1):
            cf.l_theta[i * (i + 1) // 2 + j] = f.L_theta[i, j]
    del lib
    return cf


def _rounded(f: AutonomousField, real: str) -> AutonomousField:
    """The field with its tables rounded to the build's precision (what a float blob holds)."""
    if real == "double":
        return f
    r = {k: v.astype(np.float32).astype(float) if k != "scalars" else v for k, v in f.arrays().items()}
    return AutonomousField.from_arrays(r)


@pytest.mark.parametrize("which", range(len(FIELDS)))
def test_field_eval_parity(cmod: tuple[str, Any], which: int) -> None:
    real, mod = cmod
    f = _rounded(FIELDS[which], real)
    cf = _cfield(mod, f)
    ffi, lib = mod.ffi, mod.lib
    rng = np.random.default_rng(10 + which)
    hi = 1 if real == "double" else 0  # float: states within the demonstrations' size (Mahalanobis terms of
    # 10^2 x the data's scale lose their digits in float, as they would in any float evaluation)
    rel = rng.normal(0, 1, (300, f.d)) * (np.max(np.abs(f.gate_mean)) + 0.1) * 10.0 ** rng.uniform(-3, hi, (300, 1))
    if real == "float":
        rel = rel.astype(np.float32).astype(float)  # the input the C function gets
    ref = field_eval(f, rel)
    ct = "double" if real == "double" else "float"
    got_f, got_v, got_h = np.empty_like(ref.f), np.empty_like(ref.var), np.empty_like(ref.h)
    for i, r_i in enumerate(rel):
        r_c = ffi.new(f"{ct}[]", [float(x) for x in r_i])
        out, var, h = ffi.new(f"{ct}[22]"), ffi.new(f"{ct}[22]"), ffi.new(f"{ct}[16]")
        assert lib.dsm_field_eval(cf, r_c, out, var, h) == 0
        got_f[i] = [out[j] for j in range(f.d)]
        got_v[i] = [var[j] for j in range(f.d)]
        got_h[i] = [h[k] for k in range(f.n_components)]
    if real == "double":  # row by row, relative to the row's largest value
        worst = {"f": float(np.max(np.abs(got_f - ref.f) / np.max(np.abs(ref.f), axis=1, keepdims=True))),
                 "var": float(np.max(np.abs(got_v - ref.var) / np.max(ref.var, axis=1, keepdims=True))),
                 "h": float(np.max(np.abs(got_h - ref.h)))}
        tol = 1e-12
    else:  # of the range over the states
        worst = {"f": float(np.max(np.abs(got_f - ref.f)) / np.ptp(ref.f)),
                 "var": float(np.max(np.abs(got_v - ref.var)) / np.ptp(ref.var)),
                 "h": float(np.max(np.abs(got_h - ref.h)))}
        tol = 1e-4
    assert max(worst.values()) <= tol, worst
    # NULL arguments and an unloaded field
    assert lib.dsm_field_eval(ffi.NULL, r_c, out, var, h) == 1
    cf.loaded = 0
    assert lib.dsm_field_eval(cf, r_c, out, var, h) == 13


def test_guard_parity(cmod: tuple[str, Any]) -> None:
    real, mod = cmod
    f = _rounded(FIELDS[1], real)
    cf = _cfield(mod, f)
    ffi, lib = mod.ffi, mod.lib
    ct = "double" if real == "double" else "float"
    rng = np.random.default_rng(12)
    n_cut = 0
    for _ in range(500):
        rel = rng.normal(0, 0.3, f.n)
        fv = field_eval(f, np.r_[np.zeros(f.m), rel]).f[0, f.m:]
        step = fv + rng.normal(0, 0.05, f.n) * 10.0 ** rng.uniform(-2, 1)
        want, lam = lyapunov_guard(f.L_theta, rel, fv, step)
        c_step = ffi.new(f"{ct}[]", [float(x) for x in step])
        c_lam = ffi.new(f"{ct} *")
        assert lib.dsm_field_guard(cf, ffi.new(f"{ct}[]", [float(x) for x in rel]),
                                   ffi.new(f"{ct}[]", [float(x) for x in fv]), c_step, c_lam) == 0
        got = np.array([c_step[i] for i in range(f.n)])
        scale = max(float(np.max(np.abs(want))), 1e-300)
        assert np.max(np.abs(got - want)) <= (1e-12 if real == "double" else 1e-4) * scale
        if real == "double":
            assert c_lam[0] == pytest.approx(lam, rel=1e-9, abs=1e-12)
        n_cut += lam < 1
    assert n_cut > 100


def _v3_blob(f: AutonomousField, real_size: int, n_steps: int = 100) -> bytes:
    """A version-3 blob of the autonomous mode: the header and tables of a version-2 blob (the exporter's, for
    a model of the field's sizes) with the field section before the CRC (docs/blob-format.md)."""
    import struct
    import zlib

    from dsmod.core.export import to_blob
    from dsmod.core.model import random_model

    model = random_model(np.random.default_rng(0), None, n=f.n, K=f.n_components, T=n_steps)
    v2 = bytearray(to_blob(model, real="f32" if real_size == 4 else "f64"))
    body = v2[:-4] + field_section(f, real_size)
    struct.pack_into("<I", body, 4, 3)
    flags = struct.unpack_from("<I", body, 12)[0]
    struct.pack_into("<I", body, 12, (flags & ~1) | (1 << 4))  # mode code 2: bit 0 = 0, bits 4-7 = 1
    struct.pack_into("<I", body, 36, len(body) + 4)
    return bytes(body + struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF))


def test_field_section_round_trip_and_loader(cmod: tuple[str, Any]) -> None:
    real, mod = cmod
    ffi, lib = mod.ffi, mod.lib
    size = 8 if real == "double" else 4
    f = FIELDS[0]  # m = 0, n = 2: the blob's own sizes (no robot)
    back = parse_field_section(field_section(f, size), f.n_components, f.m, f.n, size)
    assert back.rho == (f.rho if size == 8 else float(np.float32(f.rho)))
    for key in ("gate_mean", "gate_linv", "A_theta", "L_theta", "sighat"):
        want = getattr(f, key) if size == 8 else getattr(f, key).astype(np.float32).astype(float)
        assert np.array_equal(getattr(back, key), want), key
    assert lib.dsm_field_section_length(f.n_components, f.m, f.n) == field_section_length(f.n_components, f.m,
                                                                                           f.n, size)
    blob = _v3_blob(f, size)
    cf = ffi.new("dsm_field *")
    assert lib.dsm_field_load(cf, blob, len(blob)) == 0
    assert (cf.K, cf.m, cf.n, cf.p) == (f.n_components, 0, f.n, f.n)
    ref = _cfield(mod, back)
    rel = np.random.default_rng(3).normal(0, 0.3, (50, f.d))
    ct = "double" if real == "double" else "float"
    for r_i in rel:
        outs = []
        for c in (cf, ref):
            o, v = ffi.new(f"{ct}[22]"), ffi.new(f"{ct}[22]")
            assert lib.dsm_field_eval(c, ffi.new(f"{ct}[]", list(r_i)), o, v, ffi.NULL) == 0
            outs.append([o[i] for i in range(f.d)] + [v[i] for i in range(f.d)])
        assert outs[0] == outs[1]  # the loaded field is the section's numbers, exactly
    # the loader's rules
    bad = bytearray(blob)
    bad[-8] ^= 1
    assert lib.dsm_field_load(cf, bytes(bad), len(bad)) == 6 and cf.loaded == 0  # CRC
    assert lib.dsm_field_load(cf, blob[:-1], len(blob) - 1) == 5  # truncated
    assert lib.dsm_field_load(cf, blob[:40], 40) == 5

    def patched(offset_from_section_end: int, value: float) -> bytes:
        import struct
        import zlib

        body = bytearray(blob[:-4])
        struct.pack_into("<d" if size == 8 else "<f", body, len(body) - offset_from_section_end * size, value)
        return bytes(body + struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF))

    for where, value, status in ((1, 1.0, 8), (1, float("nan"), 9), (2, 0.0, 8), (3, -1.0, 10)):
        b2 = patched(where, value)  # rho = 1, rho NaN, eps = 0, a negative sighat
        assert lib.dsm_field_load(cf, b2, len(b2)) == status, (where, value)
    v2 = bytearray(blob)
    v2[4] = 2
    assert lib.dsm_field_load(cf, bytes(v2), len(v2)) == 3  # version


STEP_CDEF = """
typedef double dsm_real;
typedef struct dsm_field { uint32_t loaded; int32_t K, m, n, p; ...; } dsm_field;
typedef struct dsm_model { uint32_t loaded; ...; } dsm_model;
int dsm_model_load(dsm_model *model, const uint8_t *blob, size_t len);
int dsm_field_load(dsm_field *f, const uint8_t *blob, size_t len);
int dsm_field_step(const dsm_field *f, const dsm_model *md, const dsm_real *theta, const dsm_real *g2,
                   dsm_real *xi_dot_d, dsm_real *w, dsm_real *dtheta, dsm_real *lambda);
"""


def test_field_step_parity(tmp_path_factory: pytest.TempPathFactory) -> None:
    """dsm_field_step (FK and Jacobian of the runtime, the field, W, Eq. 21, the guard) against
    dsmod.core.autonomous.autonomous_step for the Hoap2 arm (m = 3, n = 5), double: <= 1e-9 rad per tick
    (the parity rule of the reproductions), at random postures around the demonstrations and moved goals."""
    import struct
    import zlib

    from dsmod.core.autonomous import autonomous_step
    from dsmod.core.export import to_blob
    from dsmod.core.train import train

    demos = read_demos(REPO / "data/demos/hoap2_reach")
    model = train(demos, n_components=4, n_steps=120, robot="hoap2", progress=lambda _m: None)
    data = training_data(demos, n_steps=120, robot="hoap2")
    f = fit_field(data.positions, data.velocities, data.m, 4, max_nfev=15)
    v2 = to_blob(model, real="f64")
    body = bytearray(v2[:-4] + field_section(f, 8))
    struct.pack_into("<I", body, 4, 3)
    flags = struct.unpack_from("<I", body, 12)[0]
    struct.pack_into("<I", body, 12, (flags & ~1) | (1 << 4))
    struct.pack_into("<I", body, 36, len(body) + 4)
    v3 = bytes(body + struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF))

    ffi = cffi.FFI()
    ffi.cdef(STEP_CDEF)
    name = "_dsm_field_step_" + hashlib.sha256(b"".join(p.read_bytes() for p in sorted(
        (REPO / "firmware").rglob("*.[ch]")) if "firmware/src" in str(p) or "include" in str(p))).hexdigest()[:12]
    ffi.set_source(name, '#include "dsm/dsm_field.h"\n#include "dsm/dsm_model.h"\n',
                   sources=[str(p) for p in sorted((REPO / "firmware/src").glob("*.c"))],
                   include_dirs=[str(REPO / "firmware/include"), str(REPO / "firmware/src")],
                   extra_compile_args=FLAGS)
    tmp = tmp_path_factory.mktemp("field_step")
    lib_path = ffi.compile(tmpdir=str(tmp), verbose=False)
    spec = importlib.util.spec_from_file_location(name, lib_path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    cffi_ffi, lib = mod.ffi, mod.lib
    md = cffi_ffi.new("dsm_model *")
    assert lib.dsm_model_load(md, v2, len(v2)) == 0
    cf = cffi_ffi.new("dsm_field *")
    assert lib.dsm_field_load(cf, v3, len(v3)) == 0
    rob = model.robot
    assert rob is not None
    rng = np.random.default_rng(21)
    worst = 0.0
    n_cut = 0
    for _ in range(300):
        th = rob.clamp(data.positions[rng.integers(6), rng.integers(121), 3:] + rng.normal(0, 0.2, 5))
        gth = rob.clamp(model.end[3:] + rng.normal(0, 0.05, 5))
        goal = np.concatenate([rob.fk(gth), gth])
        ref = autonomous_step(f, th, rob.fk(th), goal, model.var_floor, rob.jacobian(th))
        xd, w, dth = cffi_ffi.new("double[22]"), cffi_ffi.new("double[22]"), cffi_ffi.new("double[16]")
        lam = cffi_ffi.new("double *")
        assert lib.dsm_field_step(cf, md, cffi_ffi.new("double[]", list(th)), cffi_ffi.new("double[]", list(goal)),
                                  xd, w, dth, lam) == 0
        got = np.array([dth[i] for i in range(5)])
        worst = max(worst, float(np.max(np.abs(got - ref.dtheta))))
        assert np.allclose([w[i] for i in range(8)], ref.W, rtol=1e-10, atol=0)
        n_cut += ref.lam < 1
    assert worst <= 1e-9, worst
    assert n_cut > 0


def _doc_field_rows() -> list[str]:
    """The count column of the field-section table of docs/blob-format.md, in its order (read from the
    document: an oracle independent of dsmod.core.autonomous)."""
    text = (REPO / "docs" / "blob-format.md").read_text()
    part = text.split("## Field section (version 3)", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| ([^|]+?) \| (?!field section entry)[^|]+\|$", part, flags=re.M)


@pytest.mark.parametrize("which", range(len(FIELDS)))
def test_field_section_is_the_format_document(which: int) -> None:
    """The bytes field_section writes are the document's table: each row's count (evaluated for the field's
    K, p, m, n, d) slices out that row's numbers, in the document's order and packing (packed lower triangles
    row-major, matrices row-major), and the lengths of the Python and the document's formula F agree."""
    f = FIELDS[which]
    k, p, m, n, d = f.n_components, f.p, f.m, f.n, f.d
    rows = _doc_field_rows()
    assert len(rows) == 8, rows
    env = {"K": k, "p": p, "m": m, "n": n, "d": d}
    exprs = [re.sub(r"(?<=[\w)])\(", "*(", c.replace("·", "*").replace("²", "**2")) for c in rows]
    values_of = [eval(e, {}, env) for e in exprs]  # noqa: S307
    counts = [int(v) for v in values_of]
    assert counts == values_of  # whole numbers
    tri_p, tri_n = np.tril_indices(p), np.tril_indices(n)
    want = [f.gate_mean.reshape(-1), np.concatenate([g[tri_p] for g in f.gate_linv]), f.gate_lw0,
            f.A_x.reshape(-1), f.A_theta.reshape(-1), f.L_theta[tri_n], f.sighat.reshape(-1),
            np.array([f.eps, f.rho])]
    raw = np.frombuffer(field_section(f, 8), dtype="<f8")
    assert raw.size == sum(counts)
    at = 0
    for count, values in zip(counts, want, strict=True):
        assert count == values.size
        assert np.array_equal(raw[at:at + count], values)
        at += count
    formula = k * p + k * p * (p + 1) // 2 + k + k * m * m + k * n * n + n * (n + 1) // 2 + k * d + 2  # F / R
    for size in (4, 8):
        assert field_section_length(k, m, n, size) == size * formula == size * sum(counts)
