/* test_kinematics.c - the structured FK/Jacobian (load-time axis/offset kinds, rotation slots) against an
 * independent dense reference (the formulas of docs/numerics.md §4 in double, every rotation built and
 * multiplied in full), on random joint trees with coordinate, negated and general axes, zero, sparse and
 * full offsets, and effectors on leaves and inner joints; the packed Cholesky against the dense one. */
#include "dsm_test.h"

#ifdef DSM_REAL_FLOAT
#define TOL 2e-5
#else
#define TOL 1e-13
#endif

static uint8_t blob[65536];
static dsm_model model;
static uint64_t rng = 0x9E3779B97F4A7C15ull;

static double urand(void) /* [0, 1) */
{
    rng = rng * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(rng >> 11) / 9007199254740992.0;
}

static int irand(int n) { return (int)(urand() * n) % n; }

/* reference FK + Jacobian (dense, double) */
static void ref_fk(const test_spec *s, const double *th, double *x, double *J)
{
    double o[DSM_MAX_JOINTS][3], a[DSM_MAX_JOINTS][3], R[DSM_MAX_JOINTS][9];
    const int n = (int)s->n;
    for (int i = 0; i < n; ++i) {
        const int p = s->parent[i];
        double rp[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, op[3] = {0, 0, 0};
        if (p >= 0) {
            memcpy(rp, R[p], sizeof rp);
            memcpy(op, o[p], sizeof op);
        }
        const double *ax = s->axis[i];
        const double nrm = sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]);
        const double k[3] = {ax[0] / nrm, ax[1] / nrm, ax[2] / nrm};
        const double K[9] = {0, -k[2], k[1], k[2], 0, -k[0], -k[1], k[0], 0};
        double rot[9];
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) {
                double kk = 0;
                for (int q = 0; q < 3; ++q) kk += K[3 * r + q] * K[3 * q + c];
                rot[3 * r + c] = (r == c ? 1.0 : 0.0) + sin(th[i]) * K[3 * r + c] + (1 - cos(th[i])) * kk;
            }
        for (int r = 0; r < 3; ++r) {
            o[i][r] = op[r];
            a[i][r] = 0;
            for (int q = 0; q < 3; ++q) {
                o[i][r] += rp[3 * r + q] * s->trans[i][q];
                a[i][r] += rp[3 * r + q] * k[q];
            }
            for (int c = 0; c < 3; ++c) {
                double v = 0;
                for (int q = 0; q < 3; ++q) v += rp[3 * r + q] * rot[3 * q + c];
                R[i][3 * r + c] = v;
            }
        }
    }
    for (uint32_t e = 0; e < s->E; ++e) {
        const int j = s->eff_joint[e];
        double pe[3];
        for (int r = 0; r < 3; ++r) {
            pe[r] = o[j][r];
            for (int q = 0; q < 3; ++q) pe[r] += R[j][3 * r + q] * s->tip[e][q];
            x[3 * e + (uint32_t)r] = pe[r];
        }
        for (int i = 0; i < n; ++i) {
            int anc = 0;
            for (int q = j; q >= 0; q = s->parent[q]) anc |= q == i;
            const double b[3] = {pe[0] - o[i][0], pe[1] - o[i][1], pe[2] - o[i][2]};
            const double col[3] = {a[i][1] * b[2] - a[i][2] * b[1], a[i][2] * b[0] - a[i][0] * b[2],
                                   a[i][0] * b[1] - a[i][1] * b[0]};
            for (int r = 0; r < 3; ++r) J[(3 * e + (uint32_t)r) * (uint32_t)n + (uint32_t)i] = anc ? col[r] : 0.0;
        }
    }
}

static void random_vec(double v[3], int kind) /* 0 zero, 1 one component, 2 full */
{
    v[0] = v[1] = v[2] = 0;
    if (kind == 1) {
        v[irand(3)] = 0.2 * urand() - 0.1;
    } else if (kind == 2) {
        for (int q = 0; q < 3; ++q) v[q] = 0.2 * urand() - 0.1;
    }
}

