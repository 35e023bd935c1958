/* dsm_math.h - private: libm in the precision of dsm_real (f-suffixed functions in the float build, so
 * that no double promotion sneaks in), and small helpers. */
#ifndef DSM_MATH_H
#define DSM_MATH_H

#include <math.h>
#include <string.h>

#include "dsm/dsm_types.h"

#ifdef DSM_REAL_FLOAT
#define DSM_EXP(x) expf(x)
#define DSM_LOG(x) logf(x)
#define DSM_SQRT(x) sqrtf(x)
#define DSM_SIN(x) sinf(x)
#define DSM_COS(x) cosf(x)
#define DSM_FABS(x) fabsf(x)
#define DSM_PI DSM_R(3.14159265358979323846)
#else
#define DSM_EXP(x) exp(x)
#define DSM_LOG(x) log(x)
#define DSM_SQRT(x) sqrt(x)
#define DSM_SIN(x) sin(x)
#define DSM_COS(x) cos(x)
#define DSM_FABS(x) fabs(x)
#define DSM_PI 3.14159265358979323846
#endif

#define DSM_ISFINITE(x) (isfinite(x))

#if defined(__FINITE_MATH_ONLY__)
#if __FINITE_MATH_ONLY__
#error "the runtime's NaN/inf checks need IEEE semantics: do not build it with -ffinite-math-only / -ffast-math"
#endif
#endif

/* Keep a helper out of line (its locals then do not add to the caller's frame during other calls). */
#if defined(__GNUC__)
#define DSM_NOINLINE __attribute__((noinline))
#define DSM_INLINE static inline __attribute__((always_inline))
#else
#define DSM_NOINLINE
#define DSM_INLINE static inline
#endif

/* sqrt of a value already checked > 0 and finite: the FPU instruction (libm's sqrtf on newlib would only
 * add the errno path, the result is the same correctly rounded IEEE square root). */
#if defined(DSM_REAL_FLOAT) && defined(__GNUC__) && defined(__ARM_FP)
#if (__ARM_FP & 4) != 0
#define DSM_SQRT_POS_ASM 1
#endif
#endif
#ifdef DSM_SQRT_POS_ASM
static inline float dsm_sqrt_pos(float x)
{
    float r;
    __asm__("vsqrt.f32 %0, %1" : "=t"(r) : "t"(x));
    return r;
}
#else
static inline dsm_real dsm_sqrt_pos(dsm_real x) { return DSM_SQRT(x); }
#endif

/* Branch-free finiteness: acc + Σ (v_i − v_i) is 0 when every v_i is finite and NaN otherwise (v − v is NaN
 * exactly for ±inf and NaN). Needs IEEE semantics (no -ffinite-math-only / -ffast-math). */
DSM_INLINE dsm_real dsm_nonfinite_acc(dsm_real acc, const dsm_real *v, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        acc += v[i] - v[i];
    }
    return acc;
}

/* The shipped shape (Hoap2, 5 joints, one end-effector): the tick's stages have a copy compiled for these
 * sizes (loops unrolled, sums in registers), every other shape takes the general code, with the same
 * numbers. 0 turns a copy off. */
#ifndef DSM_FAST_JOINTS
#define DSM_FAST_JOINTS 5
#endif
#ifndef DSM_FAST_TASK
#define DSM_FAST_TASK 3
#endif
#define DSM_FAST_OUT (DSM_FAST_JOINTS > 0 ? DSM_FAST_TASK + DSM_FAST_JOINTS : 0)
/* ... and the structure of its chain (joint i's parent is i − 1, the effector on the last joint), in the loader's
 * kinds (dsm_model.h): axes +y +y +z +x +y, offsets 0, general, 0, 0, along x; tip along x. A model with this
 * structure gets a straight-line FK (its numbers are those of the general code). */
#ifndef DSM_FAST_CHAIN_AXES
#define DSM_FAST_CHAIN_AXES \
    DSM_AXIS_POS + 1u, DSM_AXIS_POS + 1u, DSM_AXIS_POS + 2u, DSM_AXIS_POS + 0u, DSM_AXIS_POS + 1u
