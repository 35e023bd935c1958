/* fuzz_common.h - invariants shared by the dsmod libFuzzer harnesses (fuzz/fuzz_*.c).
 *
 * Every check abort()s on violation after printing what broke, so that libFuzzer reports the input as a
 * crash and keeps it (crash-<sha1>). The invariants are the safety contract of dsm_controller.h:
 *   - every status is a known dsm_status (0..DSM_E_OBSTACLE) and one the called function may return;
 *   - θ_cmd is always finite (also the held command); the initial command is within [lower + margin,
 *     upper − margin];
 *   - the step bound, for every measured posture θ* a tick succeeds on (inside the limits or not): each
 *     joint moves by at most vmax·tick (plus the round-off of θ* ± vmax·tick), and ends no farther outside
 *     [lower + margin, upper − margin] than max(0, θ*'s distance outside − vmax·tick): inside whenever θ*
 *     is, moved back towards the limits by vmax·tick when θ* is farther outside, never away from them;
 *   - a successful tick has a finite Eq. 21 solution (dtheta_raw): "any non-finite intermediate" must give
 *     DSM_E_NONFINITE, never a clamped NaN;
 *   - a failed tick holds the last valid command, outputs θ̇* = 0 and does not advance k;
 *   - a node's acceptance (fz_node_tick, the rule of dsm_state_check as dsm_node applies it): an accepted
 *     state is within the limits widened by the state tolerance and, unless it follows a timeout, within
 *     vmax·dt + the jump tolerance of the last accepted one; a clearly plausible one is accepted; so two
 *     commands answering consecutive accepted states differ by at most 2·vmax·tick + vmax·dt + the jump
 *     tolerance. */
#ifndef DSM_FUZZ_COMMON_H
#define DSM_FUZZ_COMMON_H

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dsm/dsm.h"

#ifdef DSM_REAL_FLOAT
#define FZ_EPS ((double)FLT_EPSILON)
#else
#define FZ_EPS DBL_EPSILON
#endif

#define FZ_FAIL(...)                                                                    \
    do {                                                                                \
        fprintf(stderr, "dsmod fuzz invariant violated (%s:%d): ", __FILE__, __LINE__); \
        fprintf(stderr, __VA_ARGS__);                                                   \
        fprintf(stderr, "\n");                                                          \
        abort();                                                                        \
    } while (0)

static inline void fz_known_status(dsm_status st, const char *what)
{
    if ((int)st < (int)DSM_OK || (int)st > (int)DSM_E_OBSTACLE) {
        FZ_FAIL("%s returned unknown status %d", what, (int)st);
    }
    const char *name = dsm_status_name(st);
    if (name == NULL || name[0] == '\0') {
        FZ_FAIL("%s: dsm_status_name(%d) is empty", what, (int)st);
    }
}

/* The joint interval a command must lie in, computed exactly as the runtime does (same precision). */
static inline dsm_real fz_lo(const dsm_model *md, int32_t i) { return md->lower[i] + md->limit_margin; }
static inline dsm_real fz_hi(const dsm_model *md, int32_t i) { return md->upper[i] - md->limit_margin; }

static inline void fz_check_command(const dsm_model *md, const dsm_real *cmd, const char *what)
{
    for (int32_t i = 0; i < md->n; ++i) {
        if (!isfinite(cmd[i])) {
            FZ_FAIL("%s: theta_cmd[%d] = %g is not finite", what, (int)i, (double)cmd[i]);
        }
        if (!(cmd[i] >= fz_lo(md, i)) || !(cmd[i] <= fz_hi(md, i))) {
            FZ_FAIL("%s: theta_cmd[%d] = %.17g outside [%.17g, %.17g]", what, (int)i, (double)cmd[i],
                    (double)fz_lo(md, i), (double)fz_hi(md, i));
        }
    }
}

/* How far x is outside [lo, hi] (0 inside), in double. */
static inline double fz_outside(double x, double lo, double hi) { return x < lo ? lo - x : (x > hi ? x - hi : 0.0); }

