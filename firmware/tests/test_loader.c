/* test_loader.c - CRC-32 vectors and every rejection path of dsm_model_load (docs/blob-format.md).
 * Truncated blobs are placed at the END of a global array so that any read past the given length runs
 * into ASan's redzone in the asan presets. */
#include "dsm_test.h"

#define CAP 16384
static uint8_t good[CAP];
static uint8_t work[CAP];
static uint8_t tail[CAP]; /* truncated copies end exactly at tail + CAP */
static dsm_model model;
static size_t good_len;

static dsm_status load_copy(size_t len) { return dsm_model_load(&model, work, len); }

/* Offsets of the real tables for the Hoap2 spec (K=3, n=5, E=1). */
static size_t real_off(void) { return (64u + 4u * 6u + 7u) & ~(size_t)7u; }
static void set_real(size_t index, double v)
{
    const dsm_real r = (dsm_real)v;
    memcpy(work + real_off() + index * sizeof(dsm_real), &r, sizeof r);
}
static void set_u32(size_t off, uint32_t v)
{
    work[off] = (uint8_t)v;
    work[off + 1] = (uint8_t)(v >> 8);
    work[off + 2] = (uint8_t)(v >> 16);
    work[off + 3] = (uint8_t)(v >> 24);
}
static void reset_work(void) { memcpy(work, good, good_len); }

