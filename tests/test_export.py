"""Parameter blob (docs/blob-format.md): determinism, round trip, every rejection code, the C header."""

from __future__ import annotations

import shutil
import struct
import subprocess

import numpy as np
import pytest
from dsmod.core.export import (
    HEADER_FIELDS,
    HEADER_SIZE,
    UNBOUNDED,
    BlobError,
    blob_length,
    describe_blob,
    layout,
    parse_blob,
    reseal,
    to_blob,
    write_header,
)
from dsmod.core.model import Model
from dsmod.core.status import Status


def set_real(blob: bytes, name: str, offset: int, value: float) -> bytes:
    """Element ``offset`` of real table ``name`` set to ``value``, the CRC recomputed (so that a deliberate
    change reaches the rule behind the CRC check)."""
    buf, lay = bytearray(blob), layout(blob)
    struct.pack_into(lay.real_format, buf, lay.real(name, offset), value)
    return reseal(buf)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("which", ["model_paper1d", "model_hoap2"])
def test_export_deterministic(which, real, request, tmp_path):
    model: Model = request.getfixturevalue(which)
    a = to_blob(model, real=real)
    path = tmp_path / "m.npz"
    model.save(path)
    b = to_blob(Model.load(path), real=real)
    assert a == b
    assert len(a) == blob_length(model.n_components, model.n, model.m // 3, 8 if real == "f64" else 4)
    for sub, data in (("a", a), ("b", b)):
        (tmp_path / sub).mkdir()
        write_header(data, tmp_path / sub / "params.h", real)
    assert (tmp_path / "a" / "params.h").read_bytes() == (tmp_path / "b" / "params.h").read_bytes()


def test_parse_gives_model_numbers(model_hoap2):
    m = model_hoap2
    blob = parse_blob(to_blob(m, gamma0=1.5, ik_iters=33))
    tab = m.tables
    assert (blob.K, blob.n, blob.E, blob.T, blob.ik_iters) == (m.n_components, m.n, 1, m.n_steps, 33)
    assert (blob.modulation, blob.variance, blob.real) == ("velocity", "paper", "f64")
    for name in ("mu_t", "var_t", "mu_out", "slope", "sighat"):
        np.testing.assert_array_equal(getattr(blob, name), getattr(tab, name))
    np.testing.assert_array_equal(blob.priors, m.priors)
    np.testing.assert_array_equal(blob.start, m.start)
    np.testing.assert_array_equal(blob.end, m.end)
    np.testing.assert_array_equal(blob.var_floor, m.eps_rel * m.var_data)
    r = m.robot
    np.testing.assert_array_equal(blob.parents, r.parents)
    np.testing.assert_array_equal(blob.translations, r.translations)
    np.testing.assert_array_equal(blob.axes, r.axes)
    np.testing.assert_array_equal(blob.lower, r.lower)
    np.testing.assert_array_equal(blob.upper, r.upper)
    np.testing.assert_array_equal(blob.tips, r.tips)
    assert (blob.tick, blob.alpha, blob.beta, blob.t_ref, blob.gamma0) == (m.tick, 0.08, 0.02, 100.0, 1.5)
    assert blob.limit_margin == r.limit_margin
    assert "K=5" in describe_blob(blob)


def test_parse_f32_is_the_rounded_model(model_hoap2):
    blob = parse_blob(to_blob(model_hoap2, real="f32"), real="f32")
    np.testing.assert_array_equal(blob.mu_out, model_hoap2.tables.mu_out.astype(np.float32))
    np.testing.assert_allclose(blob.sighat, model_hoap2.tables.sighat, rtol=1e-7)
    with pytest.raises(BlobError) as exc:
        parse_blob(to_blob(model_hoap2, real="f32"), real="f64")
    assert exc.value.code == "DSM_E_REAL"


def test_flags_and_joint_only_robot(model_paper1d):
    blob = parse_blob(to_blob(model_paper1d, modulation="acceleration", variance="moment"))
    assert blob.flags == 3 and blob.modulation == "acceleration" and blob.variance == "moment"
    assert blob.E == 0 and blob.parents.tolist() == [-1] * model_paper1d.n
    np.testing.assert_array_equal(blob.axes, [[0.0, 0.0, 1.0]] * model_paper1d.n)
    assert np.all(blob.lower == -UNBOUNDED) and np.all(blob.upper == UNBOUNDED) and blob.limit_margin == 0
    assert "unbounded" in describe_blob(blob)


# ---- rejections ------------------------------------------------------------------------------------
def code_of(data: bytes, **kw) -> str:
    with pytest.raises(BlobError) as exc:
        parse_blob(data, **kw)
    assert exc.value.status == Status[exc.value.code]
    assert "\n" not in str(exc.value)
    return exc.value.code


def test_truncated(model_hoap2):
    good = to_blob(model_hoap2)
    for cut in (0, 10, 63, 64, 100, len(good) - 1):
        assert code_of(good[:cut]) == "DSM_E_SIZE"


def test_longer_buffer_is_accepted(model_hoap2):
    good = to_blob(model_hoap2)
    assert parse_blob(good + b"\xff" * 16).length == len(good)


def test_every_bit_flip_is_rejected(model_paper1d):
    good = to_blob(model_paper1d)
    rng = np.random.default_rng(0)
    for pos in rng.choice(len(good), size=min(len(good), 200), replace=False):
        for bit in (0, 7):
            bad = bytearray(good)
            bad[pos] ^= 1 << bit
            code = code_of(bytes(bad))
            if pos < 4:
                assert code == "DSM_E_MAGIC"
            elif HEADER_SIZE <= pos:
                assert code == "DSM_E_CRC", (pos, bit, code)


def test_header_codes(model_hoap2):
    good = to_blob(model_hoap2)

    lay = layout(good)

    def patch(offset, fmt, value, seal=True):  # offset: bytes or a header field's name
        buf = bytearray(good)
        struct.pack_into(fmt, buf, HEADER_FIELDS[offset] if isinstance(offset, str) else offset, value)
        return reseal(buf) if seal else bytes(buf)

    assert code_of(patch("magic", "4s", b"DSMX")) == "DSM_E_MAGIC"
    assert code_of(patch("version", "<I", 4)) == "DSM_E_VERSION"
    assert code_of(patch("version", "<I", 3)) == "DSM_E_SIZE"  # version 3 has a field section after the tables
    assert code_of(patch("version", "<I", 0)) == "DSM_E_VERSION"
    assert code_of(patch("real_size", "<I", 2)) == "DSM_E_REAL"
    assert code_of(good, real="f32") == "DSM_E_REAL"
    assert code_of(patch("K", "<I", 0)) == "DSM_E_DIMENSION"
    assert code_of(patch("K", "<I", 17)) == "DSM_E_DIMENSION"
    assert code_of(patch("n", "<I", 0)) == "DSM_E_DIMENSION"
    assert code_of(patch("E", "<I", 3)) == "DSM_E_DIMENSION"
    assert code_of(good, max_components=4) == "DSM_E_DIMENSION"
    assert code_of(patch("length", "<I", len(good) + 8, seal=False)) == "DSM_E_SIZE"
    assert code_of(patch("K", "<I", 4)) == "DSM_E_SIZE"  # K no longer matches the length
    assert code_of(patch("flags", "<I", 8, seal=False)) == "DSM_E_CRC"
    assert code_of(patch("flags", "<I", 8)) == "DSM_E_FORMAT"
    assert code_of(patch("rho_full", "<I", 0)) == "DSM_E_FORMAT"  # ρ_full of the phase clock (version 2)
    assert code_of(patch("T", "<I", 0)) == "DSM_E_FORMAT"
    assert code_of(patch("ik_iters", "<I", 1001)) == "DSM_E_FORMAT"
    assert code_of(patch(HEADER_FIELDS["reserved"] + 6, "B", 1)) == "DSM_E_FORMAT"
    assert code_of(patch(lay.parent(1), "<i", 1)) == "DSM_E_FORMAT"  # parent of joint 1 is itself
    assert code_of(patch(lay.parent(0), "<i", -2)) == "DSM_E_FORMAT"
    assert code_of(patch(lay.effector(0), "<i", 5)) == "DSM_E_FORMAT"  # effector on joint 5 of 5


def test_padding_must_be_zero(model_paper1d):
    good = bytearray(to_blob(model_paper1d))  # n = 1, E = 0: 4 bytes of padding at 68..71
    assert layout(good).reals == HEADER_SIZE + 8
    good[HEADER_SIZE + 5] = 1
    assert code_of(reseal(good)) == "DSM_E_FORMAT"


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_table_codes(model_hoap2, real):
    m = model_hoap2
    good = to_blob(m, real=real)

    def code(name, offset, value):
        return code_of(set_real(good, name, offset, value))

    assert code("mu_out", 3, float("nan")) == "DSM_E_NONFINITE"
    assert code("sighat", 0, float("inf")) == "DSM_E_NONFINITE"
    assert code("scalars", 0, float("-inf")) == "DSM_E_NONFINITE"
    assert code("sighat", 2, -1e-6) == "DSM_E_VARIANCE"
    assert code("var_t", 1, 0.0) == "DSM_E_VARIANCE"
    assert code("var_t", 1, -3.0) == "DSM_E_VARIANCE"
    assert code("var_floor", 4, 0.0) == "DSM_E_VARIANCE"
    assert code("priors", 0, 0.0) == "DSM_E_WEIGHTS"
    assert code("priors", 0, m.priors[0] + 1e-3) == "DSM_E_WEIGHTS"
    assert code("scalars", 0, 0.0) == "DSM_E_FORMAT"  # tick
    assert code("scalars", 4, -1.0) == "DSM_E_FORMAT"  # gamma0
    assert code("axes", 0, 0.5) == "DSM_E_FORMAT"
    assert code("upper", 2, m.robot.lower[2] + 0.01) == "DSM_E_FORMAT"
    assert code("vmax", 0, 0.0) == "DSM_E_FORMAT"
    # a NaN is reported as NONFINITE even where a value rule would also fail
    assert code("var_t", 0, float("nan")) == "DSM_E_NONFINITE"


def test_exporter_refuses_unrepresentable_models(model_hoap2, model_paper1d):
    with pytest.raises(ValueError, match="needs its robot"):
        to_blob(Model(**{**_fields(model_hoap2), "robot": None}))
    big = Model(**{**_fields(model_paper1d), "priors": np.full(17, 1 / 17),
                   "means": np.repeat(model_paper1d.means[:1], 17, 0),
                   "covs": np.repeat(model_paper1d.covs[:1], 17, 0)})
    with pytest.raises(BlobError) as exc:
        to_blob(big)
    assert exc.value.code == "DSM_E_DIMENSION"
    tiny = Model(**{**_fields(model_paper1d), "var_data": np.full(model_paper1d.d, 1e-45)})
    with pytest.raises(BlobError) as exc:
        to_blob(tiny, real="f32")  # the floor underflows to 0 in float
    assert exc.value.code == "DSM_E_VARIANCE"


def _fields(m: Model) -> dict:
    return dict(priors=m.priors, means=m.means, covs=m.covs, n_steps=m.n_steps, m=m.m, n=m.n, start=m.start,
                end=m.end, var_data=m.var_data, tick=m.tick, robot=m.robot)


# ---- the C header ----------------------------------------------------------------------------------
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
@pytest.mark.parametrize("real", ["f32", "f64"])
def test_header_compiles_and_holds_the_blob(model_hoap2, real, tmp_path):
    blob = to_blob(model_hoap2, real=real)
    write_header(blob, tmp_path / "params.h", real)
    ctype = "float" if real == "f32" else "double"
    idx = 2 * model_hoap2.d + 1
    (tmp_path / "main.c").write_text(f"""
#include <stdio.h>
#include <stdint.h>
#include "params.h"
int main(void) {{
    FILE *f = fopen("out.bin", "wb");
    if (f == NULL || ((uintptr_t)dsm_params_blob % 8u) != 0u) return 1;
    fwrite(dsm_params_blob, 1, DSM_PARAMS_BLOB_LEN, f);
    fclose(f);
    const {ctype} v = dsm_params_sighat[{idx}];
    printf("%a %d %d\\n", (double)v, DSM_PARAMS_K, DSM_PARAMS_N);
    return 0;
}}
""")
    flags = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
             "-Wvla", "-pedantic"]
    subprocess.run(["gcc", *flags, "main.c", "-o", "main"], cwd=tmp_path, check=True)
    out = subprocess.run(["./main"], cwd=tmp_path, check=True, capture_output=True, text=True).stdout.split()
    assert (tmp_path / "out.bin").read_bytes() == blob
    stored = parse_blob(blob).sighat.reshape(-1)[idx]
    assert float.fromhex(out[0]) == stored  # the printed table round-trips exactly
    assert (int(out[1]), int(out[2])) == (model_hoap2.n_components, model_hoap2.n)
