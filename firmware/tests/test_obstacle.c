/* test_obstacle.c - the obstacles of the avoidance stage (docs/numerics.md §8): dsm_obstacle_check, the
 * distance and normal of each shape at points whose answer is known by geometry and against central
 * differences of the distance, the refusals of dsm_controller_set_obstacles, the configuration checks, the
 * control points of the Hoap2 arm, the goal check, and the tick: no obstacles (or avoidance off) gives the
 * commands of a controller that never had any, bit for bit; with an obstacle on the path the hand keeps out
 * of it, without the stage it goes through. */
#include "dsm_test.h"

#ifdef DSM_REAL_FLOAT
#define TOL 2e-6
#define FD_H 1e-3
#define FD_TOL 2e-3
#else
#define TOL 1e-12
#define FD_H 1e-6
#define FD_TOL 1e-6
#endif

static uint8_t blob[16384];
static dsm_model model, jmodel;
static dsm_controller ctl, ref;

static dsm_obstacle make(int32_t shape, double p0, double p1, double p2, double s0, double s1, double s2)
{
    dsm_obstacle o;
    memset(&o, 0, sizeof o);
    o.shape = shape;
    o.p[0] = (dsm_real)p0;
    o.p[1] = (dsm_real)p1;
    o.p[2] = (dsm_real)p2;
    o.size[0] = (dsm_real)s0;
    o.size[1] = (dsm_real)s1;
    o.size[2] = (dsm_real)s2;
    return o;
}

static dsm_obstacle capsule(double a0, double a1, double a2, double b0, double b1, double b2, double r)
{
    dsm_obstacle o = make(DSM_SHAPE_CAPSULE, a0, a1, a2, r, 0, 0);
    o.q[0] = (dsm_real)b0;
    o.q[1] = (dsm_real)b1;
    o.q[2] = (dsm_real)b2;
    return o;
}

/* d and n of o at x agree with the expected values */
static void check_at(const dsm_obstacle *o, double x0, double x1, double x2, double d_exp, double n0, double n1,
                     double n2, int line)
{
    const dsm_real x[3] = {(dsm_real)x0, (dsm_real)x1, (dsm_real)x2};
    dsm_real d = 0, n[3] = {0, 0, 0};
    const dsm_status st = dsm_obstacle_distance(o, x, &d, n);
    if (st != DSM_OK || !(fabs((double)d - d_exp) <= TOL) || !(fabs((double)n[0] - n0) <= TOL) ||
        !(fabs((double)n[1] - n1) <= TOL) || !(fabs((double)n[2] - n2) <= TOL)) {
        ++dsm_test_failures;
        fprintf(stderr,
                "%s:%d: shape %d at (%g, %g, %g): status %d, d %.17g (expected %.17g), n (%g, %g, %g) (expected (%g, "
                "%g, %g))\n",
                __FILE__, line, (int)o->shape, x0, x1, x2, (int)st, (double)d, d_exp, (double)n[0], (double)n[1],
                (double)n[2], n0, n1, n2);
    }
}
#define AT(o, x0, x1, x2, d, n0, n1, n2) check_at(&(o), x0, x1, x2, d, n0, n1, n2, __LINE__)

/* a pseudo-random number in [lo, hi) (xorshift, fixed seed: the same points every run) */
static uint32_t g_rng = 0x2545F491u;
static double urand(double lo, double hi)
{
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 17;
    g_rng ^= g_rng << 5;
    return lo + (hi - lo) * (double)g_rng / 4294967296.0;
}

static double dist(const dsm_obstacle *o, const double *x)
{
    const dsm_real xr[3] = {(dsm_real)x[0], (dsm_real)x[1], (dsm_real)x[2]};
    dsm_real d = 0;
    CHECK_EQ_INT(dsm_obstacle_distance(o, xr, &d, NULL), DSM_OK);
    return (double)d;
}

/* n is the gradient of d (central differences) and a unit vector, at random points away from the kinks of d
 * (where the differences of the two sides disagree the point is skipped) */
