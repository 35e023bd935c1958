/* dsm_controller.c - the controller tick, goal setting and the goal IK (docs/numerics.md §5). */
#include "dsm/dsm_controller.h"
#include "dsm/dsm_dynamics.h"
#include "dsm/dsm_field.h"
#include "dsm/dsm_gmr.h"
#include "dsm/dsm_kinematics.h"
#include "dsm/dsm_linalg.h"
#include "dsm/dsm_modulation.h"
#include "dsm_avoid.h"
#include "dsm_fk.h"
#include "dsm_fixed.h"
#include "dsm_math.h"

/* the caller-owned structs stay small enough for static storage on a Cortex-M (defaults: ~9 KiB / ~1 KiB
 * in float); the maxima themselves are checked in dsm_types.h */
_Static_assert(sizeof(dsm_model) <= 64u * 1024u, "dsm_model too large: lower the DSM_MAX_* maxima");
_Static_assert(sizeof(dsm_controller) <= 16u * 1024u, "dsm_controller too large: lower the DSM_MAX_* maxima");

static int all_finite(const dsm_real *v, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        if (!DSM_ISFINITE(v[i])) {
            return 0;
        }
    }
    return 1;
}

DSM_INLINE void copy_r(dsm_real *dst, const dsm_real *src, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        dst[i] = src[i];
    }
}

DSM_INLINE void zero_r(dsm_real *dst, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        dst[i] = 0;
    }
}

static int cfg_valid(const dsm_controller_config *cfg)
{
    const dsm_modulation_mode *mode;
    return DSM_ISFINITE(cfg->alpha) && DSM_ISFINITE(cfg->beta) && DSM_ISFINITE(cfg->gamma0) && cfg->alpha > 0 &&
           cfg->beta > 0 && cfg->gamma0 >= 0 && dsm_modulation_get(cfg->modulation, &mode) == DSM_OK &&
           (cfg->clock == DSM_CLOCK_TIME || cfg->clock == DSM_CLOCK_PHASE) && DSM_ISFINITE(cfg->rho_full) &&
           cfg->rho_full > 0 && cfg->rho_full <= 1;
}

/* the avoidance stage's fields: avoid 0/1, avoid_links 0..DSM_MAX_JOINTS, lengths in [0, 10 m] (the influence
 * distance > 0), 0 < avoid_gain <= DSM_AVOID_GAIN_MAX, 0 < approach_angle <= DSM_APPROACH_ANGLE_MAX, all finite */
static int avoid_cfg_valid(const dsm_controller_config *cfg)
{
    const dsm_real len[4] = {cfg->avoid_margin, cfg->hand_radius, cfg->link_radius, cfg->approach_radius};
    int ok = (cfg->avoid == 0 || cfg->avoid == 1) && cfg->avoid_links >= 0 && cfg->avoid_links <= DSM_MAX_JOINTS &&
             cfg->avoid_influence > 0 && cfg->avoid_influence <= DSM_OBSTACLE_MAX_SIZE && cfg->avoid_gain > 0 &&
             cfg->avoid_gain <= DSM_AVOID_GAIN_MAX && cfg->approach_angle > 0 &&
             cfg->approach_angle <= DSM_APPROACH_ANGLE_MAX;
    for (int i = 0; i < 4; ++i) {
        ok &= len[i] >= 0 && len[i] <= DSM_OBSTACLE_MAX_SIZE;
    }
    return ok; /* NaN fails every comparison; ±inf fails the bounds */
}

