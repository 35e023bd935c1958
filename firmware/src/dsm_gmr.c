/* dsm_gmr.c - GMR on τ (docs/numerics.md §3), operation order of host_tools/dsmod/gmr.py.
 *
 * Cost O(K·d), fixed: K log-weights, K exps, then one pass over the component tables. The tables are
 * walked component by component, two components per pass over the outputs (the sums over k stay in
 * ascending k, so the rounding is that of the plain loop), with the variance form chosen outside the loop. */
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
    if (K < 1) {
        return DSM_E_NOT_INIT; /* a loaded model has K >= 1 */
    }
    dsm_real hbuf[DSM_MAX_COMPONENTS], dts[DSM_MAX_COMPONENTS];
    dsm_real *hk = h != NULL ? h : hbuf;
    dsm_real lwmax = 0;
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real dt = tau - model->mu_t[k];
        const dsm_real lw = model->lw0[k] - DSM_R(0.5) * (dt * dt) / model->var_t[k];
        dts[k] = dt;
        hk[k] = lw;
        lwmax = (k == 0 || lw > lwmax) ? lw : lwmax;
    }
    dsm_real sum = 0;
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real ek = DSM_EXP(hk[k] - lwmax);
        hk[k] = ek;
        sum += ek;
    }
    for (int32_t k = 0; k < K; ++k) {
        hk[k] = hk[k] / sum;
    }
    /* mean = Σ_k h_k·mh_k, var = Σ_k h_k²·sighat_k (paper) or Σ_k h_k·(sighat_k + mh_k²) (moment), the sums
     * over k in ascending order from 0, four components per pass over the outputs (one load and store of
     * each sum per four terms); var == NULL computes the variance into a scratch buffer */
    dsm_real vbuf[DSM_MAX_OUT];
    dsm_real *vs = var != NULL ? var : vbuf;
    const int moment = variance == DSM_VARIANCE_MOMENT;
    for (int32_t i = 0; i < d; ++i) {
        mean[i] = 0;
        vs[i] = 0;
    }
    int32_t k = 0;
    for (; k + 4 <= K; k += 4) {
        const dsm_real h0 = hk[k], h1 = hk[k + 1], h2 = hk[k + 2], h3 = hk[k + 3];
        const dsm_real t0 = dts[k], t1 = dts[k + 1], t2 = dts[k + 2], t3 = dts[k + 3];
        const dsm_real *mu = model->mu_out[k], *sl = model->slope[k], *sg = model->sighat[k];
        enum { S = DSM_MAX_OUT };
        if (!moment) {
            const dsm_real q0 = h0 * h0, q1 = h1 * h1, q2 = h2 * h2, q3 = h3 * h3;
            for (int32_t i = 0; i < d; ++i) {
                mean[i] = (((mean[i] + h0 * (mu[i] + sl[i] * t0)) + h1 * (mu[S + i] + sl[S + i] * t1)) +
                           h2 * (mu[2 * S + i] + sl[2 * S + i] * t2)) +
                          h3 * (mu[3 * S + i] + sl[3 * S + i] * t3);
                vs[i] = (((vs[i] + q0 * sg[i]) + q1 * sg[S + i]) + q2 * sg[2 * S + i]) + q3 * sg[3 * S + i];
            }
        } else {
            for (int32_t i = 0; i < d; ++i) {
                const dsm_real m0 = mu[i] + sl[i] * t0, m1 = mu[S + i] + sl[S + i] * t1;
                const dsm_real m2 = mu[2 * S + i] + sl[2 * S + i] * t2, m3 = mu[3 * S + i] + sl[3 * S + i] * t3;
                mean[i] = (((mean[i] + h0 * m0) + h1 * m1) + h2 * m2) + h3 * m3;
                vs[i] = (((vs[i] + h0 * (sg[i] + m0 * m0)) + h1 * (sg[S + i] + m1 * m1)) +
                         h2 * (sg[2 * S + i] + m2 * m2)) +
                        h3 * (sg[3 * S + i] + m3 * m3);
            }
        }
    }
    for (; k < K; ++k) {
        const dsm_real h0 = hk[k], t0 = dts[k], q0 = h0 * h0;
        const dsm_real *mu = model->mu_out[k], *sl = model->slope[k], *sg = model->sighat[k];
        for (int32_t i = 0; i < d; ++i) {
            const dsm_real m0 = mu[i] + sl[i] * t0;
            mean[i] = mean[i] + h0 * m0;
            vs[i] = vs[i] + (moment ? h0 * (sg[i] + m0 * m0) : q0 * sg[i]);
        }
    }
    if (var != NULL && moment) {
        for (int32_t i = 0; i < d; ++i) {
            var[i] = var[i] - mean[i] * mean[i];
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
        const dsm_real wi = DSM_R(1.0) / dsm_max_r(var[i], model->var_floor[i]);
        w[i] = wi;
        wmax = (i == 0 || wi > wmax) ? wi : wmax;
    }
    for (int32_t i = 0; i < d; ++i) {
        w[i] = w[i] / wmax;
    }
    return DSM_OK;
}
