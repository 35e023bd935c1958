"""The runtime's own exp and sincos (firmware/src/dsm_math.h, docs/numerics.md §7) against an independent
high-precision oracle (mpmath if installed, else the decimal module: exp correctly rounded, sin/cos by their
series after a 70-digit reduction) over the whole domain the tick uses, in both precisions; the GMR's
component skip (numerics.md §3) against the Python reference; and the tick producing no subnormal (the
FE_UNDERFLOW flag stays clear over whole reproductions, which the skipped exps used to raise)."""

from __future__ import annotations

import dataclasses
import math
import platform
from decimal import Decimal, localcontext
from typing import Any

import numpy as np
import pytest
from dsmod.core.export import to_blob
from dsmod.core.gmr import gmr
from firmware_util import random_model, runtime

REALS = ["f64", "f32"]
BITS = {"f64": 53, "f32": 24}
# the bounds stated in docs/numerics.md §7
EXP_ULP = 1.1  # relative error of exp, in ulps of the result, over [exp_min, 0]
SINCOS_ABS = 1.6  # absolute error of sin and cos, in units of 2^-p, over |x| <= sincos_max
SINCOS_ULP = 2.5  # error of sin and cos in ulps of the result, over |x| <= 2π

_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459230781640628620899863")

try:  # optional: the faster oracle
    import mpmath
except ImportError:  # pragma: no cover - depends on the environment
    mpmath = None


def ref_exp(x: float, got: float) -> tuple[float, float]:
    """(exp(x) rounded to double, |got − exp(x)| unrounded)."""
    if mpmath is not None:
        with mpmath.workprec(128):
            e = mpmath.exp(mpmath.mpf(x))
            return float(e), float(abs(mpmath.mpf(got) - e))
    with localcontext() as ctx:
        ctx.prec = 40
        e = Decimal(x).exp()
        return float(e), float(abs(Decimal(got) - e))


def ref_sincos(x: float, got: tuple[float, float]) -> tuple[float, float, float, float]:
    """(sin x, cos x rounded to double, |got_s − sin x|, |got_c − cos x| unrounded)."""
    if mpmath is not None:
        with mpmath.workprec(200):
            v = mpmath.mpf(x)
            s, c = mpmath.sin(v), mpmath.cos(v)
            return float(s), float(c), float(abs(mpmath.mpf(got[0]) - s)), float(abs(mpmath.mpf(got[1]) - c))
    with localcontext() as ctx:
        ctx.prec = 70
        xd = Decimal(x)
        half_pi = _PI / 2
        k = int((xd / half_pi).to_integral_value())
        r = xd - k * half_pi  # |r| <= π/4 (+ ε), 70 digits
        r2 = r * r
        s, c, term_s, term_c = r, Decimal(1), r, Decimal(1)
        for i in range(1, 40):
            term_s = -term_s * r2 / ((2 * i) * (2 * i + 1))
            term_c = -term_c * r2 / ((2 * i - 1) * (2 * i))
            s += term_s
            c += term_c
        sx, cx = [(s, c), (c, -s), (-s, -c), (-c, s)][k % 4]
        return float(sx), float(cx), float(abs(Decimal(got[0]) - sx)), float(abs(Decimal(got[1]) - cx))