dsm_status dsm_controller_config_default(const dsm_model *model, dsm_controller_config *cfg)
{
    if (model == NULL || cfg == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    cfg->alpha = model->alpha;
    cfg->beta = model->beta;
    cfg->gamma0 = model->gamma0;
    cfg->modulation = model->modulation;
    cfg->clock = model->clock;
    cfg->rho_full = model->rho_full;
    cfg->avoid = DSM_AVOID_ON;
    cfg->avoid_links = DSM_AVOID_LINKS;
    cfg->avoid_margin = DSM_AVOID_MARGIN;
    cfg->avoid_influence = DSM_AVOID_INFLUENCE;
    cfg->avoid_gain = DSM_AVOID_GAIN;
    cfg->hand_radius = DSM_AVOID_HAND_RADIUS;
    cfg->link_radius = DSM_AVOID_LINK_RADIUS;
    cfg->approach_radius = DSM_APPROACH_RADIUS;
    cfg->approach_angle = DSM_APPROACH_ANGLE;
    return DSM_OK;
}

dsm_status dsm_controller_init(dsm_controller *c, const dsm_model *model, const dsm_controller_config *cfg)
{
    if (c == NULL || model == NULL) {
        return DSM_E_ARG;
    }
    c->initialised = 0u;
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    dsm_controller_config use;
    if (cfg == NULL) {
        const dsm_status st = dsm_controller_config_default(model, &use);
        if (st != DSM_OK) {
            return st;
        }
    } else {
        use = *cfg;
    }
    if (!cfg_valid(&use) || !avoid_cfg_valid(&use)) {
        return DSM_E_ARG;
    }
    c->model = model;
    c->cfg = use;
    c->alpha = dsm_scale_gain(use.alpha, model->t_ref, model->T);
    c->beta = dsm_scale_gain(use.beta, model->t_ref, model->T);
    copy_r(c->g1, model->end, model->d);
    copy_r(c->g2, model->end, model->d);
    c->ik_residual = 0;
    c->error_count = 0u;
    c->field = NULL;
    c->field_lambda = DSM_R(1.0);
    dsm_avoid_init(c);
    c->initialised = DSM_CONTROLLER_INIT;
    return dsm_controller_reset(c);
}

dsm_status dsm_controller_reset(dsm_controller *c)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    const dsm_model *md = c->model;
    const int32_t d = md->d, n = md->n, m = md->m, K = md->K;
    const dsm_status st = dsm_clamp_joints(md, md->start + m, c->last_cmd);
    if (st != DSM_OK) {
        return st;
    }
    c->k = 0;
    c->phase = 0;
    c->dphase = 0;
    c->gamma = 0;
    c->tau = 0;
    copy_r(c->s1_xi, md->start, d);
    zero_r(c->s1_v, d);
    zero_r(c->s2_v, d);
    copy_r(c->path_xi, md->start, d);
    zero_r(c->path_v_prev, d);
    copy_r(c->theta_cmd, c->last_cmd, n);
    zero_r(c->prev_theta, n);
    zero_r(c->prev_step, n);
    zero_r(c->phase_lag, n);
    zero_r(c->dtheta, n);
    zero_r(c->dtheta_raw, n);
    zero_r(c->h, K);
    zero_r(c->xi_dot_o, d);
    zero_r(c->var, d);
    zero_r(c->w, d);
    zero_r(c->e, d);
    zero_r(c->xi_meas, d);
    zero_r(c->jac, m * n);
    zero_r(c->xi_dot_d, d);
    dsm_avoid_clear(c);
    c->last_status = DSM_OK;
    return DSM_OK;
}

