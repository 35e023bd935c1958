/* test_stages.c - Cholesky, Eq. 21, FK/Jacobian (finite differences), GMR, DS update, γ. */
#include "dsm_test.h"

#ifdef DSM_REAL_FLOAT
#define TOL 2e-5
#define FD_H 1e-3
#define FD_TOL 2e-3
#else
#define TOL 1e-12
#define FD_H 1e-6
#define FD_TOL 1e-8
#endif

static uint8_t blob[16384];
static dsm_model model;

static void test_cholesky(void)
{
    /* A = B Bᵀ + I for a fixed B */
    const int n = 4;
    dsm_real B[16], A[16], L[16], x[4], b[4] = {1, -2, 0.5, 3};
    for (int i = 0; i < 16; ++i) B[i] = (dsm_real)sin(1.0 + i);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            dsm_real s = i == j ? 1 : 0;
            for (int k = 0; k < n; ++k) s += B[i * n + k] * B[j * n + k];
            A[i * n + j] = s;
        }
    memcpy(L, A, sizeof A);
    CHECK_EQ_INT(dsm_chol_factor(L, n), DSM_OK);
    /* L Lᵀ == A and strict upper zero */
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            dsm_real s = 0;
            for (int k = 0; k < n; ++k) s += L[i * n + k] * L[j * n + k];
            CHECK_NEAR(s, A[i * n + j], 10 * TOL);
            if (j > i) CHECK(L[i * n + j] == 0);
        }
    CHECK_EQ_INT(dsm_chol_solve(L, n, b, x), DSM_OK);
    for (int i = 0; i < n; ++i) {
        dsm_real s = 0;
        for (int j = 0; j < n; ++j) s += A[i * n + j] * x[j];
        CHECK_NEAR(s, b[i], 100 * TOL);
    }
    /* not SPD: negative pivot, NaN */
    dsm_real bad[4] = {1, 2, 2, 1};
    CHECK_EQ_INT(dsm_chol_factor(bad, 2), DSM_E_NOT_SPD);
    dsm_real nanm[1] = {(dsm_real)NAN};
    CHECK_EQ_INT(dsm_chol_factor(nanm, 1), DSM_E_NOT_SPD);
    CHECK_EQ_INT(dsm_chol_factor(bad, 0), DSM_E_ARG);
    CHECK_EQ_INT(dsm_chol_factor(bad, DSM_MAX_JOINTS + 1), DSM_E_ARG);
}

static void test_eq21(void)
{
    /* KKT/normal-equation oracle: the solution makes the gradient of the weighted LSQ vanish */
    const int m = 3, n = 5;
    dsm_real J[15], wx[3] = {1, 0.5, 0.25}, wt[5] = {0.1, 0.2, 0.3, 0.05, 1}, xd[3] = {0.01, -0.02, 0.005},
                    td[5] = {0.001, 0, -0.003, 0.002, 0.004}, dth[5];
    for (int i = 0; i < 15; ++i) J[i] = (dsm_real)cos(0.7 * i);
    CHECK_EQ_INT(dsm_eq21_solve(m, n, J, wx, wt, xd, td, dth), DSM_OK);
    for (int i = 0; i < n; ++i) {
        dsm_real g = wt[i] * (dth[i] - td[i]);
        for (int r = 0; r < m; ++r) {
            dsm_real jr = 0;
            for (int j = 0; j < n; ++j) jr += J[r * n + j] * dth[j];
            g += J[r * n + i] * wx[r] * (jr - xd[r]);
        }
        CHECK_NEAR(g, 0, 100 * TOL);
    }
    /* m = 0 copies */
    CHECK_EQ_INT(dsm_eq21_solve(0, n, NULL, NULL, NULL, NULL, td, dth), DSM_OK);
    for (int i = 0; i < n; ++i) CHECK(dth[i] == td[i]);
    /* zero weights on θ and a rank-deficient J: not SPD */
    dsm_real wz[5] = {0, 0, 0, 0, 0};
    CHECK_EQ_INT(dsm_eq21_solve(m, n, J, wx, wz, xd, td, dth), DSM_E_NOT_SPD);
}

static void test_kinematics(void)
{
    dsm_real th[5] = {0, 0, 0, 0, 0}, x[3], J[15];
    CHECK_EQ_INT(dsm_fk(&model, th, x), DSM_OK);
    /* at zero the arm points forward: (-0.034 + 0.101 + 0.118, 0.0995, 0.09) */
    CHECK_NEAR(x[0], 0.185, TOL);
    CHECK_NEAR(x[1], 0.0995, TOL);
    CHECK_NEAR(x[2], 0.09, TOL);
    /* shoulder pitch +π/2 about +y: the arm points down (-z) */
    th[1] = (dsm_real)1.5707963267948966;
    CHECK_EQ_INT(dsm_fk(&model, th, x), DSM_OK);
    CHECK_NEAR(x[0], -0.034, 10 * TOL);
    CHECK_NEAR(x[2], 0.09 - 0.219, 10 * TOL);
    /* Jacobian against central differences at a generic posture */
    const dsm_real q[5] = {0.3, 0.7, 0.4, -0.5, -0.9};
    CHECK_EQ_INT(dsm_fk_jacobian(&model, q, x, J), DSM_OK);
    for (int j = 0; j < 5; ++j) {
        dsm_real qp[5], qm[5], xp[3], xm[3];
        memcpy(qp, q, sizeof q);
        memcpy(qm, q, sizeof q);
        qp[j] += (dsm_real)FD_H;
        qm[j] -= (dsm_real)FD_H;
        CHECK_EQ_INT(dsm_fk(&model, qp, xp), DSM_OK);
        CHECK_EQ_INT(dsm_fk(&model, qm, xm), DSM_OK);
        for (int r = 0; r < 3; ++r) CHECK_NEAR(J[r * 5 + j], (xp[r] - xm[r]) / (dsm_real)(2 * FD_H), FD_TOL);
    }
    dsm_real cl[5];
    const dsm_real wild[5] = {-5, 5, 0.5, 100, -100};
    CHECK_EQ_INT(dsm_clamp_joints(&model, wild, cl), DSM_OK);
    CHECK_NEAR(cl[0], -0.0175 + 0.01, TOL);
    CHECK_NEAR(cl[1], 2.6354 - 0.01, TOL);
    CHECK(cl[2] == (dsm_real)0.5);
}

