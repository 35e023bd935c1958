/* dsm_field.c - the autonomous modulation's field and guard (docs/numerics.md §9), in the operation order of
 * host_tools/dsmod/core/autonomous.py (field_eval, lyapunov_guard) up to the order of the sums.
 *
 * Cost O(K·(p² + m² + n² + d)) with the components far from z skipped: K log-weights (a packed triangular
 * product each), the runtime's own exp for the kept ones, then per kept component one m x m and one n x n
 * product. The guard: three triangular products Lᵀv and one square root. */
#include "dsm/dsm_field.h"
#include "dsm/dsm_controller.h"
#include "dsm/dsm_crc32.h"
#include "dsm/dsm_gmr.h"
#include "dsm/dsm_kinematics.h"
#include "dsm/dsm_linalg.h"
#include "dsm/dsm_model.h"
#include "dsm_fk.h"
#include "dsm_math.h"

static dsm_status field_tick(struct dsm_controller *c, const dsm_real *theta);

static uint32_t rd_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static dsm_real rd_real(const uint8_t *p)
{
    dsm_real v;
    memcpy(&v, p, sizeof v); /* little-endian IEEE-754, the host order of x86 and Cortex-M */
    return v;
}

/* Bytes of a version-2 blob's header and tables before the CRC (docs/blob-format.md, "Total length"). */
static size_t tables_length(int32_t K, int32_t n, int32_t E)
{
    const size_t ints = 64u + 4u * (size_t)(n + E);
    const size_t pad = (8u - ints % 8u) % 8u;
    const int32_t d = 3 * E + n;
    return ints + pad + sizeof(dsm_real) * (size_t)(8 + 9 * n + 3 * E + 3 * d + 3 * K + 3 * K * d);
}

dsm_status dsm_field_load(dsm_field *f, const uint8_t *blob, size_t len)
{
    if (f == NULL || blob == NULL) {
        return DSM_E_ARG;
    }
    f->loaded = 0u;
    f->tick = NULL;
    if (len < 64u) {
        return DSM_E_SIZE;
    }
    if (memcmp(blob, "DSMB", 4) != 0) {
        return DSM_E_MAGIC;
    }
    const uint32_t version = rd_u32(blob + 4);
    if (version < DSM_FIELD_BLOB_VERSION || version > DSM_FIELD_BLOB_VERSION) {
        return DSM_E_VERSION;
    }
    if (rd_u32(blob + 8) != (uint32_t)sizeof(dsm_real)) {
        return DSM_E_REAL;
    }
    const uint32_t uk = rd_u32(blob + 16), un = rd_u32(blob + 20), ue = rd_u32(blob + 24);
    if (uk < 1u || uk > DSM_MAX_COMPONENTS || un < 1u || un > DSM_MAX_JOINTS || ue > DSM_MAX_EFFECTORS) {
        return DSM_E_DIMENSION;
    }
    const int32_t K = (int32_t)uk, n = (int32_t)un, E = (int32_t)ue, m = 3 * E, d = m + n;
    const int32_t p = m > 0 ? m : n;
    const size_t head = tables_length(K, n, E);
    const size_t total = head + dsm_field_section_length(K, m, n) + 4u;
    if ((size_t)rd_u32(blob + 36) != total || total > len) {
        return DSM_E_SIZE;
    }
    if (dsm_crc32(blob, total - 4u) != rd_u32(blob + total - 4u)) {
        return DSM_E_CRC;
    }
    const uint32_t flags = rd_u32(blob + 12);
    const uint32_t code = (flags & 1u) | (((flags >> 4) & 0xFu) << 1);
    if (code != (uint32_t)DSM_FIELD_MODE_CODE) {
        return DSM_E_FORMAT;
    }
    const uint8_t *cur = blob + head;
    const size_t r = sizeof(dsm_real);
    dsm_real acc = DSM_R(0.0);
#define FIELD_READ(dst)       \
    do {                      \
        (dst) = rd_real(cur); \
        cur += r;             \
        acc += (dst) - (dst); \
    } while (0)
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < p; ++i) {
            FIELD_READ(f->gate_mean[k][i]);
        }
    }
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < DSM_FIELD_TRI(p); ++i) {
            FIELD_READ(f->gate_linv[k][i]);
        }
    }
    for (int32_t k = 0; k < K; ++k) {
        FIELD_READ(f->gate_lw0[k]);
    }
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < m * m; ++i) {
            FIELD_READ(f->a_x[k][i]);
        }
    }
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < n * n; ++i) {
            FIELD_READ(f->a_theta[k][i]);
        }
    }
    for (int32_t i = 0; i < DSM_FIELD_TRI(n); ++i) {
        FIELD_READ(f->l_theta[i]);
    }
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < d; ++i) {
            FIELD_READ(f->sighat[k][i]);
        }
    }
    dsm_real eps, rho;
    FIELD_READ(eps);
    FIELD_READ(rho);
