/* dsm_field.h - the learnt time-invariant velocity field of the autonomous modulation (docs/numerics.md §9):
 * f_b(ξ) = Σ_k h_k(z) A_{b,k} (ξ_b − g_b) per block b (task x when m > 0, joints θ), gated by a Gaussian
 * mixture over z (the task block relative to the goal when m > 0, else the joint block), and the Lyapunov
 * guard that holds the joint step to V_θ's decrease. Caller-owned, fixed-size tables (an image that never
 * runs the mode has none); no heap. */
#ifndef DSM_FIELD_H
#define DSM_FIELD_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Largest gating dimension p (m when m > 0, else n) and the length of a packed lower triangle. */
#if DSM_MAX_TASK > DSM_MAX_JOINTS /* chosen by the preprocessor: the array lengths stay plain constants */
#define DSM_FIELD_MAX_GATE DSM_MAX_TASK
#else
#define DSM_FIELD_MAX_GATE DSM_MAX_JOINTS
#endif
#define DSM_FIELD_TRI(p) ((p) * ((p) + 1) / 2)

struct dsm_controller;

/* A field. Packed lower triangles are row-major: entry (i, j), j <= i, at i(i+1)/2 + j. Matrices A are
 * row-major d_b x d_b. Only the first K / p / m / n / d entries are meaningful. */
typedef struct dsm_field {
    uint32_t loaded; /* DSM_FIELD_LOADED when the tables are set */
    int32_t K, m, n, p;
    dsm_real gate_mean[DSM_MAX_COMPONENTS][DSM_FIELD_MAX_GATE];
    dsm_real gate_linv[DSM_MAX_COMPONENTS][DSM_FIELD_TRI(DSM_FIELD_MAX_GATE)]; /* Σ_k⁻¹ = Lᵀ L, L lower */
    dsm_real gate_lw0[DSM_MAX_COMPONENTS];                                   /* log π_k − ½ log det 2πΣ_k */
    dsm_real a_x[DSM_MAX_COMPONENTS][DSM_MAX_TASK * DSM_MAX_TASK];
    dsm_real a_theta[DSM_MAX_COMPONENTS][DSM_MAX_JOINTS * DSM_MAX_JOINTS];
    dsm_real l_theta[DSM_FIELD_TRI(DSM_MAX_JOINTS)]; /* P_θ = L Lᵀ, L lower with a positive diagonal */
    dsm_real sighat[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
    /* steps 1-6a of the autonomous tick on the controller this field is bound to (dsm_controller_set_field),
     * set by dsm_field_load (NULL while not loaded): the modulation table reaches the field's code only through
     * it, so an image that never loads a field links none of dsm_field.c */
    dsm_status (*tick)(struct dsm_controller *c, const dsm_real *theta);
} dsm_field;

#define DSM_FIELD_LOADED 0x46494C44u /* "FILD" */
/* The blob's modulation code of the autonomous mode (flag bit 0 = its lowest bit, bits 4-7 the others) and the
 * first blob version with a field section (docs/blob-format.md). */
#define DSM_FIELD_MODE_CODE 2
#define DSM_FIELD_BLOB_VERSION 3u

/* Bytes of the field section for K components, m task dims, n joints in this build's real size (0 for counts
 * out of range). Defined in dsm_model.c (the loader checks a version-3 blob's length with it). */
size_t dsm_field_section_length(int32_t K, int32_t m, int32_t n);

/* Read the field section of an autonomous blob (version >= 3, mode code DSM_FIELD_MODE_CODE) into *f: the
 * header's rules (size, magic, version, real size, dimensions, total length, CRC) with dsm_model_load's
 * statuses, then every real finite (DSM_E_NONFINITE), the triangular factors' diagonals > 0, ε > 0 and
 * 0 < ρ < 1 (DSM_E_FORMAT), sighat >= 0 (DSM_E_VARIANCE). A blob of another mode: DSM_E_FORMAT. On failure
 * *f is marked not loaded (and its tick NULL). */
DSM_NODISCARD dsm_status dsm_field_load(dsm_field *f, const uint8_t *blob, size_t len);

/* The field at the state relative to the goal rel = ξ − g (d = m + n values, [x; θ]): the step xi_dot (d)
 * and the paper-form variance var = Σ_k h_k² sighat_k (d); h (K values) may be NULL. Components whose
 * log-weight is more than DSM_GMR_LOG_MARGIN below the largest get h_k = 0 (docs/numerics.md §3).
 * DSM_E_ARG for a NULL pointer, DSM_E_NOT_INIT for a field not loaded; no check of rel's finiteness (the
 * results are then not finite). */
DSM_NODISCARD dsm_status dsm_field_eval(const dsm_field *f, const dsm_real *rel, dsm_real *xi_dot, dsm_real *var,
                                        dsm_real *h);

/* The guard (docs/numerics.md §9, step 6a) on the joint step `step` (n values, changed in place) with the
 * joints relative to the goal theta_rel and the field's own joint step f_theta (n values each): with
 * y = Lᵀθ̃, a = Lᵀ(θ̃ + f), b = Lᵀ(step − f), c = ½(‖y‖² + ‖a‖²), a step with ‖a + b‖² <= c is kept
 * (*lambda = 1), otherwise it becomes f + λ(step − f), λ the root of ‖a + λb‖² = c in [0, 1).
 * lambda may be NULL. DSM_E_ARG / DSM_E_NOT_INIT as dsm_field_eval. */
DSM_NODISCARD dsm_status dsm_field_guard(const dsm_field *f, const dsm_real *theta_rel, const dsm_real *f_theta,
                                         dsm_real *step, dsm_real *lambda);

/* Steps 1-6a of the autonomous tick (docs/numerics.md §9) at the measured joints theta (n) towards g2 (d):
 * x = FK(θ) and J (dsm_fk_jacobian), the field at ξ − g2 (xi_dot_d, d values), W = dsm_gmr_weights of its
 * variance (w, d values, [x; θ]), Eq. 21 (m > 0; m = 0: θ̇ = f_θ) and the guard (dtheta, n values; lambda may
 * be NULL). The field and the model must have the same m and n (DSM_E_ARG otherwise); the statuses of the
 * stages otherwise (DSM_E_NOT_SPD from Eq. 21, DSM_E_NONFINITE for a non-finite field step or weight). */
struct dsm_model;
DSM_NODISCARD dsm_status dsm_field_step(const dsm_field *f, const struct dsm_model *md, const dsm_real *theta,
                                        const dsm_real *g2, dsm_real *xi_dot_d, dsm_real *w, dsm_real *dtheta,
                                        dsm_real *lambda);

#ifdef __cplusplus
}
#endif

#endif /* DSM_FIELD_H */
