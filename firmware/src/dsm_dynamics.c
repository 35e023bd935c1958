/* dsm_dynamics.c - point-attractor update and γ (docs/numerics.md §5). */
#include "dsm/dsm_dynamics.h"

dsm_status dsm_ds_update(int32_t d, dsm_real alpha, dsm_real beta, const dsm_real *goal, const dsm_real *xi,
                         dsm_real *v)
{
    if (d < 0 || d > DSM_MAX_OUT || (d > 0 && (goal == NULL || xi == NULL || v == NULL))) {
        return DSM_E_ARG;
    }
    for (int32_t i = 0; i < d; ++i) {
        v[i] = v[i] + alpha * (-v[i] + beta * (goal[i] - xi[i]));
    }
    return DSM_OK;
}

dsm_real dsm_gamma(dsm_real gamma0, int32_t k, int32_t T)
{
    if (T < 1) {
        return 0;
    }
    const int32_t left = k >= T ? 0 : (k <= 0 ? T : T - k);
    const dsm_real r = (dsm_real)left / (dsm_real)T;
    return gamma0 * (r * r);
}

dsm_real dsm_scale_gain(dsm_real gain, dsm_real t_ref, int32_t T)
{
    if (T < 1) {
        return 0;
    }
    return gain * t_ref / (dsm_real)T;
}
