/* dsm_kinematics.c - FK and the position Jacobian of a revolute joint tree (docs/numerics.md §4).
 *
 * The formulas and their operation order are those of host_tools/dsmod/robot.py:
 *   o_i = o_p + R_p·trans_i,  a_i = R_p·axis_i,  R_i = R_p·Rot(axis_i, θ_i),  Rot = (I + s·K) + (1 − c)·K²,
 *   p_e = o_j + R_j·tip_e,    J[:, i] = a_i × (p_e − o_i) for the ancestors i of the effector's joint j.
 * The loader classifies every axis and offset (dsm_model.axis_kind / trans_kind / tip_kind): for an axis
 * ±e_q, Rot has the entries 1 − (1 − c), ±s, 1 and exact zeros, so R_p·Rot only combines two columns of
 * R_p; for an offset with zero components the zero products are skipped. Skipped terms are exact zeros,
 * so every result equals that of the dense formulas (up to the sign of a zero). A general axis takes the
 * dense path. Cost per call is fixed by the model (n, E and these load-time kinds).
 *
 * Memory: joint origins (n × 3) and the rotations still needed by later children (DSM_MAX_ROT_SLOTS × 9,
 * slots assigned at load) live on the stack; the world axes a_i are written straight into the Jacobian's
 * columns and turned into a_i × (p_e − o_i) in place once p_e is known. */
#include "dsm/dsm_kinematics.h"
#include "dsm_math.h"

static const dsm_real k_eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
static const dsm_real k_zero3[3] = {0, 0, 0};

/* out = base + R·v for a vector v of the given DSM_VEC_* kind (out may alias base). */
DSM_INLINE void madd3(uint8_t kind, const dsm_real *r, const dsm_real *v, const dsm_real *base, dsm_real *out)
{
    if (kind == DSM_VEC_ZERO) {
        out[0] = base[0];
        out[1] = base[1];
        out[2] = base[2];
    } else if (kind == DSM_VEC_FULL) {
        const dsm_real v0 = v[0], v1 = v[1], v2 = v[2];
        out[0] = base[0] + (r[0] * v0 + r[1] * v1 + r[2] * v2);
        out[1] = base[1] + (r[3] * v0 + r[4] * v1 + r[5] * v2);
        out[2] = base[2] + (r[6] * v0 + r[7] * v1 + r[8] * v2);
    } else {
        const int q = (int)kind - (int)DSM_VEC_AXIS;
        const dsm_real vq = v[q];
        out[0] = base[0] + r[q] * vq;
        out[1] = base[1] + r[3 + q] * vq;
        out[2] = base[2] + r[6 + q] * vq;
    }
}

/* General axis: Rodrigues R = (I + s·K) + (1 − c)·(K·K), then out = R_p·R and the world axis R_p·axis. K has a
 * zero diagonal, so (K·K)[r][c] keeps one product off the diagonal and two on it (the dropped terms are
 * exact zeros), and the diagonal of I + s·K is 1. */
static void rotate_general(const dsm_real *rp, const dsm_real axis[3], dsm_real s, dsm_real c, dsm_real *out,
                           dsm_real *a)
{
    const dsm_real kx = axis[0], ky = axis[1], kz = axis[2];
    const dsm_real c1 = DSM_R(1.0) - c;
    /* K = [[0, -kz, ky], [kz, 0, -kx], [-ky, kx, 0]] */
    const dsm_real k01 = -kz, k02 = ky, k10 = kz, k12 = -kx, k20 = -ky, k21 = kx;
    const dsm_real rot[9] = {
        DSM_R(1.0) + c1 * (k01 * k10 + k02 * k20), s * k01 + c1 * (k02 * k21), s * k02 + c1 * (k01 * k12),
        s * k10 + c1 * (k12 * k20), DSM_R(1.0) + c1 * (k10 * k01 + k12 * k21), s * k12 + c1 * (k10 * k02),
        s * k20 + c1 * (k21 * k10), s * k21 + c1 * (k20 * k01), DSM_R(1.0) + c1 * (k20 * k02 + k21 * k12)};
    for (int i = 0; i < 3; ++i) {
        const dsm_real p0 = rp[3 * i], p1 = rp[3 * i + 1], p2 = rp[3 * i + 2];
        out[3 * i] = p0 * rot[0] + p1 * rot[3] + p2 * rot[6];
        out[3 * i + 1] = p0 * rot[1] + p1 * rot[4] + p2 * rot[7];
        out[3 * i + 2] = p0 * rot[2] + p1 * rot[5] + p2 * rot[8];
        a[i] = p0 * kx + p1 * ky + p2 * kz;
    }
}

/* Axis ±e_q: Rot[u][u] = Rot[v][v] = 1 − (1 − c), Rot[v][u] = σs, Rot[u][v] = −σs, Rot[q][q] = 1 (u, v the
 * next two indices after q, cyclically), so column u of R_p·Rot is R_p[:,u]·c' + R_p[:,v]·σs, column v is
 * R_p[:,u]·(−σs) + R_p[:,v]·c', column q is R_p[:,q]; the world axis is σ·R_p[:,q]. */
