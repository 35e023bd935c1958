/* dsm_gmr.c - GMR on τ (docs/numerics.md §3), operation order of host_tools/dsmod/core/gmr.py.
 *
 * Cost O(K·d), fixed for given K, d and τ: K log-weights; the components whose log-weight is more than
 * DSM_GMR_LOG_MARGIN below the largest are skipped (weight 0; their exp is below one ulp of the normaliser,
 * numerics.md §3), the others get the runtime's own exp (dsm_math.h) and enter the sums over k in ascending
 * order. For d = DSM_FAST_OUT (the shipped shape) and the paper variance the sums are compiled for that d,
 * with the 2·d running sums held in registers across the components; other d and the moment variance take
 * the general loop, four components per pass over the outputs. Both give the same numbers. */
#include "dsm/dsm_gmr.h"
#include "dsm_fixed.h"
#include "dsm_math.h"

/* mean = Σ_k h_k·mh_k and the paper variance Σ_k h_k²·sighat_k over the active components act[0..na),
 * ascending, for d = DSM_FAST_OUT: every output's running sums in registers across the components; with
 * SSE2, GMR_LANES outputs per instruction (the same operations element by element, so the same numbers). */
#if DSM_FAST_OUT > 0 && DSM_FAST_OUT <= DSM_MAX_OUT
#if DSM_VLANES > 1 && (DSM_FAST_OUT % DSM_VLANES) == 0
#define GMR_LANES DSM_VLANES
typedef dsm_vec gmr_vec;
#else
#define GMR_LANES 1
typedef dsm_real gmr_vec;
#endif
DSM_INLINE void sums_fixed(const dsm_model *md, const uint8_t *act, int32_t na, const dsm_real *hk, const dsm_real *dts,
                           dsm_real *mean, dsm_real *vs)
{
    enum { NV = DSM_FAST_OUT / GMR_LANES };
    gmr_vec am[NV], av[NV];
    DSM_UNROLL
    for (int32_t v = 0; v < NV; ++v) {
        am[v] = (gmr_vec){0};
        av[v] = (gmr_vec){0};
    }
    for (int32_t a = 0; a < na; ++a) {
        const int32_t k = act[a];
        const dsm_real h = hk[k], t = dts[k], q = h * h;
        const dsm_real *mu = md->mu_out[k], *sl = md->slope[k], *sg = md->sighat[k];
        DSM_UNROLL
        for (int32_t v = 0; v < NV; ++v) {
            gmr_vec mv, sv, gv;
            memcpy(&mv, mu + v * GMR_LANES, sizeof mv);
            memcpy(&sv, sl + v * GMR_LANES, sizeof sv);
            memcpy(&gv, sg + v * GMR_LANES, sizeof gv);
            const gmr_vec m = mv + sv * t;
            am[v] = am[v] + h * m;
            av[v] = av[v] + q * gv;
        }
    }
    DSM_UNROLL
    for (int32_t v = 0; v < NV; ++v) {
        memcpy(mean + v * GMR_LANES, &am[v], sizeof am[v]);
        memcpy(vs + v * GMR_LANES, &av[v], sizeof av[v]);
    }
}
#endif

/* the same sums for any d: four components per pass over the outputs (one load and store of each sum per
 * four terms) */