static void check_gradient(const dsm_obstacle *o)
{
    int used = 0;
    for (int it = 0; it < 400; ++it) {
        const double x[3] = {urand(-1.5, 1.5), urand(-1.5, 1.5), urand(-1.0, 2.5)};
        const dsm_real xr[3] = {(dsm_real)x[0], (dsm_real)x[1], (dsm_real)x[2]};
        dsm_real d = 0, n[3];
        CHECK_EQ_INT(dsm_obstacle_distance(o, xr, &d, n), DSM_OK);
        double g[3], nn = 0;
        int smooth = 1;
        for (int i = 0; i < 3; ++i) {
            double xp[3] = {x[0], x[1], x[2]}, xm[3] = {x[0], x[1], x[2]};
            xp[i] += FD_H;
            xm[i] -= FD_H;
            const double dp = dist(o, xp), dm = dist(o, xm), d0 = (double)d;
            g[i] = (dp - dm) / (2 * FD_H);
            smooth &= fabs((dp - d0) - (d0 - dm)) < 1e-2 * FD_H; /* the one-sided slopes agree: no kink */
            nn += (double)n[i] * (double)n[i];
        }
        CHECK_NEAR(nn, 1.0, 10 * TOL + 1e-12);
        if (!smooth) {
            continue;
        }
        ++used;
        for (int i = 0; i < 3; ++i) {
            CHECK_NEAR(n[i], g[i], FD_TOL);
        }
    }
    CHECK(used > 200);
}

static void test_check(void)
{
    dsm_obstacle s = make(DSM_SHAPE_SPHERE, 0.1, 0.2, 0.3, 0.05, 0, 0);
    dsm_obstacle b = make(DSM_SHAPE_BOX, 0, 0, 0, 0.1, 0.2, 0.3);
    dsm_obstacle cy = make(DSM_SHAPE_CYLINDER, 0, 0, 0, 0.04, 0.06, 0);
    dsm_obstacle ca = capsule(0, 0, 0, 0.1, 0, 0, 0.004);
    CHECK_EQ_INT(dsm_obstacle_check(&s), DSM_OK);
    CHECK_EQ_INT(dsm_obstacle_check(&b), DSM_OK);
    CHECK_EQ_INT(dsm_obstacle_check(&cy), DSM_OK);
    CHECK_EQ_INT(dsm_obstacle_check(&ca), DSM_OK);
    CHECK_EQ_INT(dsm_obstacle_check(NULL), DSM_E_ARG);
    /* any number not finite, used by the shape or not */
    dsm_real *fields[] = {&s.p[0], &s.p[2], &s.q[1], &s.size[0], &s.size[2], &s.yaw, &s.v[0], &s.v[2]};
    for (size_t i = 0; i < sizeof fields / sizeof fields[0]; ++i) {
        dsm_obstacle t = s;
        *(dsm_real *)((char *)&t + ((char *)fields[i] - (char *)&s)) = (dsm_real)NAN;
        CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_NONFINITE);
        *(dsm_real *)((char *)&t + ((char *)fields[i] - (char *)&s)) = (dsm_real)INFINITY;
        CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_NONFINITE);
    }
    /* shapes */
    dsm_obstacle t = s;
    t.shape = 0;
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    t.shape = 5;
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    t.shape = -1;
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    /* sizes: the used ones in (0, 10 m]; the unused ones anything finite */
    const dsm_obstacle *all[4] = {&s, &b, &cy, &ca};
    const int used[4] = {1, 3, 2, 1};
    for (int k = 0; k < 4; ++k) {
        for (int i = 0; i < 3; ++i) {
            const dsm_real bad[3] = {0, DSM_R(-0.1), DSM_R(10.001)};
            for (int j = 0; j < 3; ++j) {
                t = *all[k];
                t.size[i] = bad[j];
                CHECK_EQ_INT(dsm_obstacle_check(&t), i < used[k] ? DSM_E_ARG : DSM_OK);
            }
            t = *all[k];
            t.size[i] = DSM_OBSTACLE_MAX_SIZE;
            CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_OK);
        }
    }
    /* coordinates: p of every shape, q of a capsule, within ±100 m */
    t = s;
    t.p[1] = DSM_R(-100.0);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_OK);
    t.p[1] = DSM_R(-100.01);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    t = s;
    t.q[0] = DSM_R(1000.0);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_OK);
    t = ca;
    t.q[2] = DSM_R(100.01);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    /* speed ‖v‖ <= 10 m/s */
    t = s;
    t.v[0] = DSM_R(6.0);
    t.v[1] = DSM_R(8.0);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_OK);
    t.v[2] = DSM_R(0.1);
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_E_ARG);
    /* flags other than the grasp target are ignored */
    t = s;
    t.flags = 0xFFFFFFFFu;
    CHECK_EQ_INT(dsm_obstacle_check(&t), DSM_OK);
}

