/* dsm_gmr.c - GMR on τ (docs/numerics.md §3), operation order of host_tools/dsmod/gmr.py. */
#include "dsm/dsm_gmr.h"
#include "dsm_math.h"

dsm_status dsm_gmr(const dsm_model *model, dsm_real tau, int32_t variance, dsm_real *h, dsm_real *mean,
                   dsm_real *var)
{
    if (model == NULL || mean == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (variance != DSM_VARIANCE_PAPER && variance != DSM_VARIANCE_MOMENT) {
        return DSM_E_ARG;
    }
    if (!DSM_ISFINITE(tau)) {
        return DSM_E_NONFINITE;
    }
    const int32_t K = model->K, d = model->d;
    dsm_real hk[DSM_MAX_COMPONENTS];
    dsm_real lwmax = 0;
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real dt = tau - model->mu_t[k];
        hk[k] = model->lw0[k] - DSM_R(0.5) * (dt * dt) / model->var_t[k];
        lwmax = (k == 0 || hk[k] > lwmax) ? hk[k] : lwmax;
    }
    dsm_real sum = 0;
    for (int32_t k = 0; k < K; ++k) {
        hk[k] = DSM_EXP(hk[k] - lwmax);
        sum += hk[k];
    }
    for (int32_t k = 0; k < K; ++k) {
        hk[k] = hk[k] / sum;
    }
    for (int32_t i = 0; i < d; ++i) {
        mean[i] = 0;
        if (var != NULL) {
            var[i] = 0;
        }
    }
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real dt = tau - model->mu_t[k];
        for (int32_t i = 0; i < d; ++i) {
            const dsm_real mh = model->mu_out[k][i] + model->slope[k][i] * dt;
            mean[i] += hk[k] * mh;
            if (var != NULL) {
                if (variance == DSM_VARIANCE_PAPER) {
                    var[i] += (hk[k] * hk[k]) * model->sighat[k][i];
                } else {
                    var[i] += hk[k] * (model->sighat[k][i] + mh * mh);
                }
            }
        }
    }
    if (var != NULL && variance == DSM_VARIANCE_MOMENT) {
        for (int32_t i = 0; i < d; ++i) {
            var[i] = var[i] - mean[i] * mean[i];
        }
    }
    if (h != NULL) {
        for (int32_t k = 0; k < K; ++k) {
            h[k] = hk[k];
        }
    }
    return DSM_OK;
}

dsm_status dsm_gmr_weights(const dsm_model *model, const dsm_real *var, dsm_real *w)
{
    if (model == NULL || var == NULL || w == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    const int32_t d = model->d;
    dsm_real wmax = 0;
    for (int32_t i = 0; i < d; ++i) {
        w[i] = DSM_R(1.0) / dsm_max_r(var[i], model->var_floor[i]);
        wmax = (i == 0 || w[i] > wmax) ? w[i] : wmax;
    }
    for (int32_t i = 0; i < d; ++i) {
        w[i] = w[i] / wmax;
    }
    return DSM_OK;
}
