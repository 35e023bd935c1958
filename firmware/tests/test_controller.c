/* test_controller.c - whole reproductions against the ideal plant, the error contract, IK, goals. */
#include "dsm_test.h"

#ifdef DSM_REAL_FLOAT
#define TOL 1e-4
#else
#define TOL 1e-9
#endif

static uint8_t blob[16384];
static dsm_model model, jmodel;
static dsm_controller ctl;

static int within_limits(const dsm_model *md, const dsm_real *th)
{
    for (int i = 0; i < md->n; ++i) {
        if (!(th[i] >= md->lower[i] + md->limit_margin && th[i] <= md->upper[i] - md->limit_margin)) return 0;
    }
    return 1;
}

static dsm_real run(dsm_controller *c, const dsm_model *md, int ticks, dsm_real *theta)
{
    dsm_real cmd[DSM_MAX_JOINTS], dth[DSM_MAX_JOINTS], last = 0;
    for (int k = 0; k < ticks; ++k) {
        CHECK_EQ_INT(dsm_controller_step(c, theta, cmd, dth), DSM_OK);
        CHECK(within_limits(md, cmd));
        last = 0;
        for (int i = 0; i < md->n; ++i) {
            CHECK(fabs((double)dth[i]) <= (double)(md->vmax[i] * md->tick) * (1 + 1e-6));
            if (fabs((double)dth[i]) > last) last = (dsm_real)fabs((double)dth[i]);
            theta[i] = cmd[i];
        }
    }
    return last;
}

