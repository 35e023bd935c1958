/* dsm_approx.h - the runtime's own exp and sincos (docs/numerics.md §7), out of line: the tick inlines the
 * same code. For tests, and for callers that need the runtime's exact numbers. */
#ifndef DSM_APPROX_H
#define DSM_APPROX_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* exp(x) for x in [dsm_approx_exp_min(), 0] (the GMR's weights; NaN gives NaN, other x are outside the
 * contract). */
dsm_real dsm_approx_exp(dsm_real x);
/* the same for x[0..n), several per instruction where the target has vectors (the GMR's way); the results
 * are those of dsm_approx_exp, bit for bit */
void dsm_approx_exp_n(const dsm_real *x, int32_t n, dsm_real *y);
/* sin(x), cos(x) of any x (|x| > dsm_approx_sincos_max() and non-finite x: the C library's). */
void dsm_approx_sincos(dsm_real x, dsm_real *s, dsm_real *c);
/* the same for x[0..n), several angles per instruction where the target has vectors (the FK's way); the
 * results are those of dsm_approx_sincos, bit for bit */
void dsm_approx_sincos_n(const dsm_real *x, int32_t n, dsm_real *s, dsm_real *c);
dsm_real dsm_approx_exp_min(void);
dsm_real dsm_approx_sincos_max(void);
/* GMR skips the components whose log-weight is more than this below the largest (numerics.md §3). */
dsm_real dsm_approx_gmr_margin(void);

#ifdef __cplusplus
}
#endif

#endif /* DSM_APPROX_H */