static void test_distance(void)
{
    const dsm_real x0[3] = {0, 0, 0};
    dsm_real d = 0, n[3];
    dsm_obstacle s = make(DSM_SHAPE_SPHERE, 1, 2, 3, 0.5, 0, 0);
    CHECK_EQ_INT(dsm_obstacle_distance(NULL, x0, &d, n), DSM_E_ARG);
    CHECK_EQ_INT(dsm_obstacle_distance(&s, NULL, &d, n), DSM_E_ARG);
    CHECK_EQ_INT(dsm_obstacle_distance(&s, x0, NULL, n), DSM_E_ARG);
    CHECK_EQ_INT(dsm_obstacle_distance(&s, x0, &d, NULL), DSM_OK);
    const dsm_real xn[3] = {0, (dsm_real)NAN, 0};
    CHECK_EQ_INT(dsm_obstacle_distance(&s, xn, &d, n), DSM_E_NONFINITE);
    dsm_obstacle bad = s;
    bad.size[0] = 0;
    CHECK_EQ_INT(dsm_obstacle_distance(&bad, x0, &d, n), DSM_E_ARG);

    /* sphere: outside, at the centre (+z), inside */
    AT(s, 1, 2, 4, 0.5, 0, 0, 1);
    AT(s, 1, 2, 3, -0.5, 0, 0, 1);
    AT(s, 1, 2.25, 3, -0.25, 0, 1, 0);
    AT(s, 4, 6, 3, 4.5, 0.6, 0.8, 0);

    /* box, half sizes (1, 2, 3): a face, an edge, a corner, inside (nearest face; the first of equal ones) */
    dsm_obstacle b = make(DSM_SHAPE_BOX, 0, 0, 0, 1, 2, 3);
    AT(b, 2, 0, 0, 1, 1, 0, 0);
    AT(b, 0, -2.5, 0, 0.5, 0, -1, 0);
    AT(b, 2, 3, 0, sqrt(2.0), sqrt(0.5), sqrt(0.5), 0);
    AT(b, -3, 4, 5, sqrt(4.0 + 4.0 + 4.0), -sqrt(1.0 / 3), sqrt(1.0 / 3), sqrt(1.0 / 3));
    AT(b, 0.5, 0, 0, -0.5, 1, 0, 0);
    AT(b, -0.5, 0, 0, -0.5, -1, 0, 0);
    AT(b, 0, 0, 2.5, -0.5, 0, 0, 1);
    AT(b, 0, 0, 0, -1, 1, 0, 0);
    AT(b, 0, -1.5, 0, -0.5, 0, -1, 0); /* u = (−1, −0.5, −3): y wins, w_y < 0 */
    /* yaw ψ: the local frame turned about +z; at ψ = π/2 local x is world y */
    dsm_obstacle by = b;
    by.p[0] = DSM_R(1.0);
    by.yaw = (dsm_real)(3.14159265358979323846 / 2);
    AT(by, 1, 3, 0, 2, 0, 1, 0);
    AT(by, 4.5, 0, 0, 1.5, 1, 0, 0);
    by.yaw = (dsm_real)(3.14159265358979323846 / 6); /* 30°: the point 2 m out along local x */
    AT(by, 1 + 2 * cos(3.14159265358979323846 / 6), 2 * sin(3.14159265358979323846 / 6), 0, 1,
       cos(3.14159265358979323846 / 6), sin(3.14159265358979323846 / 6), 0);

    /* cylinder, base at the origin, r = 1, H = 2: side, top, bottom, rim, inside (side / top nearer) */
    dsm_obstacle cy = make(DSM_SHAPE_CYLINDER, 0, 0, 0, 1, 2, 0);
    AT(cy, 2, 0, 1, 1, 1, 0, 0);
    AT(cy, 0, -3, 0.5, 2, 0, -1, 0);
    AT(cy, 0, 0, 3, 1, 0, 0, 1);
    AT(cy, 0.3, 0.4, -0.5, 0.5, 0, 0, -1);
    AT(cy, 2, 0, 3, sqrt(2.0), sqrt(0.5), 0, sqrt(0.5));
    AT(cy, 0, 0.5, 1, -0.5, 0, 1, 0);
    AT(cy, 0, 0, 1.9, -0.1, 0, 0, 1);
    AT(cy, 0, 0, 0.2, -0.2, 0, 0, -1);
    AT(cy, 0, 0, 1, -1, 1, 0, 0); /* on the axis, in the middle: dr = dz, ρ̂ = +x */

    /* capsule a = 0, b = (1, 0, 0), r = 0.25: beside, beyond each end, on the axis (+z) */
    dsm_obstacle ca = capsule(0, 0, 0, 1, 0, 0, 0.25);
    AT(ca, 0.5, 1, 0, 0.75, 0, 1, 0);
    AT(ca, 0.5, 0, -0.5, 0.25, 0, 0, -1);
    AT(ca, 2, 0, 0, 0.75, 1, 0, 0);
    AT(ca, -1, 0, 0, 0.75, -1, 0, 0);
    AT(ca, 0.5, 0, 0, -0.25, 0, 0, 1);
    AT(ca, 1.3, 0.4, 0, 0.25, 0.6, 0.8, 0);
    dsm_obstacle cp = capsule(1, 2, 3, 1, 2, 3, 0.5); /* a = b: a sphere */
    AT(cp, 1, 2, 4, 0.5, 0, 0, 1);
    AT(cp, 1, 2, 3, -0.5, 0, 0, 1);

    /* the normal is the gradient of d, a unit vector */
    check_gradient(&s);
    check_gradient(&b);
    by.yaw = DSM_R(0.7);
    check_gradient(&by);
    check_gradient(&cy);
    check_gradient(&ca);
    dsm_obstacle ct = capsule(-0.3, 0.2, 0.1, 0.4, -0.5, 1.2, 0.3);
    check_gradient(&ct);
}

