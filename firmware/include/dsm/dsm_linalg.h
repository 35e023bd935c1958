/* dsm_linalg.h - small dense linear algebra: Cholesky factor/solve and the weighted least squares of Eq. 21.
 * Matrices are row-major and contiguous: a[i * n + j]. */
#ifndef DSM_LINALG_H
#define DSM_LINALG_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* In-place Cholesky A = L Lᵀ of a symmetric n×n matrix (only the lower triangle is read); on success the
 * lower triangle holds L, the strict upper triangle is set to 0. A pivot that is not > 0 (or not finite)
 * gives DSM_E_NOT_SPD. n in 1..DSM_MAX_JOINTS else DSM_E_ARG. Cost O(n³), data-independent. */
DSM_NODISCARD dsm_status dsm_chol_factor(dsm_real *a, int32_t n);

/* Solve L Lᵀ x = b with the factor from dsm_chol_factor (x may alias b). */
DSM_NODISCARD dsm_status dsm_chol_solve(const dsm_real *l, int32_t n, const dsm_real *b, dsm_real *x);

/* Packed forms (the tick's): the lower triangle stored row by row, L[i][j] at i(i+1)/2 + j (j <= i),
 * n(n+1)/2 values. Same operations and order as the dense functions above. dsm_chol_factor_packed factors in
 * place (DSM_E_NOT_SPD / DSM_E_ARG as dsm_chol_factor); dsm_chol_solve_packed overwrites x (= b on entry)
 * with the solution of L Lᵀ x = b. */
DSM_NODISCARD dsm_status dsm_chol_factor_packed(dsm_real *ap, int32_t n);
DSM_NODISCARD dsm_status dsm_chol_solve_packed(const dsm_real *lp, int32_t n, dsm_real *x);

/* Eq. 21: θ̇ = (W_θ + Jᵀ W_x J)⁻¹ (W_θ θ̇_d + Jᵀ W_x ẋ_d), J m×n (row-major), w_x (m), w_theta (n) the
 * diagonal weights. m = 0: θ̇ = θ̇_d. m in 0..DSM_MAX_TASK, n in 1..DSM_MAX_JOINTS. DSM_E_NOT_SPD if the
 * normal matrix is not positive definite (dtheta is then untouched). */
DSM_NODISCARD dsm_status dsm_eq21_solve(int32_t m, int32_t n, const dsm_real *J, const dsm_real *w_x,
                                        const dsm_real *w_theta, const dsm_real *xd_x, const dsm_real *xd_theta,
                                        dsm_real *dtheta);

#ifdef __cplusplus
}
#endif

#endif /* DSM_LINALG_H */