#define DSM_FAST_CHAIN_TRANS DSM_VEC_ZERO, DSM_VEC_FULL, DSM_VEC_ZERO, DSM_VEC_ZERO, DSM_VEC_AXIS + 0u
#define DSM_FAST_CHAIN_TIP (DSM_VEC_AXIS + 0u)
#endif
#if defined(__GNUC__) && !defined(__clang__)
#define DSM_UNROLL _Pragma("GCC unroll 32")
#else
#define DSM_UNROLL
#endif

/* ---- the runtime's own exp and sincos (docs/numerics.md §7) ----------------------------------------------
 * Inline, so that the tick's loops call no library. Both are written in the precision of dsm_real, in IEEE
 * arithmetic without contraction (ISO C mode: no FMA), so that the float build computes the same bits on
 * the host and on the Cortex-M4F. Coefficients: minimax (Remez, relative error) fits, cmake/dsm_math_coeffs.py.
 * The bounds are measured over the whole domain by tests/test_firmware_math.py. */

/* GMR skips a component whose log-weight is more than this below the largest (numerics.md §3): its weight
 * exp(lw − max) < e^−margin ≤ 2^−57 (double) / 2^−28 (float), so the K − 1 ≤ 15 skipped weights together are
 * below one ulp of the normaliser (≥ 1). The skipped exps would also be the only subnormals of the tick. */
#ifdef DSM_REAL_FLOAT
#define DSM_GMR_LOG_MARGIN DSM_R(20.0)
#else
#define DSM_GMR_LOG_MARGIN DSM_R(40.0)
#endif
/* Domain of dsm_exp_r: [DSM_EXP_MIN, 0] (the GMR calls it on [−margin, 0]); NaN gives NaN. */
#define DSM_EXP_MIN DSM_R(-64.0)
/* dsm_sincos_r reduces |x| <= DSM_SINCOS_MAX itself (Cody-Waite, three parts of π/2; k·P1 and k·P2 exact for
 * |k| < 2^20 / 2^12), larger |x| (and NaN, inf) go to libm (dsm_sincos_libm, out of line). */
#ifdef DSM_REAL_FLOAT
#define DSM_SINCOS_MAX DSM_R(4096.0)
#else
#define DSM_SINCOS_MAX DSM_R(1048576.0)
#endif

#ifdef DSM_REAL_FLOAT
#define DSM_REAL_SIZE 4
typedef uint32_t dsm_bits;
#else
#define DSM_REAL_SIZE 8
typedef uint64_t dsm_bits;
#endif
DSM_INLINE dsm_bits dsm_to_bits(dsm_real x)
{
    dsm_bits b;
    memcpy(&b, &x, sizeof b);
    return b;
}
DSM_INLINE dsm_real dsm_from_bits(dsm_bits b)
{
    dsm_real x;
    memcpy(&x, &b, sizeof x);
    return x;
}

#ifndef DSM_REAL_FLOAT
/* 2^(j/32), j = 0..31, correctly rounded, as bit patterns (dsm_math.c) */
extern const uint64_t dsm_exp2_table[32];
#endif

/* exp(x) for x in [DSM_EXP_MIN, 0]. double: x = (32k' + j)·ln2/32 + r, |r| <= ln2/64, exp(x) =
 * 2^k'·2^(j/32)·(1 + r + r²q(r)), q of degree 4; float: x = k·ln2 + r, |r| <= ln2/2, exp(x) =
 * 2^k·(1 + r + r²q(r)), q of degree 4. The reduction is exact (k·L1 exact, x − k·L1 exact by Sterbenz).
 * The integer of k is taken from the bits of the shifted sum (no float-to-int conversion, so NaN is safe:
 * a NaN r makes the polynomial, and the product, NaN). */
