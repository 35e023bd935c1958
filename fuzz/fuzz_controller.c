/* fuzz_controller.c - libFuzzer harness: a whole controller run on a valid model (the shipped
 * demonstrations trained and exported by `dsmod export`, embedded at build time: fz_models_*.c), driven by
 * fuzzed measurements (ideal plant plus perturbations, NaN, ±inf, huge, raw bit patterns, exact and
 * just-outside limits) and fuzzed goals (task, joint, both, none; reachable postures, raw and non-finite
 * values), with resets and bursts of ideal ticks past T. Every measurement also goes through a model of
 * the node's acceptance (fz_node_tick: limits widened by a tolerance, no jumps): the plant follows the
 * commands the node would publish. Every tick and goal is checked against the invariants of
 * fuzz_common.h; a violation abort()s.
 *
 * Input: byte 0 picks the model (bits 0-2) and the clock (bit 3 flips the blob's clock; bits 4-7: 0 keeps
 * the blob's ρ_full, v > 0 sets ρ_full = v / 15), byte 1 the configuration (modulation override, gamma0),
 * then a stream of operations, each an opcode byte followed by its operands (reads past the end give 0). */
#include <stdint.h>

#include "fuzz_common.h"

extern const unsigned char *const fz_model_blobs[];
extern const size_t fz_model_lens[];
extern const char *const fz_model_names[];
extern const int fz_model_count;

#define FZ_MAX_TICKS 1500

typedef struct reader {
    const uint8_t *p;
    size_t n, i;
} reader;

static uint8_t rd8(reader *r) { return r->i < r->n ? r->p[r->i++] : 0u; }

static dsm_real rd_raw_real(reader *r)
{
    uint8_t b[sizeof(dsm_real)];
    for (size_t i = 0; i < sizeof b; ++i) {
        b[i] = rd8(r);
    }
    dsm_real v;
    memcpy(&v, b, sizeof v);
    return v;
}

static dsm_real lerp_limit(const dsm_model *md, int32_t i, uint8_t u)
{
    const dsm_real lo = fz_lo(md, i), hi = fz_hi(md, i);
    /* joint-only models have limits ±1e30: keep postures in a sane range there */
    const dsm_real a = lo < DSM_R(-10.0) ? DSM_R(-10.0) : lo;
    const dsm_real b = hi > DSM_R(10.0) ? DSM_R(10.0) : hi;
    return a + (b - a) * ((dsm_real)u / DSM_R(255.0));
}

/* A special or arbitrary real (tag 8..15), or NaN-free perturbation of base (tag 0..7). */
static dsm_real rd_value(reader *r, dsm_real base, dsm_real lo, dsm_real hi)
{
    const uint8_t tag = rd8(r);
    switch (tag & 15u) {
    case 8: return (dsm_real)NAN;
    case 9: return (dsm_real)INFINITY;
    case 10: return -(dsm_real)INFINITY;
    case 11: return (tag & 16u) ? DSM_R(1e30) : DSM_R(-1e30);
#ifdef DSM_REAL_FLOAT
    case 12: return (tag & 16u) ? FLT_MAX : -FLT_MAX;
#else
    case 12: return (tag & 16u) ? DBL_MAX : -DBL_MAX;
#endif
    case 13: return rd_raw_real(r);
    case 14: return (tag & 16u) ? hi : lo;
    case 15: {
        const dsm_real out = (dsm_real)(rd8(r) + 1) * DSM_R(1e-3);
        return (tag & 16u) ? hi + out : lo - out;
    }
    default: {
        /* base + (int8 · 2^-e): perturbations from 1 rad down to ~1e-9 rad */
        const int8_t s = (int8_t)rd8(r);
        const int e = (int)(tag >> 4); /* 0..15 */
        return base + (dsm_real)s * DSM_R(0.01) * (dsm_real)ldexp(1.0, -2 * e);
    }
    }
}

