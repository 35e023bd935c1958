/* dsm_obstacle.c - the obstacles and the avoidance stage of the controller tick (docs/numerics.md §8):
 * the signed distance and normal of each shape, the validation of an obstacle list, the control points, the
 * modulation of one point (Khansari-Zadeh & Billard 2012) and the second, weighted Eq. 21 solve.
 *
 * The formulas and their operation order are those of host_tools/dsmod/core/obstacles.py. Only + − × ÷,
 * sqrt, min, max enter, and the sine and cosine of a box's yaw (once, in dsm_controller_set_obstacles). */
#include "dsm/dsm_obstacle.h"
#include "dsm/dsm_approx.h"
#include "dsm/dsm_controller.h"
#include "dsm/dsm_linalg.h"
#include "dsm_avoid.h"
#include "dsm_fixed.h"
#include "dsm_math.h"

#include <string.h>

#define PACKED(i) (((i) * ((i) + 1)) / 2)

_Static_assert(DSM_MAX_JOINTS <= INT8_MAX && DSM_MAX_EFFECTORS <= INT8_MAX,
               "dsm_control_point holds joint and effector indices in int8_t");
_Static_assert(DSM_MAX_CONTROL_POINTS <= INT32_MAX / 4, "DSM_MAX_CONTROL_POINTS out of range");

/* ---- shapes -------------------------------------------------------------------------------------------- */

static int obstacle_finite(const dsm_obstacle *o)
{
    int ok = DSM_ISFINITE(o->yaw);
    for (int i = 0; i < 3; ++i) {
        ok &= DSM_ISFINITE(o->p[i]) && DSM_ISFINITE(o->q[i]) && DSM_ISFINITE(o->size[i]) && DSM_ISFINITE(o->v[i]);
    }
    return ok;
}

dsm_status dsm_obstacle_check(const dsm_obstacle *o)
{
    if (o == NULL) {
        return DSM_E_ARG;
    }
    if (!obstacle_finite(o)) {
        return DSM_E_NONFINITE;
    }
    int used; /* sizes the shape uses */
    switch (o->shape) {
    case DSM_SHAPE_SPHERE: used = 1; break;
    case DSM_SHAPE_BOX: used = 3; break;
    case DSM_SHAPE_CYLINDER: used = 2; break;
    case DSM_SHAPE_CAPSULE: used = 1; break;
    default: return DSM_E_ARG;
    }
    for (int i = 0; i < used; ++i) {
        if (!(o->size[i] > 0) || !(o->size[i] <= DSM_OBSTACLE_MAX_SIZE)) {
            return DSM_E_ARG;
        }
    }
    for (int i = 0; i < 3; ++i) {
        if (!(DSM_FABS(o->p[i]) <= DSM_OBSTACLE_MAX_COORD) ||
            (o->shape == DSM_SHAPE_CAPSULE && !(DSM_FABS(o->q[i]) <= DSM_OBSTACLE_MAX_COORD))) {
            return DSM_E_ARG;
        }
    }
    const dsm_real vv = o->v[0] * o->v[0] + o->v[1] * o->v[1] + o->v[2] * o->v[2];
    if (!(DSM_SQRT(vv) <= DSM_OBSTACLE_MAX_SPEED)) {
        return DSM_E_ARG;
    }
    return DSM_OK;
}

/* cψ, sψ of a box's yaw ((1, 0) for the other shapes and for ψ = 0) */
static void yaw_cos_sin(const dsm_obstacle *o, dsm_real *cy, dsm_real *sy)
{
    if (o->shape != DSM_SHAPE_BOX || o->yaw == 0) {
        *cy = 1;
        *sy = 0;
        return;
    }
    dsm_approx_sincos(o->yaw, sy, cy); /* dsm_sincos_r out of line: outside the tick, only its size counts */
}

/* n = w / ‖w‖, or +z when ‖w‖ < DSM_AVOID_NORMAL_EPS */
DSM_INLINE void unit_or_z(dsm_real w0, dsm_real w1, dsm_real w2, dsm_real *n)
{
    const dsm_real nrm = DSM_SQRT(w0 * w0 + w1 * w1 + w2 * w2);
    if (nrm < DSM_AVOID_NORMAL_EPS) {
        n[0] = 0;
        n[1] = 0;
        n[2] = 1;
        return;
    }
    n[0] = w0 / nrm;
    n[1] = w1 / nrm;
    n[2] = w2 / nrm;
}

/* The closest point k = a + t(b − a) of a capsule's segment to x, t = clamp(⟨x − a, b − a⟩ / ‖b − a‖², 0, 1)
 * (t = 0 if a = b); returns x − k in w. */
DSM_INLINE void capsule_offset(const dsm_obstacle *o, const dsm_real *x, dsm_real *w)
{
    const dsm_real *a = o->p, *b = o->q;
    const dsm_real e0 = b[0] - a[0], e1 = b[1] - a[1], e2 = b[2] - a[2];
    const dsm_real ee = e0 * e0 + e1 * e1 + e2 * e2;
    dsm_real t = 0;
    if (ee > 0) {
        t = ((x[0] - a[0]) * e0 + (x[1] - a[1]) * e1 + (x[2] - a[2]) * e2) / ee;
        t = dsm_min_r(dsm_max_r(t, 0), 1);
    }
    w[0] = x[0] - (a[0] + t * e0);
    w[1] = x[1] - (a[1] + t * e1);
    w[2] = x[2] - (a[2] + t * e2);
}

/* d(x) of obstacle o (cψ = cy, sψ = sy) and, if n is not NULL, the unit outward normal (docs/numerics.md §8).
 * The shape is one of dsm_shape (checked when the list was set). Inline in the shipped shape's stage, called
 * (obstacle_sdf) everywhere else. */