/* a random tree of n joints; worst = the tree that needs the most rotation slots (two interleaved chains) */
static void random_spec(test_spec *s, int n, int worst)
{
    test_spec_hoap2(s, 2, 50);
    s->n = (uint32_t)n;
    s->E = DSM_MAX_EFFECTORS >= 2 ? 2u : 1u;
    for (int i = 0; i < n; ++i) {
        if (worst) {
            s->parent[i] =
                i < n / 2 ? i - 1 : i - n / 2; /* 0..n/2-1 a chain, then each later joint hangs below one of them */
        } else {
            s->parent[i] = i == 0 ? -1 : (urand() < 0.7 ? i - 1 : irand(i + 1) - 1);
        }
        random_vec(s->trans[i], irand(3));
        const int ak = irand(3);
        if (ak == 2) {
            random_vec(s->axis[i], 2);
            if (fabs(s->axis[i][0]) + fabs(s->axis[i][1]) + fabs(s->axis[i][2]) < 1e-3) s->axis[i][0] = 0.05;
            const double nrm =
                sqrt(s->axis[i][0] * s->axis[i][0] + s->axis[i][1] * s->axis[i][1] + s->axis[i][2] * s->axis[i][2]);
            for (int q = 0; q < 3; ++q) s->axis[i][q] /= nrm;
        } else {
            s->axis[i][0] = s->axis[i][1] = s->axis[i][2] = 0;
            s->axis[i][irand(3)] = ak == 0 ? 1.0 : -1.0;
        }
        s->lower[i] = -3;
        s->upper[i] = 3;
        s->vmax[i] = 5;
    }
    s->eff_joint[0] = n - 1;
    random_vec(s->tip[0], 1 + irand(2));
    if (s->E > 1) {
        s->eff_joint[1] = irand(n); /* may be an inner joint */
        random_vec(s->tip[1], irand(3));
    }
    const uint32_t d = 3 * s->E + s->n;
    for (uint32_t i = 0; i < d; ++i) {
        s->start[i] = 0.1;
        s->end[i] = 0.2;
        s->floor_[i] = 1e-10;
        for (uint32_t k = 0; k < s->K; ++k) {
            s->mu_out[k][i] = 1e-3;
            s->slope[k][i] = 0;
            s->sighat[k][i] = 1e-8;
        }
    }
}

static void test_fk_trees(void)
{
    for (int trial = 0; trial < 60; ++trial) {
        static test_spec s;
        const int n = trial < 10 ? DSM_MAX_JOINTS : 1 + irand(DSM_MAX_JOINTS);
        random_spec(&s, n, trial < 3);
        const size_t len = test_write_blob(&s, blob, sizeof blob);
        CHECK(len > 0);
        CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);
        int used = 0;
        for (int i = 0; i < n; ++i) {
            CHECK(model.rot_slot[i] < DSM_MAX_ROT_SLOTS);
            if (model.rot_slot[i] + 1 > used) used = model.rot_slot[i] + 1;
        }
        if (trial < 3) CHECK(used >= n / 2); /* the interleaved tree keeps n/2 rotations live */
        for (int rep = 0; rep < 3; ++rep) {
            double th[DSM_MAX_JOINTS], xr[DSM_MAX_TASK], Jr[DSM_MAX_TASK * DSM_MAX_JOINTS];
            dsm_real tq[DSM_MAX_JOINTS], x[DSM_MAX_TASK], J[DSM_MAX_TASK * DSM_MAX_JOINTS], x2[DSM_MAX_TASK];
            for (int i = 0; i < n; ++i) {
                tq[i] = (dsm_real)(6 * urand() - 3);
                th[i] = (double)tq[i];
            }
            ref_fk(&s, th, xr, Jr);
            for (int i = 0; i < (int)(3 * s.E) * n; ++i) J[i] = (dsm_real)NAN; /* every entry must be written */
            CHECK_EQ_INT(dsm_fk_jacobian(&model, tq, x, J), DSM_OK);
            CHECK_EQ_INT(dsm_fk(&model, tq, x2), DSM_OK);
            for (uint32_t r = 0; r < 3 * s.E; ++r) {
                CHECK_NEAR(x[r], xr[r], TOL);
                CHECK(x2[r] == x[r]);
                for (int i = 0; i < n; ++i)
                    CHECK_NEAR(J[r * (uint32_t)n + (uint32_t)i], Jr[r * (uint32_t)n + (uint32_t)i], TOL);
            }
        }
    }
}