/* a model with the Hoap2 arm, a joint-only one */
static void load_models(void)
{
    test_spec s;
    test_spec_hoap2(&s, 4, 100);
    size_t len = test_write_blob(&s, blob, sizeof blob);
    CHECK_EQ_INT(dsm_model_load(&model, blob, len), DSM_OK);
    test_spec js = s;
    js.E = 0;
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
}

static void test_config(void)
{
    dsm_controller_config cfg, t;
    CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
    CHECK_EQ_INT(cfg.avoid, 1);
    CHECK_EQ_INT(cfg.avoid_links, 2);
    CHECK_NEAR(cfg.avoid_margin, 0.003, 1e-9); /* docs/numerics.md §8 */
    CHECK_NEAR(cfg.avoid_influence, 0.05, 1e-9);
    CHECK_NEAR(cfg.avoid_gain, 1e3, 1e-9);
    CHECK_NEAR(cfg.hand_radius, 0.01, 1e-9);
    CHECK_NEAR(cfg.link_radius, 0.01, 1e-9);
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
#define BAD(field, value)                                               \
    do {                                                                \
        t = cfg;                                                        \
        t.field = value;                                                \
        CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &t), DSM_E_ARG); \
        CHECK(ctl.initialised != DSM_CONTROLLER_INIT);                  \
    } while (0)
#define GOOD(field, value)                                           \
    do {                                                             \
        t = cfg;                                                     \
        t.field = value;                                             \
        CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &t), DSM_OK); \
    } while (0)
    BAD(avoid, 2);
    BAD(avoid, -1);
    GOOD(avoid, 0);
    BAD(avoid_links, -1);
    BAD(avoid_links, DSM_MAX_JOINTS + 1);
    GOOD(avoid_links, 0);
    GOOD(avoid_links, DSM_MAX_JOINTS);
    BAD(avoid_margin, DSM_R(-0.001));
    BAD(avoid_margin, (dsm_real)NAN);
    BAD(avoid_margin, DSM_R(10.5));
    GOOD(avoid_margin, 0);
    BAD(avoid_influence, 0);
    BAD(avoid_influence, (dsm_real)INFINITY);
    GOOD(avoid_influence, DSM_R(10.0));
    BAD(avoid_gain, 0);
    BAD(avoid_gain, DSM_R(-1.0));
    BAD(avoid_gain, DSM_R(2e9));
    BAD(avoid_gain, (dsm_real)NAN);
    GOOD(avoid_gain, DSM_AVOID_GAIN_MAX);
    BAD(hand_radius, DSM_R(-0.01));
    BAD(hand_radius, (dsm_real)INFINITY);
    GOOD(hand_radius, 0);
    BAD(link_radius, DSM_R(-0.01));
    BAD(link_radius, DSM_R(11.0));
    GOOD(link_radius, 0);
    BAD(approach_radius, DSM_R(-0.01));
    BAD(approach_radius, (dsm_real)NAN);
    BAD(approach_radius, DSM_R(10.5));
    GOOD(approach_radius, 0);
    BAD(approach_angle, 0);
    BAD(approach_angle, DSM_R(1.4));
    BAD(approach_angle, (dsm_real)INFINITY);
    GOOD(approach_angle, DSM_APPROACH_ANGLE_MAX);