#ifdef DSM_REAL_FLOAT
#define DSM_EX_INV 0x1.715476p+0f
#define DSM_EX_SHIFT 0x1.8p23f
#define DSM_EX_L1 0x1.62e4p-1f
#define DSM_EX_L2 0x1.7f7d1cp-20f
#define DSM_EX_Q0 0x1p-1f
#define DSM_EX_Q1 0x1.5554dep-3f
#define DSM_EX_Q2 0x1.5555bap-5f
#define DSM_EX_Q3 0x1.120b1cp-7f
#define DSM_EX_Q4 0x1.6c69f2p-10f
#else
#define DSM_EX_INV 0x1.71547652b82fep+5
#define DSM_EX_SHIFT 0x1.8p52
#define DSM_EX_L1 0x1.62e42fefa4000p-6
#define DSM_EX_L2 -0x1.8432a1b0e2634p-48
#define DSM_EX_Q0 0x1p-1
#define DSM_EX_Q1 0x1.555555554dd45p-3
#define DSM_EX_Q2 0x1.555555555b961p-5
#define DSM_EX_Q3 0x1.11114f8a74c37p-7
#define DSM_EX_Q4 0x1.6c16d63fbd76dp-10
#endif
#define DSM_EX_CONSTANTS(V) V(INV), V(SHIFT), V(L1), V(L2), V(Q0), V(Q1), V(Q2), V(Q3), V(Q4)
enum {
    DSM_EXI_INV,
    DSM_EXI_SHIFT,
    DSM_EXI_L1,
    DSM_EXI_L2,
    DSM_EXI_Q0,
    DSM_EXI_Q1,
    DSM_EXI_Q2,
    DSM_EXI_Q3,
    DSM_EXI_Q4,
    DSM_EXI_COUNT
};
#define DSM_EX_SCALAR(name) (DSM_EX_##name)
/* the kernel, for a dsm_real or a dsm_vec x: kd = x·(32 or 1)/ln2 + shift (its low bits are k), then the
 * reduced argument r and p = r + r²q(r) (exp(x) = 2^k-part · (1 + p)) */
#define DSM_EX_SHIFTED(K, x) ((x) * K(INV) + K(SHIFT))
#define DSM_EX_POLY(T, K, x, kd, p)                                           \
    const T r = ((x) - (kd) * K(L1)) - (kd) * K(L2);                          \
    const T q_ = K(Q0) + r * (K(Q1) + r * (K(Q2) + r * (K(Q3) + r * K(Q4)))); \
    const T p = r + (r * r) * q_

DSM_INLINE dsm_real dsm_exp_r(dsm_real x)
{
    dsm_real kd = DSM_EX_SHIFTED(DSM_EX_SCALAR, x);
    const dsm_bits kb = dsm_to_bits(kd);
    kd = kd - DSM_EX_SHIFT;
    DSM_EX_POLY(dsm_real, DSM_EX_SCALAR, x, kd, p);
#ifdef DSM_REAL_FLOAT
    const float t = dsm_from_bits((kb << 23) + 0x3f800000u); /* 2^k: the low bits of kb are k */
#else
    /* 2^(k>>5)·2^(j/32): the exponent field of the table entry raised by k >> 5 (the low bits of kb are k) */
    const double t = dsm_from_bits(dsm_exp2_table[kb & 31u] + ((kb & ~(uint64_t)31u) << 47));
#endif
    return t + t * p;
}

/* sin and cos of |x| > DSM_SINCOS_MAX, inf and NaN: libm (dsm_math.c, out of line). */
void dsm_sincos_libm(dsm_real x, dsm_real *s, dsm_real *c);

/* sin(x) and cos(x): x = k·π/2 + r, |r| <= π/4 (+ rounding), sin r = r + r³P(r²), P of degree 5 (double) /
 * 2 (float), cos r = 1 − r²/2 + r⁴Q(r²), Q of degree 5 / 2 (1 − r²/2 with its rounding error carried,
 * as in fdlibm), then the quadrant k mod 4. The kernel is written once for a dsm_real or a dsm_vec x (the
 * same operations lane by lane): DSM_SC_SHIFTED(K, x) = x·2/π + 1.5·2^(p−1), whose low bits are k, then
 * DSM_SC_POLY(T, K, x, kd − shift) the reduced polynomials; K(NAME) is the constant DSM_SC_NAME as a T. */