class Approx:
    """dsm_approx_* of one build, through cffi (ABI mode, the library dsmod.cruntime loads)."""

    def __init__(self, real: str) -> None:
        import cffi

        rt = runtime(real)
        self.real = real
        self.ctype = "float" if real == "f32" else "double"
        self.ffi = cffi.FFI()
        self.ffi.cdef(f"typedef {self.ctype} dsm_real;\n"
                      "dsm_real dsm_approx_exp(dsm_real x);\n"
                      "void dsm_approx_sincos(dsm_real x, dsm_real *s, dsm_real *c);\n"
                      "void dsm_approx_sincos_n(const dsm_real *x, int32_t n, dsm_real *s, dsm_real *c);\n"
                      "void dsm_approx_exp_n(const dsm_real *x, int32_t n, dsm_real *y);\n"
                      "dsm_real dsm_approx_exp_min(void); dsm_real dsm_approx_sincos_max(void);\n"
                      "dsm_real dsm_approx_gmr_margin(void);")
        self.lib: Any = self.ffi.dlopen(rt.info["library"])
        self._s = self.ffi.new("dsm_real *")
        self._c = self.ffi.new("dsm_real *")
        self.np = np.float32 if real == "f32" else np.float64

    def exp(self, x: float) -> float:
        return float(self.lib.dsm_approx_exp(x))

    def sincos(self, x: float) -> tuple[float, float]:
        self.lib.dsm_approx_sincos(x, self._s, self._c)
        return float(self._s[0]), float(self._c[0])


@pytest.fixture(scope="module", params=REALS)
def approx(request: pytest.FixtureRequest) -> Approx:
    return Approx(request.param)


def ulp(y: float, bits: int) -> float:
    """The spacing of the p-bit floats (double: 53, float: 24) at |y|, subnormals included."""
    tiniest = -1074 if bits == 53 else -149
    return math.ldexp(1.0, max(math.frexp(abs(y))[1] - bits, tiniest))


def test_exp_bound_over_its_domain(approx: Approx) -> None:
    bits = BITS[approx.real]
    lo = float(approx.lib.dsm_approx_exp_min())
    margin = float(approx.lib.dsm_approx_gmr_margin())
    assert lo <= -margin < 0  # the GMR's arguments lie inside the domain
    rng = np.random.default_rng(1)
    step = math.log(2) / (64 if approx.real == "f64" else 2)
    xs = np.concatenate([
        np.linspace(lo, 0.0, 20001),
        rng.uniform(lo, 0.0, 20000),
        # around the reduction's interval ends (k·ln2/32 ± ln2/64 in double, k·ln2 ± ln2/2 in float)
        np.ravel(np.arange(0, math.ceil(-lo / step) + 1)[:, None] * -step + np.array([-1e-12, 0.0, 1e-12])),
        [0.0, -0.0, lo, -margin, -1e-300, -1e-30],
    ])
    xs = xs[(xs >= lo) & (xs <= 0)].astype(approx.np)
    worst = 0.0
    for x in map(float, xs):
        ref, err = ref_exp(x, approx.exp(x))
        worst = max(worst, err / ulp(ref, bits))
    assert worst <= EXP_ULP, f"exp: {worst:.3f} ulp"
    assert approx.exp(0.0) == 1.0
    assert math.isnan(approx.exp(math.nan))


def test_sincos_bound_over_its_domain(approx: Approx) -> None:
    bits = BITS[approx.real]
    big = float(approx.lib.dsm_approx_sincos_max())
    rng = np.random.default_rng(2)
    near = np.array([k * math.pi / 2 for k in range(-4, 5)])
    small = np.concatenate([
        np.linspace(-2 * math.pi, 2 * math.pi, 8001),
        rng.uniform(-2 * math.pi, 2 * math.pi, 8000),
        near, np.nextafter(near, np.inf), np.nextafter(near, -np.inf),
        [0.0, -0.0, 1e-300, -1e-30, math.pi / 4, -math.pi / 4],
    ]).astype(approx.np)
    wide = np.concatenate([rng.uniform(-big, big, 8000), np.geomspace(1.0, big, 400), [big, -big]]).astype(approx.np)
    worst_ulp = worst_abs = 0.0
    for x in map(float, small):
        rs, rc, es, ec = ref_sincos(x, approx.sincos(x))
        worst_ulp = max(worst_ulp, es / ulp(rs, bits), ec / ulp(rc, bits))
        worst_abs = max(worst_abs, es, ec)
    for x in map(float, wide):
        _rs, _rc, es, ec = ref_sincos(x, approx.sincos(x))
        worst_abs = max(worst_abs, es, ec)
    unit = math.ldexp(1.0, -bits)
    assert worst_ulp <= SINCOS_ULP, f"sincos: {worst_ulp:.3f} ulp on |x| <= 2π"
    assert worst_abs <= SINCOS_ABS * unit, f"sincos: absolute {worst_abs / unit:.3f}·2^-{bits}"
    # beyond the own reduction: the C library's (its error is libm's), still within the absolute bound
    for x in (big * 1.5, -big * 3.0, 1e7, 1e15):
        x = float(approx.np(x))
        _rs, _rc, es, ec = ref_sincos(x, approx.sincos(x))
        assert es <= SINCOS_ABS * unit and ec <= SINCOS_ABS * unit, x
    for x in (math.inf, -math.inf, math.nan):
        s, c = approx.sincos(x)
        assert math.isnan(s) and math.isnan(c)