#undef BAD
#undef GOOD
}

static void test_control_points(void)
{
    /* Hoap2 arm: segments waist → shoulder (joint 1's offset), upper arm (joint 4's: carried by the upper-arm
     * yaw, from its origin, the shoulder's), forearm (the tip offset, carried by the elbow); the last two
     * carry P = 3 points each, the last the hand */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    CHECK_EQ_INT(ctl.n_points, 6);
    for (int i = 0; i < 6; ++i) {
        const dsm_control_point *cp = &ctl.points[i];
        CHECK_EQ_INT(cp->joint, i < 3 ? 3 : 4);
        CHECK_EQ_INT(cp->from, i < 3 ? 3 : 4);
        CHECK_EQ_INT(cp->to, i < 3 ? 4 : -1);
        CHECK_EQ_INT(cp->hand, i == 5);
        CHECK_NEAR(cp->f, (double)(i % 3 + 1) / 3.0, 1e-7);
    }
    dsm_controller_config cfg;
    CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
    cfg.avoid_links = 3; /* all three segments */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
    CHECK_EQ_INT(ctl.n_points, 9);
    CHECK_EQ_INT(ctl.points[0].joint, 0);
    CHECK_EQ_INT(ctl.points[0].from, 0);
    CHECK_EQ_INT(ctl.points[0].to, 1);
    cfg.avoid_links = 1; /* the forearm only */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
    CHECK_EQ_INT(ctl.n_points, 3);
    CHECK_EQ_INT(ctl.points[2].hand, 1);
    cfg.avoid_links = 0;
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
    CHECK_EQ_INT(ctl.n_points, 0);
    CHECK_EQ_INT(dsm_controller_init(&ctl, &jmodel, NULL), DSM_OK);
    CHECK_EQ_INT(ctl.n_points, 0);

    /* the tick's frames are dsm_fk_frames's, and the effector's Jacobian column i is a_i × (x − o_i) */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    const dsm_obstacle far = make(DSM_SHAPE_SPHERE, 5, 5, 5, 0.1, 0, 0);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &far, 1), DSM_OK);
    const dsm_real th[5] = {DSM_R(0.1), DSM_R(0.9), DSM_R(0.4), DSM_R(-0.3), DSM_R(-0.8)};
    CHECK_EQ_INT(dsm_controller_step(&ctl, th, NULL, NULL), DSM_OK);
    dsm_real org[DSM_MAX_JOINTS][3], ax[DSM_MAX_JOINTS][3], x[3];
    CHECK_EQ_INT(dsm_fk_frames(&model, th, &org[0][0], &ax[0][0], x), DSM_OK);
    for (int i = 0; i < 5; ++i) {
        for (int q = 0; q < 3; ++q) {
            CHECK(ctl.org[i][q] == org[i][q]);
            CHECK(ctl.axes[i][q] == ax[i][q]);
        }
        const dsm_real b0 = x[0] - org[i][0], b1 = x[1] - org[i][1], b2 = x[2] - org[i][2];
        CHECK_NEAR(ctl.jac[0 * 5 + i], ax[i][1] * b2 - ax[i][2] * b1, 10 * TOL);
        CHECK_NEAR(ctl.jac[1 * 5 + i], ax[i][2] * b0 - ax[i][0] * b2, 10 * TOL);
        CHECK_NEAR(ctl.jac[2 * 5 + i], ax[i][0] * b1 - ax[i][1] * b0, 10 * TOL);
    }
    for (int q = 0; q < 3; ++q) {
        CHECK(ctl.xi_meas[q] == x[q]);
    }
    /* the far sphere: nothing active, the clearance is its distance to the nearest point */
    CHECK_EQ_INT(ctl.avoid_active, 0);
    double best = 1e300;
    for (int i = 0; i < 6; ++i) {
        const dsm_control_point *cp = &ctl.points[i];
        const dsm_real *A = org[cp->from], *B = cp->to >= 0 ? org[cp->to] : x;
        const double p[3] = {(double)(A[0] + cp->f * (B[0] - A[0])), (double)(A[1] + cp->f * (B[1] - A[1])),
                             (double)(A[2] + cp->f * (B[2] - A[2]))};
        const double dd =
            sqrt((p[0] - 5) * (p[0] - 5) + (p[1] - 5) * (p[1] - 5) + (p[2] - 5) * (p[2] - 5)) - 0.1 - 0.01 - 0.003;
        best = dd < best ? dd : best;
    }
    CHECK_NEAR(ctl.min_clearance, best, 1e-5);
    for (int i = 0; i < 5; ++i) {
        CHECK(ctl.dtheta_eq21[i] == ctl.dtheta_raw[i]);
    }
}