#ifdef DSM_REAL_FLOAT
#define DSM_SC_INV 0x1.45f306p-1f
#define DSM_SC_SHIFT 0x1.8p23f
#define DSM_SC_P1 0x1.922p+0f
#define DSM_SC_P2 -0x1.2aep-18f
#define DSM_SC_P3 -0x1.de973ep-31f
#define DSM_SC_S0 -0x1.555552p-3f
#define DSM_SC_S1 0x1.110c22p-7f
#define DSM_SC_S2 -0x1.9ac6d8p-13f
#define DSM_SC_C0 0x1.555554p-5f
#define DSM_SC_C1 -0x1.6c12d0p-10f
#define DSM_SC_C2 0x1.9bd72cp-16f
#define DSM_SC_HALF 0.5f
#define DSM_SC_ONE 1.0f
#define DSM_SC_POLY(T, K, x, kd, sp, cp)                              \
    const T r = (((x) - (kd) * K(P1)) - (kd) * K(P2)) - (kd) * K(P3); \
    const T z = r * r;                                                \
    const T sp = r + (r * z) * (K(S0) + z * (K(S1) + z * K(S2)));     \
    const T hz_ = K(HALF) * z, w_ = K(ONE) - hz_;                     \
    const T cp = w_ + (((K(ONE) - w_) - hz_) + (z * z) * (K(C0) + z * (K(C1) + z * K(C2))))
#define DSM_SC_CONSTANTS(V) \
    V(INV), V(SHIFT), V(P1), V(P2), V(P3), V(S0), V(S1), V(S2), V(C0), V(C1), V(C2), V(HALF), V(ONE)
enum {
    DSM_SCI_INV,
    DSM_SCI_SHIFT,
    DSM_SCI_P1,
    DSM_SCI_P2,
    DSM_SCI_P3,
    DSM_SCI_S0,
    DSM_SCI_S1,
    DSM_SCI_S2,
    DSM_SCI_C0,
    DSM_SCI_C1,
    DSM_SCI_C2,
    DSM_SCI_HALF,
    DSM_SCI_ONE,
    DSM_SCI_COUNT
};
#else
#define DSM_SC_INV 0x1.45f306dc9c883p-1
#define DSM_SC_SHIFT 0x1.8p52
#define DSM_SC_P1 0x1.921fb54400000p+0
#define DSM_SC_P2 0x1.0b4611a600000p-34
#define DSM_SC_P3 0x1.3198a2e037073p-69
#define DSM_SC_S0 -0x1.5555555555555p-3
#define DSM_SC_S1 0x1.1111111110ba5p-7
#define DSM_SC_S2 -0x1.a01a019e80e58p-13
#define DSM_SC_S3 0x1.71de379366122p-19
#define DSM_SC_S4 -0x1.ae60081aa3840p-26
#define DSM_SC_S5 0x1.5e0a28e72de6dp-33
#define DSM_SC_C0 0x1.5555555555555p-5
#define DSM_SC_C1 -0x1.6c16c16c16962p-10
#define DSM_SC_C2 0x1.a01a019f4dca3p-16
#define DSM_SC_C3 -0x1.27e4fa16d5705p-22
#define DSM_SC_C4 0x1.1eeb67f7fcac0p-29
#define DSM_SC_C5 -0x1.907d070d39d6fp-37
#define DSM_SC_HALF 0.5
#define DSM_SC_ONE 1.0
#define DSM_SC_POLY(T, K, x, kd, sp, cp)                                                                    \
    const T r = (((x) - (kd) * K(P1)) - (kd) * K(P2)) - (kd) * K(P3);                                       \
    const T z = r * r;                                                                                      \
    const T sp = r + (r * z) * (K(S0) + z * (K(S1) + z * (K(S2) + z * (K(S3) + z * (K(S4) + z * K(S5)))))); \
    const T hz_ = K(HALF) * z, w_ = K(ONE) - hz_;                                                           \
    const T cp = w_ + (((K(ONE) - w_) - hz_) +                                                              \
                       (z * z) * (K(C0) + z * (K(C1) + z * (K(C2) + z * (K(C3) + z * (K(C4) + z * K(C5)))))))
