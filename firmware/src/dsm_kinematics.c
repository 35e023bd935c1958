/* dsm_kinematics.c - FK and the position Jacobian of a revolute joint tree (docs/numerics.md §4).
 *
 * The formulas and their operation order are those of host_tools/dsmod/core/robot.py:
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
#include "dsm_fk.h"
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
    const dsm_real rot[9] = {DSM_R(1.0) + c1 * (k01 * k10 + k02 * k20),
                             s * k01 + c1 * (k02 * k21),
                             s * k02 + c1 * (k01 * k12),
                             s * k10 + c1 * (k12 * k20),
                             DSM_R(1.0) + c1 * (k10 * k01 + k12 * k21),
                             s * k12 + c1 * (k10 * k02),
                             s * k20 + c1 * (k21 * k10),
                             s * k21 + c1 * (k20 * k01),
                             DSM_R(1.0) + c1 * (k20 * k02 + k21 * k12)};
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
#define ROT_COORD_ROW(r, q, u, v)                                                              \
    do {                                                                                       \
        const dsm_real pu = rp[3 * (r) + (u)], pv = rp[3 * (r) + (v)], pq = rp[3 * (r) + (q)]; \
        out[3 * (r) + (u)] = pu * cc + pv * ss;                                                \
        out[3 * (r) + (v)] = pu * (-ss) + pv * cc;                                             \
        out[3 * (r) + (q)] = pq;                                                               \
        a[r] = pq * sign;                                                                      \
    } while (0)
#define ROT_COORD(q, u, v)         \
    do {                           \
        ROT_COORD_ROW(0, q, u, v); \
        ROT_COORD_ROW(1, q, u, v); \
        ROT_COORD_ROW(2, q, u, v); \
    } while (0)

DSM_INLINE void rotate_coord(const dsm_real *rp, uint8_t kind, dsm_real s, dsm_real c, dsm_real *out, dsm_real *a)
{
    const int neg = kind >= DSM_AXIS_NEG;
    const dsm_real ss = neg ? -s : s, sign = neg ? DSM_R(-1.0) : DSM_R(1.0);
    const dsm_real cc = DSM_R(1.0) - (DSM_R(1.0) - c);
    switch ((int)kind - (neg ? (int)DSM_AXIS_NEG : (int)DSM_AXIS_POS)) {
    case 0: ROT_COORD(0, 1, 2); break;
    case 1: ROT_COORD(1, 2, 0); break;
    default: ROT_COORD(2, 0, 1); break;
    }
}

/* R ← R·Rot(±e_q, θ) for an axis kind, and the world axis a = ±R[:, q] (before the update) */
#define CHAIN_ROT_ROW(r, q, u, v)                                    \
    do {                                                             \
        const dsm_real pu = R[3 * (r) + (u)], pv = R[3 * (r) + (v)]; \
        a[r] = R[3 * (r) + (q)] * sign;                              \
        R[3 * (r) + (u)] = pu * cc + pv * ss;                        \
        R[3 * (r) + (v)] = pu * (-ss) + pv * cc;                     \
    } while (0)
#define CHAIN_ROT(q, u, v)         \
    do {                           \
        CHAIN_ROT_ROW(0, q, u, v); \
        CHAIN_ROT_ROW(1, q, u, v); \
        CHAIN_ROT_ROW(2, q, u, v); \
    } while (0)

/* out = base + R·v as madd3, every index of R a constant (so that R can live in registers) */
DSM_INLINE void madd3_c(uint8_t kind, const dsm_real *r, const dsm_real *v, const dsm_real *base, dsm_real *out)
{
    switch (kind) {
    case DSM_VEC_ZERO:
        out[0] = base[0];
        out[1] = base[1];
        out[2] = base[2];
        break;
    case DSM_VEC_AXIS + 0u:
        out[0] = base[0] + r[0] * v[0];
        out[1] = base[1] + r[3] * v[0];
        out[2] = base[2] + r[6] * v[0];
        break;
    case DSM_VEC_AXIS + 1u:
        out[0] = base[0] + r[1] * v[1];
        out[1] = base[1] + r[4] * v[1];
        out[2] = base[2] + r[7] * v[1];
        break;
    case DSM_VEC_AXIS + 2u:
        out[0] = base[0] + r[2] * v[2];
        out[1] = base[1] + r[5] * v[2];
        out[2] = base[2] + r[8] * v[2];
        break;
    default: madd3(DSM_VEC_FULL, r, v, base, out); break;
    }
}