def test_sincos_n_is_the_scalar_code_bit_for_bit(approx: Approx) -> None:
    """The FK's several-angles-at-once sincos (SIMD lanes where the target has them) gives exactly the bits of
    the scalar one, also when a lane is outside the reduction range or not finite."""
    rng = np.random.default_rng(9)
    big = float(approx.lib.dsm_approx_sincos_max())
    xs = np.concatenate([rng.uniform(-7, 7, 997), rng.uniform(-big, big, 200), [big * 2, -1e9, 0.0, -0.0],
                         [math.inf, 1.0, math.nan, -2.0, 3.0]]).astype(approx.np)
    ffi = approx.ffi
    for n in (1, 2, 3, 5, 16, len(xs)):
        x = ffi.new("dsm_real[]", [float(v) for v in xs[:n]])
        s, c = ffi.new("dsm_real[]", n), ffi.new("dsm_real[]", n)
        approx.lib.dsm_approx_sincos_n(x, n, s, c)
        for i in range(n):
            rs, rc = approx.sincos(float(xs[i]))
            got = (float(s[i]), float(c[i]))
            if math.isnan(rs):
                assert math.isnan(got[0]) and math.isnan(got[1])
            else:
                assert np.array([got[0], got[1]], dtype=approx.np).tobytes() == np.array(
                    [rs, rc], dtype=approx.np).tobytes(), (n, i, xs[i])


def test_exp_n_is_the_scalar_code_bit_for_bit(approx: Approx) -> None:
    """The GMR's several-at-once exp (SIMD lanes where the target has them) gives exactly the scalar bits."""
    lo = float(approx.lib.dsm_approx_exp_min())
    xs = np.concatenate([np.random.default_rng(4).uniform(lo, 0.0, 4001), [0.0, -0.0, lo, math.nan]])
    xs = xs.astype(approx.np)
    ffi = approx.ffi
    for n in (1, 2, 3, 7, len(xs)):
        x = ffi.new("dsm_real[]", [float(v) for v in xs[:n]])
        y = ffi.new("dsm_real[]", n)
        approx.lib.dsm_approx_exp_n(x, n, y)
        got = np.array([float(y[i]) for i in range(n)], dtype=approx.np)
        ref = np.array([approx.exp(float(v)) for v in xs[:n]], dtype=approx.np)
        assert got.tobytes() == ref.tobytes() or np.array_equal(got, ref, equal_nan=True), n