static void test_set_obstacles(void)
{
    dsm_obstacle list[DSM_MAX_OBSTACLES + 1];
    for (int k = 0; k <= DSM_MAX_OBSTACLES; ++k) {
        list[k] = make(DSM_SHAPE_SPHERE, 1 + k, 1, 1, 0.1, 0, 0);
    }
    dsm_controller raw;
    memset(&raw, 0, sizeof raw);
    CHECK_EQ_INT(dsm_controller_set_obstacles(NULL, list, 1), DSM_E_ARG);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&raw, list, 1), DSM_E_NOT_INIT);
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, 2), DSM_OK);
    CHECK_EQ_INT(ctl.n_obstacles, 2);
    CHECK_EQ_INT(ctl.avoid_run, 1);
    /* refused as a whole: nothing changes */
    static dsm_controller before; /* byte for byte, padding included */
    memcpy(&before, &ctl, sizeof before);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, -1), DSM_E_ARG);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, DSM_MAX_OBSTACLES + 1), DSM_E_ARG);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, NULL, 1), DSM_E_ARG);
    list[3].size[0] = DSM_R(-1.0);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, 5), DSM_E_ARG);
    list[3].size[0] = DSM_R(0.1);
    list[4].v[1] = (dsm_real)NAN;
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, 5), DSM_E_NONFINITE);
    list[4].v[1] = 0;
    list[0].shape = 9;
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, 5), DSM_E_ARG);
    list[0].shape = DSM_SHAPE_SPHERE;
    CHECK(memcmp(&before, &ctl, sizeof ctl) == 0);
    /* the maximum; then 0 clears (the list pointer may be NULL) */
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, DSM_MAX_OBSTACLES), DSM_OK);
    CHECK_EQ_INT(ctl.n_obstacles, DSM_MAX_OBSTACLES);
    CHECK(ctl.obstacles[DSM_MAX_OBSTACLES - 1].p[0] == list[DSM_MAX_OBSTACLES - 1].p[0]);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, NULL, 0), DSM_OK);
    CHECK_EQ_INT(ctl.n_obstacles, 0);
    CHECK_EQ_INT(ctl.avoid_run, 0);
    CHECK_EQ_INT(ctl.avoid_active, 0);
    CHECK(isinf((double)ctl.min_clearance) && ctl.min_clearance > 0);
    /* a joint-only model has no control points: no obstacles (clearing is fine) */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &jmodel, NULL), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, list, 1), DSM_E_ARG);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, NULL, 0), DSM_OK);
    CHECK_EQ_INT(ctl.n_obstacles, 0);
}

static void test_goal(void)
{
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    const dsm_real *gx = model.end; /* the default goal's hand */
    /* a sphere whose inflated surface (r + hand radius + margin) holds the hand goal */
    dsm_obstacle o = make(DSM_SHAPE_SPHERE, (double)gx[0] + 0.05, (double)gx[1], (double)gx[2], 0.01, 0, 0);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &o, 1), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, NULL), DSM_OK); /* δ = 0.04 − 0.01 − 0.003 > 0 */
    o.size[0] = DSM_R(0.04);                                         /* δ = 0.01 − 0.013 < 0 */
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &o, 1), DSM_OK);
    const dsm_real g[3] = {gx[0], gx[1], DSM_R(0.05) + gx[2]};
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, NULL), DSM_E_OBSTACLE);
    for (int i = 0; i < model.d; ++i) {
        CHECK(ctl.g2[i] == ctl.g1[i]); /* applied */
    }
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, g, NULL), DSM_OK);
    CHECK(ctl.g2[2] == g[2]);
    /* a grasp target may hold the hand */
    o.flags = DSM_OBSTACLE_GRASP_TARGET;
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &o, 1), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, NULL), DSM_OK);
    /* a joint goal whose FK puts the hand inside */
    o.flags = 0;
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &o, 1), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, model.end + 3), DSM_E_OBSTACLE);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, NULL, 0), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_goal(&ctl, NULL, model.end + 3), DSM_OK);
}

