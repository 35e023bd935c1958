/* dsm_math.h - private: libm in the precision of dsm_real (f-suffixed functions in the float build, so
 * that no double promotion sneaks in), and small helpers. */
#ifndef DSM_MATH_H
#define DSM_MATH_H

#include <math.h>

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

static inline dsm_real dsm_min_r(dsm_real a, dsm_real b) { return a < b ? a : b; }
static inline dsm_real dsm_max_r(dsm_real a, dsm_real b) { return a > b ? a : b; }
/* np.clip semantics: min(max(x, lo), hi). */
static inline dsm_real dsm_clip_r(dsm_real x, dsm_real lo, dsm_real hi) { return dsm_min_r(dsm_max_r(x, lo), hi); }

_Static_assert(sizeof(dsm_real) == 4 || sizeof(dsm_real) == 8, "dsm_real must be an IEEE float or double");
_Static_assert(DSM_MAX_COMPONENTS >= 1 && DSM_MAX_COMPONENTS <= 64, "DSM_MAX_COMPONENTS out of range");
_Static_assert(DSM_MAX_JOINTS >= 1 && DSM_MAX_JOINTS <= 64, "DSM_MAX_JOINTS out of range");
_Static_assert(DSM_MAX_EFFECTORS >= 0 && DSM_MAX_EFFECTORS <= 8, "DSM_MAX_EFFECTORS out of range");

#endif /* DSM_MATH_H */
