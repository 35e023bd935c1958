/* dsm_kinematics.c - FK and the position Jacobian of a revolute joint tree (docs/numerics.md §4), with the
 * operation order of host_tools/dsmod/robot.py. */
#include "dsm/dsm_kinematics.h"
#include "dsm_math.h"

typedef struct frame {
    dsm_real o[3];    /* joint origin */
    dsm_real a[3];    /* world axis */
    dsm_real r[9];    /* joint rotation, row-major */
} frame;

/* Rodrigues: R = I + s·K + (1 − c)·(K·K), K the cross-product matrix of the unit axis. */
static void rotation(const dsm_real axis[3], dsm_real angle, dsm_real out[9])
{
    const dsm_real kx = axis[0], ky = axis[1], kz = axis[2];
    const dsm_real k[3][3] = {{0, -kz, ky}, {kz, 0, -kx}, {-ky, kx, 0}};
    const dsm_real s = DSM_SIN(angle);
    const dsm_real c1 = DSM_R(1.0) - DSM_COS(angle);
    for (int r = 0; r < 3; ++r) {
        for (int col = 0; col < 3; ++col) {
            const dsm_real kk = k[r][0] * k[0][col] + k[r][1] * k[1][col] + k[r][2] * k[2][col];
            const dsm_real eye = r == col ? DSM_R(1.0) : DSM_R(0.0);
            out[3 * r + col] = (eye + s * k[r][col]) + c1 * kk;
        }
    }
}

static void matvec(const dsm_real r[9], const dsm_real v[3], dsm_real out[3])
{
    for (int i = 0; i < 3; ++i) {
        out[i] = r[3 * i] * v[0] + r[3 * i + 1] * v[1] + r[3 * i + 2] * v[2];
    }
}

static void matmul(const dsm_real a[9], const dsm_real b[9], dsm_real out[9])
{
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
        }
    }
}

static void frames(const dsm_model *model, const dsm_real *theta, frame *f)
{
    static const dsm_real eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const dsm_real zero[3] = {0, 0, 0};
    for (int32_t i = 0; i < model->n; ++i) {
        const int32_t p = model->parent[i];
        const dsm_real *rp = p < 0 ? eye : f[p].r;
        const dsm_real *op = p < 0 ? zero : f[p].o;
        dsm_real t[3], rot[9];
        matvec(rp, model->trans[i], t);
        for (int j = 0; j < 3; ++j) {
            f[i].o[j] = op[j] + t[j];
        }
        matvec(rp, model->axis[i], f[i].a);
        rotation(model->axis[i], theta[i], rot);
        matmul(rp, rot, f[i].r);
    }
}

dsm_status dsm_fk_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J)
{
    if (model == NULL || theta == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    frame f[DSM_MAX_JOINTS];
    frames(model, theta, f);
    const int32_t n = model->n;
    for (int32_t e = 0; e < model->E; ++e) {
        const int32_t j = model->eff_joint[e];
        dsm_real t[3], pe[3];
        matvec(f[j].r, model->tip[e], t);
        for (int c = 0; c < 3; ++c) {
            pe[c] = f[j].o[c] + t[c];
        }
        if (x != NULL) {
            for (int c = 0; c < 3; ++c) {
                x[3 * e + c] = pe[c];
            }
        }
        if (J != NULL) {
            for (int32_t i = 0; i < n; ++i) {
                dsm_real col[3] = {0, 0, 0};
                if (model->eff_ancestor[e][i] != 0u) {
                    const dsm_real *a = f[i].a;
                    const dsm_real b[3] = {pe[0] - f[i].o[0], pe[1] - f[i].o[1], pe[2] - f[i].o[2]};
                    col[0] = a[1] * b[2] - a[2] * b[1];
                    col[1] = a[2] * b[0] - a[0] * b[2];
                    col[2] = a[0] * b[1] - a[1] * b[0];
                }
                for (int c = 0; c < 3; ++c) {
                    J[(3 * e + c) * n + i] = col[c];
                }
            }
        }
    }
    return DSM_OK;
}

dsm_status dsm_fk(const dsm_model *model, const dsm_real *theta, dsm_real *x)
{
    return dsm_fk_jacobian(model, theta, x, NULL);
}

dsm_status dsm_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *J)
{
    return dsm_fk_jacobian(model, theta, NULL, J);
}

dsm_status dsm_clamp_joints(const dsm_model *model, const dsm_real *theta, dsm_real *out)
{
    if (model == NULL || theta == NULL || out == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    for (int32_t i = 0; i < model->n; ++i) {
        out[i] = dsm_clip_r(theta[i], model->lower[i] + model->limit_margin, model->upper[i] - model->limit_margin);
    }
    return DSM_OK;
}