dsm_status dsm_ik(const dsm_model *model, const dsm_real *x_goal, dsm_real *theta_out, dsm_real *residual)
{
    if (model == NULL || x_goal == NULL || theta_out == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    const int32_t n = model->n, m = model->m;
    if (m == 0) {
        return DSM_E_ARG;
    }
    if (!all_finite(x_goal, m)) {
        return DSM_E_NONFINITE;
    }
    const dsm_real *theta0 = model->end + m;
    const dsm_real lam = model->ik_mu + model->ik_damping;
    dsm_real th[DSM_MAX_JOINTS], x[DSM_MAX_TASK], r[DSM_MAX_TASK], J[DSM_MAX_TASK * DSM_MAX_JOINTS];
    dsm_real ap[DSM_MAX_JOINTS * (DSM_MAX_JOINTS + 1) / 2], step[DSM_MAX_JOINTS];
    copy_r(th, theta0, n);
    for (int32_t it = 0; it < model->ik_iters; ++it) {
        dsm_status st = dsm_fk_jacobian(model, th, x, J);
        if (st != DSM_OK) {
            return st;
        }
        for (int32_t i = 0; i < m; ++i) {
            r[i] = x_goal[i] - x[i];
        }
        /* A = JᵀJ + λI (lower triangle, packed by rows), b = Jᵀr − ik_mu·(θ − θ̄_T) */
        dsm_real *ai = ap;
        for (int32_t i = 0; i < n; ai += ++i) {
            for (int32_t j = 0; j <= i; ++j) {
                dsm_real s = 0;
                for (int32_t q = 0; q < m; ++q) {
                    s += J[q * n + i] * J[q * n + j];
                }
                ai[j] = s + (i == j ? lam : DSM_R(0.0));
            }
            dsm_real t = 0;
            for (int32_t q = 0; q < m; ++q) {
                t += J[q * n + i] * r[q];
            }
            step[i] = t - model->ik_mu * (th[i] - theta0[i]);
        }
        st = dsm_chol_factor_packed(ap, n);
        if (st == DSM_OK) {
            st = dsm_chol_solve_packed(ap, n, step);
        }
        if (st != DSM_OK) {
            return st;
        }
        for (int32_t i = 0; i < n; ++i) {
            th[i] = th[i] + step[i];
        }
        const dsm_status sc = dsm_clamp_joints(model, th, th);
        if (sc != DSM_OK) {
            return sc;
        }
        if (!all_finite(th, n)) {
            return DSM_E_NONFINITE;
        }
    }
    const dsm_status sf = dsm_fk(model, th, x);
    if (sf != DSM_OK) {
        return sf;
    }
    dsm_real rr = 0;
    for (int32_t i = 0; i < m; ++i) {
        const dsm_real di = x_goal[i] - x[i];
        rr += di * di;
    }
    copy_r(theta_out, th, n);
    if (residual != NULL) {
        *residual = DSM_SQRT(rr);
    }
    return DSM_OK;
}

dsm_status dsm_controller_set_goal(dsm_controller *c, const dsm_real *x, const dsm_real *theta)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    const dsm_model *md = c->model;
    const int32_t m = md->m, n = md->n, d = md->d;
    const dsm_real *gx = m > 0 ? x : NULL;
    if ((gx != NULL && !all_finite(gx, m)) || (theta != NULL && !all_finite(theta, n))) {
        return DSM_E_NONFINITE;
    }
    dsm_real g[DSM_MAX_OUT];
    dsm_status st = DSM_OK;
    dsm_real resid = 0;
    if (gx != NULL && theta != NULL) {
        copy_r(g, gx, m);
        copy_r(g + m, theta, n);
    } else if (theta != NULL) {
        const dsm_status sf = dsm_fk(md, theta, g);
        if (sf != DSM_OK) {
            return sf;
        }
        copy_r(g + m, theta, n);
    } else if (gx != NULL) {
        copy_r(g, gx, m);
        st = dsm_ik(md, gx, g + m, &resid);
        if (st != DSM_OK) {
            return st;
        }
        if (!(resid <= DSM_IK_RESIDUAL_MAX)) {
            st = DSM_E_WORKSPACE;
        }
    } else {
        copy_r(g, c->g1, d);
    }
    if (!all_finite(g, d)) {
        return DSM_E_NONFINITE;
    }
    copy_r(c->g2, g, d);
    c->ik_residual = resid;
    if (c->avoid_goal != NULL && c->avoid_goal(c) && st == DSM_OK) {
        st = DSM_E_OBSTACLE;
    }
    return st;
}

