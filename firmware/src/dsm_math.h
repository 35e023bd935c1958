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

static inline dsm_real dsm_min_r(dsm_real a, dsm_real b) { return a < b ? a : b; }
static inline dsm_real dsm_max_r(dsm_real a, dsm_real b) { return a > b ? a : b; }
/* np.clip semantics: min(max(x, lo), hi). */
static inline dsm_real dsm_clip_r(dsm_real x, dsm_real lo, dsm_real hi) { return dsm_min_r(dsm_max_r(x, lo), hi); }

_Static_assert(sizeof(dsm_real) == 4 || sizeof(dsm_real) == 8, "dsm_real must be an IEEE float or double");
_Static_assert(DSM_MAX_COMPONENTS >= 1 && DSM_MAX_COMPONENTS <= 64, "DSM_MAX_COMPONENTS out of range");
_Static_assert(DSM_MAX_JOINTS >= 1 && DSM_MAX_JOINTS <= 64, "DSM_MAX_JOINTS out of range");
_Static_assert(DSM_MAX_EFFECTORS >= 0 && DSM_MAX_EFFECTORS <= 8, "DSM_MAX_EFFECTORS out of range");

#endif /* DSM_MATH_H */
