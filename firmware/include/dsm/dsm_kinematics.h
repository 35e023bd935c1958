/* dsm_kinematics.h - forward kinematics and the position Jacobian of the model's joint tree
 * (docs/numerics.md §4), and the joint clamp. */
#ifndef DSM_KINEMATICS_H
#define DSM_KINEMATICS_H

#include "dsm/dsm_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* x (m = 3E values, effectors in file order) and, if J is not NULL, the m×n Jacobian (row-major) at θ (n).
 * x may be NULL too. m = 0 is fine (nothing written). */
DSM_NODISCARD dsm_status dsm_fk_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J);
/* The frames of every joint at θ (n): origins o_i and world axes a_i (n×3 each, row i = joint i) and, if x is
 * not NULL, the effector positions (m values), the numbers of dsm_fk_jacobian (docs/numerics.md §4; the
 * general code path for every model). */
DSM_NODISCARD dsm_status dsm_fk_frames(const dsm_model *model, const dsm_real *theta, dsm_real *origins, dsm_real *axes,
                                       dsm_real *x);
/* x alone (m values) / the m×n Jacobian alone (row-major), as dsm_fk_jacobian; x / J NULL: DSM_E_ARG. */
DSM_NODISCARD dsm_status dsm_fk(const dsm_model *model, const dsm_real *theta, dsm_real *x);
DSM_NODISCARD dsm_status dsm_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *J);

/* out_i = min(max(theta_i, lower_i + margin), upper_i − margin) (out may alias theta). */
DSM_NODISCARD dsm_status dsm_clamp_joints(const dsm_model *model, const dsm_real *theta, dsm_real *out);

#ifdef __cplusplus
}
#endif

#endif /* DSM_KINEMATICS_H */