/* The step bound for one successful tick (see the top of this file). */
static inline void fz_check_step(const dsm_model *md, const dsm_real *theta, const dsm_real *cmd, const dsm_real *dth)
{
    for (int32_t i = 0; i < md->n; ++i) {
        const double v = (double)(md->vmax[i] * md->tick), t = (double)theta[i], c = (double)cmd[i];
        const double lo = (double)fz_lo(md, i), hi = (double)fz_hi(md, i);
        /* θ* ± vmax·tick and θ_cmd − θ* are each rounded once in dsm_real */
        const double slack = 4.0 * FZ_EPS * (fabs(t) + v);
        if (!isfinite(c)) {
            FZ_FAIL("step output: theta_cmd[%d] = %g is not finite", (int)i, c);
        }
        const double step = fabs(c - t);
        if (!(step <= v + slack) || !(fabs((double)dth[i]) <= v + slack)) {
            FZ_FAIL("joint %d: |theta_cmd - theta*| = %.17g, |dtheta| = %.17g > vmax*tick = %.17g (theta* %.17g)",
                    (int)i, step, (double)dth[i], v, t);
        }
        const double out_t = fz_outside(t, lo, hi), out_c = fz_outside(c, lo, hi);
        const double allowed = out_t == 0.0 ? 0.0 : (out_t > v ? out_t - v : 0.0) + slack;
        if (!(out_c <= allowed)) {
            FZ_FAIL("joint %d: theta_cmd %.17g is %.17g outside [%.17g, %.17g] for theta* %.17g (%.17g outside; "
                    "at most %.17g allowed)",
                    (int)i, c, out_c, lo, hi, t, out_t, allowed);
        }
        if (out_c > 0.0 && (c < lo) != (t < lo)) {
            FZ_FAIL("joint %d: theta_cmd %.17g outside on the other side of theta* %.17g", (int)i, c, t);
        }
    }
}

/* Checks named in DSMOD_FUZZ_KNOWN are skipped, for exploratory runs past a known violation (never in CI,
 * where tests/test_fuzz.py clears it): "nan-clip" skips the check that a successful tick has a finite
 * Eq. 21 solution. */
static inline int fz_known(const char *tag)
{
    const char *env = getenv("DSMOD_FUZZ_KNOWN");
    return env != NULL && strstr(env, tag) != NULL;
}

/* Negative control of the reporting chain (tests/test_fuzz.py): with DSMOD_FUZZ_SELFTEST set, an input
 * starting with "SELFTEST" is a violation. */
static inline void fz_selftest(const uint8_t *data, size_t size)
{
    if (size >= 8 && memcmp(data, "SELFTEST", 8) == 0 && getenv("DSMOD_FUZZ_SELFTEST") != NULL) {
        FZ_FAIL("self-test input (DSMOD_FUZZ_SELFTEST)");
    }
}