#define DSM_SC_CONSTANTS(V)                                                                                      \
    V(INV), V(SHIFT), V(P1), V(P2), V(P3), V(S0), V(S1), V(S2), V(S3), V(S4), V(S5), V(C0), V(C1), V(C2), V(C3), \
        V(C4), V(C5), V(HALF), V(ONE)
enum {
    DSM_SCI_INV,
    DSM_SCI_SHIFT,
    DSM_SCI_P1,
    DSM_SCI_P2,
    DSM_SCI_P3,
    DSM_SCI_S0,
    DSM_SCI_S1,
    DSM_SCI_S2,
    DSM_SCI_S3,
    DSM_SCI_S4,
    DSM_SCI_S5,
    DSM_SCI_C0,
    DSM_SCI_C1,
    DSM_SCI_C2,
    DSM_SCI_C3,
    DSM_SCI_C4,
    DSM_SCI_C5,
    DSM_SCI_HALF,
    DSM_SCI_ONE,
    DSM_SCI_COUNT
};
#endif
#define DSM_SC_SCALAR(name) (DSM_SC_##name)
#define DSM_SC_SHIFTED(K, x) ((x) * K(INV) + K(SHIFT))

DSM_INLINE void dsm_sincos_r(dsm_real x, dsm_real *s, dsm_real *c)
{
    if (!(DSM_FABS(x) <= DSM_SINCOS_MAX)) {
        dsm_sincos_libm(x, s, c);
        return;
    }
    dsm_real kd = DSM_SC_SHIFTED(DSM_SC_SCALAR, x);
    const uint32_t q = (uint32_t)dsm_to_bits(kd) & 3u;
    kd = kd - DSM_SC_SHIFT;
    DSM_SC_POLY(dsm_real, DSM_SC_SCALAR, x, kd, sp, cp);
    switch (q) {
    case 0u:
        *s = sp;
        *c = cp;
        break;
    case 1u:
        *s = cp;
        *c = -sp;
        break;
    case 2u:
        *s = -sp;
        *c = -cp;
        break;
    default:
        *s = -cp;
        *c = sp;
        break;
    }
}

/* SSE2: DSM_VLANES reals per 16-byte vector (GCC vector extensions; the operations are those of the scalar
 * code, lane by lane, so the results are the same bits). Elsewhere DSM_VLANES is 1. */
#if defined(__GNUC__) && defined(__SSE2__)
#define DSM_VLANES (16 / DSM_REAL_SIZE)
typedef dsm_real dsm_vec __attribute__((vector_size(16)));
typedef dsm_bits dsm_bvec __attribute__((vector_size(16)));
#ifdef DSM_REAL_FLOAT
#define DSM_VINIT(c) {(c), (c), (c), (c)}
#else
#define DSM_VINIT(c) {(c), (c)}
#endif
#else
#define DSM_VLANES 1
typedef dsm_real dsm_vec;
#endif

#if DSM_VLANES > 1
/* sin and cos of DSM_VLANES angles at once, the same bits as dsm_sincos_r lane by lane: the quadrant by
 * bit operations (swap by mask, negation by the sign bit). A lane outside the reduction range (or not
 * finite) sends the whole vector through dsm_sincos_r. */