static void test_gmr(void)
{
    dsm_real h[DSM_MAX_COMPONENTS], mean[DSM_MAX_OUT], var[DSM_MAX_OUT], var2[DSM_MAX_OUT], w[DSM_MAX_OUT];
    for (int t = 0; t <= 100; t += 7) {
        CHECK_EQ_INT(dsm_gmr(&model, (dsm_real)t, DSM_VARIANCE_PAPER, h, mean, var), DSM_OK);
        /* independent oracle: plain (non-log-domain) Gaussian weights in double */
        double hs[DSM_MAX_COMPONENTS], sum = 0;
        for (int k = 0; k < model.K; ++k) {
            const double dt = t - (double)model.mu_t[k];
            hs[k] = (double)model.prior[k] / sqrt(2 * 3.141592653589793 * (double)model.var_t[k]) *
                    exp(-0.5 * dt * dt / (double)model.var_t[k]);
            sum += hs[k];
        }
        double hsum = 0;
        for (int k = 0; k < model.K; ++k) {
            CHECK_NEAR(h[k], hs[k] / sum, 10 * TOL);
            hsum += (double)h[k];
        }
        CHECK_NEAR(hsum, 1.0, 10 * TOL);
        for (int i = 0; i < model.d; ++i) {
            double mo = 0, vp = 0, vm = 0;
            for (int k = 0; k < model.K; ++k) {
                const double hk = hs[k] / sum;
                const double mh = (double)model.mu_out[k][i] + (double)model.slope[k][i] * (t - (double)model.mu_t[k]);
                mo += hk * mh;
                vp += hk * hk * (double)model.sighat[k][i];
                vm += hk * ((double)model.sighat[k][i] + mh * mh);
            }
            vm -= mo * mo;
            CHECK_NEAR(mean[i], mo, 1e-5 * fabs(mo) + 1e-15);
            CHECK_NEAR(var[i], vp, 1e-5 * vp + 1e-20);
            CHECK_EQ_INT(dsm_gmr(&model, (dsm_real)t, DSM_VARIANCE_MOMENT, NULL, mean, var2), DSM_OK);
            CHECK_NEAR(var2[i], vm, 1e-4 * fabs(vm) + 1e-12);
        }
        CHECK_EQ_INT(dsm_gmr_weights(&model, var, w), DSM_OK);
        dsm_real wmax = 0;
        for (int i = 0; i < model.d; ++i) {
            CHECK(w[i] > 0 && w[i] <= 1);
            if (w[i] > wmax) wmax = w[i];
        }
        CHECK(wmax == 1);
    }
    CHECK_EQ_INT(dsm_gmr(&model, (dsm_real)NAN, 0, h, mean, var), DSM_E_NONFINITE);
    CHECK_EQ_INT(dsm_gmr(&model, 1, 2, h, mean, var), DSM_E_ARG);
    /* far outside the data the log-domain weights stay finite and sum to 1 */
    CHECK_EQ_INT(dsm_gmr(&model, (dsm_real)1e4, 0, h, mean, var), DSM_OK);
    CHECK_NEAR(h[model.K - 1], 1.0, TOL);
}

static void test_dynamics(void)
{
    dsm_real v[2] = {0.5, -1}, g[2] = {1, 2}, xi[2] = {0, 4};
    CHECK_EQ_INT(dsm_ds_update(2, (dsm_real)0.1, (dsm_real)0.2, g, xi, v), DSM_OK);
    CHECK_NEAR(v[0], 0.5 + 0.1 * (-0.5 + 0.2 * 1), TOL);
    CHECK_NEAR(v[1], -1 + 0.1 * (1 + 0.2 * -2), TOL);
    CHECK_NEAR(dsm_gamma(2, 0, 100), 2, TOL);
    CHECK_NEAR(dsm_gamma(2, 50, 100), 0.5, TOL);
    CHECK(dsm_gamma(2, 100, 100) == 0);
    CHECK(dsm_gamma(2, 1000, 100) == 0);
    CHECK_NEAR(dsm_scale_gain((dsm_real)0.08, 100, 300), 0.08 / 3, TOL);
}

int main(void)
{
    test_spec s;
    test_spec_hoap2(&s, 4, 100);
    const size_t len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);
    test_cholesky();
    test_eq21();
    test_kinematics();
    test_gmr();
    test_dynamics();
    TEST_MAIN_END();
}