dsm_status dsm_controller_set_gamma0(dsm_controller *c, dsm_real gamma0)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (!DSM_ISFINITE(gamma0) || !(gamma0 >= 0) || !(gamma0 <= DSM_GAMMA0_MAX)) {
        return DSM_E_ARG;
    }
    c->cfg.gamma0 = gamma0;
    return DSM_OK;
}

/* §5 step 7 for joint i: the step clamped to ±vmax·tick, the target clamped into the limit box shrunk by the
 * margin, and the result clamped again to within vmax·tick of θ. For θ inside the box the last clamp changes
 * nothing (the box clamp only moves θ + s back towards θ); for θ outside it, the command moves back towards
 * the box by at most vmax·tick (exactly vmax·tick while the box is farther than that). */
DSM_INLINE dsm_real safe_command(const dsm_model *md, int32_t i, dsm_real theta, dsm_real step)
{
    const dsm_real vlim = md->vmax[i] * md->tick;
    const dsm_real to = dsm_clip_r(theta + dsm_clip_r(step, -vlim, vlim), md->lower[i] + md->limit_margin,
                                   md->upper[i] - md->limit_margin);
    return dsm_clip_r(to, theta - vlim, theta + vlim);
}

dsm_status dsm_safety_step(const dsm_model *model, const dsm_real *theta, const dsm_real *step, dsm_real *cmd)
{
    if (model == NULL || theta == NULL || cmd == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    const int32_t n = model->n;
    if (!all_finite(theta, n) || (step != NULL && !all_finite(step, n))) {
        return DSM_E_NONFINITE;
    }
    for (int32_t i = 0; i < n; ++i) {
        cmd[i] = safe_command(model, i, theta[i], step != NULL ? step[i] : DSM_R(0.0));
    }
    return DSM_OK;
}

dsm_status dsm_state_check(const dsm_model *model, const dsm_real *theta, const dsm_real *ref, dsm_real dt,
                           dsm_real limit_tol, dsm_real jump_tol)
{
    if (model == NULL || theta == NULL) {
        return DSM_E_ARG;
    }
    if (model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (!(dt >= 0) || !(limit_tol >= 0) || !(jump_tol >= 0) || !DSM_ISFINITE(dt) || !DSM_ISFINITE(limit_tol) ||
        !DSM_ISFINITE(jump_tol)) {
        return DSM_E_ARG;
    }
    const int32_t n = model->n;
    if (!all_finite(theta, n) || (ref != NULL && !all_finite(ref, n))) {
        return DSM_E_NONFINITE;
    }
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real th = theta[i];
        if (!(th >= model->lower[i] - limit_tol) || !(th <= model->upper[i] + limit_tol)) {
            return DSM_E_ARG; /* outside the limits widened by the tolerance */
        }
        if (ref != NULL) {
            const dsm_real jump = th - ref[i];
            const dsm_real allowed = model->vmax[i] * dt + jump_tol;
            if (!(jump <= allowed) || !(-jump <= allowed)) {
                return DSM_E_ARG; /* moved farther than vmax·dt + jump_tol since ref */
            }
        }
    }
    return DSM_OK;
}

/* Δs of tick k > 0 with the phase clock: ρ = ⟨a, ĉ⟩ / ⟨ĉ, ĉ⟩, a = θ*_k − prev_theta the step made, ĉ =
 * prev_step − phase_lag the step commanded less the standing following error b; clamp(ρ / ρ_full, 0, 1), or 1
 * when ‖ĉ‖ <= DSM_PHASE_MIN_STEP. */
static dsm_real phase_rate(const dsm_controller *c, const dsm_real *theta, int32_t n)
{
    dsm_real ac = 0, cc = 0;
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real ci = c->prev_step[i] - c->phase_lag[i];
        ac += (theta[i] - c->prev_theta[i]) * ci;
        cc += ci * ci;
    }
    if (!(cc > DSM_PHASE_MIN_STEP * DSM_PHASE_MIN_STEP)) {
        return 1;
    }
    const dsm_real r = (ac / cc) / c->cfg.rho_full;
    return r > 0 ? (r < 1 ? r : DSM_R(1.0)) : DSM_R(0.0);
}

