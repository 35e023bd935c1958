/* fuzz_common.h - invariants shared by the dsmod libFuzzer harnesses (fuzz/fuzz_*.c).
 *
 * Every check abort()s on violation after printing what broke, so that libFuzzer reports the input as a
 * crash and keeps it (crash-<sha1>). The invariants are the safety contract of dsm_controller.h:
 *   - every status is a known dsm_status (0..DSM_E_WORKSPACE) and one the called function may return;
 *   - θ_cmd is always finite and within [lower + margin, upper − margin] (also the held command);
 *   - a successful tick from a valid measured posture θ* (finite, within the limits with margin) moves
 *     each joint by at most vmax·tick (plus the round-off of θ* + θ̇*);
 *   - a successful tick has a finite Eq. 21 solution (dtheta_raw): "any non-finite intermediate" must give
 *     DSM_E_NONFINITE, never a clamped NaN;
 *   - a failed tick holds the last valid command, outputs θ̇* = 0 and does not advance k. */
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

#define FZ_FAIL(...)                                                                                       \
    do {                                                                                                   \
        fprintf(stderr, "dsmod fuzz invariant violated (%s:%d): ", __FILE__, __LINE__);                   \
        fprintf(stderr, __VA_ARGS__);                                                                      \
        fprintf(stderr, "\n");                                                                             \
        abort();                                                                                           \
    } while (0)

static inline void fz_known_status(dsm_status st, const char *what)
{
    if ((int)st < (int)DSM_OK || (int)st > (int)DSM_E_WORKSPACE) {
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

static inline int fz_posture_valid(const dsm_model *md, const dsm_real *th)
{
    for (int32_t i = 0; i < md->n; ++i) {
        if (!isfinite(th[i]) || !(th[i] >= fz_lo(md, i)) || !(th[i] <= fz_hi(md, i))) {
            return 0;
        }
    }
    return 1;
}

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

/* Known, reported findings can be skipped for exploratory runs (never in CI) so that the fuzzer looks for
 * other bugs: DSMOD_FUZZ_KNOWN="nan-clip" skips the check that a successful tick has a finite Eq. 21
 * solution (finding F1, see fuzz/README.md). */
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
    fz_check_command(md, cmd, "step output");
    fz_check_command(md, c->last_cmd, "last_cmd");
    for (int32_t i = 0; i < n; ++i) {
        if (cmd[i] != c->theta_cmd[i]) {
            FZ_FAIL("theta_cmd out %.17g != struct %.17g", (double)cmd[i], (double)c->theta_cmd[i]);
        }
    }
    if (st != DSM_OK) {
        if (c->k != k0) {
            FZ_FAIL("failed tick advanced k from %d to %d", (int)k0, (int)c->k);
        }
        if (c->error_count != err0 + 1u) {
            FZ_FAIL("failed tick: error_count %u, expected %u", (unsigned)c->error_count, (unsigned)(err0 + 1u));
        }
        for (int32_t i = 0; i < n; ++i) {
            if (cmd[i] != held[i] || dth[i] != 0) {
                FZ_FAIL("failed tick (%s): joint %d cmd %.17g (held %.17g), dtheta %g (want 0)",
                        dsm_status_name(st), (int)i, (double)cmd[i], (double)held[i], (double)dth[i]);
            }
        }
        return st;
    }
    if (c->k != k0 + 1 && k0 != INT32_MAX) {
        FZ_FAIL("successful tick: k %d -> %d", (int)k0, (int)c->k);
    }
    static int skip_nan_clip = -1;
    if (skip_nan_clip < 0) {
        skip_nan_clip = fz_known("nan-clip");
    }
    const int valid = fz_posture_valid(md, theta);
    for (int32_t i = 0; i < n; ++i) {
        const double vlim = (double)(md->vmax[i] * md->tick);
        if (!isfinite(dth[i]) || (!skip_nan_clip && !isfinite(c->dtheta_raw[i]))) {
            FZ_FAIL("successful tick with a non-finite velocity: joint %d dtheta %g, Eq. 21 solution %g "
                    "(a non-finite intermediate must give DSM_E_NONFINITE)",
                    (int)i, (double)dth[i], (double)c->dtheta_raw[i]);
        }
        if (valid) {
            /* θ̇* is θ_cmd − θ*: within vmax·tick up to the round-off of that difference */
            const double dtol = vlim * (1.0 + 4.0 * FZ_EPS) + 2.0 * FZ_EPS * fabs((double)theta[i]);
            if (!(fabs((double)dth[i]) <= dtol)) {
                FZ_FAIL("joint %d: |dtheta| = %.17g > vmax*tick = %.17g", (int)i, (double)dth[i], vlim);
            }
            const double step = fabs((double)cmd[i] - (double)theta[i]);
            const double tol = vlim * (1.0 + 4.0 * FZ_EPS) + 2.0 * FZ_EPS * fabs((double)theta[i]);
            if (!(step <= tol)) {
                FZ_FAIL("joint %d: |theta_cmd - theta*| = %.17g > vmax*tick = %.17g (theta* %.17g valid)",
                        (int)i, step, vlim, (double)theta[i]);
            }
        }
    }
    return st;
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
    if (st != DSM_OK && st != DSM_E_NONFINITE && st != DSM_E_WORKSPACE && st != DSM_E_NOT_SPD) {
        FZ_FAIL("dsm_controller_set_goal returned %s (%d)", dsm_status_name(st), (int)st);
    }
    if (st == DSM_OK || st == DSM_E_WORKSPACE) {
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
            /* IK posture within the limits (clamped after every step; 0 steps leave the seed θ̄_T) */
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
