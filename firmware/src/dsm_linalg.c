/* dsm_linalg.c - Cholesky (Cholesky-Banachiewicz, row by row) and Eq. 21. Fixed cost for given sizes.
 *
 * The tick uses the packed forms: the lower triangle row by row, L[i][j] at i(i+1)/2 + j (j <= i), factored
 * in place, and the triangular solves done in place in the right-hand side. The dense-matrix functions keep
 * their interface and the same operation order, so both give the same numbers. */
#include "dsm/dsm_linalg.h"
#include "dsm_fixed.h"
#include "dsm_math.h"

#define PACKED(i) (((i) * ((i) + 1)) / 2)

dsm_status dsm_chol_factor_packed(dsm_real *ap, int32_t n)
{
    if (ap == NULL || n < 1 || n > DSM_MAX_JOINTS) {
        return DSM_E_ARG;
    }
    dsm_real *lj = ap; /* row j */
    for (int32_t j = 0; j < n; lj += ++j) {
        dsm_real s = lj[j];
        for (int32_t k = 0; k < j; ++k) {
            s -= lj[k] * lj[k];
        }
        if (!(s > 0) || !DSM_ISFINITE(s)) {
            return DSM_E_NOT_SPD;
        }
        const dsm_real ljj = dsm_sqrt_pos(s);
        lj[j] = ljj;
        dsm_real *li = lj + j + 1; /* row j + 1 */
        for (int32_t i = j + 1; i < n; li += ++i) {
            dsm_real t = li[j];
            for (int32_t k = 0; k < j; ++k) {
                t -= li[k] * lj[k];
            }
            li[j] = t / ljj;
        }
    }
    return DSM_OK;
}