/* After a successful tick k > 0 with the phase clock: b ← b + Δb, Δb = Δs·(f − b), f = prev_step − (θ*_k −
 * prev_theta) what the last command left undone, Δb shortened to ‖prev_step‖ when longer (numerics.md §5):
 * learned while the arm follows, kept while it is held. Two passes, no buffer: Δb is computed twice alike. */
static void phase_lag_learn(dsm_controller *c, const dsm_real *theta, dsm_real ds, int32_t n)
{
    dsm_real nb = 0, nc = 0;
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real ci = c->prev_step[i];
        const dsm_real db = ds * ((ci - (theta[i] - c->prev_theta[i])) - c->phase_lag[i]);
        nb += db * db;
        nc += ci * ci;
    }
    const int shorten = nb > nc;
    const dsm_real scale = shorten ? DSM_SQRT(nc / nb) : DSM_R(1.0);
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real db = ds * ((c->prev_step[i] - (theta[i] - c->prev_theta[i])) - c->phase_lag[i]);
        c->phase_lag[i] += shorten ? db * scale : db;
    }
}

dsm_status dsm_controller_set_field(dsm_controller *c, const dsm_field *field)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (field != NULL) {
        if (field->loaded != DSM_FIELD_LOADED) {
            return DSM_E_NOT_INIT;
        }
        if (field->K != c->model->K || field->m != c->model->m || field->n != c->model->n) {
            return DSM_E_ARG;
        }
    }
    c->field = field;
    return DSM_OK;
}

static dsm_status step_fail(dsm_controller *c, dsm_status st, dsm_real *theta_cmd, dsm_real *dtheta)
{
    const int32_t n = c->model->n;
    copy_r(c->theta_cmd, c->last_cmd, n);
    zero_r(c->dtheta, n);
    if (theta_cmd != NULL) {
        copy_r(theta_cmd, c->last_cmd, n);
    }
    if (dtheta != NULL) {
        zero_r(dtheta, n);
    }
    c->last_status = st;
    c->error_count += 1u;
    return st;
}

/* Finiteness of several arrays at once, as dsm_nonfinite_acc: fin_add accumulates Σ (v_i − v_i), with SSE2
 * DSM_VLANES at a time in one vector of partial sums; fin_ok is 1 when every value was finite (each partial
 * sum 0; v − v is NaN exactly for ±inf and NaN). */
#if DSM_VLANES > 1
typedef dsm_vec fin_acc;
DSM_INLINE fin_acc fin_add(fin_acc acc, const dsm_real *v, int32_t count)
{
    int32_t i = 0;
    for (; i + DSM_VLANES <= count; i += DSM_VLANES) {
        dsm_vec x;
        memcpy(&x, v + i, sizeof x);
        acc = acc + (x - x);
    }
    for (; i < count; ++i) {
        acc[0] += v[i] - v[i];
    }
    return acc;
}
DSM_INLINE int fin_ok(fin_acc acc)
{
    dsm_real s = acc[0];
    for (int l = 1; l < DSM_VLANES; ++l) {
        s += acc[l];
    }
    return s == 0;
}
#else
typedef dsm_real fin_acc;
DSM_INLINE fin_acc fin_add(fin_acc acc, const dsm_real *v, int32_t count) { return dsm_nonfinite_acc(acc, v, count); }
DSM_INLINE int fin_ok(fin_acc acc) { return acc == 0; }
#endif
/* The end of a tick, after Eq. 21, for n joints and d = m + n outputs: v^s2 (v2n) and the Eq. 21 solution
 * checked finite, then the mode's states advanced (by Δs = c->dphase; the mode checks its own and stores
 * nothing unless all are finite); only then is v^s2 committed. */