def _separated_model(K: int, T: int, sigma: float, variance: str = "paper"):
    """A Hoap2 model whose components are narrow in t (σ ticks): at any τ the far ones are skipped."""
    from dsmod import load_robot

    model = random_model(np.random.default_rng(5), load_robot("hoap2"), K=K, T=T, variance=variance)
    covs = model.covs.copy()
    for k in range(K):
        scale = sigma / math.sqrt(covs[k, 0, 0])
        covs[k, 0, :] *= scale
        covs[k, :, 0] *= scale  # keeps Σ_k SPD: D Σ D with D = diag(scale, 1, ...)
    return dataclasses.replace(model, covs=covs)


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("variance", ["paper", "moment"])
def test_gmr_skips_far_components_within_the_bound(real: str, variance: str) -> None:
    rt = runtime(real)
    margin = float(Approx(real).lib.dsm_approx_gmr_margin())
    model = _separated_model(K=8, T=230, sigma=6.0, variance=variance)
    cm = rt.model(to_blob(model, real=real, variance=variance))
    tab = model.tables
    taus = np.arange(0, model.n_steps + 1, 3, dtype=float)
    ref = gmr(tab, taus, variance)
    lw = np.log(tab.prior) - 0.5 * np.log(2 * np.pi * tab.var_t) - 0.5 * (taus[:, None] - tab.mu_t) ** 2 / tab.var_t
    lo = lw.max(axis=1, keepdims=True) - margin
    skipped = lw < lo
    sure = np.abs(lw - lo) > 1e-3 * np.maximum(1.0, np.abs(lw))  # not at the threshold (float rounding of lw)
    assert (skipped & sure).sum() > len(taus), "the scenario must skip components"
    K = tab.n_components
    # f64: the renormalisation by at most (K−1)·e^−margin plus round-off; f32: the float tolerance of the
    # stage tests (the blob's tables are rounded to float)
    rtol = (K - 1) * math.exp(-margin) + 64 * np.finfo(np.float64).eps if real == "f64" else 2e-4
    scale = np.max(np.abs(tab.mu_out), axis=0) + np.max(np.abs(tab.slope), axis=0) * model.n_steps
    for i, tau in enumerate(taus):
        h, mean, _var = cm.gmr(float(tau), variance)
        assert np.all(h[skipped[i] & sure[i]] == 0.0)  # skipped: exactly 0
        assert np.all(h[~skipped[i] & sure[i]] > 0.0)
        assert np.all(ref.h[i][skipped[i]] <= math.exp(-margin))  # what the reference gives them
        np.testing.assert_allclose(h, ref.h[i] * (h > 0), rtol=rtol, atol=0)
        assert np.all(np.abs(mean - ref.mean[i]) <= 2 * rtol * scale)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="fenv flag values of x86-64")
@pytest.mark.parametrize("real", REALS)
def test_tick_raises_no_underflow(real: str, model_hoap2) -> None:
    """No operation of the tick has a tiny (subnormal or flushed) result: FE_UNDERFLOW stays clear over a
    whole reproduction (the trained Hoap2 model, a separated random model), checked around every call."""
    import cffi
    from dsmod.cruntime import CController

    rt = runtime(real)
    fe = cffi.FFI()
    fe.cdef("int feclearexcept(int); int fetestexcept(int); double exp(double);")
    libm: Any = fe.dlopen("libm.so.6")
    FE_UNDERFLOW, FE_ALL = 0x10, 0x3D
    libm.feclearexcept(FE_ALL)
    libm.exp(-800.0)
    assert libm.fetestexcept(FE_UNDERFLOW), "the probe must see an underflow"
    for model in (model_hoap2, _separated_model(K=8, T=230, sigma=6.0)):
        c = CController(to_blob(model, real=real), runtime=rt)
        c.set_goal(x=model.end[:3] + np.array([0.01, -0.01, 0.005]))
        tp, ta = rt._in(c.last_command, c.n)
        cp, ca = rt._out(c.n)
        dp, _da = rt._out(c.n)
        ticks = 2 * model.n_steps
        flagged = []
        for k in range(ticks):
            libm.feclearexcept(FE_ALL)
            st = rt.lib.dsm_controller_step(c.ptr, tp, cp, dp)
            if libm.fetestexcept(FE_UNDERFLOW):
                flagged.append(k)
            assert st == 0
            ta[: c.n] = ca[: c.n]
        assert not flagged, f"{len(flagged)} of {ticks} ticks raised FE_UNDERFLOW (first at k = {flagged[0]})"