/* One dsm_controller_step with every invariant checked. theta is the measured posture (n values). */
static inline dsm_status fz_step(dsm_controller *c, const dsm_real *theta)
{
    const dsm_model *md = c->model;
    const int32_t n = md->n;
    dsm_real held[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], dth[DSM_MAX_JOINTS];
    memcpy(held, c->last_cmd, sizeof held);
    const int32_t k0 = c->k;
    const uint32_t err0 = c->error_count;
    /* the clock (numerics.md §5): s before the tick, and whether the arm stood still after a command that
     * asked more than the standing following error the clock tolerates */
    const dsm_real s0 = c->phase;
    double cc = 0.0;
    int still = 1;
    for (int32_t i = 0; i < n; ++i) {
        const double ci = (double)c->prev_step[i] - (double)c->phase_lag[i];
        cc += ci * ci;
        still = still && theta[i] == c->prev_theta[i];
    }
    const int held_after_command = c->cfg.clock == DSM_CLOCK_PHASE && k0 > 0 && still &&
                                   cc > 4.0 * (double)DSM_PHASE_MIN_STEP * (double)DSM_PHASE_MIN_STEP;
    for (int32_t i = 0; i < n; ++i) {
        cmd[i] = (dsm_real)NAN; /* must be overwritten */
        dth[i] = (dsm_real)NAN;
    }
    const dsm_status st = dsm_controller_step(c, theta, cmd, dth);
    fz_known_status(st, "dsm_controller_step");
    if (st != DSM_OK && st != DSM_E_NONFINITE && st != DSM_E_NOT_SPD) {
        FZ_FAIL("dsm_controller_step returned %s (%d), not OK/NONFINITE/NOT_SPD", dsm_status_name(st), (int)st);
    }
    if (c->last_status != (int32_t)st) {
        FZ_FAIL("last_status %d != returned %d", (int)c->last_status, (int)st);
    }
    for (int32_t i = 0; i < n; ++i) {
        if (!isfinite(cmd[i]) || !isfinite(c->last_cmd[i])) {
            FZ_FAIL("%s tick: joint %d theta_cmd %g, last_cmd %g (must be finite)", dsm_status_name(st), (int)i,
                    (double)cmd[i], (double)c->last_cmd[i]);
        }
        if (cmd[i] != c->theta_cmd[i] || cmd[i] != c->last_cmd[i]) {
            FZ_FAIL("theta_cmd out %.17g != struct %.17g / last_cmd %.17g", (double)cmd[i], (double)c->theta_cmd[i],
                    (double)c->last_cmd[i]);
        }
    }
    if (st != DSM_OK) {
        if (c->k != k0) {
            FZ_FAIL("failed tick advanced k from %d to %d", (int)k0, (int)c->k);
        }
        if (c->phase != s0) {
            FZ_FAIL("failed tick moved the phase from %.17g to %.17g", (double)s0, (double)c->phase);
        }
        if (c->error_count != err0 + 1u) {
            FZ_FAIL("failed tick: error_count %u, expected %u", (unsigned)c->error_count, (unsigned)(err0 + 1u));
        }
        for (int32_t i = 0; i < n; ++i) {
            if (cmd[i] != held[i] || dth[i] != 0) {
                FZ_FAIL("failed tick (%s): joint %d cmd %.17g (held %.17g), dtheta %g (want 0)", dsm_status_name(st),
                        (int)i, (double)cmd[i], (double)held[i], (double)dth[i]);
            }
        }
        return st;
    }
    if (c->k != k0 + 1 && k0 != INT32_MAX) {
        FZ_FAIL("successful tick: k %d -> %d", (int)k0, (int)c->k);
    }
    const dsm_real ds = c->dphase;
    if (!(ds >= 0 && ds <= 1) || c->phase != s0 + ds || !(c->phase <= (dsm_real)c->k)) {
        FZ_FAIL("successful tick: phase %.17g + %.17g -> %.17g at k %d (want 0 <= ds <= 1, s <= k)", (double)s0,
                (double)ds, (double)c->phase, (int)c->k);
    }
    if ((c->cfg.clock == DSM_CLOCK_TIME || k0 == 0) && (ds != 1 || c->phase != (dsm_real)c->k)) {
        FZ_FAIL("clock %d, tick %d: ds %.17g, phase %.17g (want 1 and s = k)", (int)c->cfg.clock, (int)k0, (double)ds,
                (double)c->phase);
    }
    if (held_after_command && ds != 0) {
        FZ_FAIL("phase clock: the arm stood still after a command, but ds = %.17g (want 0)", (double)ds);
    }
    static int skip_nan_clip = -1;
    if (skip_nan_clip < 0) {
        skip_nan_clip = fz_known("nan-clip");
    }
    for (int32_t i = 0; i < n; ++i) {
        if (!isfinite(dth[i]) || (!skip_nan_clip && !isfinite(c->dtheta_raw[i]))) {
            FZ_FAIL("successful tick with a non-finite velocity: joint %d dtheta %g, Eq. 21 solution %g "
                    "(a non-finite intermediate must give DSM_E_NONFINITE)",
                    (int)i, (double)dth[i], (double)c->dtheta_raw[i]);
        }
        if (!isfinite(theta[i])) {
            FZ_FAIL("successful tick on a non-finite measurement: joint %d = %g", (int)i, (double)theta[i]);
        }
    }
    fz_check_step(md, theta, cmd, dth);
    return st;
}