int main(void)
{
    test_spec s;
    test_spec_hoap2(&s, 4, 100);
    size_t len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);

    /* not initialised / bad config */
    dsm_controller raw;
    memset(&raw, 0, sizeof raw);
    dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], dth[DSM_MAX_JOINTS];
    CHECK_EQ_INT(dsm_controller_step(&raw, th, cmd, dth), DSM_E_NOT_INIT);
    CHECK_EQ_INT(dsm_controller_init(NULL, &model, NULL), DSM_E_ARG);
    dsm_controller_config cfg;
    CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
    CHECK_NEAR(cfg.alpha, 0.08, 1e-7);
    CHECK_EQ_INT(cfg.modulation, DSM_MODULATION_VELOCITY);
    cfg.modulation = 7;
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_E_ARG);
    cfg.modulation = 0;
    cfg.alpha = (dsm_real)NAN;
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_E_ARG);

    for (int mod = 0; mod < 2; ++mod) {
        CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
        cfg.modulation = mod;
        CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
        CHECK_NEAR(ctl.alpha, 0.08, 1e-7); /* T = t_ref = 100 */
        for (int i = 0; i < 5; ++i) th[i] = model.start[3 + i];
        /* reach the demonstrated end (g2 = g1) */
        dsm_real last = run(&ctl, &model, 1500, th);
        CHECK(last < 1e-5);
        for (int i = 0; i < 5; ++i) CHECK_NEAR(th[i], model.end[3 + i], 2e-3);
        CHECK_EQ_INT(ctl.k, 1500);
        CHECK(ctl.gamma == 0);

        /* a new x goal: FK of a known posture; IK recovers a posture reaching it */
        const dsm_real post[5] = {0.2, 0.5, 0.6, 0.1, -1.0};
        dsm_real gx[3];
        CHECK_EQ_INT(dsm_fk(&model, post, gx), DSM_OK);
        CHECK_EQ_INT(dsm_controller_reset(&ctl), DSM_OK);
        CHECK_EQ_INT(ctl.k, 0);
        CHECK_EQ_INT(dsm_controller_set_goal(&ctl, gx, NULL), DSM_OK);
        if (!(ctl.ik_residual < 1e-3 /* the μ prior biases the optimum by ~0.1 mm */))
            fprintf(stderr, "ik residual %g\n", (double)ctl.ik_residual);
        CHECK(ctl.ik_residual < 1e-3 /* the μ prior biases the optimum by ~0.1 mm */);
        for (int i = 0; i < 5; ++i) th[i] = model.start[3 + i];
        run(&ctl, &model, 2000, th);
        dsm_real x[3];
        CHECK_EQ_INT(dsm_fk(&model, th, x), DSM_OK);
        for (int i = 0; i < 3; ++i) CHECK_NEAR(x[i], gx[i], 1e-3);

        /* non-finite measurement: hold the last valid command, state not advanced */
        const int32_t k0 = ctl.k;
        dsm_real held[5];
        memcpy(held, ctl.last_cmd, sizeof held);
        dsm_real bad[5];
        memcpy(bad, th, sizeof bad);
        bad[2] = (dsm_real)NAN;
        CHECK_EQ_INT(dsm_controller_step(&ctl, bad, cmd, dth), DSM_E_NONFINITE);
        CHECK_EQ_INT(ctl.k, k0);
        for (int i = 0; i < 5; ++i) {
            CHECK(cmd[i] == held[i]);
            CHECK(dth[i] == 0);
        }
        bad[2] = (dsm_real)INFINITY;
        CHECK_EQ_INT(dsm_controller_step(&ctl, bad, NULL, NULL), DSM_E_NONFINITE);
        CHECK_EQ_INT(ctl.error_count, 2);
        CHECK_EQ_INT(dsm_controller_step(&ctl, NULL, cmd, dth), DSM_E_ARG);

        /* goals: non-finite rejected and unchanged; unreachable reported, still applied and safe */
        dsm_real g2[DSM_MAX_OUT];
        memcpy(g2, ctl.g2, sizeof g2);
        dsm_real nang[3] = {0.1, (dsm_real)NAN, 0};
        CHECK_EQ_INT(dsm_controller_set_goal(&ctl, nang, NULL), DSM_E_NONFINITE);
        CHECK(memcmp(g2, ctl.g2, sizeof g2) == 0);
        dsm_real far[3] = {2.0, 2.0, 2.0};
        CHECK_EQ_INT(dsm_controller_set_goal(&ctl, far, NULL), DSM_E_WORKSPACE);
        CHECK(ctl.ik_residual > 1.0);
        CHECK(within_limits(&model, ctl.g2 + 3));
        run(&ctl, &model, 300, th);
        /* θ goal only: x = FK(θ) */
        CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, post), DSM_OK);
        for (int i = 0; i < 3; ++i) CHECK_NEAR(ctl.g2[i], gx[i], 1e-6);
        /* none: back to g1 */
        CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, NULL), DSM_OK);
        for (int i = 0; i < 8; ++i) CHECK(ctl.g2[i] == model.end[i]);
    }

    /* γ0 at run time: the same ticks as a controller configured with it; bad values refused, γ0 kept */
    {
        static dsm_controller c2;
        dsm_real th2[DSM_MAX_JOINTS], cmd2[DSM_MAX_JOINTS];
        CHECK_EQ_INT(dsm_controller_set_gamma0(NULL, 1), DSM_E_ARG);
        CHECK_EQ_INT(dsm_controller_set_gamma0(&raw, 1), DSM_E_NOT_INIT);
        CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
        CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
        cfg.gamma0 = DSM_R(3.25);
        CHECK_EQ_INT(dsm_controller_init(&c2, &model, &cfg), DSM_OK);
        const dsm_real bad_g[4] = {DSM_R(-0.5), (dsm_real)NAN, (dsm_real)INFINITY, DSM_GAMMA0_MAX * 2};
        for (int j = 0; j < 4; ++j) {
            CHECK_EQ_INT(dsm_controller_set_gamma0(&ctl, bad_g[j]), DSM_E_ARG);
            CHECK(ctl.cfg.gamma0 == model.gamma0);
        }
        CHECK_EQ_INT(dsm_controller_set_gamma0(&ctl, DSM_GAMMA0_MAX), DSM_OK);
        CHECK_EQ_INT(dsm_controller_set_gamma0(&ctl, DSM_R(3.25)), DSM_OK);
        for (int i = 0; i < 5; ++i) th[i] = th2[i] = model.start[3 + i];
        for (int k = 0; k < 60; ++k) {
            CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
            CHECK_EQ_INT(dsm_controller_step(&c2, th2, cmd2, NULL), DSM_OK);
            CHECK(ctl.gamma == dsm_gamma(DSM_R(3.25), k, model.T));
            for (int i = 0; i < 5; ++i) {
                CHECK(cmd[i] == cmd2[i]);
                th[i] = cmd[i];
                th2[i] = cmd2[i];
            }
        }
        CHECK(ctl.gamma > 0);
        CHECK_EQ_INT(dsm_controller_set_gamma0(&ctl, 0), DSM_OK); /* from the next tick on */
        CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
        CHECK(ctl.gamma == 0);
    }

    /* the step bound for postures measured outside the limits (shrunk by the margin): within vmax·tick of
     * them the command lands inside, farther out it moves back by exactly vmax·tick; never a jump */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    {
        const dsm_real v = model.vmax[0] * model.tick, lo = model.lower[0] + model.limit_margin;
        const dsm_real hi = model.upper[1] - model.limit_margin;
        const dsm_real outs[4] = {DSM_R(0.5), DSM_R(1.0), DSM_R(2.0), DSM_R(2.2)}; /* × vmax·tick outside */
        for (int j = 0; j < 4; ++j) {
            for (int i = 0; i < 5; ++i) th[i] = model.start[3 + i];
            th[0] = lo - outs[j] * v;
            th[1] = hi + outs[j] * v;
            CHECK_EQ_INT(dsm_controller_reset(&ctl), DSM_OK);
            CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
            for (int i = 0; i < 5; ++i) CHECK(fabs((double)(cmd[i] - th[i])) <= (double)v * (1 + 1e-6));
            if (outs[j] <= 1) {
                CHECK(cmd[0] >= lo && cmd[1] <= hi);
            } else {
                CHECK_NEAR(cmd[0] - th[0], v, 1e-6); /* back towards the limit at vmax */
                CHECK_NEAR(cmd[1] - th[1], -v, 1e-6);
            }
            CHECK_NEAR(dth[0], cmd[0] - th[0], 0);
            /* dsm_safety_step is the same rule: with the tick's own Eq. 21 solution it gives the same command */
            dsm_real same[DSM_MAX_JOINTS];
            CHECK_EQ_INT(dsm_safety_step(&model, th, ctl.dtheta_raw, same), DSM_OK);
            for (int i = 0; i < 5; ++i) CHECK(same[i] == cmd[i]);
        }
        /* no step: the hold command of a posture outside moves it back by vmax·tick, inside it is θ */
        dsm_real hold[DSM_MAX_JOINTS];
        CHECK_EQ_INT(dsm_safety_step(&model, th, NULL, hold), DSM_OK);
        CHECK_NEAR(hold[0] - th[0], v, 1e-6);
        CHECK(hold[2] == th[2]);
        th[2] = (dsm_real)NAN;
        CHECK_EQ_INT(dsm_safety_step(&model, th, NULL, hold), DSM_E_NONFINITE);
        CHECK_EQ_INT(dsm_safety_step(NULL, th, NULL, hold), DSM_E_ARG);
    }
    /* dsm_state_check: limits widened by the tolerance, jumps beyond vmax·dt + tolerance */
    {
        dsm_real p[DSM_MAX_JOINTS], ref[DSM_MAX_JOINTS];
        for (int i = 0; i < 5; ++i) p[i] = ref[i] = model.start[3 + i];
        CHECK_EQ_INT(dsm_state_check(&model, p, NULL, 0, DSM_R(0.1), DSM_R(0.2)), DSM_OK);
        p[0] = model.lower[0] - DSM_R(0.09);
        CHECK_EQ_INT(dsm_state_check(&model, p, NULL, 0, DSM_R(0.1), DSM_R(0.2)), DSM_OK);
        p[0] = model.lower[0] - DSM_R(0.11);
        CHECK_EQ_INT(dsm_state_check(&model, p, NULL, 0, DSM_R(0.1), DSM_R(0.2)), DSM_E_ARG);
        p[0] = ref[0];
        p[3] = ref[3] + DSM_R(0.24); /* vmax·0.01 s + 0.2 = 0.25 */
        CHECK_EQ_INT(dsm_state_check(&model, p, ref, DSM_R(0.01), DSM_R(0.1), DSM_R(0.2)), DSM_OK);
        p[3] = ref[3] - DSM_R(0.26);
        CHECK_EQ_INT(dsm_state_check(&model, p, ref, DSM_R(0.01), DSM_R(0.1), DSM_R(0.2)), DSM_E_ARG);
        CHECK_EQ_INT(dsm_state_check(&model, p, ref, DSM_R(0.02), DSM_R(0.1), DSM_R(0.2)), DSM_OK);
        CHECK_EQ_INT(dsm_state_check(&model, p, NULL, DSM_R(0.01), DSM_R(0.1), DSM_R(0.2)), DSM_OK);
        CHECK_EQ_INT(dsm_state_check(&model, p, ref, DSM_R(-0.01), DSM_R(0.1), DSM_R(0.2)), DSM_E_ARG);
        CHECK_EQ_INT(dsm_state_check(&model, p, ref, DSM_R(0.01), (dsm_real)NAN, DSM_R(0.2)), DSM_E_ARG);
        p[1] = (dsm_real)INFINITY;
        CHECK_EQ_INT(dsm_state_check(&model, p, NULL, 0, DSM_R(0.1), DSM_R(0.2)), DSM_E_NONFINITE);
    }

    /* joint-only model in acceleration mode: exact replay of the generalised path (numerics.md §5) */
    test_spec js = s;
    js.E = 0;
    js.flags = DSM_FLAG_ACCELERATION;
    for (uint32_t k = 0; k < js.K; ++k) {
        for (int i = 0; i < 5; ++i) {
            js.mu_out[k][i] = s.mu_out[k][3 + i];
            js.slope[k][i] = s.slope[k][3 + i];
            js.sighat[k][i] = s.sighat[k][3 + i];
        }
    }
    for (int i = 0; i < 5; ++i) {
        js.start[i] = s.start[3 + i];
        js.end[i] = s.end[3 + i];
        js.floor_[i] = s.floor_[3 + i];
    }
    len = test_write_blob(&js, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&jmodel, blob, len), DSM_OK);
    CHECK_EQ_INT(jmodel.m, 0);
    CHECK_EQ_INT(jmodel.modulation, DSM_MODULATION_ACCELERATION);
    CHECK_EQ_INT(dsm_controller_init(&ctl, &jmodel, NULL), DSM_OK);
    for (int i = 0; i < 5; ++i) th[i] = jmodel.start[i];
    for (int k = 0; k <= jmodel.T; ++k) {
        /* before tick k, ξ*_k must equal ξ^o_k */
        for (int i = 0; i < 5; ++i) CHECK_NEAR(th[i], ctl.path_xi[i], TOL);
        CHECK_EQ_INT(dsm_controller_step(&ctl, th, cmd, dth), DSM_OK);
        memcpy(th, cmd, sizeof(dsm_real) * 5);
    }
    CHECK_EQ_INT(dsm_ik(&jmodel, th, cmd, NULL), DSM_E_ARG);
    TEST_MAIN_END();
}