static void test_kinds(void)
{
    /* the loader's classification of axes and offsets */
    static test_spec s;
    test_spec_hoap2(&s, 2, 50);
    s.axis[2][0] = 0;
    s.axis[2][1] = 0;
    s.axis[2][2] = -1;
    s.axis[3][0] = 0.6;
    s.axis[3][1] = 0.8;
    s.axis[3][2] = 0;
    const size_t len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);
    CHECK_EQ_INT(model.axis_kind[0], DSM_AXIS_POS + 1);
    CHECK_EQ_INT(model.axis_kind[2], DSM_AXIS_NEG + 2);
    CHECK_EQ_INT(model.axis_kind[3], DSM_AXIS_GENERAL);
    CHECK_EQ_INT(model.trans_kind[0], DSM_VEC_ZERO);
    CHECK_EQ_INT(model.trans_kind[1], DSM_VEC_FULL);
    CHECK_EQ_INT(model.trans_kind[4], DSM_VEC_AXIS + 0);
    CHECK_EQ_INT(model.tip_kind[0], DSM_VEC_AXIS + 0);
    CHECK_EQ_INT(model.eff_mask[4], 1);
    CHECK_EQ_INT(model.eff_mask[3], 0);
    /* a chain needs two alternating slots; the leaf none */
    CHECK(model.rot_slot[0] >= 0 && model.rot_slot[3] >= 0 && model.rot_slot[4] == -1);
    CHECK(model.rot_slot[0] != model.rot_slot[1]);
    /* the FK path: joint 3's general axis makes it general; the Hoap2 arm is the shipped chain (unless the
     * build compiles in another shape); one axis flipped, still a chain of coordinate axes */
    CHECK_EQ_INT(model.fk_path, DSM_FK_GENERAL);
    test_spec_hoap2(&s, 2, 50);
    CHECK_EQ_INT(dsm_model_load(&model, blob, test_write_blob(&s, blob, sizeof blob)), DSM_OK);
    CHECK(model.fk_path == DSM_FK_FAST_CHAIN || model.fk_path == DSM_FK_CHAIN);
    s.axis[2][2] = -s.axis[2][2];
    CHECK_EQ_INT(dsm_model_load(&model, blob, test_write_blob(&s, blob, sizeof blob)), DSM_OK);
    CHECK_EQ_INT(model.fk_path, DSM_FK_CHAIN);
}

static void test_packed_cholesky(void)
{
    for (int n = 1; n <= DSM_MAX_JOINTS; ++n) {
        dsm_real A[DSM_MAX_JOINTS * DSM_MAX_JOINTS], P[DSM_MAX_JOINTS * (DSM_MAX_JOINTS + 1) / 2];
        dsm_real b[DSM_MAX_JOINTS], x[DSM_MAX_JOINTS], xp[DSM_MAX_JOINTS], B[DSM_MAX_JOINTS * DSM_MAX_JOINTS];
        for (int i = 0; i < n * n; ++i) B[i] = (dsm_real)(2 * urand() - 1);
        for (int i = 0; i < n; ++i) {
            b[i] = (dsm_real)(2 * urand() - 1);
            for (int j = 0; j < n; ++j) {
                dsm_real s = i == j ? (dsm_real)0.5 : 0;
                for (int k = 0; k < n; ++k) s += B[i * n + k] * B[j * n + k];
                A[i * n + j] = s;
            }
        }
        for (int i = 0; i < n; ++i)
            for (int j = 0; j <= i; ++j) P[i * (i + 1) / 2 + j] = A[i * n + j];
        CHECK_EQ_INT(dsm_chol_factor(A, n), DSM_OK);
        CHECK_EQ_INT(dsm_chol_factor_packed(P, n), DSM_OK);
        for (int i = 0; i < n; ++i)
            for (int j = 0; j <= i; ++j) CHECK(P[i * (i + 1) / 2 + j] == A[i * n + j]); /* same operations */
        CHECK_EQ_INT(dsm_chol_solve(A, n, b, x), DSM_OK);
        memcpy(xp, b, sizeof(dsm_real) * (size_t)n);
        CHECK_EQ_INT(dsm_chol_solve_packed(P, n, xp), DSM_OK);
        for (int i = 0; i < n; ++i) CHECK(xp[i] == x[i]);
        /* in place: x aliases b */
        memcpy(xp, b, sizeof(dsm_real) * (size_t)n);
        CHECK_EQ_INT(dsm_chol_solve(A, n, xp, xp), DSM_OK);
        for (int i = 0; i < n; ++i) CHECK(xp[i] == x[i]);
    }
    dsm_real bad[3] = {1, 2, 1}; /* [[1, 2], [2, 1]] */
    CHECK_EQ_INT(dsm_chol_factor_packed(bad, 2), DSM_E_NOT_SPD);
    CHECK_EQ_INT(dsm_chol_factor_packed(bad, 0), DSM_E_ARG);
    CHECK_EQ_INT(dsm_chol_solve_packed(NULL, 2, bad), DSM_E_ARG);
}

int main(void)
{
    test_kinds();
    test_fk_trees();
    test_packed_cholesky();
    TEST_MAIN_END();
}
