/* dsm_modulation.h - the modulation modes: steps 2-5 of the tick (docs/numerics.md §5), one entry per mode in
 * a const table indexed by the mode's code (cfg.modulation; the blob's flags, docs/blob-format.md). The
 * controller reaches a mode only through its entry; docs/design.md ("Adding a modulation mode") lists what a
 * new mode touches. */
#ifndef DSM_MODULATION_H
#define DSM_MODULATION_H

#include "dsm/dsm_controller.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Mode codes are 0..DSM_MODULATION_CODES - 1 (the blob's five mode bits). */
#define DSM_MODULATION_CODES 32

/* One mode. The controller calls, in each tick that got as far (after the GMR and the FK, s the clock of the
 * tick: k, or the phase s):
 *   desired(c, s, v2n): e (c->e), the reported γ (c->gamma), ξ̇^d (c->xi_dot_d) and v^s2 of the next tick
 *     (v2n, d values) from the GMR mean c->xi_dot_o, the measured state c->xi_meas, c->g1, c->g2, c->s2_v and
 *     the mode's own states; it changes no state;
 *   advance(c), once Eq. 21, the avoidance stage and v2n were found finite: the mode's next states (with
 *     Δs = c->dphase); DSM_OK when every one is finite, and only then are they stored; else
 *     DSM_E_NONFINITE and nothing changes. */
typedef struct dsm_modulation_mode {
    const char *name; /* the --modulation / dsmod name, e.g. "velocity" */
    void (*desired)(dsm_controller *c, dsm_real s, dsm_real *v2n);
    dsm_status (*advance)(dsm_controller *c);
    /* the same two for the shape the tick has a copy for (the build's DSM_FAST_TASK, DSM_FAST_JOINTS: d a
     * constant), called only for a model of that shape; the general ones where the build has no such copy */
    void (*desired_fast)(dsm_controller *c, dsm_real s, dsm_real *v2n);
    dsm_status (*advance_fast)(dsm_controller *c);
    /* a mode on the state (autonomous; NULL for the time-indexed ones): steps 1-6a of the tick at the measured
     * joints theta (c->xi_dot_d, c->w, c->dtheta_raw, c->e = 0, c->gamma = 0), replacing the GMR, desired and
     * Eq. 21; it keeps no state, so advance is not called. DSM_OK or the status of the failed stage. */
    dsm_status (*field_tick)(dsm_controller *c, const dsm_real *theta);
} dsm_modulation_mode;

/* The entry of mode code `code` in *mode: DSM_OK, or DSM_E_ARG (and *mode = NULL) for a code no mode has
 * (outside 0..DSM_MODULATION_CODES - 1 or an empty entry); mode NULL: DSM_E_ARG. */
DSM_NODISCARD dsm_status dsm_modulation_get(int32_t code, const dsm_modulation_mode **mode);

/* The code of the mode called `name` (NUL-terminated) in *code: DSM_OK, or DSM_E_ARG (code unchanged). */
DSM_NODISCARD dsm_status dsm_modulation_code(const char *name, int32_t *code);

#ifdef __cplusplus
}
#endif

#endif /* DSM_MODULATION_H */