#undef FIELD_READ
    if (!(acc == DSM_R(0.0))) {
        return DSM_E_NONFINITE;
    }
    int ok = eps > DSM_R(0.0) && rho > DSM_R(0.0) && rho < DSM_R(1.0);
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < p; ++i) {
            ok = ok && f->gate_linv[k][DSM_FIELD_TRI(i) + i] > DSM_R(0.0);
        }
    }
    for (int32_t i = 0; i < n; ++i) {
        ok = ok && f->l_theta[DSM_FIELD_TRI(i) + i] > DSM_R(0.0);
    }
    if (!ok) {
        return DSM_E_FORMAT;
    }
    for (int32_t k = 0; k < K; ++k) {
        for (int32_t i = 0; i < d; ++i) {
            if (!(f->sighat[k][i] >= DSM_R(0.0))) {
                return DSM_E_VARIANCE;
            }
        }
    }
    f->K = K;
    f->m = m;
    f->n = n;
    f->p = p;
    f->tick = field_tick;
    f->loaded = DSM_FIELD_LOADED;
    return DSM_OK;
}

/* Lᵀu for a packed lower L (row-major, entry (i, j) at i(i+1)/2 + j): (Lᵀu)_j = Σ_{i >= j} L_ij u_i. */
DSM_INLINE void lt_mul(const dsm_real *low, int32_t n, const dsm_real *u, dsm_real *out)
{
    DSM_UNROLL
    for (int32_t j = 0; j < n; ++j) {
        out[j] = DSM_R(0.0);
    }
    int32_t at = 0;
    DSM_UNROLL
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real ui = u[i];
        DSM_UNROLL
        for (int32_t j = 0; j <= i; ++j) {
            out[j] += low[at + j] * ui;
        }
        at += i + 1;
    }
}

/* The field for compile-time sizes when called with constants (the shipped shape, m = 3, n = 5, and the free
 * 2-D state, m = 0, n = 2, get their own unrolled copies; the general call the same code with loop bounds):
 * log-weights, the kept components' weights, then per kept component the step A_k ξ̃ (the state in registers)
 * and the variance, accumulated in ascending k. */
DSM_INLINE void eval_kernel(const dsm_field *f, int32_t K, int32_t m, int32_t n, int32_t p, const dsm_real *rel,
                            dsm_real *xi_dot, dsm_real *var, dsm_real *h)
{
    const int32_t d = m + n;
    const dsm_real *z = m > 0 ? rel : rel + m;
    dsm_real lw[DSM_MAX_COMPONENTS];
    dsm_real lmax = -DSM_R(0.0);
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real *mu = f->gate_mean[k];
        const dsm_real *low = f->gate_linv[k];
        dsm_real q = DSM_R(0.0);
        int32_t at = 0;
        DSM_UNROLL
        for (int32_t i = 0; i < p; ++i) {
            dsm_real u = DSM_R(0.0);
            DSM_UNROLL
            for (int32_t j = 0; j <= i; ++j) {
                u += low[at + j] * (z[j] - mu[j]);
            }
            at += i + 1;
            q += u * u;
        }
        lw[k] = f->gate_lw0[k] - DSM_R(0.5) * q;
        lmax = (k == 0 || lw[k] > lmax) ? lw[k] : lmax;
    }
    dsm_real w[DSM_MAX_COMPONENTS];
    dsm_real sum = DSM_R(0.0);
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real x = lw[k] - lmax;
        if (x < -DSM_GMR_LOG_MARGIN) {
            w[k] = DSM_R(0.0); /* skipped */
        } else {
            w[k] = dsm_exp_r(x); /* a NaN stays NaN, and so do the sums */
            sum += w[k];
        }
    }
    const dsm_real inv = DSM_R(1.0) / sum;
    dsm_real acc[DSM_MAX_OUT], av[DSM_MAX_OUT];
    DSM_UNROLL
    for (int32_t i = 0; i < d; ++i) {
        acc[i] = DSM_R(0.0);
        av[i] = DSM_R(0.0);
    }
    for (int32_t k = 0; k < K; ++k) {
        const dsm_real hk = w[k] * inv;
        if (h != NULL) {
            h[k] = hk;
        }
        if (hk == DSM_R(0.0)) {
            continue; /* skipped */
        }
        const dsm_real *ax = f->a_x[k];
        DSM_UNROLL
        for (int32_t i = 0; i < m; ++i) {
            dsm_real s = DSM_R(0.0);
            DSM_UNROLL
            for (int32_t j = 0; j < m; ++j) {
                s += ax[i * m + j] * rel[j];
            }
            acc[i] += hk * s;
        }
        const dsm_real *at = f->a_theta[k];
        DSM_UNROLL
        for (int32_t i = 0; i < n; ++i) {
            dsm_real s = DSM_R(0.0);
            DSM_UNROLL
            for (int32_t j = 0; j < n; ++j) {
                s += at[i * n + j] * rel[m + j];
            }
            acc[m + i] += hk * s;
        }
        const dsm_real h2 = hk * hk;
        const dsm_real *sg = f->sighat[k];
        DSM_UNROLL
        for (int32_t i = 0; i < d; ++i) {
            av[i] += h2 * sg[i];
        }
    }
    DSM_UNROLL
    for (int32_t i = 0; i < d; ++i) {
        xi_dot[i] = acc[i];
        var[i] = av[i];
    }
}

