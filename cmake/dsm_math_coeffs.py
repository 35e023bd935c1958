"""Constants of the runtime's exp and sincos (firmware/src/dsm_math.h, docs/numerics.md §7), reproducibly.

    python cmake/dsm_math_coeffs.py        (needs mpmath)

Prints, as C hex-float literals: the polynomial coefficients (minimax on the relative error of the fitted
part, Remez exchange at 60 digits), the split constants of the reductions (ln2/32 and ln2, π/2 in three
parts, each leading part short enough that k times it is exact) and the table 2^(j/32). The numbers in
dsm_math.h / dsm_math.c are this output; tests/test_firmware_math.py measures the resulting error bounds.
"""

from __future__ import annotations

import struct
import sys

try:
    import mpmath as mp
except ImportError:
    sys.exit("dsm_math_coeffs.py: needs mpmath (pip install mpmath)")

mp.mp.dps = 60


def f32(v: object) -> float:
    return float(struct.unpack("<f", struct.pack("<f", float(v)))[0])


def round_bits(v: object, bits: int) -> object:
    """v rounded to `bits` significant bits."""
    m, e = mp.frexp(v)
    return mp.ldexp(mp.nint(mp.ldexp(m, bits)), e - bits)


def remez(f, w, a, b, deg: int, iters: int = 40) -> tuple[list, object]:
    """Coefficients c_0..c_deg minimising max |w(t)·(f(t) − Σ c_j t^j)| on [a, b], and that maximum."""
    n = deg + 1
    pts = [(a + b) / 2 - (b - a) / 2 * mp.cos(mp.pi * i / n) for i in range(n + 1)]
    coef, worst = [], mp.mpf(0)
    for _ in range(iters):
        A = mp.matrix(n + 1, n + 1)
        rhs = mp.matrix(n + 1, 1)
        for i, t in enumerate(pts):
            for j in range(n):
                A[i, j] = w(t) * t**j
            A[i, n] = (-1) ** i
            rhs[i] = w(t) * f(t)
        sol = mp.lu_solve(A, rhs)
        coef = [sol[j] for j in range(n)]
        level = abs(sol[n])

        def err(t, c=coef):
            return w(t) * (f(t) - sum(c[j] * t**j for j in range(n)))

        grid = [a + (b - a) * i / 4000 for i in range(4001)]
        vals = [err(t) for t in grid]
        ext = []
        for i, v in enumerate(vals):
            if (i == 0 or abs(v) >= abs(vals[i - 1])) and (i == len(vals) - 1 or abs(v) >= abs(vals[i + 1])):
                ext.append((grid[i], v))
        alt: list = []
        for t, v in ext:
            if alt and mp.sign(alt[-1][1]) == mp.sign(v):
                if abs(v) > abs(alt[-1][1]):
                    alt[-1] = (t, v)
            else:
                alt.append((t, v))
        while len(alt) > n + 1:
            alt.pop(0 if abs(alt[0][1]) < abs(alt[-1][1]) else -1)
        worst = max(abs(v) for _, v in alt)
        if len(alt) < n + 1 or abs(worst - level) <= worst * mp.mpf("1e-12"):
            break
        pts = [t for t, _ in alt]
    return coef, worst


def q_exp(t):
    return (mp.exp(t) - 1 - t) / t**2 if t != 0 else mp.mpf(1) / 2


def p_sin(z):
    return (mp.sin(mp.sqrt(z)) - mp.sqrt(z)) / z**1.5 if z != 0 else -mp.mpf(1) / 6


def q_cos(z):
    return (mp.cos(mp.sqrt(z)) - 1 + z / 2) / z**2 if z != 0 else mp.mpf(1) / 24


def main() -> None:
    ln2 = mp.log(2)
    zb = (mp.pi / 4) ** 2
    fits = [
        ("exp, double: 1 + r + r^2 q(r), |r| <= ln2/64", q_exp, -ln2 / 64, ln2 / 64, 4, float),
        ("exp, float: 1 + r + r^2 q(r), |r| <= ln2/2", q_exp, -ln2 / 2, ln2 / 2, 4, f32),
        ("sin, double: r + r^3 P(r^2)", p_sin, mp.mpf(0), zb, 5, float),
        ("cos, double: 1 - r^2/2 + r^4 Q(r^2)", q_cos, mp.mpf(0), zb, 5, float),
        ("sin, float", p_sin, mp.mpf(0), zb, 2, f32),
        ("cos, float", q_cos, mp.mpf(0), zb, 2, f32),
    ]
    for name, f, a, b, deg, rnd in fits:
        coef, worst = remez(f, lambda t, f=f: 1 / f(t), a, b, deg)
        print(f"{name}: relative error of the fit {mp.nstr(worst, 3)}")
        print("   ", ", ".join(rnd(c).hex() for c in coef))
    l1 = round_bits(ln2 / 32, 53 - 12)
    print("exp, double: 32/ln2", float(32 / ln2).hex(), " ln2/32 = L1 + L2:", float(l1).hex(),
          float(ln2 / 32 - l1).hex())
    l1f = round_bits(ln2, 24 - 8)
    print("exp, float: 1/ln2", f32(1 / ln2).hex(), " ln2 = L1 + L2:", f32(l1f).hex(), f32(ln2 - l1f).hex())
    for name, bits, rnd in (("double", 33, float), ("float", 12, f32)):
        p1 = round_bits(mp.pi / 2, bits)
        p2 = round_bits(mp.pi / 2 - p1, bits)
        print(f"sincos, {name}: 2/pi", rnd(2 / mp.pi).hex(), " pi/2 = P1 + P2 + P3:", rnd(p1).hex(), rnd(p2).hex(),
              rnd(mp.pi / 2 - p1 - p2).hex())
    print("2^(j/32), j = 0..31 (bit patterns):")
    words = [struct.unpack("<Q", struct.pack("<d", float(mp.power(2, mp.mpf(j) / 32))))[0] for j in range(32)]
    for i in range(0, 32, 4):
        print("    " + ", ".join(f"0x{w:016x}u" for w in words[i:i + 4]) + ",")


if __name__ == "__main__":
    main()
