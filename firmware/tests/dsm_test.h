/* dsm_test.h - tiny test harness and a blob writer for the C unit tests (host only). */
#ifndef DSM_TEST_H
#define DSM_TEST_H

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "dsm/dsm.h"

extern int dsm_test_failures;
#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            ++dsm_test_failures;                                                     \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                            \
    } while (0)
#define CHECK_EQ_INT(a, b)                                                                                 \
    do {                                                                                                   \
        long _a = (long)(a), _b = (long)(b);                                                               \
        if (_a != _b) {                                                                                    \
            ++dsm_test_failures;                                                                           \
            fprintf(stderr, "%s:%d: %s == %ld, expected %s == %ld\n", __FILE__, __LINE__, #a, _a, #b, _b); \
        }                                                                                                  \
    } while (0)
#define CHECK_NEAR(a, b, tol)                                                                               \
    do {                                                                                                    \
        double _a = (double)(a), _b = (double)(b);                                                          \
        if (!(fabs(_a - _b) <= (double)(tol))) {                                                            \
            ++dsm_test_failures;                                                                            \
            fprintf(stderr, "%s:%d: %s = %.17g, expected %.17g (tol %g)\n", __FILE__, __LINE__, #a, _a, _b, \
                    (double)(tol));                                                                         \
        }                                                                                                   \
    } while (0)
#define TEST_MAIN_END()                                                 \
    do {                                                                \
        if (dsm_test_failures != 0) {                                   \
            fprintf(stderr, "%d check(s) failed\n", dsm_test_failures); \
            return 1;                                                   \
        }                                                               \
        printf("all checks passed\n");                                  \
        return 0;                                                       \
    } while (0)

/* A model description the writer turns into a version-1 blob (doubles; written as dsm_real). */
typedef struct test_spec {
    uint32_t flags, K, n, E, T, ik_iters;
    int32_t parent[DSM_MAX_JOINTS];
    int32_t eff_joint[DSM_MAX_EFFECTORS];
    double scalars[8];
    double trans[DSM_MAX_JOINTS][3], axis[DSM_MAX_JOINTS][3];
    double lower[DSM_MAX_JOINTS], upper[DSM_MAX_JOINTS], vmax[DSM_MAX_JOINTS];
    double tip[DSM_MAX_EFFECTORS][3];
    double start[DSM_MAX_OUT], end[DSM_MAX_OUT], floor_[DSM_MAX_OUT];
    double prior[DSM_MAX_COMPONENTS], mu_t[DSM_MAX_COMPONENTS], var_t[DSM_MAX_COMPONENTS];
    double mu_out[DSM_MAX_COMPONENTS][DSM_MAX_OUT], slope[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
    double sighat[DSM_MAX_COMPONENTS][DSM_MAX_OUT];
} test_spec;

/* The Hoap2 5-DOF arm (host_tools/dsmod/core/robots/hoap2.json) with a K-component model of a reach (T ticks). */
void test_spec_hoap2(test_spec *s, uint32_t K, uint32_t T);
/* Serialise; returns the length (0 if cap is too small). */
size_t test_write_blob(const test_spec *s, uint8_t *buf, size_t cap);
/* Recompute the trailing CRC of a blob of length len. */
void test_fix_crc(uint8_t *buf, size_t len);

#endif /* DSM_TEST_H */
