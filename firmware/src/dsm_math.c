/* dsm_math.c - the out-of-line parts of the runtime's exp and sincos (dsm_math.h, docs/numerics.md §7). */
#include "dsm/dsm_approx.h"
#include "dsm_math.h"

#ifndef DSM_REAL_FLOAT
/* 2^(j/32), j = 0..31, correctly rounded doubles (bit patterns) */
const uint64_t dsm_exp2_table[32] = {
    0x3ff0000000000000u, 0x3ff059b0d3158574u, 0x3ff0b5586cf9890fu, 0x3ff11301d0125b51u, 0x3ff172b83c7d517bu,
    0x3ff1d4873168b9aau, 0x3ff2387a6e756238u, 0x3ff29e9df51fdee1u, 0x3ff306fe0a31b715u, 0x3ff371a7373aa9cbu,
    0x3ff3dea64c123422u, 0x3ff44e086061892du, 0x3ff4bfdad5362a27u, 0x3ff5342b569d4f82u, 0x3ff5ab07dd485429u,
    0x3ff6247eb03a5585u, 0x3ff6a09e667f3bcdu, 0x3ff71f75e8ec5f74u, 0x3ff7a11473eb0187u, 0x3ff82589994cce13u,
    0x3ff8ace5422aa0dbu, 0x3ff93737b0cdc5e5u, 0x3ff9c49182a3f090u, 0x3ffa5503b23e255du, 0x3ffae89f995ad3adu,
    0x3ffb7f76f2fb5e47u, 0x3ffc199bdd85529cu, 0x3ffcb720dcef9069u, 0x3ffd5818dcfba487u, 0x3ffdfc97337b9b5fu,
    0x3ffea4afa2a490dau, 0x3fff50765b6e4540u,
};
#endif

/* The cold path of dsm_sincos_r (|x| beyond the own reduction, inf, NaN): kept out of line so that the tick's
 * FK loop holds no library call. */
DSM_NOINLINE void dsm_sincos_libm(dsm_real x, dsm_real *s, dsm_real *c)
{
    *s = DSM_SIN(x);
    *c = DSM_COS(x);
}

dsm_real dsm_approx_exp(dsm_real x) { return dsm_exp_r(x); }

void dsm_approx_sincos(dsm_real x, dsm_real *s, dsm_real *c)
{
    dsm_real sv, cv;
    dsm_sincos_r(x, &sv, &cv);
    if (s != NULL) {
        *s = sv;
    }
    if (c != NULL) {
        *c = cv;
    }
}

void dsm_approx_exp_n(const dsm_real *x, int32_t n, dsm_real *y)
{
    if (x == NULL || y == NULL) {
        return;
    }
    int32_t i = 0;
#if DSM_VLANES > 1
    for (; i + DSM_VLANES <= n; i += DSM_VLANES) {
        dsm_vec v;
        memcpy(&v, x + i, sizeof v);
        v = dsm_exp_v(v);
        memcpy(y + i, &v, sizeof v);
    }
#endif
    for (; i < n; ++i) {
        y[i] = dsm_exp_r(x[i]);
    }
}

void dsm_approx_sincos_n(const dsm_real *x, int32_t n, dsm_real *s, dsm_real *c)
{
    if (x == NULL || s == NULL || c == NULL) {
        return;
    }
    for (int32_t i = 0; i < n; i += DSM_VLANES) {
        dsm_real xv[DSM_VLANES], sv[DSM_VLANES], cv[DSM_VLANES];
        for (int32_t l = 0; l < DSM_VLANES; ++l) {
            xv[l] = i + l < n ? x[i + l] : DSM_R(0.0);
        }
#if DSM_VLANES > 1
        dsm_sincos_v(xv, sv, cv);
#else
        dsm_sincos_r(xv[0], &sv[0], &cv[0]);
#endif
        for (int32_t l = 0; l < DSM_VLANES && i + l < n; ++l) {
            s[i + l] = sv[l];
            c[i + l] = cv[l];
        }
    }
}

dsm_real dsm_approx_exp_min(void) { return DSM_EXP_MIN; }
dsm_real dsm_approx_sincos_max(void) { return DSM_SINCOS_MAX; }
dsm_real dsm_approx_gmr_margin(void) { return DSM_GMR_LOG_MARGIN; }