DSM_INLINE dsm_status commit_sized(dsm_controller *c, const dsm_modulation_mode *mode, const dsm_real *v2n,
                                   const int32_t n, const int32_t d, const int fixed)
{
    fin_acc acc = fin_add((fin_acc){0}, v2n, d);
    acc = fin_add(acc, c->dtheta_raw, n);
    if (!fin_ok(acc)) {
        return DSM_E_NONFINITE;
    }
    const dsm_status st = fixed ? mode->advance_fast(c) : mode->advance(c);
    if (st != DSM_OK) {
        return st;
    }
    copy_r(c->s2_v, v2n, d);
    return DSM_OK;
}

/* §5 step 7 after a successful Eq. 21 (finite: the solution was checked finite and the bounds are): the
 * commands, the steps commanded and the phase-clock inputs of the next tick. With the buffers thv, cmdv (n
 * entries) every input is read before the first store, so that loops of constant size need no run-time
 * overlap checks; with thv = cmdv = NULL one loop reads and stores. */
DSM_INLINE void safety_sized(dsm_controller *c, const dsm_real *theta_measured, const int32_t n, dsm_real *thv,
                             dsm_real *cmdv)
{
    const dsm_model *md = c->model;
    if (thv == NULL) {
        for (int32_t i = 0; i < n; ++i) {
            const dsm_real th = theta_measured[i];
            const dsm_real cmd = safe_command(md, i, th, c->dtheta_raw[i]);
            c->dtheta[i] = cmd - th; /* the step actually commanded (0 into a limit) */
            c->theta_cmd[i] = cmd;
            c->last_cmd[i] = cmd;
            c->prev_theta[i] = th;
            c->prev_step[i] = cmd - th;
        }
        return;
    }
    for (int32_t i = 0; i < n; ++i) {
        thv[i] = theta_measured[i];
        cmdv[i] = safe_command(md, i, thv[i], c->dtheta_raw[i]);
    }
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real th = thv[i], cmd = cmdv[i];
        c->dtheta[i] = cmd - th;
        c->theta_cmd[i] = cmd;
        c->last_cmd[i] = cmd;
        c->prev_theta[i] = th;
        c->prev_step[i] = cmd - th;
    }
}

/* The end of every committed tick: the command and step out (where asked), the tick counter (saturating) and the
 * phase s + Δs of the next tick. */
DSM_INLINE dsm_status tick_done(dsm_controller *c, dsm_real *theta_cmd, dsm_real *dtheta, const int32_t n,
                                const int32_t k, const dsm_real phase_next)
{
    if (theta_cmd != NULL) {
        copy_r(theta_cmd, c->theta_cmd, n);
    }
    if (dtheta != NULL) {
        copy_r(dtheta, c->dtheta, n);
    }
    c->k = k < INT32_MAX ? k + 1 : k;
    c->phase = phase_next;
    c->last_status = DSM_OK;
    return DSM_OK;
}

/* The tick of a mode on the state (autonomous, numerics.md §9): its field_tick for steps 1-6b (the avoidance
 * stage while obstacles are set: dsm_field.c), then step 7 as every mode; no mode state to advance. */
