/* dsm_test.c - blob writer and the Hoap2 test model for the C unit tests. */
#include "dsm_test.h"

int dsm_test_failures = 0;

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)((v >> 24) & 0xFFu);
}

static size_t put_reals(uint8_t *p, const double *v, size_t count)
{
    for (size_t i = 0; i < count; ++i) {
        const dsm_real r = (dsm_real)v[i];
        memcpy(p + i * sizeof(dsm_real), &r, sizeof r);
    }
    return count * sizeof(dsm_real);
}

void test_fix_crc(uint8_t *buf, size_t len) { put_u32(buf + len - 4, dsm_crc32(buf, len - 4)); }

size_t test_write_blob(const test_spec *s, uint8_t *buf, size_t cap)
{
    const size_t len = dsm_blob_length((int32_t)s->K, (int32_t)s->n, (int32_t)s->E);
    const size_t d = 3u * s->E + s->n;
    if (len > cap) {
        return 0;
    }
    memset(buf, 0, len);
    memcpy(buf, "DSMB", 4);
    put_u32(buf + 4, 1u);
    put_u32(buf + 8, (uint32_t)sizeof(dsm_real));
    put_u32(buf + 12, s->flags);
    put_u32(buf + 16, s->K);
    put_u32(buf + 20, s->n);
    put_u32(buf + 24, s->E);
    put_u32(buf + 28, s->T);
    put_u32(buf + 32, s->ik_iters);
    put_u32(buf + 36, (uint32_t)len);
    size_t off = 64;
    for (uint32_t i = 0; i < s->n; ++i, off += 4) {
        put_u32(buf + off, (uint32_t)s->parent[i]);
    }
    for (uint32_t e = 0; e < s->E; ++e, off += 4) {
        put_u32(buf + off, (uint32_t)s->eff_joint[e]);
    }
    off = (off + 7u) & ~(size_t)7u;
    off += put_reals(buf + off, s->scalars, 8);
    for (uint32_t i = 0; i < s->n; ++i) off += put_reals(buf + off, s->trans[i], 3);
    for (uint32_t i = 0; i < s->n; ++i) off += put_reals(buf + off, s->axis[i], 3);
    off += put_reals(buf + off, s->lower, s->n);
    off += put_reals(buf + off, s->upper, s->n);
    off += put_reals(buf + off, s->vmax, s->n);
    for (uint32_t e = 0; e < s->E; ++e) off += put_reals(buf + off, s->tip[e], 3);
    off += put_reals(buf + off, s->start, d);
    off += put_reals(buf + off, s->end, d);
    off += put_reals(buf + off, s->floor_, d);
    off += put_reals(buf + off, s->prior, s->K);
    off += put_reals(buf + off, s->mu_t, s->K);
    off += put_reals(buf + off, s->var_t, s->K);
    for (uint32_t k = 0; k < s->K; ++k) off += put_reals(buf + off, s->mu_out[k], d);
    for (uint32_t k = 0; k < s->K; ++k) off += put_reals(buf + off, s->slope[k], d);
    for (uint32_t k = 0; k < s->K; ++k) off += put_reals(buf + off, s->sighat[k], d);
    if (off + 4 != len) {
        return 0;
    }
    test_fix_crc(buf, len);
    return len;
}

void test_spec_hoap2(test_spec *s, uint32_t K, uint32_t T)
{
    memset(s, 0, sizeof *s);
    static const int32_t parent[5] = {-1, 0, 1, 2, 3};
    static const double trans[5][3] = {{0, 0, 0}, {-0.034, 0.0995, 0.09}, {0, 0, 0}, {0, 0, 0}, {0.101, 0, 0}};
    static const double axis[5][3] = {{0, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 0}, {0, 1, 0}};
    static const double lower[5] = {-0.0175, -1.5882, -0.0175, -1.5882, -2.0071};
    static const double upper[5] = {1.5708, 2.6354, 1.6755, 1.5882, 0.01745};
    static const double th0[5] = {0.0, 1.4, 0.2, -0.15, -0.5};
    static const double th1[5] = {0.1, 0.4, 0.5, 0.2, -1.1};
    s->flags = 0;
    s->K = K;
    s->n = 5;
    s->E = 1;
    s->T = T;
    s->ik_iters = 40;
    const double sc[8] = {0.01, 0.08, 0.02, 100.0, 2.0, 1e-4, 1e-3, 0.01};
    memcpy(s->scalars, sc, sizeof sc);
    for (int i = 0; i < 5; ++i) {
        s->parent[i] = parent[i];
        memcpy(s->trans[i], trans[i], sizeof trans[i]);
        memcpy(s->axis[i], axis[i], sizeof axis[i]);
        s->lower[i] = lower[i];
        s->upper[i] = upper[i];
        s->vmax[i] = 5.0;
    }
    s->eff_joint[0] = 4;
    s->tip[0][0] = 0.118;
    /* start / end: x from a crude guess is fine for the tests (the controller uses them as given) */
    const double x0[3] = {0.05, 0.12, -0.10}, x1[3] = {0.12, 0.13, 0.0};
    for (int i = 0; i < 3; ++i) {
        s->start[i] = x0[i];
        s->end[i] = x1[i];
    }
    for (int i = 0; i < 5; ++i) {
        s->start[3 + i] = th0[i];
        s->end[3 + i] = th1[i];
    }
    const size_t d = 8;
    for (size_t i = 0; i < d; ++i) {
        s->floor_[i] = 1e-10;
    }
    /* components tile the movement; the mean velocity per tick is about (end − start)/T with a bump */
    for (uint32_t k = 0; k < K; ++k) {
        s->prior[k] = 1.0 / (double)K;
        s->mu_t[k] = ((double)k + 0.5) * (double)T / (double)K;
        s->var_t[k] = pow((double)T / (double)K / 2.0, 2.0);
        const double bump = 1.5 * sin(3.14159265358979 * ((double)k + 0.5) / (double)K);
        for (size_t i = 0; i < d; ++i) {
            const double v = (s->end[i] - s->start[i]) / (double)T;
            s->mu_out[k][i] = v * bump * (1.0 + 0.1 * (double)i / (double)d);
            s->slope[k][i] = v * 0.01 * ((double)k - (double)K / 2.0) / (double)T;
            s->sighat[k][i] = 1e-8 * (1.0 + (double)(k + i));
        }
    }
    /* priors that sum to exactly 1 in the build's precision for K = 3 would be 1/3 rounding: fix the last */
    double psum = 0;
    for (uint32_t k = 0; k + 1 < K; ++k) psum += s->prior[k];
    s->prior[K - 1] = 1.0 - psum;
    /* x of start and end consistent with the postures: FK through the runtime itself */
    static uint8_t tmp[16384];
    static dsm_model md;
    const size_t len = test_write_blob(s, tmp, sizeof tmp);
    if (len > 0 && dsm_model_load(&md, tmp, len) == DSM_OK) {
        dsm_real q0[5], q1[5], x[3];
        for (int i = 0; i < 5; ++i) {
            q0[i] = (dsm_real)th0[i];
            q1[i] = (dsm_real)th1[i];
        }
        CHECK_EQ_INT(dsm_fk(&md, q0, x), DSM_OK);
        for (int i = 0; i < 3; ++i) s->start[i] = (double)x[i];
        CHECK_EQ_INT(dsm_fk(&md, q1, x), DSM_OK);
        for (int i = 0; i < 3; ++i) s->end[i] = (double)x[i];
    }
}