/* R = Rot(±e_q, θ) = I·Rot of the first joint, a = ±e_q */
#define CHAIN_ROT0(q, u, v)            \
    do {                               \
        R[3 * (q) + (q)] = DSM_R(1.0); \
        R[3 * (q) + (u)] = DSM_R(0.0); \
        R[3 * (q) + (v)] = DSM_R(0.0); \
        R[3 * (u) + (q)] = DSM_R(0.0); \
        R[3 * (v) + (q)] = DSM_R(0.0); \
        R[3 * (u) + (u)] = cc;         \
        R[3 * (v) + (u)] = ss;         \
        R[3 * (u) + (v)] = -ss;        \
        R[3 * (v) + (v)] = cc;         \
        a[q] = sign;                   \
        a[u] = DSM_R(0.0);             \
        a[v] = DSM_R(0.0);             \
    } while (0)

/* Joint i of the chain, axis kind `kind` (±e_q) and offset kind `tkind`: o ← o_p + R_p·trans_i (o_0 = trans_0),
 * a_i = ±R_p[:, q] (into a), R ← R_p·Rot(±e_q, θ_i); sin θ_i and cos θ_i come in org[i][0..1], o_i replaces
 * them. Every index of R is a constant, so R and o can stay in registers. */
DSM_INLINE void chain_joint(const dsm_model *md, int32_t i, uint8_t kind, uint8_t tkind, dsm_real *R, dsm_real *o,
                            dsm_real org[][3], dsm_real *a)
{
    const dsm_real s = org[i][0], c = org[i][1];
    const int neg = kind >= DSM_AXIS_NEG;
    const dsm_real ss = neg ? -s : s, sign = neg ? DSM_R(-1.0) : DSM_R(1.0);
    const dsm_real cc = DSM_R(1.0) - (DSM_R(1.0) - c);
    const int q = (int)kind - (neg ? (int)DSM_AXIS_NEG : (int)DSM_AXIS_POS);
    if (i == 0) { /* o_p = 0, R_p = I */
        o[0] = md->trans[0][0];
        o[1] = md->trans[0][1];
        o[2] = md->trans[0][2];
        if (q == 0) {
            CHAIN_ROT0(0, 1, 2);
        } else if (q == 1) {
            CHAIN_ROT0(1, 2, 0);
        } else {
            CHAIN_ROT0(2, 0, 1);
        }
    } else {
        madd3_c(tkind, R, md->trans[i], o, o);
        if (q == 0) {
            CHAIN_ROT(0, 1, 2);
        } else if (q == 1) {
            CHAIN_ROT(1, 2, 0);
        } else {
            CHAIN_ROT(2, 0, 1);
        }
    }
    org[i][0] = o[0];
    org[i][1] = o[1];
    org[i][2] = o[2];
}

/* p_e = o_{n-1} + R_{n-1}·tip, also into x */
DSM_INLINE void chain_end(const dsm_model *md, uint8_t tip_kind, const dsm_real *R, const dsm_real *o, dsm_real *pe,
                          dsm_real *x)
{
    madd3_c(tip_kind, R, md->tip[0], o, pe);
    if (x != NULL) {
        x[0] = pe[0];
        x[1] = pe[1];
        x[2] = pe[2];
    }
}

/* J[:, i] = a × (p_e − o_i) */
DSM_INLINE void chain_column(int32_t n, int32_t i, const dsm_real *a, const dsm_real *pe, const dsm_real *oi,
                             dsm_real *J)
{
    const dsm_real a0 = a[0], a1 = a[1], a2 = a[2];
    const dsm_real b0 = pe[0] - oi[0], b1 = pe[1] - oi[1], b2 = pe[2] - oi[2];
    J[i] = a1 * b2 - a2 * b1;
    J[n + i] = a2 * b0 - a0 * b2;
    J[2 * n + i] = a0 * b1 - a1 * b0;
}

/* A serial chain of coordinate axes (parent of joint i is i − 1, every axis ±e_q) with one end-effector on
 * its last joint (DSM_FK_CHAIN): every joint is an ancestor of the effector, R_i and o_i are carried from
 * joint to joint (no rotation slots), the rotation update only combines two columns (rotate_coord's
 * formulas). Same numbers as the general path (up to the sign of a zero). Any such chain: the kinds read
 * from the model, joint by joint (a_i parked in column i of J). */