static void sums_general(const dsm_model *md, int32_t d, int moment, const uint8_t *act, int32_t na, const dsm_real *hk,
                         const dsm_real *dts, dsm_real *mean, dsm_real *vs)
{
    for (int32_t i = 0; i < d; ++i) {
        mean[i] = 0;
        vs[i] = 0;
    }
    int32_t a = 0;
    for (; a + 4 <= na; a += 4) {
        const int32_t k0 = act[a], k1 = act[a + 1], k2 = act[a + 2], k3 = act[a + 3];
        const dsm_real h0 = hk[k0], h1 = hk[k1], h2 = hk[k2], h3 = hk[k3];
        const dsm_real t0 = dts[k0], t1 = dts[k1], t2 = dts[k2], t3 = dts[k3];
        const dsm_real *mu0 = md->mu_out[k0], *mu1 = md->mu_out[k1], *mu2 = md->mu_out[k2], *mu3 = md->mu_out[k3];
        const dsm_real *sl0 = md->slope[k0], *sl1 = md->slope[k1], *sl2 = md->slope[k2], *sl3 = md->slope[k3];
        const dsm_real *sg0 = md->sighat[k0], *sg1 = md->sighat[k1], *sg2 = md->sighat[k2], *sg3 = md->sighat[k3];
        if (!moment) {
            const dsm_real q0 = h0 * h0, q1 = h1 * h1, q2 = h2 * h2, q3 = h3 * h3;
            for (int32_t i = 0; i < d; ++i) {
                mean[i] = (((mean[i] + h0 * (mu0[i] + sl0[i] * t0)) + h1 * (mu1[i] + sl1[i] * t1)) +
                           h2 * (mu2[i] + sl2[i] * t2)) +
                          h3 * (mu3[i] + sl3[i] * t3);
                vs[i] = (((vs[i] + q0 * sg0[i]) + q1 * sg1[i]) + q2 * sg2[i]) + q3 * sg3[i];
            }
        } else {
            for (int32_t i = 0; i < d; ++i) {
                const dsm_real m0 = mu0[i] + sl0[i] * t0, m1 = mu1[i] + sl1[i] * t1;
                const dsm_real m2 = mu2[i] + sl2[i] * t2, m3 = mu3[i] + sl3[i] * t3;
                mean[i] = (((mean[i] + h0 * m0) + h1 * m1) + h2 * m2) + h3 * m3;
                vs[i] = (((vs[i] + h0 * (sg0[i] + m0 * m0)) + h1 * (sg1[i] + m1 * m1)) + h2 * (sg2[i] + m2 * m2)) +
                        h3 * (sg3[i] + m3 * m3);
            }
        }
    }
    for (; a < na; ++a) {
        const int32_t k = act[a];
        const dsm_real h0 = hk[k], t0 = dts[k], q0 = h0 * h0;
        const dsm_real *mu = md->mu_out[k], *sl = md->slope[k], *sg = md->sighat[k];
        for (int32_t i = 0; i < d; ++i) {
            const dsm_real m0 = mu[i] + sl[i] * t0;
            mean[i] = mean[i] + h0 * m0;
            vs[i] = vs[i] + (moment ? h0 * (sg[i] + m0 * m0) : q0 * sg[i]);
        }
    }
}

dsm_status dsm_gmr(const dsm_model *model, dsm_real tau, int32_t variance, dsm_real *h, dsm_real *mean, dsm_real *var)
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
    if (K < 1 || K > DSM_MAX_COMPONENTS) {
        return DSM_E_NOT_INIT; /* a loaded model has 1 <= K <= DSM_MAX_COMPONENTS */
    }
    dsm_real hbuf[DSM_MAX_COMPONENTS], dts[DSM_MAX_COMPONENTS];
    uint8_t act[DSM_MAX_COMPONENTS];
    dsm_real *hk = h != NULL ? h : hbuf;
    dsm_real lwmax = 0;
    int32_t k0 = 0;
#if DSM_VLANES > 1
    /* the log-weights DSM_VLANES components at a time (the same operations as the loop below) */
    if (K >= DSM_VLANES) {
        dsm_vec vmax;
        for (; k0 + DSM_VLANES <= K; k0 += DSM_VLANES) {
            dsm_vec mu, vt, l0;
            memcpy(&mu, model->mu_t + k0, sizeof mu);
            memcpy(&vt, model->var_t + k0, sizeof vt);
            memcpy(&l0, model->lw0 + k0, sizeof l0);
            const dsm_vec dt = tau - mu;
            const dsm_vec lw = l0 - DSM_R(0.5) * (dt * dt) / vt;
            memcpy(dts + k0, &dt, sizeof dt);
            memcpy(hk + k0, &lw, sizeof lw);
            if (k0 == 0) {
                vmax = lw;
            } else {
                dsm_bvec gt, a, b;
                const __typeof__(lw > vmax) m = lw > vmax;
                memcpy(&gt, &m, sizeof gt);
                memcpy(&a, &lw, sizeof a);
                memcpy(&b, &vmax, sizeof b);
                const dsm_bvec sel = (a & gt) | (b & ~gt);
                memcpy(&vmax, &sel, sizeof vmax);
            }
        }
        lwmax = vmax[0];
        for (int l = 1; l < DSM_VLANES; ++l) {
            lwmax = vmax[l] > lwmax ? vmax[l] : lwmax;
        }
    }
#endif
    for (int32_t k = k0; k < K; ++k) {
        const dsm_real dt = tau - model->mu_t[k];
        const dsm_real lw = model->lw0[k] - DSM_R(0.5) * (dt * dt) / model->var_t[k];
        dts[k] = dt;
        hk[k] = lw;
        lwmax = (k == 0 || lw > lwmax) ? lw : lwmax;
    }
    /* weights exp(lw − max) of the components within the margin (ascending k), 0 for the others; the
     * argument lies in [−margin, 0] (NaN only if every lw is −inf, which then reaches the outputs) */
    const dsm_real lwlo = lwmax - DSM_GMR_LOG_MARGIN;
    int32_t na = 0;
    dsm_real sum = 0;