/* ticks of the ideal plant from the start posture; returns the smallest min_clearance seen (+inf with none)
 * and leaves the commands in cmds (ticks × n) */
static double run(dsm_controller *c, int ticks, dsm_real *cmds)
{
    dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS];
    for (int i = 0; i < 5; ++i) {
        th[i] = c->last_cmd[i];
    }
    double minc = 1e300;
    for (int k = 0; k < ticks; ++k) {
        CHECK_EQ_INT(dsm_controller_step(c, th, cmd, NULL), DSM_OK);
        if (c->avoid_run && (double)c->min_clearance < minc) {
            minc = (double)c->min_clearance;
        }
        for (int i = 0; i < 5; ++i) {
            th[i] = cmd[i];
            cmds[k * 5 + i] = cmd[i];
        }
    }
    return minc;
}

static dsm_real cmds_a[300 * 5], cmds_b[300 * 5];

static void test_tick(void)
{
    const int ticks = 150;
    /* the reference: a controller that never had obstacles, and the hand path it takes */
    CHECK_EQ_INT(dsm_controller_init(&ref, &model, NULL), DSM_OK);
    dsm_real path[300][3];
    {
        dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS];
        for (int i = 0; i < 5; ++i) th[i] = ref.last_cmd[i];
        for (int k = 0; k < ticks; ++k) {
            CHECK_EQ_INT(dsm_controller_step(&ref, th, cmd, NULL), DSM_OK);
            for (int q = 0; q < 3; ++q) path[k][q] = ref.xi_meas[q];
            for (int i = 0; i < 5; ++i) {
                th[i] = cmd[i];
                cmds_a[k * 5 + i] = cmd[i];
            }
        }
    }
    /* obstacles set and cleared again: the same commands, bit for bit */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    const dsm_obstacle on_path =
        make(DSM_SHAPE_SPHERE, (double)path[60][0], (double)path[60][1], (double)path[60][2] + 0.005, 0.01, 0, 0);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &on_path, 1), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, NULL, 0), DSM_OK);
    (void)run(&ctl, ticks, cmds_b);
    CHECK(memcmp(cmds_a, cmds_b, sizeof(dsm_real) * (size_t)ticks * 5u) == 0);
    CHECK_EQ_INT(ctl.avoid_active, 0);
    CHECK(isinf((double)ctl.min_clearance));

    /* avoidance off with the obstacle on the path: the same commands; the clearance measured (negative: the
     * hand goes through it) */
    dsm_controller_config cfg;
    CHECK_EQ_INT(dsm_controller_config_default(&model, &cfg), DSM_OK);
    cfg.avoid = 0;
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, &cfg), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &on_path, 1), DSM_OK);
    const double off = run(&ctl, ticks, cmds_b);
    CHECK(memcmp(cmds_a, cmds_b, sizeof(dsm_real) * (size_t)ticks * 5u) == 0);
    CHECK(off < -0.01);

    /* avoidance on: the points keep much farther out (this synthetic model's steps are large: the stage does
     * not keep it entirely out; the Hoap2 reach model, tests/test_obstacle_parity.py, keeps within mm) */
    CHECK_EQ_INT(dsm_controller_init(&ctl, &model, NULL), DSM_OK);
    CHECK_EQ_INT(dsm_controller_set_obstacles(&ctl, &on_path, 1), DSM_OK);
    const double on = run(&ctl, ticks, cmds_b);
    printf("obstacle on the path: min clearance %.4g m with the stage, %.4g m without\n", on, off);
    CHECK(on > off + 0.01);
    CHECK(memcmp(cmds_a, cmds_b, sizeof(dsm_real) * (size_t)ticks * 5u) != 0);
}

int main(void)
{
    test_check();
    test_distance();
    load_models();
    test_config();
    test_control_points();
    test_set_obstacles();
    test_goal();
    test_tick();
    TEST_MAIN_END();
}
