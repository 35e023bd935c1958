/* dsm_gmr.h - Gaussian Mixture Regression on the tick τ and the weights of Eq. 20 (docs/numerics.md §3). */
#ifndef DSM_GMR_H
#define DSM_GMR_H

#include "dsm/dsm_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* GMR at τ: responsibilities h (K values, may be NULL), mean (d), variance (d, may be NULL) in the given
 * form (dsm_variance; DSM_E_ARG otherwise). τ must be finite (DSM_E_NONFINITE). Cost O(K·d), fixed.
 * h, mean and var must not overlap. */
DSM_NODISCARD dsm_status dsm_gmr(const dsm_model *model, dsm_real tau, int32_t variance, dsm_real *h, dsm_real *mean,
                                 dsm_real *var);

/* W_i = 1/max(var_i, floor_i), then divided by the largest W (d values; w may alias var). */
DSM_NODISCARD dsm_status dsm_gmr_weights(const dsm_model *model, const dsm_real *var, dsm_real *w);

#ifdef __cplusplus
}
#endif

#endif /* DSM_GMR_H */