DSM_INLINE dsm_real sdf_body(const dsm_obstacle *o, dsm_real cy, dsm_real sy, const dsm_real *x, dsm_real *n)
{
    switch (o->shape) {
    case DSM_SHAPE_BOX: {
        const dsm_real dx = x[0] - o->p[0], dy = x[1] - o->p[1], dz = x[2] - o->p[2];
        const dsm_real w[3] = {cy * dx + sy * dy, -sy * dx + cy * dy, dz};
        dsm_real u[3], c[3];
        for (int i = 0; i < 3; ++i) {
            u[i] = DSM_FABS(w[i]) - o->size[i];
            c[i] = dsm_max_r(u[i], 0);
        }
        const dsm_real cc = DSM_SQRT(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        const dsm_real d = dsm_min_r(dsm_max_r(dsm_max_r(u[0], u[1]), u[2]), 0) + cc;
        if (n != NULL) {
            dsm_real nl[3];
            if (c[0] > 0 || c[1] > 0 || c[2] > 0) {
                for (int i = 0; i < 3; ++i) {
                    nl[i] = (c[i] * (w[i] >= 0 ? DSM_R(1.0) : DSM_R(-1.0))) / cc;
                }
            } else {
                int j = 0;
                for (int i = 1; i < 3; ++i) {
                    if (u[i] > u[j]) {
                        j = i;
                    }
                }
                nl[0] = 0;
                nl[1] = 0;
                nl[2] = 0;
                nl[j] = w[j] >= 0 ? DSM_R(1.0) : DSM_R(-1.0);
            }
            n[0] = cy * nl[0] - sy * nl[1];
            n[1] = sy * nl[0] + cy * nl[1];
            n[2] = nl[2];
        }
        return d;
    }
    case DSM_SHAPE_CYLINDER: {
        const dsm_real r = o->size[0], hh = DSM_R(0.5) * o->size[1];
        const dsm_real wx = x[0] - o->p[0], wy = x[1] - o->p[1], wz = x[2] - o->p[2];
        const dsm_real rho = DSM_SQRT(wx * wx + wy * wy);
        const dsm_real dr = rho - r, dz = DSM_FABS(wz - hh) - hh;
        const dsm_real a = dsm_max_r(dr, 0), b = dsm_max_r(dz, 0);
        const dsm_real ab = DSM_SQRT(a * a + b * b);
        if (n != NULL) {
            const int axis = rho < DSM_AVOID_NORMAL_EPS;
            const dsm_real rx = axis ? DSM_R(1.0) : wx / rho, ry = axis ? DSM_R(0.0) : wy / rho;
            const dsm_real sigma = wz >= hh ? DSM_R(1.0) : DSM_R(-1.0);
            if (a + b > 0) {
                n[0] = a * rx / ab;
                n[1] = a * ry / ab;
                n[2] = b * sigma / ab;
            } else if (dr >= dz) {
                n[0] = rx;
                n[1] = ry;
                n[2] = 0;
            } else {
                n[0] = 0;
                n[1] = 0;
                n[2] = sigma;
            }
        }
        return dsm_min_r(dsm_max_r(dr, dz), 0) + ab;
    }
    case DSM_SHAPE_CAPSULE: {
        dsm_real w[3];
        capsule_offset(o, x, w);
        if (n != NULL) {
            unit_or_z(w[0], w[1], w[2], n);
        }
        return DSM_SQRT(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) - o->size[0];
    }
    default: { /* DSM_SHAPE_SPHERE */
        const dsm_real dx = x[0] - o->p[0], dy = x[1] - o->p[1], dz = x[2] - o->p[2];
        if (n != NULL) {
            unit_or_z(dx, dy, dz, n);
        }
        return DSM_SQRT(dx * dx + dy * dy + dz * dz) - o->size[0];
    }
    }
}

static dsm_real obstacle_sdf(const dsm_obstacle *o, dsm_real cy, dsm_real sy, const dsm_real *x, dsm_real *n)
{
    return sdf_body(o, cy, sy, x, n);
}

dsm_status dsm_obstacle_distance(const dsm_obstacle *o, const dsm_real x[3], dsm_real *d, dsm_real n[3])
{
    if (o == NULL || x == NULL || d == NULL) {
        return DSM_E_ARG;
    }
    const dsm_status st = dsm_obstacle_check(o);
    if (st != DSM_OK) {
        return st;
    }
    if (!DSM_ISFINITE(x[0]) || !DSM_ISFINITE(x[1]) || !DSM_ISFINITE(x[2])) {
        return DSM_E_NONFINITE;
    }
    dsm_real cy, sy, nn[3];
    yaw_cos_sin(o, &cy, &sy);
    *d = obstacle_sdf(o, cy, sy, x, n != NULL ? nn : NULL);
    if (n != NULL) {
        n[0] = nn[0];
        n[1] = nn[1];
        n[2] = nn[2];
    }
    return DSM_OK;
}

/* ---- the list and the control points ----------------------------------------------------------------- */

void dsm_avoid_clear(dsm_controller *c)
{
    c->avoid_active = 0;
    c->min_clearance = (dsm_real)INFINITY;
    for (int32_t i = 0; i < DSM_MAX_JOINTS; ++i) {
        c->dtheta_eq21[i] = 0;
    }
}

void dsm_avoid_init(dsm_controller *c)
{
    const dsm_model *md = c->model;
    const int32_t links = c->cfg.avoid_links;
    int32_t np = 0;
    for (int32_t e = 0; e < DSM_MAX_EFFECTORS; ++e) {
        c->goal_approach[e] = 0;
        c->approach_contact[e] = 0;
    }
    c->approach_c0 = 1;
    c->approach_c1 = 1;
    c->approach_r_out = 0;
    for (int32_t e = 0; e < md->E; ++e) {
        /* the chain c_1 .. c_L, root to eff_joint[e] */
        int32_t chain[DSM_MAX_JOINTS], L = 0;
        for (int32_t j = md->eff_joint[e]; j >= 0 && L < DSM_MAX_JOINTS; j = md->parent[j]) {
            chain[L++] = j;
        }
        for (int32_t i = 0; i < L / 2; ++i) {
            const int32_t t = chain[i];
            chain[i] = chain[L - 1 - i];
            chain[L - 1 - i] = t;
        }
        /* its segments (from, to, carrying joint): (c_{i−1} → c_i) with a translation, then the tip */
        int8_t seg[DSM_MAX_JOINTS + 1][3];
        int32_t ns = 0;
        for (int32_t i = 1; i < L; ++i) {
            const dsm_real *t = md->trans[chain[i]];
            if (t[0] != 0 || t[1] != 0 || t[2] != 0) {
                seg[ns][0] = (int8_t)chain[i - 1];
                seg[ns][1] = (int8_t)chain[i];
                seg[ns][2] = (int8_t)chain[i - 1];
                ++ns;
            }
        }
        const dsm_real *tip = md->tip[e];
        if (L > 0 && (tip[0] != 0 || tip[1] != 0 || tip[2] != 0)) {
            seg[ns][0] = (int8_t)chain[L - 1];
            seg[ns][1] = (int8_t)(-1 - e);
            seg[ns][2] = (int8_t)chain[L - 1];
            ++ns;
        }
        for (int32_t s = ns > links ? ns - links : 0; s < ns; ++s) {
            for (int32_t j = 1; j <= DSM_AVOID_POINTS_PER_LINK && np < DSM_MAX_CONTROL_POINTS; ++j) {
                dsm_control_point *cp = &c->points[np++];
                cp->from = seg[s][0];
                cp->to = seg[s][1];
                cp->joint = seg[s][2];
                cp->hand = (int8_t)(seg[s][1] < 0 && j == DSM_AVOID_POINTS_PER_LINK);
                cp->f = (dsm_real)j / (dsm_real)DSM_AVOID_POINTS_PER_LINK;
            }
        }
    }
    c->n_points = np;
    c->n_obstacles = 0;
    c->obs_moving = 0;
    c->avoid_run = 0;
    c->avoid_stage = NULL;
    c->avoid_goal = NULL;
    dsm_avoid_clear(c);
}

/* A ball that holds the obstacle: centre b[0..2], radius b[3], rounded up (relative 2^-10, plus 1 µm) so that
 * ‖x − b‖ − b[3] stays below d(x) whatever the rounding (inside a convex shape, the ball of radius |d| around
 * x lies in the shape, so the bound holds there too). */
static void obstacle_ball(const dsm_obstacle *o, dsm_real *b)
{
    const dsm_real *p = o->p, *h = o->size;
    dsm_real r;
    for (int i = 0; i < 3; ++i) {
        b[i] = p[i];
    }
    if (o->shape == DSM_SHAPE_BOX) {
        r = DSM_SQRT(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
    } else if (o->shape == DSM_SHAPE_CYLINDER) {
        const dsm_real hh = DSM_R(0.5) * h[1];
        b[2] = p[2] + hh;
        r = DSM_SQRT(h[0] * h[0] + hh * hh);
    } else if (o->shape == DSM_SHAPE_CAPSULE) {
        dsm_real ee = 0;
        for (int i = 0; i < 3; ++i) {
            const dsm_real e = o->q[i] - p[i];
            b[i] = p[i] + DSM_R(0.5) * e;
            ee += e * e;
        }
        r = DSM_R(0.5) * DSM_SQRT(ee) + h[0];
    } else {
        r = h[0];
    }
    b[3] = r * (DSM_R(1.0) + DSM_R(0.0009765625)) + DSM_R(1e-6);
}

/* ‖x − b‖ < b[4] (a link point's radius) or b[5] (a hand point's) leaves η > 0 possible; farther, η = 0:
 * b[4 + hand] = b[3] + radius + margin + influence. */
static void ball_reach(const dsm_controller_config *cfg, dsm_real *b)
{
    const dsm_real reach = cfg->avoid_margin + cfg->avoid_influence;
    b[4] = b[3] + cfg->link_radius + reach;
    b[5] = b[3] + cfg->hand_radius + reach;
}

dsm_status dsm_controller_set_obstacles(dsm_controller *c, const dsm_obstacle *obs, int32_t count)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (count < 0 || count > DSM_MAX_OBSTACLES || (count > 0 && (obs == NULL || c->model->m == 0))) {
        return DSM_E_ARG;
    }
    for (int32_t k = 0; k < count; ++k) {
        const dsm_status st = dsm_obstacle_check(&obs[k]);
        if (st != DSM_OK) {
            return st;
        }
    }
    int32_t moving = 0;
    uint32_t grasp = 0;
    if (count > 0) {
        memcpy(c->obstacles, obs, (size_t)count * sizeof obs[0]);
    }
    for (int32_t k = 0; k < count; ++k) {
        grasp |= (uint32_t)((obs[k].flags & DSM_OBSTACLE_GRASP_TARGET) != 0u) << k;
        yaw_cos_sin(&obs[k], &c->obs_cos[k], &c->obs_sin[k]);
        obstacle_ball(&obs[k], c->obs_bound[k]);
        ball_reach(&c->cfg, c->obs_bound[k]);
        moving |= obs[k].v[0] != 0 || obs[k].v[1] != 0 || obs[k].v[2] != 0;
    }
    c->n_obstacles = count;
    c->obs_moving = moving;
    c->obs_all_mask = count > 0 ? 0xFFFFFFFFu >> (32 - count) : 0u;
    c->obs_hand_mask = c->obs_all_mask & ~grasp;
    (void)dsm_avoid_goal(c);
    c->avoid_run = count > 0; /* with avoid = 0 the stage only measures the clearance */
    c->avoid_stage = count > 0 ? dsm_avoid_stage : NULL;
    c->avoid_goal = count > 0 ? dsm_avoid_goal : NULL;
    c->avoid_active = 0;
    c->min_clearance = (dsm_real)INFINITY;
    return DSM_OK;
}

int dsm_avoid_goal(dsm_controller *c)
{
    int blocked = 0;
    dsm_approx_sincos(c->cfg.approach_angle, NULL, &c->approach_c0);
    dsm_approx_sincos(c->cfg.approach_angle + DSM_APPROACH_FADE_ANGLE, NULL, &c->approach_c1);
    c->approach_r_out = c->cfg.approach_radius * (DSM_R(1.0) + DSM_APPROACH_FADE_RADIUS);
    for (int32_t i = 0; i < c->n_points; ++i) {
        const dsm_control_point *cp = &c->points[i];
        if (!cp->hand) {
            continue;
        }
        const int32_t e = -1 - cp->to;
        const dsm_real *x = c->g2 + 3 * e;
        c->goal_approach[e] = 0;
        c->approach_contact[e] = 0;
        for (int32_t k = 0; k < c->n_obstacles; ++k) {
            const dsm_obstacle *o = &c->obstacles[k];
            const dsm_real d = obstacle_sdf(o, c->obs_cos[k], c->obs_sin[k], x, NULL);
            const dsm_real delta = (d - c->cfg.hand_radius) - c->cfg.avoid_margin;
            if ((o->flags & DSM_OBSTACLE_GRASP_TARGET) != 0u) {
                /* the goal on a grasp target (within hand_radius + margin of it): the approach funnel acts,
                 * standing aside within the contact distance ℓ_c = max(0, hand_radius − d) of the goal */
                c->goal_clear[e][k] = (dsm_real)INFINITY;
                if (delta <= 0) {
                    const dsm_real lc = c->cfg.hand_radius - d;
                    c->goal_approach[e] = 1;
                    c->approach_contact[e] = lc > c->approach_contact[e] ? lc : c->approach_contact[e];
                }
                continue;
            }
            c->goal_clear[e][k] = delta;
            blocked |= delta < 0;
        }
    }
    return blocked;
}

/* ---- the stage ------------------------------------------------------------------------------------------ */

_Static_assert(DSM_MAX_OBSTACLES <= 32, "the stage keeps one bit per obstacle in a uint32_t");

/* |x − b| − r for the ball b (centre, radius) */
DSM_INLINE dsm_real ball_gap(const dsm_real *x, const dsm_real *b)
{
    const dsm_real bx = x[0] - b[0], by = x[1] - b[1], bz = x[2] - b[2];
    return DSM_SQRT(bx * bx + by * by + bz * bz) - b[3];
}

/* 1 when ‖x − b‖ < reach (squares compared: no root) */
DSM_INLINE int ball_within(const dsm_real *x, const dsm_real *b, dsm_real reach)
{
    const dsm_real bx = x[0] - b[0], by = x[1] - b[1], bz = x[2] - b[2];
    return bx * bx + by * by + bz * bz < reach * reach;
}

/* Khansari's modulation (docs/numerics.md §8, "The modulation of one point"), in two parts. The weights: over
 * the obstacles of the mask cons with their distances delta and influence distances dinf (δ_inf, or a hand
 * point's goal-aware D_k), ν_k = ω_k η_k into nu; returns the mask of those with ν_k > 0 (0: not active). */
DSM_INLINE uint32_t weights_body(const dsm_controller *c, uint32_t cons, const dsm_real *delta, const dsm_real *dinf,
                                 dsm_real *nu)
{
    const int32_t no = c->n_obstacles;
    dsm_real hp[DSM_MAX_OBSTACLES];
    uint32_t mod = 0;
    for (int32_t k = 0; k < no; ++k) {
        hp[k] = dsm_max_r(delta[k], 0); /* δ⁺ */
    }
    for (int32_t k = 0; k < no; ++k) {
        /* Γ = 1 + δ⁺/D, η = (1 − min(Γ − 1, 1))², ν = ω η, ω = Π_{i ≠ k} δ⁺_i / (δ⁺_k + δ⁺_i), ω = 1 where δ⁺_k = 0
         * (on or inside the inflated surface) */
        const dsm_real hk = hp[k];
        const dsm_real g = DSM_R(1.0) + hk / dinf[k];
        const dsm_real t = DSM_R(1.0) - dsm_min_r(g - DSM_R(1.0), 1);
        if ((cons >> k & 1u) == 0u || !(t > 0)) {
            continue;
        }
        dsm_real om = 1;
        if (hk > 0) {
            for (int32_t i = 0; i < no; ++i) {
                if (i != k && (cons >> i & 1u) != 0u) {
                    om *= hp[i] / (hk + hp[i]);
                }
            }
        }
        nu[k] = om * (t * t);
        mod |= (uint32_t)(nu[k] > 0) << k;
    }
    return mod;
}

/* The modulation of the velocity u (m per tick) by the obstacles of the mask mod (weights nu, normals nrm):
 * ũ into um; returns 1 when some obstacle changed the relative velocity (the point is active). */
DSM_INLINE int apply_body(const dsm_controller *c, uint32_t mod, const dsm_real *nu, const dsm_real (*nrm)[3],
                          const dsm_real *u, dsm_real *um)
{
    const int32_t no = c->n_obstacles;
    /* v̄ = Σ ν_k v_k·tick, w = u − v̄ */
    dsm_real vb[3] = {0, 0, 0}, w[3] = {u[0], u[1], u[2]};
    if (c->obs_moving) {
        const dsm_real tick = c->model->tick;
        for (int32_t k = 0; k < no; ++k) {
            if ((mod >> k & 1u) != 0u) {
                for (int i = 0; i < 3; ++i) {
                    vb[i] = vb[i] + nu[k] * c->obstacles[k].v[i] * tick;
                }
            }
        }
        for (int i = 0; i < 3; ++i) {
            w[i] = u[i] - vb[i];
        }
    }
    int active = 0;
    for (int32_t k = 0; k < no; ++k) {
        if ((mod >> k & 1u) == 0u) {
            continue;
        }
        const dsm_real *n = nrm[k];
        const dsm_real a = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
        if (!(a < 0)) {
            continue; /* moving away or tangentially: no modulation */
        }
        const dsm_real ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        const dsm_real cn = (DSM_R(1.0) - nu[k]) * a;
        const dsm_real ct = DSM_R(1.0) + nu[k] * (a * a) / ww;
        for (int i = 0; i < 3; ++i) {
            w[i] = cn * n[i] + ct * (w[i] - a * n[i]);
        }
        active = 1;
    }
    for (int i = 0; i < 3; ++i) {
        um[i] = w[i] + vb[i];
    }
    return active;
}

/* The approach funnel (docs/numerics.md §8) of a hand point at p with goal g (contact distance lc) on its
 * velocity u (m per tick, in place): with e = p − g, ℓ = ‖e‖, ĝ = e/ℓ, c = ĝ_z, ν = s(c)·q(ℓ)·q_c(ℓ); when the
 * point moves towards the goal (a = ⟨ĝ, u⟩ < 0) with ν > 0, u ← u − ν a (ĝ + ê), ê the unit direction towards
 * the cone's axis tangent to the sphere about g. Returns 1 when u changed. */
DSM_INLINE int approach_funnel(const dsm_controller *c, const dsm_real *p, const dsm_real *g, dsm_real lc, dsm_real *u)
{
    const dsm_real radius = c->cfg.approach_radius;
    const dsm_real r_out = c->approach_r_out;
    const dsm_real e0 = p[0] - g[0], e1 = p[1] - g[1], e2 = p[2] - g[2];
    const dsm_real l2 = e0 * e0 + e1 * e1 + e2 * e2;
    if (!(l2 > 0 && l2 < r_out * r_out)) {
        return 0;
    }
    const dsm_real ell = dsm_sqrt_pos(l2);
    const dsm_real h0 = e0 / ell, h1 = e1 / ell, h2 = e2 / ell;
    const dsm_real cz = h2, c0 = c->approach_c0, c1 = c->approach_c1;
    if (!(cz < c0)) {
        return 0; /* inside the cone */
    }
    dsm_real sv = 1, qv = 1;
    if (!(cz <= c1)) {
        const dsm_real ts = DSM_R(1.0) - (cz - c1) / (c0 - c1);
        sv = ts * ts;
    }
    if (!(ell <= radius)) {
        const dsm_real tq = DSM_R(1.0) - (ell - radius) / (r_out - radius);
        qv = tq * tq;
    }
    if (ell < lc) {
        const dsm_real r_in = lc * (DSM_R(1.0) - DSM_APPROACH_CONTACT_FADE);
        if (!(ell > r_in)) {
            return 0; /* the hand touches the target: the funnel stands aside */
        }
        const dsm_real ti = (ell - r_in) / (lc - r_in);
        qv = qv * (ti * ti);
    }
    const dsm_real nu = sv * qv;
    const dsm_real a = (h0 * u[0] + h1 * u[1]) + h2 * u[2];
    if (!(a < 0 && nu > 0)) {
        return 0;
    }
    dsm_real t0 = -cz * h0, t1 = -cz * h1, t2 = DSM_R(1.0) - cz * h2;
    const dsm_real tn = DSM_SQRT((t0 * t0 + t1 * t1) + t2 * t2);
    if (tn < DSM_APPROACH_AXIS_EPS) {
        t0 = 1;
        t1 = 0;
        t2 = 0;
    } else {
        t0 = t0 / tn;
        t1 = t1 / tn;
        t2 = t2 / tn;
    }
    const dsm_real k = nu * a;
    u[0] = u[0] - k * (h0 + t0);
    u[1] = u[1] - k * (h1 + t1);
    u[2] = u[2] - k * (h2 + t2);
    return 1;
}

static uint32_t weights(const dsm_controller *c, uint32_t cons, const dsm_real *delta, const dsm_real *dinf,
                        dsm_real *nu)
{
    return weights_body(c, cons, delta, dinf, nu);
}

static int apply(const dsm_controller *c, uint32_t mod, const dsm_real *nu, const dsm_real (*nrm)[3], const dsm_real *u,
                 dsm_real *um)
{
    return apply_body(c, mod, nu, nrm, u, um);
}

/* The segment A → B of control point cp at this tick's frames. */
DSM_INLINE void segment_ends(const dsm_controller *c, const dsm_control_point *cp, const dsm_real **A,
                             const dsm_real **B)
{
    *A = c->org[cp->from];
    *B = cp->to >= 0 ? c->org[cp->to] : c->xi_meas + 3 * (-1 - cp->to);
}

/* The smallest δ of the points the stage did not evaluate (every such δ is at least avoid_influence), where it
 * is below the smallest found (min_so_far): each point's δ exactly where the balls do not rule it out. */
static dsm_real far_clearance(const dsm_controller *c, const uint8_t *done, dsm_real min_so_far)
{
    dsm_real minc = min_so_far;
    for (int32_t ip = 0; ip < c->n_points; ++ip) {
        const dsm_control_point *cp = &c->points[ip];
        if (done[ip]) {
            continue;
        }
        const dsm_real *A, *B;
        segment_ends(c, cp, &A, &B);
        const dsm_real p[3] = {A[0] + cp->f * (B[0] - A[0]), A[1] + cp->f * (B[1] - A[1]),
                               A[2] + cp->f * (B[2] - A[2])};
        const dsm_real off = (cp->hand ? c->cfg.hand_radius : c->cfg.link_radius) + c->cfg.avoid_margin;
        for (int32_t k = 0; k < c->n_obstacles; ++k) {
            const dsm_obstacle *o = &c->obstacles[k];
            if ((cp->hand && (o->flags & DSM_OBSTACLE_GRASP_TARGET) != 0u) ||
                !(ball_gap(p, c->obs_bound[k]) - off < minc)) {
                continue;
            }
            const dsm_real rc = cp->hand ? c->cfg.hand_radius : c->cfg.link_radius;
            minc = dsm_min_r(minc, (obstacle_sdf(o, c->obs_cos[k], c->obs_sin[k], p, NULL) - rc) - c->cfg.avoid_margin);
        }
    }
    return minc;
}

#if !defined(__OPTIMIZE_SIZE__)
/* L Lᵀ = A (packed lower triangle, in place) and A x = b (x = b on entry): dsm_chol_factor_packed and
 * dsm_chol_solve_packed, inline so that a constant n unrolls them (where size counts, those two are called). */
DSM_INLINE dsm_status chol_solve(dsm_real *ap, const int32_t n, dsm_real *x)
{
    dsm_real *lj = ap;
    for (int32_t j = 0; j < n; lj += ++j) {
        dsm_real sj = lj[j];
        for (int32_t k = 0; k < j; ++k) {
            sj -= lj[k] * lj[k];
        }
        if (!(sj > 0) || !DSM_ISFINITE(sj)) {
            return DSM_E_NOT_SPD;
        }
        const dsm_real ljj = dsm_sqrt_pos(sj);
        lj[j] = ljj;
        dsm_real *li = lj + j + 1;
        for (int32_t i = j + 1; i < n; li += ++i) {
            dsm_real t = li[j];
            for (int32_t k = 0; k < j; ++k) {
                t -= li[k] * lj[k];
            }
            li[j] = t / ljj;
        }
    }
    const dsm_real *li = ap;
    for (int32_t i = 0; i < n; li += ++i) {
        dsm_real t = x[i];
        for (int32_t k = 0; k < i; ++k) {
            t -= li[k] * x[k];
        }
        x[i] = t / li[i];
    }
    for (int32_t i = n - 1; i >= 0; --i) {
        dsm_real t = x[i];
        for (int32_t k = i + 1; k < n; ++k) {
            t -= ap[PACKED(k) + i] * x[k];
        }
        x[i] = t / ap[PACKED(i) + i];
    }
    return DSM_OK;
}
#endif

#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
/* The shipped shape's copies of the stage's matrix parts (n = DSM_FAST_JOINTS, m = DSM_FAST_TASK): the same
 * operations in the same order as the loops of stage_sized, every loop unrolled, the matrices in registers. */
enum { FX_N = DSM_FAST_JOINTS, FX_M = DSM_FAST_TASK };

/* J_c (column a_j × (p − o_j) for the joints of the mask anc, 0 elsewhere) and u = J_c θ̇⁰, as in stage_sized */
DSM_INLINE void point_jacobian_fx(const dsm_controller *c, uint32_t anc, const dsm_real *p, const dsm_real *th0,
                                  dsm_real (*jc)[DSM_MAX_JOINTS], dsm_real *u)
{
    DSM_UNROLL
    for (int32_t j = 0; j < FX_N; ++j) {
        if ((anc >> j & 1u) != 0u) {
            const dsm_real *a = c->axes[j], *o = c->org[j];
            const dsm_real b0 = p[0] - o[0], b1 = p[1] - o[1], b2 = p[2] - o[2];
            jc[0][j] = a[1] * b2 - a[2] * b1;
            jc[1][j] = a[2] * b0 - a[0] * b2;
            jc[2][j] = a[0] * b1 - a[1] * b0;
        } else {
            jc[0][j] = 0;
            jc[1][j] = 0;
            jc[2][j] = 0;
        }
    }
    DSM_UNROLL
    for (int r = 0; r < 3; ++r) {
        dsm_real t = 0;
        DSM_UNROLL
        for (int32_t j = 0; j < FX_N; ++j) {
            t += jc[r][j] * th0[j];
        }
        u[r] = t;
    }
}

_Static_assert(DSM_FAST_TASK == 3, "the shipped shape's task rows are its one hand's");

/* 1: an active hand point's share enters the weighted solve through the task rows (weighted_solve_fx). Double
 * only: in float, W_x + κ keeps W_x to the precision of κ and the C runtime drifts further from the reference
 * (measured on the bucket scenes of tests/test_obstacle_parity.py: 5.6e-5 of the range against 4.1e-5). */
#if defined(DSM_REAL_FLOAT)
#define STAGE_HAND_ROWS 0
#else
#define STAGE_HAND_ROWS 1
#endif

/* (A + κ S) x = b + κ s, A = W_θ + Jᵀ W_x J, b = W_θ θ̇^d + Jᵀ W_x ẋ^d, by Cholesky (as chol_solve). hum: NULL,
 * or the modulated velocity ũ of the hand point when it is active, whose J_c is the task Jacobian J (one hand):
 * its share κ Jᵀ J of κ S and κ Jᵀ ũ of κ s then enter as the weights W_x + κ and the task term W_x ẋ^d + κ ũ
 * (the same sums, rounded once less), not through S and s. */
DSM_INLINE dsm_status weighted_solve_fx(const dsm_controller *c, const dsm_real *S, const dsm_real *s,
                                        const dsm_real *hum, dsm_real *x)
{
    const dsm_real *J = c->jac, *wt = c->w + FX_M, *xd = c->xi_dot_d;
    const dsm_real kappa = c->cfg.avoid_gain;
    dsm_real a[FX_N][FX_N], wv[FX_M], wx[FX_M];
    DSM_UNROLL
    for (int32_t r = 0; r < FX_M; ++r) {
        wx[r] = hum != NULL ? c->w[r] + kappa : c->w[r];
    }
    DSM_UNROLL
    for (int32_t j = 0; j < FX_N; ++j) {
        DSM_UNROLL
        for (int32_t r = 0; r < FX_M; ++r) {
            wv[r] = wx[r] * J[r * FX_N + j];
        }
        DSM_UNROLL
        for (int32_t i = j; i < FX_N; ++i) {
            dsm_real t = 0;
            DSM_UNROLL
            for (int32_t r = 0; r < FX_M; ++r) {
                t += J[r * FX_N + i] * wv[r];
            }
            a[i][j] = (i == j ? wt[i] + t : t) + kappa * S[PACKED(i) + j];
        }
    }
    DSM_UNROLL
    for (int32_t r = 0; r < FX_M; ++r) {
        wv[r] = hum != NULL ? c->w[r] * xd[r] + kappa * hum[r] : c->w[r] * xd[r];
    }
    dsm_real y[FX_N];
    DSM_UNROLL
    for (int32_t i = 0; i < FX_N; ++i) {
        dsm_real t = 0;
        DSM_UNROLL
        for (int32_t r = 0; r < FX_M; ++r) {
            t += J[r * FX_N + i] * wv[r];
        }
        y[i] = (wt[i] * xd[FX_M + i] + t) + kappa * s[i];
    }
    DSM_UNROLL
    for (int32_t j = 0; j < FX_N; ++j) {
        dsm_real sj = a[j][j];
        DSM_UNROLL
        for (int32_t k = 0; k < j; ++k) {
            sj -= a[j][k] * a[j][k];
        }
        if (!(sj > 0) || !DSM_ISFINITE(sj)) {
            return DSM_E_NOT_SPD;
        }
        const dsm_real ljj = dsm_sqrt_pos(sj);
        a[j][j] = ljj;
        DSM_UNROLL
        for (int32_t i = j + 1; i < FX_N; ++i) {
            dsm_real t = a[i][j];
            DSM_UNROLL
            for (int32_t k = 0; k < j; ++k) {
                t -= a[i][k] * a[j][k];
            }
            a[i][j] = t / ljj;
        }
    }
    DSM_UNROLL
    for (int32_t i = 0; i < FX_N; ++i) {
        dsm_real t = y[i];
        DSM_UNROLL
        for (int32_t k = 0; k < i; ++k) {
            t -= a[i][k] * y[k];
        }
        y[i] = t / a[i][i];
    }
    DSM_UNROLL
    for (int32_t i = FX_N - 1; i >= 0; --i) {
        dsm_real t = y[i];
        DSM_UNROLL
        for (int32_t k = i + 1; k < FX_N; ++k) {
            t -= a[k][i] * y[k];
        }
        y[i] = t / a[i][i];
    }
    DSM_UNROLL
    for (int32_t i = 0; i < FX_N; ++i) {
        if (!DSM_ISFINITE(y[i])) {
            return DSM_E_NONFINITE;
        }
        x[i] = y[i];
    }
    return DSM_OK;
}
#endif

/* The stage for n joints and m task coordinates (constants in the shipped shape's copy): per link segment, the
 * obstacles whose balls come within the influence distance of the segment's ball; per point of such a segment
 * those that come within it of the point; a point near some obstacle gets every δ exactly, its Jacobian, u,
 * the modulation, and when active its share of S = Σ J_cᵀ J_c and s = Σ J_cᵀ ũ; then the weighted solve. */
DSM_INLINE dsm_status stage_sized(dsm_controller *c, const int32_t n, const int32_t m, const int fixed)
{
    const dsm_model *md = c->model;
    const dsm_controller_config *cfg = &c->cfg;
    const int32_t no = c->n_obstacles, np = c->n_points;
    const dsm_real infl = cfg->avoid_influence, margin = cfg->avoid_margin;
    const int hand_wider = cfg->hand_radius > cfg->link_radius;
    dsm_real *th0 = c->dtheta_eq21;
    memcpy(th0, c->dtheta_raw, (size_t)n * sizeof *th0); /* distinct fields (a loop compiles to memmove) */
#if defined(__OPTIMIZE_SIZE__)
    dsm_real *S = c->avoid_S, *s = c->avoid_s; /* where size counts: in the struct, the tick's stack stays small */
    uint8_t *done = c->avoid_done;
#else
    dsm_real S[PACKED(DSM_MAX_JOINTS)], s[DSM_MAX_JOINTS]; /* on the stack: no aliasing with the struct's fields */
    uint8_t done[DSM_MAX_CONTROL_POINTS];
#endif
    int32_t active = 0;
    dsm_real minc = (dsm_real)INFINITY;
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
    dsm_real hum[3] = {0, 0, 0}; /* the active hand point's ũ (shipped shape, STAGE_HAND_ROWS) */
    int hand_on = 0;
#endif
    for (int32_t i = 0; i < PACKED(n); ++i) {
        S[i] = 0;
    }
    for (int32_t i = 0; i < n; ++i) {
        s[i] = 0;
    }
    for (int32_t ip = 0; ip < np; ip += DSM_AVOID_POINTS_PER_LINK) {
        /* the segment's ball (centre, half length rounded up) against the obstacles' balls */
        const dsm_real *A, *B;
        segment_ends(c, &c->points[ip], &A, &B);
        const dsm_real e[3] = {B[0] - A[0], B[1] - A[1], B[2] - A[2]};
        const dsm_real mid[3] = {A[0] + DSM_R(0.5) * e[0], A[1] + DSM_R(0.5) * e[1], A[2] + DSM_R(0.5) * e[2]};
        const dsm_real half =
            DSM_R(0.5) * DSM_SQRT(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) * (DSM_R(1.0) + DSM_R(0.0009765625)) +
            DSM_R(1e-6);
        uint32_t seg = 0; /* the obstacles that may come within the influence of some point of the segment */
        for (int32_t k = 0; k < no; ++k) {
            seg |= (uint32_t)ball_within(mid, c->obs_bound[k], c->obs_bound[k][4 + hand_wider] + half) << k;
        }
        for (int32_t j = 0; j < DSM_AVOID_POINTS_PER_LINK; ++j) {
            done[ip + j] = 0;
        }
        /* the tip segment of a hand whose goal is on a grasp target: its hand point may lie in the funnel */
        const dsm_control_point *last = &c->points[ip + DSM_AVOID_POINTS_PER_LINK - 1];
        const dsm_real *fgoal = NULL;
        if (last->hand && cfg->avoid && cfg->approach_radius > 0 && c->goal_approach[-1 - last->to]) {
            const dsm_real *g = c->g2 + 3 * (-1 - last->to);
            fgoal = ball_within(mid, g, c->approach_r_out + half) ? g : NULL;
        }
        if (seg == 0u && fgoal == NULL) {
            continue;
        }
        for (int32_t jp = 0; jp < DSM_AVOID_POINTS_PER_LINK; ++jp) {
            const dsm_control_point *cp = &c->points[ip + jp];
            const dsm_real f = cp->f;
            const dsm_real p[3] = {A[0] + f * e[0], A[1] + f * e[1], A[2] + f * e[2]};
            const dsm_real rc = cp->hand ? cfg->hand_radius : cfg->link_radius;
            const uint32_t cons = cp->hand ? c->obs_hand_mask : c->obs_all_mask;
            uint32_t near = 0;
            for (int32_t k = 0; k < no; ++k) {
                if ((seg & cons) >> k & 1u) {
                    near |= (uint32_t)ball_within(p, c->obs_bound[k], c->obs_bound[k][4 + cp->hand]) << k;
                }
            }
            const dsm_real *pg = cp->hand ? fgoal : NULL; /* the funnel's goal for this point, if any */
            if (near == 0u && pg == NULL) {
                continue; /* η = 0 for every obstacle and no funnel: not active */
            }
            /* every δ of the obstacles the point avoids (cons), the normals where the ball is near (η > 0 only
             * there), and the influence distance D of each: δ_inf, or for a hand point the goal-aware one (§8):
             * with the goal's clearance δ^g (c->goal_clear, from set_goal / set_obstacles) and
             * ρ = min(‖p − g‖/δ_inf, 1), D = δ^g + (δ_inf − δ^g)·ρ where 0 < δ^g < δ_inf; D ≤ δ_inf, so the balls
             * stay valid */
            dsm_real delta[DSM_MAX_OBSTACLES], nrm[DSM_MAX_OBSTACLES][3], dinf[DSM_MAX_OBSTACLES],
                nu[DSM_MAX_OBSTACLES];
            dsm_real rho = 1;
            const dsm_real *dgoal = NULL;
            if (cp->hand && cfg->avoid) {
                const int32_t eff = -1 - cp->to;
                const dsm_real *g = c->g2 + 3 * eff;
                const dsm_real g0 = p[0] - g[0], g1 = p[1] - g[1], g2 = p[2] - g[2];
                rho = dsm_min_r(DSM_SQRT(g0 * g0 + g1 * g1 + g2 * g2) / infl, DSM_R(1.0));
                dgoal = c->goal_clear[eff];
            }
            done[ip + jp] = 1;
            for (int32_t k = 0; k < no; ++k) {
                delta[k] = (dsm_real)INFINITY;
                dinf[k] = infl;
                nu[k] = 0;
                if ((cons >> k & 1u) != 0u) {
                    const dsm_obstacle *o = &c->obstacles[k];
                    dsm_real *nk = (near >> k & 1u) != 0u ? nrm[k] : NULL;
                    const dsm_real d = fixed ? sdf_body(o, c->obs_cos[k], c->obs_sin[k], p, nk)
                                             : obstacle_sdf(o, c->obs_cos[k], c->obs_sin[k], p, nk);
                    delta[k] = (d - rc) - margin;
                    minc = dsm_min_r(minc, delta[k]);
                    if (dgoal != NULL && dgoal[k] > 0 && dgoal[k] < infl) {
                        dinf[k] = dgoal[k] + (infl - dgoal[k]) * rho;
                    }
                }
            }
            if (!cfg->avoid) {
                continue; /* avoidance off: the clearance only */
            }
            const uint32_t mod = fixed ? weights_body(c, cons, delta, dinf, nu) : weights(c, cons, delta, dinf, nu);
            if (mod == 0u && pg == NULL) {
                continue;
            }
            /* J_c: column a_j × (p − o_j) for the carrying joint and every joint above it, 0 elsewhere; u = J_c θ̇⁰ */
            dsm_real jc[3][DSM_MAX_JOINTS], u[3], um[3];
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
            if (fixed && cp->hand) {
                /* a hand point lies on its effector (f = 1 on the tip segment; p = A + (B − A) is B up to
                 * rounding): its J_c is the tick's task Jacobian of that effector */
                const dsm_real *jt = c->jac + 3 * (-1 - cp->to) * DSM_FAST_JOINTS;
                for (int r = 0; r < 3; ++r) {
                    dsm_real t = 0;
                    for (int32_t j = 0; j < DSM_FAST_JOINTS; ++j) {
                        jc[r][j] = jt[r * DSM_FAST_JOINTS + j];
                        t += jc[r][j] * th0[j];
                    }
                    u[r] = t;
                }
            } else if (fixed) {
                /* the carrying joints: 0 .. cp->joint on a serial chain (the parent of i is i − 1) */
                uint32_t anc = 0;
                if (md->fk_path != DSM_FK_GENERAL) {
                    anc = (2u << cp->joint) - 1u;
                } else {
                    for (int32_t j = cp->joint; j >= 0; j = md->parent[j]) {
                        anc |= 1u << j;
                    }
                }
                point_jacobian_fx(c, anc, p, th0, jc, u);
            } else
#endif
            {
                for (int32_t j = 0; j < n; ++j) {
                    jc[0][j] = 0;
                    jc[1][j] = 0;
                    jc[2][j] = 0;
                }
                for (int32_t j = cp->joint; j >= 0; j = md->parent[j]) {
                    const dsm_real *a = c->axes[j], *o = c->org[j];
                    const dsm_real b0 = p[0] - o[0], b1 = p[1] - o[1], b2 = p[2] - o[2];
                    jc[0][j] = a[1] * b2 - a[2] * b1;
                    jc[1][j] = a[2] * b0 - a[0] * b2;
                    jc[2][j] = a[0] * b1 - a[1] * b0;
                }
                for (int r = 0; r < 3; ++r) {
                    dsm_real t = 0;
                    for (int32_t j = 0; j < n; ++j) {
                        t += jc[r][j] * th0[j];
                    }
                    u[r] = t;
                }
            }
            /* the approach funnel first, then the obstacles modulate its result */
            const int funneled = pg != NULL && approach_funnel(c, p, pg, c->approach_contact[-1 - last->to], u);
            const dsm_real(*cn)[3] = (const dsm_real(*)[3])nrm;
            const int modded = fixed ? apply_body(c, mod, nu, cn, u, um) : apply(c, mod, nu, cn, u, um);
            if (!(modded || funneled)) {
                continue;
            }
            ++active;
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
            if (STAGE_HAND_ROWS && fixed && cp->hand) { /* J_c is the task Jacobian: into the task rows */
                hum[0] = um[0];
                hum[1] = um[1];
                hum[2] = um[2];
                hand_on = 1;
                continue;
            }
#endif
            dsm_real *si = S;
            for (int32_t i = 0; i < n; si += ++i) {
                const dsm_real j0 = jc[0][i], j1 = jc[1][i], j2 = jc[2][i];
                for (int32_t k = 0; k <= i; ++k) {
                    si[k] += (j0 * jc[0][k] + j1 * jc[1][k]) + j2 * jc[2][k];
                }
                s[i] += (j0 * um[0] + j1 * um[1]) + j2 * um[2];
            }
        }
    }
    /* every point not evaluated has δ >= avoid_influence: only needed when nothing nearer was found */
    c->min_clearance = minc < infl ? minc : far_clearance(c, done, minc);
    c->avoid_active = active;
    if (active == 0) {
        return DSM_OK; /* θ̇* = θ̇⁰ bit for bit */
    }
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
    if (fixed) {
        return weighted_solve_fx(c, S, s, hand_on ? hum : NULL, c->dtheta_raw);
    }
#endif
    /* (A + κ S) θ̇* = b + κ s, A = W_θ + Jᵀ W_x J, b = W_θ θ̇^d + Jᵀ W_x ẋ^d */
    const dsm_real *J = c->jac, *wx = c->w, *wt = c->w + m, *xd = c->xi_dot_d;
    const dsm_real kappa = cfg->avoid_gain;
    dsm_real *x = c->dtheta_raw, wv[DSM_MAX_TASK];
    for (int32_t j = 0; j < n; ++j) { /* column j of the lower triangle: A_ij, i >= j */
        for (int32_t r = 0; r < m; ++r) {
            wv[r] = wx[r] * J[r * n + j];
        }
        for (int32_t i = j; i < n; ++i) {
            dsm_real t = 0;
            for (int32_t r = 0; r < m; ++r) {
                t += J[r * n + i] * wv[r];
            }
            S[PACKED(i) + j] = (i == j ? wt[i] + t : t) + kappa * S[PACKED(i) + j];
        }
    }
    for (int32_t r = 0; r < m; ++r) {
        wv[r] = wx[r] * xd[r];
    }
    for (int32_t i = 0; i < n; ++i) {
        dsm_real t = 0;
        for (int32_t r = 0; r < m; ++r) {
            t += J[r * n + i] * wv[r];
        }
        x[i] = (wt[i] * xd[m + i] + t) + kappa * s[i];
    }
#if defined(__OPTIMIZE_SIZE__)
    dsm_status st = dsm_chol_factor_packed(S, n);
    if (st == DSM_OK) {
        st = dsm_chol_solve_packed(S, n, x);
    }
#else
    const dsm_status st = chol_solve(S, n, x);
#endif
    if (st != DSM_OK) {
        return st;
    }
    for (int32_t i = 0; i < n; ++i) {
        if (!DSM_ISFINITE(x[i])) {
            return DSM_E_NONFINITE;
        }
    }
    return DSM_OK;
}

#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
static DSM_NOINLINE dsm_status stage_fixed(dsm_controller *c)
{
    return stage_sized(c, DSM_FAST_JOINTS, DSM_FAST_TASK, 1);
}
#endif

static DSM_NOINLINE dsm_status stage_general(dsm_controller *c) { return stage_sized(c, c->model->n, c->model->m, 0); }

dsm_status dsm_avoid_stage(dsm_controller *c)
{
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
    if (c->model->n == DSM_FAST_JOINTS && c->model->m == DSM_FAST_TASK) {
        return stage_fixed(c);
    }
#endif
    return stage_general(c);
}