static DSM_NOINLINE dsm_status tick_field(dsm_controller *c, const dsm_modulation_mode *mode,
                                          const dsm_real *theta_measured, dsm_real *theta_cmd, dsm_real *dtheta,
                                          const dsm_real s, const dsm_real ds)
{
    const dsm_model *md = c->model;
    const int32_t n = md->n, k = c->k;
    const dsm_real Tr = (dsm_real)md->T;
    c->tau = s < Tr ? s : Tr;
    copy_r(c->xi_meas + md->m, theta_measured, n);
    dsm_status st = mode->field_tick(c, theta_measured);
    if (st == DSM_OK && !fin_ok(fin_add((fin_acc){0}, c->dtheta_raw, n))) {
        st = DSM_E_NONFINITE;
    }
    if (st != DSM_OK) {
        return step_fail(c, st, theta_cmd, dtheta);
    }
    if (c->cfg.clock == DSM_CLOCK_PHASE && k > 0) {
        phase_lag_learn(c, theta_measured, ds, n);
    }
    safety_sized(c, theta_measured, n, NULL, NULL);
    return tick_done(c, theta_cmd, dtheta, n, k, s + ds);
}

/* Steps 1.-7. of a tick whose arguments are checked, for n joints and m task coordinates: instantiated for
 * the shipped shape (tick_fixed: fixed = 1, n and m constants, the loops unrolled, the safety step inline)
 * and for every other shape (tick_general: fixed = 0). Both perform the same operations in the same order,
 * so they compute the same numbers. */
DSM_INLINE dsm_status tick_sized(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd,
                                 dsm_real *dtheta, const int32_t n, const int32_t m, const int fixed, const int avoid)
{
    const dsm_model *md = c->model;
    const int32_t d = m + n, T = md->T, k = c->k;
    if (!fin_ok(fin_add((fin_acc){0}, theta_measured, n))) {
        return step_fail(c, DSM_E_NONFINITE, theta_cmd, dtheta);
    }
    /* the clock: Δs of this tick, τ = min(s, T) (s = k with the time clock) */
    const dsm_real ds = (c->cfg.clock == DSM_CLOCK_PHASE && k > 0) ? phase_rate(c, theta_measured, n) : DSM_R(1.0);
    const dsm_real s = c->phase, Tr = (dsm_real)T;
    c->dphase = ds;
    const dsm_modulation_mode *mode;
    dsm_status st = dsm_modulation_get(c->cfg.modulation, &mode);
    if (st != DSM_OK) {
        return step_fail(c, st, theta_cmd, dtheta);
    }
    if (mode->field_tick != NULL) {
        return tick_field(c, mode, theta_measured, theta_cmd, dtheta, s, ds);
    }
    /* 1. GMR at τ */
    c->tau = s < Tr ? s : Tr;
    st = dsm_gmr(md, c->tau, md->variance, c->h, c->xi_dot_o, c->var);
    if (st == DSM_OK) {
#if DSM_FAST_SHAPE
        if (fixed) {
            dsm_gmr_weights_fixed(md->var_floor, c->var, c->w);
        } else {
            st = dsm_gmr_weights(md, c->var, c->w);
        }
#else
        st = dsm_gmr_weights(md, c->var, c->w);
#endif
    }
    if (st != DSM_OK) {
        return step_fail(c, st, theta_cmd, dtheta);
    }
    /* measured state ξ*_k = [FK(θ*); θ*] and J(θ*) */
    st = avoid ? dsm_fk_all(md, theta_measured, c->xi_meas, c->jac, c->org, c->axes)
               : dsm_fk_tick(md, theta_measured, c->xi_meas, c->jac);
    if (st != DSM_OK) {
        return step_fail(c, st, theta_cmd, dtheta);
    }
    copy_r(c->xi_meas + m, theta_measured, n);
    /* 2.-5.: the modulation mode (dsm_modulation.c): e, ξ̇^d and v^s2 of the next tick (committed only on
     * success, as the mode's own states, advanced in commit_sized()) */
    dsm_real v2n[DSM_MAX_OUT];
    dsm_real *xdd = c->xi_dot_d;
    if (fixed) {
        mode->desired_fast(c, s, v2n);
    } else {
        mode->desired(c, s, v2n);
    }
    /* 6. Eq. 21 */
#if DSM_FAST_SHAPE
    st = fixed ? dsm_eq21_fixed(c->jac, c->w, c->w + m, xdd, xdd + m, c->dtheta_raw)
               : dsm_eq21_solve(m, n, c->jac, c->w, c->w + m, xdd, xdd + m, c->dtheta_raw);
#else
    st = dsm_eq21_solve(m, n, c->jac, c->w, c->w + m, xdd, xdd + m, c->dtheta_raw);
#endif
    /* 6b. the avoidance stage (only while obstacles are set: one branch otherwise) */
    if (st == DSM_OK && avoid && c->avoid_stage != NULL) {
        st = c->avoid_stage(c);
    }
    if (st == DSM_OK) {
        st = commit_sized(c, mode, v2n, n, d, fixed);
    }
    if (st != DSM_OK) {
        return step_fail(c, st, theta_cmd, dtheta);
    }
    /* the phase clock's standing following error, from the inputs of this tick (before step 7 replaces them) */
    if (c->cfg.clock == DSM_CLOCK_PHASE && k > 0) {
        phase_lag_learn(c, theta_measured, ds, n);
    }
    /* 7. the safety step */
    if (fixed) {
        dsm_real thv[DSM_FAST_JOINTS > 0 ? DSM_FAST_JOINTS : 1], cmdv[DSM_FAST_JOINTS > 0 ? DSM_FAST_JOINTS : 1];
        safety_sized(c, theta_measured, n, thv, cmdv);
    } else {
        safety_sized(c, theta_measured, n, NULL, NULL);
    }
    return tick_done(c, theta_cmd, dtheta, n, k, s + ds);
}

