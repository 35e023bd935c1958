/* dsm_linalg.c - Cholesky (Cholesky-Banachiewicz, row by row) and Eq. 21. Fixed cost for given sizes. */
#include "dsm/dsm_linalg.h"
#include "dsm_math.h"

dsm_status dsm_chol_factor(dsm_real *a, int32_t n)
{
    if (a == NULL || n < 1 || n > DSM_MAX_JOINTS) {
        return DSM_E_ARG;
    }
    for (int32_t j = 0; j < n; ++j) {
        dsm_real s = a[j * n + j];
        for (int32_t k = 0; k < j; ++k) {
            s -= a[j * n + k] * a[j * n + k];
        }
        if (!(s > 0) || !DSM_ISFINITE(s)) {
            return DSM_E_NOT_SPD;
        }
        const dsm_real ljj = DSM_SQRT(s);
        a[j * n + j] = ljj;
        for (int32_t i = j + 1; i < n; ++i) {
            dsm_real t = a[i * n + j];
            for (int32_t k = 0; k < j; ++k) {
                t -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = t / ljj;
            a[j * n + i] = 0;
        }
    }
    return DSM_OK;
}

dsm_status dsm_chol_solve(const dsm_real *l, int32_t n, const dsm_real *b, dsm_real *x)
{
    if (l == NULL || b == NULL || x == NULL || n < 1 || n > DSM_MAX_JOINTS) {
        return DSM_E_ARG;
    }
    dsm_real y[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) { /* L y = b */
        dsm_real s = b[i];
        for (int32_t k = 0; k < i; ++k) {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    for (int32_t i = n - 1; i >= 0; --i) { /* Lᵀ x = y */
        dsm_real s = y[i];
        for (int32_t k = i + 1; k < n; ++k) {
            s -= l[k * n + i] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    for (int32_t i = 0; i < n; ++i) {
        x[i] = y[i];
    }
    return DSM_OK;
}

dsm_status dsm_eq21_solve(int32_t m, int32_t n, const dsm_real *J, const dsm_real *w_x,
                          const dsm_real *w_theta, const dsm_real *xd_x, const dsm_real *xd_theta,
                          dsm_real *dtheta)
{
    if (m < 0 || m > DSM_MAX_TASK || n < 1 || n > DSM_MAX_JOINTS || xd_theta == NULL || dtheta == NULL ||
        (m > 0 && (J == NULL || w_x == NULL || w_theta == NULL || xd_x == NULL))) {
        return DSM_E_ARG;
    }
    if (m == 0) {
        for (int32_t i = 0; i < n; ++i) {
            dtheta[i] = xd_theta[i];
        }
        return DSM_OK;
    }
    dsm_real a[DSM_MAX_JOINTS * DSM_MAX_JOINTS];
    dsm_real b[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) {
        for (int32_t j = 0; j <= i; ++j) {
            dsm_real s = 0;
            for (int32_t r = 0; r < m; ++r) {
                s += J[r * n + i] * (w_x[r] * J[r * n + j]);
            }
            a[i * n + j] = (i == j ? w_theta[i] : DSM_R(0.0)) + s;
            a[j * n + i] = a[i * n + j];
        }
        dsm_real t = 0;
        for (int32_t r = 0; r < m; ++r) {
            t += J[r * n + i] * (w_x[r] * xd_x[r]);
        }
        b[i] = w_theta[i] * xd_theta[i] + t;
    }
    const dsm_status st = dsm_chol_factor(a, n);
    if (st != DSM_OK) {
        return st;
    }
    return dsm_chol_solve(a, n, b, dtheta);
}