/* A node in front of the controller, as dsm_node runs it: a measured state goes to the tick only when
 * dsm_state_check accepts it (limits widened by FZ_STATE_TOL; during the run no jump larger than
 * vmax·dt + FZ_JUMP_TOL since the last accepted state, dt = the ticks since then, at least one); a state
 * that follows more than FZ_TIMEOUT_TICKS rejected ones is a resync (no jump check), as after the node's
 * timeout. The published command is the last successful tick's. */
#define FZ_STATE_TOL 0.1
#define FZ_JUMP_TOL 0.2
#define FZ_TIMEOUT_TICKS 10

typedef struct fz_node {
    int have_ref;                /* a state was accepted */
    int ticks;                   /* ticks since it was */
    int pub_answers_ref;         /* pub is the command of a successful tick on ref */
    dsm_real ref[DSM_MAX_JOINTS];
    dsm_real pub[DSM_MAX_JOINTS];
} fz_node;

/* Whether a node accepts theta: dsm_state_check, checked against an independent computation in double
 * (a clearly implausible state must be rejected, a clearly plausible one accepted). */
static inline int fz_node_accepts(const dsm_model *md, fz_node *nd, const dsm_real *theta, double *dt_out)
{
    const int resync = nd->have_ref && nd->ticks > FZ_TIMEOUT_TICKS;
    const int jump_check = nd->have_ref && !resync;
    const double dt = (double)md->tick * (double)(nd->ticks < 1 ? 1 : nd->ticks);
    *dt_out = dt;
    const dsm_status st = dsm_state_check(md, theta, jump_check ? nd->ref : NULL, (dsm_real)dt, (dsm_real)FZ_STATE_TOL,
                                          (dsm_real)FZ_JUMP_TOL);
    fz_known_status(st, "dsm_state_check");
    if (st != DSM_OK && st != DSM_E_ARG && st != DSM_E_NONFINITE) {
        FZ_FAIL("dsm_state_check returned %s (%d)", dsm_status_name(st), (int)st);
    }
    /* the oracle: the margin by which theta is inside every bound (negative: outside), relative */
    int finite = 1;
    double worst = INFINITY;
    for (int32_t i = 0; i < md->n; ++i) {
        const double t = (double)theta[i];
        if (!isfinite(t)) {
            finite = 0;
            continue;
        }
        const double lo = (double)md->lower[i] - FZ_STATE_TOL, hi = (double)md->upper[i] + FZ_STATE_TOL;
        double in = fmin(t - lo, hi - t) / (1.0 + fabs(lo) + fabs(hi) + fabs(t));
        if (jump_check) {
            const double allowed = (double)md->vmax[i] * dt + FZ_JUMP_TOL;
            const double r = (double)nd->ref[i];
            const double j = (allowed - fabs(t - r)) / (1.0 + allowed + fabs(t) + fabs(r));
            in = fmin(in, j);
        }
        worst = fmin(worst, in);
    }
    const double fuzz = 64.0 * FZ_EPS;
    if (!finite && st != DSM_E_NONFINITE) {
        FZ_FAIL("dsm_state_check on a non-finite state returned %s", dsm_status_name(st));
    }
    if (finite && worst > fuzz && st != DSM_OK) {
        FZ_FAIL("dsm_state_check rejected a plausible state (%s; margin %g)", dsm_status_name(st), worst);
    }
    if (finite && worst < -fuzz && st == DSM_OK) {
        FZ_FAIL("dsm_state_check accepted an implausible state (margin %g)", worst);
    }
    if (resync && st == DSM_OK) {
        nd->pub_answers_ref = 0; /* after a timeout the node may start again from wherever the arm is */
    }
    return st == DSM_OK;
}

/* One measured state through the node: if accepted, one checked tick (fz_step) and the bound between the
 * commands of consecutive accepted states; if rejected, time passes and nothing is commanded. Returns 1
 * when a new command was published (the plant may follow it), 0 after a failed tick (the node holds), -1
 * when the state was rejected (the controller was not called). */