dsm_status dsm_field_eval(const dsm_field *f, const dsm_real *rel, dsm_real *xi_dot, dsm_real *var, dsm_real *h)
{
    if (f == NULL || rel == NULL || xi_dot == NULL || var == NULL) {
        return DSM_E_ARG;
    }
    if (f->loaded != DSM_FIELD_LOADED) {
        return DSM_E_NOT_INIT;
    }
#if DSM_FAST_JOINTS > 0 && DSM_FAST_TASK > 0
    if (f->m == DSM_FAST_TASK && f->n == DSM_FAST_JOINTS) {
        eval_kernel(f, f->K, DSM_FAST_TASK, DSM_FAST_JOINTS, DSM_FAST_TASK, rel, xi_dot, var, h);
        return DSM_OK;
    }
#endif
    if (f->m == 0 && f->n == 2) {
        eval_kernel(f, f->K, 0, 2, 2, rel, xi_dot, var, h);
        return DSM_OK;
    }
    eval_kernel(f, f->K, f->m, f->n, f->p, rel, xi_dot, var, h);
    return DSM_OK;
}

/* The guard for n joints (unrolled when n is a constant); returns λ. */
DSM_INLINE dsm_real guard_kernel(const dsm_real *low, int32_t n, const dsm_real *theta_rel, const dsm_real *f_theta,
                                 dsm_real *step)
{
    /* y = Lᵀθ̃, a = y + Lᵀf, b = Lᵀstep − Lᵀf, and their products in one pass */
    dsm_real y[DSM_MAX_JOINTS], lf[DSM_MAX_JOINTS], ls[DSM_MAX_JOINTS];
    lt_mul(low, n, theta_rel, y);
    lt_mul(low, n, f_theta, lf);
    lt_mul(low, n, step, ls);
    dsm_real v0 = DSM_R(0.0), vf = DSM_R(0.0), vab = DSM_R(0.0), bb = DSM_R(0.0), adb = DSM_R(0.0);
    DSM_UNROLL
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real ai = y[i] + lf[i], bi = ls[i] - lf[i], si = ai + bi;
        v0 += y[i] * y[i];
        vf += ai * ai;
        vab += si * si;
        bb += bi * bi;
        adb += ai * bi;
    }
    const dsm_real c = DSM_R(0.5) * (v0 + vf);
    if (vab <= c) {
        return DSM_R(1.0);
    }
    const dsm_real disc = adb * adb + bb * (c - vf);
    const dsm_real lam = (-adb + (disc > DSM_R(0.0) ? dsm_sqrt_pos(disc) : DSM_R(0.0))) / bb;
    for (int32_t i = 0; i < n; ++i) {
        step[i] = f_theta[i] + lam * (step[i] - f_theta[i]);
    }
    return lam;
}

dsm_status dsm_field_guard(const dsm_field *f, const dsm_real *theta_rel, const dsm_real *f_theta, dsm_real *step,
                           dsm_real *lambda)
{
    if (f == NULL || theta_rel == NULL || f_theta == NULL || step == NULL) {
        return DSM_E_ARG;
    }
    if (f->loaded != DSM_FIELD_LOADED) {
        return DSM_E_NOT_INIT;
    }
    dsm_real lam;
#if DSM_FAST_JOINTS > 0
    if (f->n == DSM_FAST_JOINTS) {
        lam = guard_kernel(f->l_theta, DSM_FAST_JOINTS, theta_rel, f_theta, step);
    } else
#endif
    {
        lam = guard_kernel(f->l_theta, f->n, theta_rel, f_theta, step);
    }
    if (lambda != NULL) {
        *lambda = lam;
    }
    return DSM_OK;
}

/* Steps 1-6a with x = FK(θ) (m values) and J(θ) (m x n) stored in the caller's x and jac; the joint frames too
 * when org and axes are not NULL (both or neither: for the avoidance stage). */