#define ROT_COORD_ROW(r, q, u, v)                                                                           \
    do {                                                                                                    \
        const dsm_real pu = rp[3 * (r) + (u)], pv = rp[3 * (r) + (v)], pq = rp[3 * (r) + (q)];              \
        out[3 * (r) + (u)] = pu * cc + pv * ss;                                                             \
        out[3 * (r) + (v)] = pu * (-ss) + pv * cc;                                                          \
        out[3 * (r) + (q)] = pq;                                                                            \
        a[r] = pq * sign;                                                                                   \
    } while (0)
#define ROT_COORD(q, u, v)                                                                                  \
    do {                                                                                                    \
        ROT_COORD_ROW(0, q, u, v);                                                                          \
        ROT_COORD_ROW(1, q, u, v);                                                                          \
        ROT_COORD_ROW(2, q, u, v);                                                                          \
    } while (0)

DSM_INLINE void rotate_coord(const dsm_real *rp, uint8_t kind, dsm_real s, dsm_real c, dsm_real *out, dsm_real *a)
{
    const int neg = kind >= DSM_AXIS_NEG;
    const dsm_real ss = neg ? -s : s, sign = neg ? DSM_R(-1.0) : DSM_R(1.0);
    const dsm_real cc = DSM_R(1.0) - (DSM_R(1.0) - c);
    switch ((int)kind - (neg ? (int)DSM_AXIS_NEG : (int)DSM_AXIS_POS)) {
    case 0:
        ROT_COORD(0, 1, 2);
        break;
    case 1:
        ROT_COORD(1, 2, 0);
        break;
    default:
        ROT_COORD(2, 0, 1);
        break;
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
    const int32_t n = model->n, E = model->E;
    if (E == 0 || (x == NULL && J == NULL)) {
        return DSM_OK;
    }
    dsm_real org[DSM_MAX_JOINTS][3];
    dsm_real slots[DSM_MAX_ROT_SLOTS][9];
    dsm_real rtmp[9];
    dsm_real pe[DSM_MAX_EFFECTORS][3];
    /* pass 1: sin and cos of every joint angle, parked in org[i][0..1] until joint i's origin replaces them
     * (keeps the libm calls out of the pass below, which then needs no register spills around calls) */
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real th = theta[i];
        org[i][0] = DSM_SIN(th);
        org[i][1] = DSM_COS(th);
    }
    /* pass 2: frames in index order (parent first) */
    for (int32_t i = 0; i < n; ++i) {
        const int32_t p = model->parent[i];
        const dsm_real *rp = p < 0 ? k_eye : slots[model->rot_slot[p]];
        const dsm_real *op = p < 0 ? k_zero3 : org[p];
        dsm_real *ri = model->rot_slot[i] >= 0 ? slots[model->rot_slot[i]] : rtmp;
        dsm_real a[3];
        const dsm_real s = org[i][0], c = org[i][1];
        madd3(model->trans_kind[i], rp, model->trans[i], op, org[i]);
        const uint8_t kind = model->axis_kind[i];
        if (kind == DSM_AXIS_GENERAL) {
            rotate_general(rp, model->axis[i], s, c, ri, a);
        } else {
            rotate_coord(rp, kind, s, c, ri, a);
        }
        if (model->eff_mask[i] != 0u) {
            for (int32_t e = 0; e < E; ++e) {
                if (model->eff_joint[e] == i) {
                    madd3(model->tip_kind[e], ri, model->tip[e], org[i], pe[e]);
                }
            }
        }
        if (J != NULL) { /* a_i into column i of every effector's rows (zeroed below for non-ancestors) */
            dsm_real *col = J + i;
            for (int32_t e = 0; e < E; ++e, col += 3 * n) {
                col[0] = a[0];
                col[n] = a[1];
                col[2 * n] = a[2];
            }
        }
    }
    if (x != NULL) {
        for (int32_t e = 0; e < E; ++e) {
            x[3 * e] = pe[e][0];
            x[3 * e + 1] = pe[e][1];
            x[3 * e + 2] = pe[e][2];
        }
    }
    if (J != NULL) {
        for (int32_t e = 0; e < E; ++e) {
            const dsm_real p0 = pe[e][0], p1 = pe[e][1], p2 = pe[e][2];
            dsm_real *j0 = J + (3 * e) * n, *j1 = j0 + n, *j2 = j1 + n;
            const uint8_t *anc = model->eff_ancestor[e];
            for (int32_t i = 0; i < n; ++i) {
                if (anc[i] != 0u) {
                    const dsm_real a0 = j0[i], a1 = j1[i], a2 = j2[i];
                    const dsm_real b0 = p0 - org[i][0], b1 = p1 - org[i][1], b2 = p2 - org[i][2];
                    j0[i] = a1 * b2 - a2 * b1;
                    j1[i] = a2 * b0 - a0 * b2;
                    j2[i] = a0 * b1 - a1 * b0;
                } else {
                    j0[i] = 0;
                    j1[i] = 0;
                    j2[i] = 0;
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