static inline int fz_node_tick(dsm_controller *c, fz_node *nd, const dsm_real *theta)
{
    const dsm_model *md = c->model;
    double dt = 0.0;
    if (!fz_node_accepts(md, nd, theta, &dt)) {
        nd->ticks++;
        return -1;
    }
    const dsm_status st = fz_step(c, theta);
    if (st == DSM_OK && nd->pub_answers_ref) {
        for (int32_t i = 0; i < md->n; ++i) {
            const double v = (double)(md->vmax[i] * md->tick);
            const double bound = 2.0 * v + (double)md->vmax[i] * dt + FZ_JUMP_TOL;
            const double change = fabs((double)c->theta_cmd[i] - (double)nd->pub[i]);
            const double slack = 16.0 * FZ_EPS * (fabs((double)nd->pub[i]) + bound);
            if (!(change <= bound + slack)) {
                FZ_FAIL("joint %d: the command changed by %.17g between consecutive accepted states "
                        "(at most %.17g)",
                        (int)i, change, bound);
            }
        }
    }
    memcpy(nd->ref, theta, sizeof(dsm_real) * (size_t)md->n);
    nd->have_ref = 1;
    nd->ticks = 1;
    nd->pub_answers_ref = st == DSM_OK;
    if (st == DSM_OK) {
        memcpy(nd->pub, c->theta_cmd, sizeof(dsm_real) * (size_t)md->n);
    }
    return st == DSM_OK ? 1 : 0;
}

/* dsm_controller_set_goal with its contract checked: a non-finite goal changes nothing; an applied goal
 * is finite. x (m values, may be NULL), theta (n values, may be NULL). */
static inline dsm_status fz_set_goal(dsm_controller *c, const dsm_real *x, const dsm_real *theta)
{
    const dsm_model *md = c->model;
    dsm_real g2_before[DSM_MAX_OUT];
    memcpy(g2_before, c->g2, sizeof g2_before);
    const dsm_status st = dsm_controller_set_goal(c, x, theta);
    fz_known_status(st, "dsm_controller_set_goal");
    if (st != DSM_OK && st != DSM_E_NONFINITE && st != DSM_E_WORKSPACE && st != DSM_E_NOT_SPD &&
        !(st == DSM_E_OBSTACLE && c->n_obstacles > 0)) {
        FZ_FAIL("dsm_controller_set_goal returned %s (%d)", dsm_status_name(st), (int)st);
    }
    if (st == DSM_OK || st == DSM_E_WORKSPACE || st == DSM_E_OBSTACLE) { /* applied */
        for (int32_t i = 0; i < md->d; ++i) {
            if (!isfinite(c->g2[i])) {
                FZ_FAIL("set_goal %s left g2[%d] = %g", dsm_status_name(st), (int)i, (double)c->g2[i]);
            }
        }
        if (x == NULL && theta == NULL) {
            for (int32_t i = 0; i < md->d; ++i) {
                if (c->g2[i] != c->g1[i]) {
                    FZ_FAIL("set_goal(NULL, NULL): g2[%d] != g1", (int)i);
                }
            }
        }
        if (x != NULL && theta == NULL && md->m > 0 && md->ik_iters >= 1) {
            /* IK posture within the limits (clamped after every step; 0 steps leave the start θ̄_T) */
            for (int32_t i = 0; i < md->n; ++i) {
                const dsm_real v = c->g2[md->m + i];
                if (!(v >= fz_lo(md, i)) || !(v <= fz_hi(md, i))) {
                    FZ_FAIL("IK goal posture joint %d = %.17g outside the limits", (int)i, (double)v);
                }
            }
        }
    } else {
        if (memcmp(g2_before, c->g2, sizeof g2_before) != 0) {
            FZ_FAIL("set_goal failed with %s but changed g2", dsm_status_name(st));
        }
    }
    return st;
}

#endif /* DSM_FUZZ_COMMON_H */