static void fk_chain(const dsm_model *md, dsm_real org[][3], dsm_real *x, dsm_real *J, dsm_real (*axes)[3])
{
    const int32_t n = md->n;
    dsm_real R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, o[3] = {0, 0, 0}, pe[3]; /* R, o: set by joint 0 (n >= 1) */
    dsm_real park[DSM_MAX_JOINTS][3];
    dsm_real(*a)[3] = axes != NULL ? axes : park;
    for (int32_t i = 0; i < n; ++i) {
        chain_joint(md, i, md->axis_kind[i], md->trans_kind[i], R, o, org, a[i]);
    }
    chain_end(md, md->tip_kind[0], R, o, pe, x);
    if (J != NULL) {
        for (int32_t i = 0; i < n; ++i) {
            chain_column(n, i, a[i], pe, org[i], J);
        }
    }
}

#if DSM_FAST_JOINTS > 0 && DSM_FAST_JOINTS <= DSM_MAX_JOINTS
/* The shipped chain, structure compiled in (dsm_math.h): its kinds are constants, the code straight-line. */
static const uint8_t k_fast_axes[] = {DSM_FAST_CHAIN_AXES};
static const uint8_t k_fast_trans[] = {DSM_FAST_CHAIN_TRANS};
_Static_assert(sizeof k_fast_axes == DSM_FAST_JOINTS && sizeof k_fast_trans == DSM_FAST_JOINTS,
               "DSM_FAST_CHAIN_AXES / _TRANS need DSM_FAST_JOINTS entries");

DSM_INLINE void fk_chain_fixed_impl(const dsm_model *md, dsm_real org[][3], dsm_real *x, dsm_real *J,
                                    dsm_real (*org_out)[3], dsm_real (*axes_out)[3])
{
    enum { N = DSM_FAST_JOINTS };
    dsm_real R[9], o[3], pe[3], a[N][3];
    DSM_UNROLL
    for (int32_t i = 0; i < N; ++i) {
        chain_joint(md, i, k_fast_axes[i], k_fast_trans[i], R, o, org, a[i]);
    }
    chain_end(md, DSM_FAST_CHAIN_TIP, R, o, pe, x);
    if (J != NULL) {
        DSM_UNROLL
        for (int32_t i = 0; i < N; ++i) {
            chain_column(N, i, a[i], pe, org[i], J);
        }
    }
    if (org_out != NULL) { /* the frames, when asked for (the avoidance stage) */
        for (int32_t i = 0; i < N; ++i) {
            for (int q = 0; q < 3; ++q) {
                org_out[i][q] = org[i][q];
                axes_out[i][q] = a[i][q];
            }
        }
    }
}

/* Two copies where speed counts: without the frames (the tick without obstacles: the origins and axes stay in
 * registers) and with them; one copy, frames asked for at run time, where size counts (-Os). */
#if defined(__OPTIMIZE_SIZE__)
static void fk_chain_fixed(const dsm_model *md, dsm_real org[][3], dsm_real *x, dsm_real *J, dsm_real (*org_out)[3],
                           dsm_real (*axes_out)[3])
{
    fk_chain_fixed_impl(md, org, x, J, org_out, axes_out);
}
#else
static DSM_NOINLINE void fk_chain_fixed_frames(const dsm_model *md, dsm_real org[][3], dsm_real *x, dsm_real *J,
                                               dsm_real (*org_out)[3], dsm_real (*axes_out)[3])
{
    fk_chain_fixed_impl(md, org, x, J, org_out, axes_out);
}

DSM_INLINE void fk_chain_fixed(const dsm_model *md, dsm_real org[][3], dsm_real *x, dsm_real *J, dsm_real (*org_out)[3],
                               dsm_real (*axes_out)[3])
{
    if (org_out != NULL) {
        fk_chain_fixed_frames(md, org, x, J, org_out, axes_out);
    } else {
        fk_chain_fixed_impl(md, org, x, J, NULL, NULL);
    }
}
#endif
#endif

/* Pass 1 of the FK: sin and cos of every joint angle, parked in org[i][0..1] until joint i's origin replaces
 * them (keeps the sincos code out of the passes below, which then hold the frame in registers); with SSE2
 * DSM_VLANES angles at a time (the same bits). */
DSM_INLINE void joint_sincos(int32_t n, const dsm_real *theta, dsm_real org[][3])
{
#if DSM_VLANES > 1
    for (int32_t i = 0; i < n; i += DSM_VLANES) {
        dsm_real th[DSM_VLANES], sv[DSM_VLANES], cv[DSM_VLANES];
        for (int l = 0; l < DSM_VLANES; ++l) {
            th[l] = i + l < n ? theta[i + l] : DSM_R(0.0);
        }
        dsm_sincos_v(th, sv, cv);
        for (int l = 0; l < DSM_VLANES && i + l < n; ++l) {
            org[i + l][0] = sv[l];
            org[i + l][1] = cv[l];
        }
    }
#else
    for (int32_t i = 0; i < n; ++i) {
        dsm_sincos_r(theta[i], &org[i][0], &org[i][1]);
    }
#endif
}