dsm_status dsm_chol_solve_packed(const dsm_real *lp, int32_t n, dsm_real *x)
{
    if (lp == NULL || x == NULL || n < 1 || n > DSM_MAX_JOINTS) {
        return DSM_E_ARG;
    }
    const dsm_real *li = lp;
    for (int32_t i = 0; i < n; li += ++i) { /* L y = b */
        dsm_real s = x[i];
        for (int32_t k = 0; k < i; ++k) {
            s -= li[k] * x[k];
        }
        x[i] = s / li[i];
    }
    for (int32_t i = n - 1; i >= 0; --i) { /* Lᵀ x = y */
        dsm_real s = x[i];
        const dsm_real *lk = lp + PACKED(i + 1); /* row i + 1 */
        for (int32_t k = i + 1; k < n; lk += ++k) {
            s -= lk[i] * x[k];
        }
        x[i] = s / lp[PACKED(i) + i];
    }
    return DSM_OK;
}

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
        const dsm_real ljj = dsm_sqrt_pos(s);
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
    for (int32_t i = 0; i < n; ++i) { /* L y = b, y in x (b[i] is read before x[i] is written) */
        dsm_real s = b[i];
        for (int32_t k = 0; k < i; ++k) {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for (int32_t i = n - 1; i >= 0; --i) { /* Lᵀ x = y */
        dsm_real s = x[i];
        for (int32_t k = i + 1; k < n; ++k) {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    return DSM_OK;
}

/* y_i = Σ_r J[r][i]·(w_x[r]·v[r·vs]) for i = i0..n−1, r = 0..m−1 in ascending order, rows taken three at a
 * time (one effector); y_i at y[0], then stride i + 1 (down a column of the packed lower triangle) if packed,
 * else 1. */
DSM_INLINE void jt_mul(const dsm_real *J, int32_t m, int32_t n, const dsm_real *w_x, const dsm_real *v, int32_t vs,
                       int32_t i0, dsm_real *y, int packed)
{
    int32_t r = 0;
    for (; r + 3 <= m; r += 3) {
        const dsm_real *c0 = J + r * n, *c1 = c0 + n, *c2 = c1 + n;
        const dsm_real w0 = w_x[r] * v[r * vs], w1 = w_x[r + 1] * v[(r + 1) * vs], w2 = w_x[r + 2] * v[(r + 2) * vs];
        dsm_real *yi = y;
        if (r == 0) {
            for (int32_t i = i0; i < n; ++i) {
                *yi = (c0[i] * w0 + c1[i] * w1) + c2[i] * w2;
                yi += packed ? i + 1 : 1;
            }
        } else {
            for (int32_t i = i0; i < n; ++i) {
                *yi = ((*yi + c0[i] * w0) + c1[i] * w1) + c2[i] * w2;
                yi += packed ? i + 1 : 1;
            }
        }
    }
    for (; r < m; ++r) {
        const dsm_real *c0 = J + r * n;
        const dsm_real w0 = w_x[r] * v[r * vs];
        dsm_real *yi = y;
        for (int32_t i = i0; i < n; ++i) {
            *yi = r == 0 ? c0[i] * w0 : *yi + c0[i] * w0;
            yi += packed ? i + 1 : 1;
        }
    }
}

#if DSM_FAST_SHAPE
/* Eq. 21 for m = DSM_FAST_TASK, n = DSM_FAST_JOINTS: the operations of the general path below (jt_mul, the
 * packed factor and solves) in the same order, every loop unrolled, the matrix in registers. Out of line:
 * one copy, called by dsm_eq21_solve and by the controller's tick of that shape. */
DSM_NOINLINE dsm_status dsm_eq21_fixed(const dsm_real *J, const dsm_real *w_x, const dsm_real *w_theta,
                                       const dsm_real *xd_x, const dsm_real *xd_theta, dsm_real *dtheta)
{
    enum { M = DSM_FAST_TASK, N = DSM_FAST_JOINTS, M3 = DSM_FAST_TASK / 3 * 3 };
    dsm_real a[N][N], l[N][N], x[N], wv[M];
    /* A = W_θ + Jᵀ W_x J (lower triangle, column by column; rows three at a time, then one at a time) */
    DSM_UNROLL
    for (int32_t j = 0; j < N; ++j) {
        DSM_UNROLL
        for (int32_t r = 0; r < M; ++r) {
            wv[r] = w_x[r] * J[r * N + j];
        }
        DSM_UNROLL
        for (int32_t i = j; i < N; ++i) {
            dsm_real y = 0;
            DSM_UNROLL
            for (int32_t r = 0; r < M3; r += 3) {
                const dsm_real t =
                    (J[r * N + i] * wv[r] + J[(r + 1) * N + i] * wv[r + 1]) + J[(r + 2) * N + i] * wv[r + 2];
                y = r == 0 ? t
                           : ((y + J[r * N + i] * wv[r]) + J[(r + 1) * N + i] * wv[r + 1]) +
                                 J[(r + 2) * N + i] * wv[r + 2];
            }
            DSM_UNROLL
            for (int32_t r = M3; r < M; ++r) {
                y = r == 0 ? J[r * N + i] * wv[r] : y + J[r * N + i] * wv[r];
            }
            a[i][j] = i == j ? w_theta[j] + y : y;
        }
    }
    /* L Lᵀ = A */
    DSM_UNROLL
    for (int32_t j = 0; j < N; ++j) {
        dsm_real s = a[j][j];
        DSM_UNROLL
        for (int32_t k = 0; k < j; ++k) {
            s -= l[j][k] * l[j][k];
        }
        if (!(s > 0) || !DSM_ISFINITE(s)) {
            return DSM_E_NOT_SPD;
        }
        const dsm_real ljj = dsm_sqrt_pos(s);
        l[j][j] = ljj;
        DSM_UNROLL
        for (int32_t i = j + 1; i < N; ++i) {
            dsm_real t = a[i][j];
            DSM_UNROLL
            for (int32_t k = 0; k < j; ++k) {
                t -= l[i][k] * l[j][k];
            }
            l[i][j] = t / ljj;
        }
    }
    /* b = W_θ θ̇_d + Jᵀ W_x ẋ_d */
    DSM_UNROLL
    for (int32_t r = 0; r < M; ++r) {
        wv[r] = w_x[r] * xd_x[r];
    }
    DSM_UNROLL
    for (int32_t i = 0; i < N; ++i) {
        dsm_real y = 0;
        DSM_UNROLL
        for (int32_t r = 0; r < M3; r += 3) {
            const dsm_real t = (J[r * N + i] * wv[r] + J[(r + 1) * N + i] * wv[r + 1]) + J[(r + 2) * N + i] * wv[r + 2];
            y = r == 0 ? t
                       : ((y + J[r * N + i] * wv[r]) + J[(r + 1) * N + i] * wv[r + 1]) + J[(r + 2) * N + i] * wv[r + 2];
        }
        DSM_UNROLL
        for (int32_t r = M3; r < M; ++r) {
            y = r == 0 ? J[r * N + i] * wv[r] : y + J[r * N + i] * wv[r];
        }
        x[i] = w_theta[i] * xd_theta[i] + y;
    }
    /* L y = b, Lᵀ x = y */
    DSM_UNROLL
    for (int32_t i = 0; i < N; ++i) {
        dsm_real s = x[i];
        DSM_UNROLL
        for (int32_t k = 0; k < i; ++k) {
            s -= l[i][k] * x[k];
        }
        x[i] = s / l[i][i];
    }
    DSM_UNROLL
    for (int32_t i = N - 1; i >= 0; --i) {
        dsm_real s = x[i];
        DSM_UNROLL
        for (int32_t k = i + 1; k < N; ++k) {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    DSM_UNROLL
    for (int32_t i = 0; i < N; ++i) {
        dtheta[i] = x[i];
    }
    return DSM_OK;
}
#endif

dsm_status dsm_eq21_solve(int32_t m, int32_t n, const dsm_real *J, const dsm_real *w_x, const dsm_real *w_theta,
                          const dsm_real *xd_x, const dsm_real *xd_theta, dsm_real *dtheta)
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
#if DSM_FAST_SHAPE
    if (m == DSM_FAST_TASK && n == DSM_FAST_JOINTS) {
        return dsm_eq21_fixed(J, w_x, w_theta, xd_x, xd_theta, dtheta);
    }
#endif
    /* A = W_θ + Jᵀ W_x J, lower triangle packed, column by column: A_ij = [i = j]·w_θi + Σ_r J_ri·(w_r·J_rj),
     * the sum over r in ascending order, three rows (one effector) at a time */
    dsm_real ap[PACKED(DSM_MAX_JOINTS)];
    dsm_real *ajj = ap; /* A[j][j], then down column j */
    for (int32_t j = 0; j < n; ajj += j + 2, ++j) {
        jt_mul(J, m, n, w_x, J + j, n, j, ajj, 1);
        *ajj = w_theta[j] + *ajj;
    }
    const dsm_status st = dsm_chol_factor_packed(ap, n);
    if (st != DSM_OK) {
        return st;
    }
    /* b = W_θ θ̇_d + Jᵀ W_x ẋ_d, solved in place in dtheta */
    jt_mul(J, m, n, w_x, xd_x, 1, 0, dtheta, 0);
    for (int32_t i = 0; i < n; ++i) {
        dtheta[i] = w_theta[i] * xd_theta[i] + dtheta[i];
    }
    return dsm_chol_solve_packed(ap, n, dtheta);
}