/* The instances, each out of line: one frame each, neither adds to the others'. Where speed counts the shipped
 * shape has one without the avoidance stage (the frames of the FK stay in registers, no branch) and one with
 * it; where size counts (-Os) one, the stage chosen at run time. */
#if DSM_FAST_SHAPE
static DSM_NOINLINE dsm_status tick_fixed(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd,
                                          dsm_real *dtheta)
{
#if defined(__OPTIMIZE_SIZE__)
    return tick_sized(c, theta_measured, theta_cmd, dtheta, DSM_FAST_JOINTS, DSM_FAST_TASK, 1, c->avoid_run);
#else
    return tick_sized(c, theta_measured, theta_cmd, dtheta, DSM_FAST_JOINTS, DSM_FAST_TASK, 1, 0);
#endif
}
#if !defined(__OPTIMIZE_SIZE__)
static DSM_NOINLINE dsm_status tick_fixed_avoid(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd,
                                                dsm_real *dtheta)
{
    return tick_sized(c, theta_measured, theta_cmd, dtheta, DSM_FAST_JOINTS, DSM_FAST_TASK, 1, 1);
}
#endif
#endif

static DSM_NOINLINE dsm_status tick_general(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd,
                                            dsm_real *dtheta)
{
    return tick_sized(c, theta_measured, theta_cmd, dtheta, c->model->n, c->model->m, 0, c->avoid_run);
}

dsm_status dsm_controller_step(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd, dsm_real *dtheta)
{
    if (c == NULL) {
        return DSM_E_ARG;
    }
    if (c->initialised != DSM_CONTROLLER_INIT || c->model == NULL || c->model->loaded != DSM_MODEL_LOADED) {
        return DSM_E_NOT_INIT;
    }
    if (theta_measured == NULL) {
        return step_fail(c, DSM_E_ARG, theta_cmd, dtheta);
    }
#if DSM_FAST_SHAPE
    if (c->model->n == DSM_FAST_JOINTS && c->model->m == DSM_FAST_TASK) {
#if !defined(__OPTIMIZE_SIZE__)
        if (c->avoid_run) {
            return tick_fixed_avoid(c, theta_measured, theta_cmd, dtheta);
        }
#endif
        return tick_fixed(c, theta_measured, theta_cmd, dtheta);
    }
#endif
    return tick_general(c, theta_measured, theta_cmd, dtheta);
}