DSM_INLINE void dsm_sincos_v(const dsm_real *x, dsm_real *s, dsm_real *c)
{
    const unsigned top = 8u * DSM_REAL_SIZE - 2u; /* bit 1 of k to the sign bit */
    dsm_vec xv, ax;
    dsm_bvec xb, inr;
    memcpy(&xv, x, sizeof xv);
    memcpy(&xb, x, sizeof xb);
    xb &= ~((dsm_bits)1u << (top + 1u)); /* |x| */
    memcpy(&ax, &xb, sizeof ax);
    {
        const __typeof__(ax <= DSM_SINCOS_MAX) m = ax <= DSM_SINCOS_MAX; /* NaN: false */
        memcpy(&inr, &m, sizeof inr);
    }
    int all_in = 1;
    for (int l = 0; l < DSM_VLANES; ++l) {
        all_in &= inr[l] != 0u;
    }
    if (!all_in) {
        for (int l = 0; l < DSM_VLANES; ++l) {
            dsm_sincos_r(x[l], &s[l], &c[l]);
        }
        return;
    }
    /* the constants from a table the compiler cannot see through (the empty asm): each is then one aligned
     * memory operand, not a scalar load and a duplication per use */
#define DSM_SC_VREP(name) DSM_VINIT(DSM_SC_##name)
    static const dsm_vec k_scv[DSM_SCI_COUNT] = {DSM_SC_CONSTANTS(DSM_SC_VREP)};
#undef DSM_SC_VREP
    const dsm_vec *kv = k_scv;
    __asm__("" : "+r"(kv));
#define DSM_SC_VECTOR(name) (kv[DSM_SCI_##name])
    dsm_vec kd = DSM_SC_SHIFTED(DSM_SC_VECTOR, xv);
    dsm_bvec kb;
    memcpy(&kb, &kd, sizeof kb);
    kd = kd - DSM_SC_VECTOR(SHIFT);
    DSM_SC_POLY(dsm_vec, DSM_SC_VECTOR, xv, kd, sp, cp);
#undef DSM_SC_VECTOR
    const dsm_bvec swap = -(kb & 1u);             /* all ones where k is odd */
    dsm_bvec sb, cb;
    memcpy(&sb, &sp, sizeof sb);
    memcpy(&cb, &cp, sizeof cb);
    const dsm_bvec a = (sb & ~swap) | (cb & swap), b = (cb & ~swap) | (sb & swap);
    const dsm_bvec so = a ^ ((kb & 2u) << top), co = b ^ (((kb + 1u) & 2u) << top);
    memcpy(s, &so, sizeof so);
    memcpy(c, &co, sizeof co);
}

/* exp of DSM_VLANES arguments in [DSM_EXP_MIN, 0] at once, the bits of dsm_exp_r lane by lane (the table
 * entries of the double build looked up lane by lane) */
DSM_INLINE dsm_vec dsm_exp_v(dsm_vec x)
{
#define DSM_EX_VREP(name) DSM_VINIT(DSM_EX_##name)
    static const dsm_vec k_exv[DSM_EXI_COUNT] = {DSM_EX_CONSTANTS(DSM_EX_VREP)};
#undef DSM_EX_VREP
    const dsm_vec *kv = k_exv;
    __asm__("" : "+r"(kv));
#define DSM_EX_VECTOR(name) (kv[DSM_EXI_##name])
    dsm_vec kd = DSM_EX_SHIFTED(DSM_EX_VECTOR, x);
    dsm_bvec kb;
    memcpy(&kb, &kd, sizeof kb);
    kd = kd - DSM_EX_VECTOR(SHIFT);
    DSM_EX_POLY(dsm_vec, DSM_EX_VECTOR, x, kd, p);
#undef DSM_EX_VECTOR
#ifdef DSM_REAL_FLOAT
    const dsm_bvec tb = (kb << 23) + 0x3f800000u;
#else
    const dsm_bvec tb =
        (dsm_bvec){dsm_exp2_table[kb[0] & 31u], dsm_exp2_table[kb[1] & 31u]} + ((kb & ~(uint64_t)31u) << 47);
#endif
    dsm_vec t;
    memcpy(&t, &tb, sizeof t);
    return t + t * p;
}
#endif

static inline dsm_real dsm_min_r(dsm_real a, dsm_real b) { return a < b ? a : b; }
static inline dsm_real dsm_max_r(dsm_real a, dsm_real b) { return a > b ? a : b; }
/* np.clip semantics: min(max(x, lo), hi). */
static inline dsm_real dsm_clip_r(dsm_real x, dsm_real lo, dsm_real hi) { return dsm_min_r(dsm_max_r(x, lo), hi); }

#endif /* DSM_MATH_H */