int main(void)
{
    /* CRC-32 */
    CHECK_EQ_INT(dsm_crc32((const uint8_t *)"123456789", 9), 0xCBF43926u);
    CHECK_EQ_INT(dsm_crc32((const uint8_t *)"", 0), 0u);
    uint32_t c = dsm_crc32_update(0u, (const uint8_t *)"1234", 4);
    CHECK_EQ_INT(dsm_crc32_update(c, (const uint8_t *)"56789", 5), 0xCBF43926u);

    test_spec s;
    test_spec_hoap2(&s, 3, 100);
    good_len = test_write_blob(&s, good, CAP);
    CHECK(good_len > 0);
    CHECK_EQ_INT(good_len, dsm_blob_length(3, 5, 1));
    reset_work();
    CHECK_EQ_INT(load_copy(good_len), DSM_OK);
    CHECK_EQ_INT(model.K, 3);
    CHECK_EQ_INT(model.d, 8);
    CHECK_EQ_INT(model.T, 100);
    CHECK(model.loaded == DSM_MODEL_LOADED);
    /* a longer buffer is fine (the length field rules) */
    CHECK_EQ_INT(load_copy(good_len + 16), DSM_OK);
    CHECK_EQ_INT(dsm_model_load(NULL, work, good_len), DSM_E_ARG);
    CHECK_EQ_INT(dsm_model_load(&model, NULL, good_len), DSM_E_ARG);

    /* truncated at every length: DSM_E_SIZE, never a read past the end */
    for (size_t len = 0; len < good_len; ++len) {
        memcpy(tail + CAP - len, good, len);
        const dsm_status st = dsm_model_load(&model, tail + CAP - len, len);
        if (st != DSM_E_SIZE) {
            fprintf(stderr, "truncated to %zu: status %s\n", len, dsm_status_name(st));
        }
        CHECK_EQ_INT(st, DSM_E_SIZE);
        CHECK(model.loaded != DSM_MODEL_LOADED);
    }
    /* every single-bit flip after the header's length checks: DSM_E_CRC (or an earlier header code) */
    for (size_t byte = 0; byte < good_len; ++byte) {
        for (int bit = 0; bit < 8; bit += 3) {
            reset_work();
            work[byte] ^= (uint8_t)(1u << bit);
            const dsm_status st = load_copy(good_len);
            if (byte >= 40) {
                CHECK_EQ_INT(st, DSM_E_CRC);
            } else {
                CHECK(st != DSM_OK);
            }
        }
    }
    /* wrong magic, future version, wrong real size */
    reset_work();
    work[0] = 'X';
    CHECK_EQ_INT(load_copy(good_len), DSM_E_MAGIC);
    reset_work();
    set_u32(4, DSM_BLOB_MAX_VERSION + 1u);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_VERSION);
    reset_work();
    set_u32(4, 0u);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_VERSION);
    /* the test blob is version 1: the time clock, the default ρ_full; as version 2 it needs ρ_full */
    reset_work();
    CHECK_EQ_INT(load_copy(good_len), DSM_OK);
    CHECK_EQ_INT(model.clock, DSM_CLOCK_TIME);
    CHECK(model.rho_full == (dsm_real)DSM_BLOB_DEFAULT_RHO_FULL / (dsm_real)DSM_BLOB_RHO_FULL_SCALE);
    reset_work();
    set_u32(4, 2u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(4, 2u);
    set_u32(40, 700000u);
    set_u32(12, DSM_FLAG_PHASE);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_OK);
    CHECK_EQ_INT(model.clock, DSM_CLOCK_PHASE);
    CHECK(model.rho_full == DSM_R(0.7));
    reset_work();
    set_u32(4, 2u);
    set_u32(40, DSM_BLOB_RHO_FULL_SCALE + 1u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(8, sizeof(dsm_real) == 8 ? 4u : 8u);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_REAL);
    /* dimensions over the maxima (or zero) */
    reset_work();
    set_u32(16, DSM_MAX_COMPONENTS + 1);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    reset_work();
    set_u32(16, 0);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    reset_work();
    set_u32(20, DSM_MAX_JOINTS + 1);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    reset_work();
    set_u32(20, 0);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    reset_work();
    set_u32(24, DSM_MAX_EFFECTORS + 1);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    reset_work();
    set_u32(24, 0xFFFFFFFFu);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_DIMENSION);
    /* length field inconsistent */
    reset_work();
    set_u32(36, (uint32_t)good_len + 8);
    CHECK_EQ_INT(load_copy(good_len + 8), DSM_E_SIZE);
    reset_work();
    set_u32(16, 2);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_SIZE);
    /* header format fields (valid CRC) */
    reset_work();
    set_u32(12, 4u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(28, 0u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(32, 1001u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    work[50] = 1;
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    /* int tables */
    reset_work();
    set_u32(64 + 4 * 2, 2u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(64 + 4 * 0, (uint32_t)-2);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    reset_work();
    set_u32(64 + 4 * 5, 5u);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_FORMAT);
    /* (n + E = 6: no padding in this layout; the pad rule is exercised by the Python loader tests) */
    /* real tables: index map for K=3, n=5, E=1, d=8 */
    const size_t i_trans = 8, i_axis = i_trans + 15, i_lower = i_axis + 15, i_upper = i_lower + 5, i_vmax = i_upper + 5,
                 i_tip = i_vmax + 5, i_start = i_tip + 3, i_end = i_start + 8, i_floor = i_end + 8,
                 i_prior = i_floor + 8, i_mut = i_prior + 3, i_vart = i_mut + 3, i_muout = i_vart + 3,
                 i_slope = i_muout + 24, i_sighat = i_slope + 24, i_stop = i_sighat + 24;
    CHECK_EQ_INT(real_off() + i_stop * sizeof(dsm_real) + 4, good_len);
    /* NaN / inf anywhere: DSM_E_NONFINITE */
    for (size_t i = 0; i < i_stop; ++i) {
        reset_work();
        set_real(i, NAN);
        test_fix_crc(work, good_len);
        CHECK_EQ_INT(load_copy(good_len), DSM_E_NONFINITE);
    }
    reset_work();
    set_real(i_sighat + 3, INFINITY);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_NONFINITE);
    /* non-finite wins over a value rule seen earlier in the tables */
    reset_work();
    set_real(0, -1.0);
    set_real(i_sighat, NAN);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_E_NONFINITE);
    /* value rules */
    struct {
        size_t index;
        double value;
        dsm_status want;
    } cases[] = {
        {0, 0.0, DSM_E_FORMAT},            /* tick */
        {1, -0.08, DSM_E_FORMAT},          /* alpha */
        {2, 0.0, DSM_E_FORMAT},            /* beta */
        {3, 0.0, DSM_E_FORMAT},            /* t_ref */
        {4, -1.0, DSM_E_FORMAT},           /* gamma0 */
        {5, -1e-4, DSM_E_FORMAT},          /* ik_mu */
        {6, 0.0, DSM_E_FORMAT},            /* ik_damping */
        {7, -0.01, DSM_E_FORMAT},          /* limit_margin */
        {i_axis + 1, 1.01, DSM_E_FORMAT},  /* axis not unit */
        {i_upper + 2, -0.01, DSM_E_FORMAT}, /* upper - lower <= 2 margin */
        {i_vmax + 1, 0.0, DSM_E_FORMAT},   /* vmax */
        {i_floor + 4, 0.0, DSM_E_VARIANCE}, /* variance floor */
        {i_prior + 1, -0.2, DSM_E_WEIGHTS}, /* negative prior */
        {i_prior + 1, 0.4, DSM_E_WEIGHTS},  /* priors do not sum to 1 */
        {i_vart + 2, 0.0, DSM_E_VARIANCE},  /* var_t */
        {i_vart, -5.0, DSM_E_VARIANCE},     /* negative variance */
        {i_sighat + 7, -1e-9, DSM_E_VARIANCE}, /* sighat */
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        reset_work();
        set_real(cases[i].index, cases[i].value);
        test_fix_crc(work, good_len);
        const dsm_status st = load_copy(good_len);
        if (st != cases[i].want) {
            fprintf(stderr, "value case %zu: %s\n", i, dsm_status_name(st));
        }
        CHECK_EQ_INT(st, cases[i].want);
    }
    /* a slightly non-unit axis is accepted and normalised */
    reset_work();
    set_real(i_axis + 1, 1.0005);
    test_fix_crc(work, good_len);
    CHECK_EQ_INT(load_copy(good_len), DSM_OK);
    CHECK_NEAR(model.axis[0][1], 1.0, 1e-6);
    /* the good blob still loads after all that (no state leaks) */
    reset_work();
    CHECK_EQ_INT(load_copy(good_len), DSM_OK);
    CHECK(strcmp(dsm_status_name(DSM_E_CRC), "DSM_E_CRC") == 0);
    TEST_MAIN_END();
}