static dsm_status step_at(const dsm_field *f, const dsm_model *md, const dsm_real *theta, const dsm_real *g2,
                          dsm_real *x, dsm_real *jac, dsm_real (*org)[3], dsm_real (*axes)[3], dsm_real *xi_dot_d,
                          dsm_real *w, dsm_real *dtheta, dsm_real *lambda)
{
    if (f->loaded != DSM_FIELD_LOADED || md->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (f->m != md->m || f->n != md->n) {
        return DSM_E_ARG;
    }
    const int32_t m = f->m, n = f->n, d = m + n;
    dsm_real rel[DSM_MAX_OUT], var[DSM_MAX_OUT];
    dsm_status st = DSM_OK;
    if (m > 0) {
        st = dsm_fk_all(md, theta, x, jac, org, axes);
        if (st != DSM_OK) {
            return st;
        }
    }
    for (int32_t i = 0; i < m; ++i) {
        rel[i] = x[i] - g2[i];
    }
    for (int32_t i = 0; i < n; ++i) {
        rel[m + i] = theta[i] - g2[m + i];
    }
    st = dsm_field_eval(f, rel, xi_dot_d, var, NULL);
    if (st != DSM_OK) {
        return st;
    }
    st = dsm_gmr_weights(md, var, w);
    if (st != DSM_OK) {
        return st;
    }
    dsm_real acc = DSM_R(0.0);
    for (int32_t i = 0; i < d; ++i) {
        acc += (xi_dot_d[i] - xi_dot_d[i]) + (w[i] - w[i]);
    }
    if (!(acc == DSM_R(0.0))) {
        return DSM_E_NONFINITE;
    }
    if (m == 0) {
        for (int32_t i = 0; i < n; ++i) {
            dtheta[i] = xi_dot_d[i];
        }
        if (lambda != NULL) {
            *lambda = DSM_R(1.0);
        }
        return DSM_OK;
    }
    st = dsm_eq21_solve(m, n, jac, w, w + m, xi_dot_d, xi_dot_d + m, dtheta);
    if (st != DSM_OK) {
        return st;
    }
    return dsm_field_guard(f, rel + m, xi_dot_d + m, dtheta, lambda);
}

dsm_status dsm_field_step(const dsm_field *f, const dsm_model *md, const dsm_real *theta, const dsm_real *g2,
                          dsm_real *xi_dot_d, dsm_real *w, dsm_real *dtheta, dsm_real *lambda)
{
    if (f == NULL || md == NULL || theta == NULL || g2 == NULL || xi_dot_d == NULL || w == NULL || dtheta == NULL) {
        return DSM_E_ARG;
    }
    dsm_real x[DSM_MAX_TASK], jac[DSM_MAX_TASK * DSM_MAX_JOINTS];
    return step_at(f, md, theta, g2, x, jac, NULL, NULL, xi_dot_d, w, dtheta, lambda);
}

/* Step 6b of the autonomous tick (numerics.md §9, step 5): the avoidance stage on the field's θ̇⁰. When the guard
 * changed the step (λ < 1), ξ̇^d is taken as [J θ̇⁰; θ̇⁰], whose Eq. 21 solution is θ̇⁰, so that with no active
 * control point the stage returns the guarded step. The joint frames the stage needs come from the field step's
 * FK (field_tick). */
static dsm_status field_avoid(struct dsm_controller *c)
{
    const int32_t m = c->model->m, n = c->model->n;
    if (c->field_lambda < DSM_R(1.0)) {
        const dsm_real *th0 = c->dtheta_raw;
        for (int32_t r = 0; r < m; ++r) {
            dsm_real t = 0;
            for (int32_t j = 0; j < n; ++j) {
                t += c->jac[r * n + j] * th0[j];
            }
            c->xi_dot_d[r] = t;
        }
        for (int32_t i = 0; i < n; ++i) {
            c->xi_dot_d[m + i] = th0[i];
        }
    }
    return c->avoid_stage(c);
}

/* The autonomous tick's steps 1-6b on the field bound to the controller c (the hook dsm_field_load sets), the
 * measured state's FK and Jacobian stored in the tick's intermediates (c->xi_meas, c->jac) as every mode's;
 * the avoidance stage while obstacles are set. */
static dsm_status field_tick(struct dsm_controller *c, const dsm_real *theta)
{
    const int avoid = c->avoid_run && c->avoid_stage != NULL;
    dsm_status st = step_at(c->field, c->model, theta, c->g2, c->xi_meas, c->jac, avoid ? c->org : NULL,
                            avoid ? c->axes : NULL, c->xi_dot_d, c->w, c->dtheta_raw, &c->field_lambda);
    if (st == DSM_OK && avoid) {
        for (int32_t i = 0; i < c->model->n; ++i) {
            if (!DSM_ISFINITE(c->dtheta_raw[i])) {
                return DSM_E_NONFINITE;
            }
        }
        st = field_avoid(c);
    }
    return st;
}
