/* dsm_modulation.c - the modulation modes of docs/numerics.md §5 (steps 2-5) and their table. A mode is two
 * bodies for d outputs (desired, advance: dsm/dsm_modulation.h says what each does), MODE_FUNCTIONS(mode) and
 * one line of `modes` below at its code. */
#include "dsm/dsm_modulation.h"
#include "dsm/dsm_field.h"
#include "dsm_fixed.h"
#include "dsm_math.h"

/* ---- velocity (the paper's): e = ξ̇^o − v^s1, ξ̇^d = v^s2 + γ e; s1 replays from ξ̄_0 towards g1 at Δs·α ---- */
DSM_INLINE void velocity_desired_d(dsm_controller *c, dsm_real s, dsm_real *v2n, const int32_t d)
{
    const dsm_real a = c->alpha, b = c->beta, Tr = (dsm_real)c->model->T;
    const dsm_real r = s < Tr ? (Tr - s) / Tr : DSM_R(0.0);
    const dsm_real gam = c->cfg.gamma0 * (r * r);
    const dsm_real *xo = c->xi_dot_o, *g2 = c->g2, *xm = c->xi_meas, *v2 = c->s2_v, *v1 = c->s1_v;
    c->gamma = gam;
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real ei = xo[i] - v1[i];
        const dsm_real v = v2[i];
        const dsm_real vn = v + a * (-v + b * (g2[i] - xm[i]));
        c->e[i] = ei;
        v2n[i] = vn;
        c->xi_dot_d[i] = vn + gam * ei;
    }
}

/* s1 advanced by Δs: v ← v + Δs·α(−v + β(g1 − ξ^s1)), ξ^s1 ← ξ^s1 + Δs·v; checked finite first (computed
 * twice, the same expressions: no buffer), stored only then */
DSM_INLINE dsm_status velocity_advance_d(dsm_controller *c, const int32_t d)
{
    const dsm_real ds = c->dphase, a = ds * c->alpha, b = c->beta;
    dsm_real acc = 0;
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real v = c->s1_v[i];
        const dsm_real v1 = v + a * (-v + b * (c->g1[i] - c->s1_xi[i]));
        const dsm_real x1 = c->s1_xi[i] + ds * v1;
        acc += (v1 - v1) + (x1 - x1); /* NaN exactly when v1 or x1 is ±inf or NaN */
    }
    if (acc != 0) {
        return DSM_E_NONFINITE;
    }
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real v = c->s1_v[i];
        const dsm_real v1 = v + a * (-v + b * (c->g1[i] - c->s1_xi[i]));
        c->s1_v[i] = v1;
        c->s1_xi[i] = c->s1_xi[i] + ds * v1;
    }
    return DSM_OK;
}

/* ---- acceleration: while s < T the path ξ^o's residual with respect to the DS as an acceleration of v^s2,
 * ξ̇^d = v^s2, γ reported 0; the path frozen from T on ---- */
DSM_INLINE void acceleration_desired_d(dsm_controller *c, dsm_real s, dsm_real *v2n, const int32_t d)
{
    const dsm_real a = c->alpha, b = c->beta, Tr = (dsm_real)c->model->T;
    const dsm_real *xo = c->xi_dot_o, *g2 = c->g2, *xm = c->xi_meas, *v2 = c->s2_v;
    const dsm_real *pv = c->path_v_prev, *px = c->path_xi, *g1 = c->g1;
    c->gamma = 0;
    for (int32_t i = 0; i < d; ++i) {
        /* full α, not Δs·α: this term cancels the reaching DS's own step, which runs every tick, so a held arm
         * keeps v^s2 at the path's velocity (numerics.md §5, the phase clock) */
        const dsm_real ei = s < Tr ? (xo[i] - pv[i]) - a * (-pv[i] + b * (g1[i] - px[i])) : DSM_R(0.0);
        const dsm_real v = v2[i];
        const dsm_real vn = (v + a * (-v + b * (g2[i] - xm[i]))) + ei;
        c->e[i] = ei;
        v2n[i] = vn;
        c->xi_dot_d[i] = vn;
    }
}

/* the path advanced by Δs while s < T: ξ^o ← ξ^o + Δs·ξ̇^o, ξ̇^o_prev ← ξ̇^o; checked finite first */
DSM_INLINE dsm_status acceleration_advance_d(dsm_controller *c, const int32_t d)
{
    if (!(c->phase < (dsm_real)c->model->T)) {
        return DSM_OK; /* the path stays frozen */
    }
    const dsm_real ds = c->dphase;
    dsm_real acc = 0;
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real x1 = c->path_xi[i] + ds * c->xi_dot_o[i];
        acc += (x1 - x1) + (c->xi_dot_o[i] - c->xi_dot_o[i]);
    }
    if (acc != 0) {
        return DSM_E_NONFINITE;
    }
    for (int32_t i = 0; i < d; ++i) {
        const dsm_real v1 = c->xi_dot_o[i];
        c->path_xi[i] = c->path_xi[i] + ds * v1;
        c->path_v_prev[i] = v1;
    }
    return DSM_OK;
}