#if DSM_VLANES > 1
    /* the active list first, then their exps DSM_VLANES at a time, then the sum in ascending k */
    for (int32_t k = 0; k < K; ++k) {
        if (!(hk[k] < lwlo)) {
            act[na++] = (uint8_t)k;
        } else {
            hk[k] = 0;
        }
    }
    int32_t a0 = 0;
    for (; a0 + DSM_VLANES <= na; a0 += DSM_VLANES) {
        dsm_vec x;
        for (int l = 0; l < DSM_VLANES; ++l) {
            x[l] = hk[act[a0 + l]] - lwmax;
        }
        const dsm_vec e = dsm_exp_v(x);
        for (int l = 0; l < DSM_VLANES; ++l) {
            hk[act[a0 + l]] = e[l];
        }
    }
    for (int32_t a = a0; a < na; ++a) {
        hk[act[a]] = dsm_exp_r(hk[act[a]] - lwmax);
    }
    for (int32_t a = 0; a < na; ++a) {
        sum += hk[act[a]];
    }
#else
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real lw = hk[k];
        dsm_real ek = 0;
        if (!(lw < lwlo)) {
            ek = dsm_exp_r(lw - lwmax);
            sum += ek;
            act[na++] = (uint8_t)k;
        }
        hk[k] = ek;
    }
#endif
    for (int32_t a = 0; a < na; ++a) {
        hk[act[a]] = hk[act[a]] / sum;
    }
    dsm_real vbuf[DSM_MAX_OUT];
    dsm_real *vs = var != NULL ? var : vbuf;
    const int moment = variance == DSM_VARIANCE_MOMENT;
#if DSM_FAST_OUT > 0 && DSM_FAST_OUT <= DSM_MAX_OUT
    if (d == DSM_FAST_OUT && !moment) {
        sums_fixed(model, act, na, hk, dts, mean, vs);
    } else
#endif
    {
        sums_general(model, d, moment, act, na, hk, dts, mean, vs);
    }
    if (var != NULL && moment) {
        for (int32_t i = 0; i < d; ++i) {
            var[i] = var[i] - mean[i] * mean[i];
        }
    }
    return DSM_OK;
}

/* W_i = 1/max(var_i, floor_i), then W / max W; a copy of the loops for d = DSM_FAST_OUT (unrolled) */
DSM_INLINE void weights_d(const dsm_real *floor, int32_t d, const dsm_real *var, dsm_real *w)
{
    dsm_real wmax = 0;
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real wi = DSM_R(1.0) / dsm_max_r(var[i], floor[i]);
        w[i] = wi;
        wmax = (i == 0 || wi > wmax) ? wi : wmax;
    }
    for (int32_t i = 0; i < d; ++i) {
        w[i] = w[i] / wmax;
    }
}

#if DSM_FAST_OUT > 0 && DSM_FAST_OUT <= DSM_MAX_OUT
/* out of line: one copy, called by dsm_gmr_weights and by the controller's tick of the shipped shape */
DSM_NOINLINE void dsm_gmr_weights_fixed(const dsm_real *floor, const dsm_real *var, dsm_real *w)
{
    dsm_real wt[DSM_FAST_OUT];
    dsm_real wmax = 0;
    DSM_UNROLL
    for (int32_t i = 0; i < DSM_FAST_OUT; ++i) {
        const dsm_real wi = DSM_R(1.0) / dsm_max_r(var[i], floor[i]);
        wt[i] = wi;
        wmax = (i == 0 || wi > wmax) ? wi : wmax;
    }
    DSM_UNROLL
    for (int32_t i = 0; i < DSM_FAST_OUT; ++i) {
        w[i] = wt[i] / wmax;
    }
}
#endif

dsm_status dsm_gmr_weights(const dsm_model *model, const dsm_real *var, dsm_real *w)
{
    if (model == NULL || var == NULL || w == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
#if DSM_FAST_OUT > 0 && DSM_FAST_OUT <= DSM_MAX_OUT
    if (model->d == DSM_FAST_OUT) {
        dsm_gmr_weights_fixed(model->var_floor, var, w);
        return DSM_OK;
    }
#endif
    weights_d(model->var_floor, model->d, var, w);
    return DSM_OK;
}