static void rd_posture(reader *r, const dsm_model *md, dsm_real *th)
{
    for (int32_t i = 0; i < md->n; ++i) {
        th[i] = lerp_limit(md, i, rd8(r));
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_selftest(data, size);
    static dsm_model md;
    static dsm_controller c;
    reader r = {data, size, 0};
    const uint8_t mbyte = rd8(&r);
    const int which = (int)((mbyte & 7u) % (uint8_t)fz_model_count);
    const dsm_status lst = dsm_model_load(&md, fz_model_blobs[which], fz_model_lens[which]);
    if (lst != DSM_OK) {
        FZ_FAIL("embedded model %s does not load: %s", fz_model_names[which], dsm_status_name(lst));
    }
    dsm_controller_config cfg;
    const dsm_status cst = dsm_controller_config_default(&md, &cfg);
    if (cst != DSM_OK) {
        FZ_FAIL("dsm_controller_config_default of a loaded model: %s", dsm_status_name(cst));
    }
    const uint8_t cbyte = rd8(&r);
    if (cbyte & 1u) {
        cfg.modulation = 1 - cfg.modulation;
    }
    if (cbyte & 2u) {
        cfg.gamma0 = (dsm_real)(cbyte >> 2) * DSM_R(0.25); /* 0 .. 15.75 */
    }
    if (mbyte & 8u) {
        cfg.clock = cfg.clock == DSM_CLOCK_PHASE ? DSM_CLOCK_TIME : DSM_CLOCK_PHASE;
    }
    if (mbyte >> 4) {
        cfg.rho_full = (dsm_real)(mbyte >> 4) / DSM_R(15.0); /* 1/15 .. 1 */
    }
    dsm_status st = dsm_controller_init(&c, &md, &cfg);
    if (st != DSM_OK) {
        FZ_FAIL("dsm_controller_init: %s", dsm_status_name(st));
    }
    const int32_t m = md.m, n = md.n;
    dsm_real theta[DSM_MAX_JOINTS], meas[DSM_MAX_JOINTS], gx[DSM_MAX_TASK], gt[DSM_MAX_JOINTS];
    dsm_real post[DSM_MAX_JOINTS];
    memcpy(theta, c.last_cmd, sizeof theta); /* the plant starts at the initial command */
    fz_node node;
    memset(&node, 0, sizeof node);
    int ticks = 0;
    while (r.i < r.n && ticks < FZ_MAX_TICKS) {
        const uint8_t op = rd8(&r);
        switch (op % 10u) {
        case 0:
        case 1:
        case 2:
        case 3: { /* one tick, fuzzed measurement */
            for (int32_t i = 0; i < n; ++i) {
                meas[i] = rd_value(&r, theta[i], fz_lo(&md, i), fz_hi(&md, i));
            }
            ++ticks;
            const int out = fz_node_tick(&c, &node, meas);
            if (out == 1) {
                /* the node published the command: the plant goes there (a plant measured outside the
                 * limits comes back at vmax) */
                memcpy(theta, c.theta_cmd, sizeof theta);
            } else if (out < 0) {
                /* not accepted: the bare controller gets it all the same (its own error contract, and the
                 * step bound for any finite measurement); the node model publishes nothing */
                (void)fz_step(&c, meas);
            }
            break;
        }
        case 4: { /* a burst of ideal-plant ticks (gets k past T); opcodes >= 200: the arm held where it is */
            const int held = op >= 200u;
            const int burst = 1 + 2 * (int)rd8(&r);
            for (int b = 0; b < burst && ticks < FZ_MAX_TICKS; ++b, ++ticks) {
                if (fz_node_tick(&c, &node, theta) == 1 && !held) {
                    memcpy(theta, c.theta_cmd, sizeof theta);
                }
            }
            break;
        }
        case 5: { /* task goal: FK of a posture within the limits, each coordinate maybe fuzzed */
            rd_posture(&r, &md, post);
            if (m > 0 && dsm_fk(&md, post, gx) != DSM_OK) {
                FZ_FAIL("dsm_fk of a posture within the limits fails");
            }
            for (int32_t i = 0; i < m; ++i) {
                gx[i] = rd_value(&r, gx[i], gx[i] - DSM_R(0.1), gx[i] + DSM_R(0.1));
            }
            (void)fz_set_goal(&c, gx, NULL);
            break;
        }
        case 6: { /* joint goal */
            rd_posture(&r, &md, post);
            for (int32_t i = 0; i < n; ++i) {
                gt[i] = rd_value(&r, post[i], fz_lo(&md, i), fz_hi(&md, i));
            }
            (void)fz_set_goal(&c, NULL, gt);
            break;
        }
        case 7: { /* both */
            rd_posture(&r, &md, post);
            if (m > 0 && dsm_fk(&md, post, gx) != DSM_OK) {
                FZ_FAIL("dsm_fk of a posture within the limits fails");
            }
            for (int32_t i = 0; i < m; ++i) {
                gx[i] = rd_value(&r, gx[i], gx[i] - DSM_R(0.1), gx[i] + DSM_R(0.1));
            }
            for (int32_t i = 0; i < n; ++i) {
                gt[i] = rd_value(&r, post[i], fz_lo(&md, i), fz_hi(&md, i));
            }
            (void)fz_set_goal(&c, m > 0 ? gx : NULL, gt);
            break;
        }
        case 8: /* no goal: back to g1 */ (void)fz_set_goal(&c, NULL, NULL); break;
        default: { /* reset (the goal is kept) */
            dsm_real g2[DSM_MAX_OUT];
            memcpy(g2, c.g2, sizeof g2);
            st = dsm_controller_reset(&c);
            if (st != DSM_OK || c.k != 0 || c.phase != 0 || memcmp(g2, c.g2, sizeof g2) != 0) {
                FZ_FAIL("dsm_controller_reset: %s, k %d, phase %g, goal kept %d", dsm_status_name(st), (int)c.k,
                        (double)c.phase, memcmp(g2, c.g2, sizeof g2) == 0);
            }
            fz_check_command(&md, c.last_cmd, "last_cmd after reset");
            break;
        }
        }
    }
    return 0;
}
