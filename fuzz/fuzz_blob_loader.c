/* fuzz_blob_loader.c - libFuzzer harness: arbitrary bytes into dsm_model_load(); whatever loads is then
 * run for a few controller ticks with every safety invariant of fuzz_common.h checked.
 *
 * Each input is tried twice:
 *   1. as is, in libFuzzer's exactly-sized heap copy (ASan catches any read outside [0, len)), and
 *   2. "repaired": if the header's K, n, E are in range, the total-length field is set to the length
 *      those dimensions need, the bytes are copied (zero-padded or cut) into an exactly-sized heap buffer
 *      at an odd address (the loader must accept unaligned blobs), and the CRC is recomputed, so that the
 *      fuzzer gets past the CRC and exercises every table rule, the GMR, the kinematics and Eq. 21 on
 *      adversarial (but loader-accepted) numbers.
 * The loader must also be deterministic and must not depend on bytes past the blob's length. */
#include <stdint.h>

#include "fuzz_common.h"

#define FZ_TICKS 24

static uint32_t rd_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void wr_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void run_controller(const dsm_model *md)
{
    static dsm_controller c; /* static: the struct is large, keep the fuzzer's stack small */
    memset(&c, 0xA5, sizeof c); /* garbage in: init must set everything it reads */
    dsm_status st = dsm_controller_init(&c, md, NULL);
    fz_known_status(st, "dsm_controller_init");
    if (st != DSM_OK) {
        /* the loader accepted alpha, beta > 0, gamma0 >= 0 and finite: init must accept them */
        FZ_FAIL("dsm_controller_init on a loaded model returned %s", dsm_status_name(st));
    }
    fz_check_command(md, c.last_cmd, "last_cmd after init");
    dsm_real theta[DSM_MAX_JOINTS];
    memcpy(theta, c.last_cmd, sizeof theta);
    for (int t = 0; t < FZ_TICKS; ++t) {
        if (t == FZ_TICKS / 3 && md->m > 0) {
            /* a task goal: the mean end's x (IK inside), then a perturbation-free continuation */
            (void)fz_set_goal(&c, md->end, NULL);
        }
        if (t == 2 * FZ_TICKS / 3) {
            (void)fz_set_goal(&c, NULL, md->start + md->m);
        }
        st = fz_step(&c, theta);
        if (st == DSM_OK) {
            memcpy(theta, c.theta_cmd, sizeof theta); /* ideal plant */
        }
    }
    /* the tick after T: exercise τ clamp and γ = 0 cheaply by jumping k is not possible from outside;
     * a reset must bring back the initial command */
    st = dsm_controller_reset(&c);
    if (st != DSM_OK || c.k != 0) {
        FZ_FAIL("dsm_controller_reset: %s, k = %d", dsm_status_name(st), (int)c.k);
    }
    fz_check_command(md, c.last_cmd, "last_cmd after reset");
}

static void try_load(const uint8_t *blob, size_t len)
{
    static dsm_model md, md2;
    memset(&md, 0x5A, sizeof md);
    const dsm_status st = dsm_model_load(&md, blob, len);
    fz_known_status(st, "dsm_model_load");
    if (st != DSM_OK) {
        if (md.loaded == DSM_MODEL_LOADED) {
            FZ_FAIL("dsm_model_load failed (%s) but marked the model loaded", dsm_status_name(st));
        }
        return;
    }
    if (md.loaded != DSM_MODEL_LOADED) {
        FZ_FAIL("dsm_model_load OK but the model is not marked loaded");
    }
    /* deterministic: a second load gives the same status and the same tables */
    memset(&md2, 0x00, sizeof md2);
    if (dsm_model_load(&md2, blob, len) != DSM_OK || md2.K != md.K || md2.n != md.n || md2.E != md.E ||
        memcmp(md2.prior, md.prior, (size_t)md.K * sizeof md.prior[0]) != 0) {
        FZ_FAIL("dsm_model_load is not deterministic");
    }
    for (int32_t k = 0; k < md.K; ++k) {
        if (memcmp(md2.sighat[k], md.sighat[k], (size_t)md.d * sizeof md.sighat[k][0]) != 0 ||
            memcmp(md2.mu_out[k], md.mu_out[k], (size_t)md.d * sizeof md.mu_out[k][0]) != 0) {
            FZ_FAIL("dsm_model_load is not deterministic (component %d)", (int)k);
        }
    }
    if (md.K < 1 || md.K > DSM_MAX_COMPONENTS || md.n < 1 || md.n > DSM_MAX_JOINTS || md.E < 0 ||
        md.E > DSM_MAX_EFFECTORS || md.m != 3 * md.E || md.d != md.m + md.n || md.T < 1) {
        FZ_FAIL("loaded model with dimensions K=%d n=%d E=%d T=%d", (int)md.K, (int)md.n, (int)md.E, (int)md.T);
    }
    if (dsm_blob_length(md.K, md.n, md.E) > len) {
        FZ_FAIL("loaded a blob longer than the buffer");
    }
    run_controller(&md);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_selftest(data, size);
    try_load(data, size);
    if (size < DSM_BLOB_HEADER_SIZE) {
        return 0;
    }
    const uint32_t K = rd_u32(data + 16), n = rd_u32(data + 20), E = rd_u32(data + 24);
    if (K < 1u || K > DSM_MAX_COMPONENTS || n < 1u || n > DSM_MAX_JOINTS || E > DSM_MAX_EFFECTORS) {
        return 0;
    }
    const size_t want = dsm_blob_length((int32_t)K, (int32_t)n, (int32_t)E);
    uint8_t *raw = (uint8_t *)malloc(want + 1u);
    if (raw == NULL) {
        return 0;
    }
    uint8_t *blob = raw + 1; /* odd address; the allocation ends exactly at the blob's end */
    memset(blob, 0, want);
    memcpy(blob, data, size < want ? size : want);
    wr_u32(blob + 36, (uint32_t)want);
    wr_u32(blob + want - 4u, dsm_crc32(blob, want - 4u));
    try_load(blob, want);
    free(raw);
    return 0;
}