/* Pass 2 of the general FK: the frames in index order (parent first): o_i into org[i] (which holds sin θ_i
 * and cos θ_i on entry), the effector positions into pe, and the world axis a_i into column i of every
 * effector's rows of J (if J is not NULL) and into axes[i] (if axes is not NULL). */
DSM_INLINE void frames_general(const dsm_model *model, dsm_real org[][3], dsm_real pe[][3], dsm_real *J,
                               dsm_real (*axes)[3])
{
    const int32_t n = model->n, E = model->E;
    dsm_real slots[DSM_MAX_ROT_SLOTS][9];
    dsm_real rtmp[9];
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
        if (axes != NULL) {
            axes[i][0] = a[0];
            axes[i][1] = a[1];
            axes[i][2] = a[2];
        }
    }
}

DSM_INLINE dsm_status fk_all(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J,
                             dsm_real (*org_out)[3], dsm_real (*axes)[3])
{
    const int32_t n = model->n, E = model->E;
    if (E == 0) {
        return DSM_OK;
    }
    dsm_real org_local[DSM_MAX_JOINTS][3];
    joint_sincos(n, theta, org_local);
    const uint8_t path = model->fk_path; /* classified at load (dsm_model.c) */
#if DSM_FAST_JOINTS > 0 && DSM_FAST_JOINTS <= DSM_MAX_JOINTS
    if (path == DSM_FK_FAST_CHAIN) {
        fk_chain_fixed(model, org_local, x, J, org_out, axes);
        return DSM_OK;
    }
#endif
    dsm_real(*org)[3] = org_out != NULL ? org_out : org_local;
    if (org_out != NULL) {
        for (int32_t i = 0; i < n; ++i) {
            org[i][0] = org_local[i][0];
            org[i][1] = org_local[i][1];
        }
    }
    if (path == DSM_FK_CHAIN) {
        fk_chain(model, org, x, J, axes);
        return DSM_OK;
    }
    dsm_real pe[DSM_MAX_EFFECTORS][3] = {{0}}; /* every effector is set below (its joint is one of 0..n-1) */
    frames_general(model, org, pe, J, axes);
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

dsm_status dsm_fk_all(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J, dsm_real (*org)[3],
                      dsm_real (*axes)[3])
{
    return fk_all(model, theta, x, J, org, axes);
}

/* without the frames: a copy of its own where speed counts (the frames then stay in registers) */
dsm_status dsm_fk_tick(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J)
{
#if defined(__OPTIMIZE_SIZE__)
    return dsm_fk_all(model, theta, x, J, NULL, NULL);
#else
    return fk_all(model, theta, x, J, NULL, NULL);
#endif
}

dsm_status dsm_fk_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *x, dsm_real *J)
{
    if (model == NULL || theta == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (x == NULL && J == NULL) {
        return DSM_OK;
    }
    return dsm_fk_tick(model, theta, x, J);
}

dsm_status dsm_fk_frames(const dsm_model *model, const dsm_real *theta, dsm_real *origins, dsm_real *axes, dsm_real *x)
{
    if (model == NULL || theta == NULL || origins == NULL || axes == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    dsm_real(*org)[3] = (dsm_real(*)[3])origins;
    dsm_real pe[DSM_MAX_EFFECTORS][3] = {{0}};
    joint_sincos(model->n, theta, org);
    frames_general(model, org, pe, NULL, (dsm_real(*)[3])axes);
    if (x != NULL) {
        for (int32_t e = 0; e < model->E; ++e) {
            x[3 * e] = pe[e][0];
            x[3 * e + 1] = pe[e][1];
            x[3 * e + 2] = pe[e][2];
        }
    }
    return DSM_OK;
}

dsm_status dsm_fk(const dsm_model *model, const dsm_real *theta, dsm_real *x)
{
    if (x == NULL) {
        return DSM_E_ARG;
    }
    return dsm_fk_jacobian(model, theta, x, NULL);
}

dsm_status dsm_jacobian(const dsm_model *model, const dsm_real *theta, dsm_real *J)
{
    if (J == NULL) {
        return DSM_E_ARG;
    }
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
