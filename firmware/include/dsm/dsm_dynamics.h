/* dsm_dynamics.h - the point-attractor dynamics and the modulation gain (docs/numerics.md §5). */
#ifndef DSM_DYNAMICS_H
#define DSM_DYNAMICS_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* v_i ← v_i + α·(−v_i + β·(goal_i − xi_i)), i < d (Eq. 9/12/14/16). */
DSM_NODISCARD dsm_status dsm_ds_update(int32_t d, dsm_real alpha, dsm_real beta, const dsm_real *goal,
                                       const dsm_real *xi, dsm_real *v);

/* γ_k = γ0 · (max(T − k, 0) / T)²; T >= 1 (else 0 is returned). */
dsm_real dsm_gamma(dsm_real gamma0, int32_t k, int32_t T);

/* The per-tick gain of a movement of T ticks: gain · t_ref / T (T >= 1, else 0). */
dsm_real dsm_scale_gain(dsm_real gain, dsm_real t_ref, int32_t T);

#ifdef __cplusplus
}
#endif

#endif /* DSM_DYNAMICS_H */