/* The entry points of mode `fn` from its bodies fn##_desired_d / fn##_advance_d: for any shape (d of the
 * model) and, where the tick has a copy for the shipped shape (dsm_fixed.h) and speed counts, for that shape
 * with d a constant (the loops unrolled); else (no such copy, or -Os: the board image) the general ones serve
 * both. */
#if DSM_FAST_SHAPE && !defined(__OPTIMIZE_SIZE__)
#define MODE_FAST(fn)                                                           \
    static void fn##_desired_fast(dsm_controller *c, dsm_real s, dsm_real *v2n) \
    {                                                                           \
        fn##_desired_d(c, s, v2n, DSM_FAST_OUT);                                \
    }                                                                           \
    static dsm_status fn##_advance_fast(dsm_controller *c) { return fn##_advance_d(c, DSM_FAST_OUT); }
#define MODE_ENTRY(name, fn) {name, fn##_desired, fn##_advance, fn##_desired_fast, fn##_advance_fast, NULL}
#else
#define MODE_FAST(fn)
#define MODE_ENTRY(name, fn) {name, fn##_desired, fn##_advance, fn##_desired, fn##_advance, NULL}
#endif
#define MODE_FUNCTIONS(fn)                                                                                             \
    static void fn##_desired(dsm_controller *c, dsm_real s, dsm_real *v2n) { fn##_desired_d(c, s, v2n, c->model->d); } \
    static dsm_status fn##_advance(dsm_controller *c) { return fn##_advance_d(c, c->model->d); }                       \
    MODE_FAST(fn)

MODE_FUNCTIONS(velocity)
MODE_FUNCTIONS(acceleration)

/* ---- autonomous (docs/numerics.md §9): the learnt field of the state replaces steps 1-6a; no state, e = 0,
 * γ = 0. desired / advance are what the tick would call for a mode without field_tick: ξ̇^d as it stands, v^s2
 * kept, nothing advanced. ---- */
static void autonomous_desired(dsm_controller *c, dsm_real s, dsm_real *v2n)
{
    (void)s;
    const int32_t d = c->model->d;
    c->gamma = 0;
    for (int32_t i = 0; i < d; ++i) {
        c->e[i] = 0;
        v2n[i] = c->s2_v[i];
    }
}

static dsm_status autonomous_advance(dsm_controller *c)
{
    (void)c;
    return DSM_OK;
}

/* the field's steps through the bound field's tick (set by dsm_field_load): the table names no field code, so an
 * image that never loads a field links none of dsm_field.c */
static dsm_status autonomous_field_tick(dsm_controller *c, const dsm_real *theta)
{
    const dsm_field *f = c->field;
    if (f == NULL || f->tick == NULL) {
        return DSM_E_NOT_INIT;
    }
    const int32_t d = c->model->d;
    c->gamma = 0;
    for (int32_t i = 0; i < d; ++i) {
        c->e[i] = 0;
    }
    return f->tick(c, theta);
}

_Static_assert(DSM_MODULATION_AUTONOMOUS == DSM_FIELD_MODE_CODE, "the autonomous mode's code is the field's");

/* ---- the table: one line per mode, at its code; as long as the largest code + 1 (the codes above it have no
 * mode, and a table of all DSM_MODULATION_CODES entries would be flash of zeros in every image) ---- */
static const dsm_modulation_mode modes[] = {
    [DSM_MODULATION_VELOCITY] = MODE_ENTRY("velocity", velocity),
    [DSM_MODULATION_ACCELERATION] = MODE_ENTRY("acceleration", acceleration),
    [DSM_MODULATION_AUTONOMOUS] = {"autonomous", autonomous_desired, autonomous_advance, autonomous_desired,
                                   autonomous_advance, autonomous_field_tick},
};
#define MODE_COUNT ((int32_t)(sizeof modes / sizeof modes[0]))
_Static_assert(sizeof modes / sizeof modes[0] <= DSM_MODULATION_CODES, "a mode's code is one of the blob's codes");

dsm_status dsm_modulation_get(int32_t code, const dsm_modulation_mode **mode)
{
    if (mode == NULL) {
        return DSM_E_ARG;
    }
    *mode = NULL;
    if (code < 0 || code >= MODE_COUNT || modes[code].desired == NULL) {
        return DSM_E_ARG;
    }
    *mode = &modes[code];
    return DSM_OK;
}

dsm_status dsm_modulation_code(const char *name, int32_t *code)
{
    if (name == NULL || code == NULL) {
        return DSM_E_ARG;
    }
    for (int32_t k = 0; k < MODE_COUNT; ++k) {
        const char *p = modes[k].name, *q = name;
        if (p == NULL) {
            continue;
        }
        while (*p != '\0' && *p == *q) {
            ++p;
            ++q;
        }
        if (*p == '\0' && *q == '\0') {
            *code = k;
            return DSM_OK;
        }
    }
    return DSM_E_ARG;
}
