/* dsm_controller.h - the controller tick of docs/numerics.md §5: GMR, the modulated dynamics (s1, s2, γ),
 * FK/Jacobian, Eq. 21 and the safety clamps; plus the fixed-cost goal IK.
 *
 * Usage: dsm_model_load(); dsm_controller_init(); [dsm_controller_set_goal()]; then once per tick
 * dsm_controller_step(θ*_k) → θ_cmd, θ̇*. Cost per tick is fixed by K, n, E (no data-dependent loops).
 *
 * Errors and the safe output (documented contract):
 *  - dsm_controller_step() with a non-finite measured joint (DSM_E_NONFINITE), a normal matrix of Eq. 21
 *    that is not positive definite (DSM_E_NOT_SPD), or any non-finite intermediate (DSM_E_NONFINITE):
 *    the state (k, s1, s2, acceleration path) is NOT advanced, θ_cmd = the last valid command (held,
 *    always finite; within the limits with margin unless it answered a posture measured farther than
 *    vmax·tick outside them, see the step bound below) and θ̇* = 0. The intermediates of the failed tick
 *    stay readable in the struct; error_count is incremented and last_status records the code.
 *  - dsm_controller_set_goal() with a non-finite goal: DSM_E_NONFINITE, the goal is unchanged.
 *    With an x goal whose IK residual ‖g_x − FK(IK(g_x))‖₂ exceeds DSM_IK_RESIDUAL_MAX (a goal outside
 *    the workspace): the goal IS applied (g2 = [g_x; IK posture], as the Python reference does, so the
 *    arm moves to the closest reachable posture found, within limits) and DSM_E_WORKSPACE is returned so
 *    the caller knows; ik_residual holds the residual.
 *  - dsm_controller_set_goal() with a hand goal inside an inflated obstacle: applied, DSM_E_OBSTACLE.
 *  - The avoidance stage (step 6b, docs/numerics.md §8; only while obstacles are set; with cfg.avoid = 0 it
 *    only measures min_clearance): a normal matrix that is not positive definite or a non-finite
 *    intermediate fails the tick as above. With no obstacles, or with cfg.avoid = 0, the tick computes every
 *    number of its command exactly as without the stage.
 *  - NULL pointers or a controller that was not initialised: DSM_E_ARG / DSM_E_NOT_INIT, nothing done.
 *
 * The step bound (every accepted measured posture, inside the limits or not): a successful tick's θ_cmd is
 * within vmax_i·tick of θ*_i on every joint (dsm_safety_step). It is inside the limits shrunk by the margin
 * whenever θ*_i is no farther than vmax_i·tick outside them; a joint measured farther outside is commanded
 * back towards the limits by exactly vmax_i·tick per tick (never a jump into them, never away from them).
 * What a node accepts as a measured posture (the limits widened by a tolerance, no jump larger than physics
 * allows since the last accepted posture) is dsm_state_check.
 */
#ifndef DSM_CONTROLLER_H
#define DSM_CONTROLLER_H

#include "dsm/dsm_model.h"
#include "dsm/dsm_obstacle.h"

#ifdef __cplusplus
extern "C" {
#endif

/* IK residual [m] above which set_goal reports DSM_E_WORKSPACE (1 cm). */
#ifndef DSM_IK_RESIDUAL_MAX
#define DSM_IK_RESIDUAL_MAX DSM_R(0.01)
#endif

/* Largest modulation factor γ0 that dsm_controller_set_gamma0 accepts (γ0 = 2 is the paper's;
 * far above every useful value, it keeps γ·e finite for any finite GMR mean). */
#ifndef DSM_GAMMA0_MAX
#define DSM_GAMMA0_MAX DSM_R(100.0)
#endif

/* The codes of the shipped modulation modes (their table: dsm/dsm_modulation.h, src/dsm_modulation.c). */
typedef enum dsm_modulation {
    DSM_MODULATION_VELOCITY = 0,
    DSM_MODULATION_ACCELERATION = 1,
    DSM_MODULATION_AUTONOMOUS = 2 /* = DSM_FIELD_MODE_CODE (dsm_field.h) */
} dsm_modulation;

/* The clock that indexes the modulation (docs/numerics.md §5, "The phase clock"): the tick k, or the phase
 * s that advances by Δs = clamp(ρ / ρ_full, 0, 1) per tick, ρ the projection of the step the robot made
 * on the step commanded by the previous tick. */
typedef enum dsm_clock { DSM_CLOCK_TIME = 0, DSM_CLOCK_PHASE = 1 } dsm_clock;

/* ‖θ̇*_out‖ of the previous tick (rad per tick) at or below which nothing was asked: Δs = 1. */
#ifndef DSM_PHASE_MIN_STEP
#define DSM_PHASE_MIN_STEP DSM_R(1e-6)
#endif

/* Unscaled gains (per tick for a movement of t_ref ticks: the controller uses gain · t_ref / T). */
typedef struct dsm_controller_config {
    dsm_real alpha, beta, gamma0;
    int32_t modulation; /* the mode code: dsm_modulation, or another entry of dsm/dsm_modulation.h */
    int32_t clock;      /* dsm_clock */
    dsm_real rho_full;  /* ρ at which the phase runs at full rate, 0 < rho_full <= 1 */
    /* the avoidance stage (docs/numerics.md §8; defaults DSM_AVOID_* of dsm_obstacle.h) */
    int32_t avoid;       /* 1: the avoidance stage runs when obstacles are set (default); 0: off (with obstacles
                          * the tick then only measures min_clearance; its command is that of no obstacles) */
    int32_t avoid_links; /* distal link segments per effector with control points (2), 0..DSM_MAX_JOINTS */
    dsm_real avoid_margin, avoid_influence, avoid_gain, hand_radius, link_radius; /* 0.003, 0.05, 1e3, 0.01, 0.01 */
    /* the approach funnel of a hand whose goal lies on a grasp target: radius (m; 0: off), the cone's
     * half-angle about +z (rad); DSM_APPROACH_* defaults */
    dsm_real approach_radius, approach_angle;
} dsm_controller_config;

/* Control points of the avoidance stage: at most P points on each of at most n link segments per effector. */
#define DSM_MAX_CONTROL_POINTS (DSM_MAX_EFFECTORS * DSM_MAX_JOINTS * DSM_AVOID_POINTS_PER_LINK)

/* One control point (docs/numerics.md §8, "Control points"), fixed at init from the model's kinematics: at
 * p = A + f·(B − A) on the segment A → B, A the origin of joint `from`, B the origin of joint `to` (or, with
 * to < 0, the position of effector −1 − to), rigid in the frame of joint `joint` (its Jacobian has columns
 * for that joint and every joint above it). */
typedef struct dsm_control_point {
    int8_t joint; /* carrying joint */
    int8_t from;  /* joint whose origin is A */
    int8_t to;    /* joint whose origin is B; −1 − e: B is effector e's position */
    int8_t hand;  /* 1: a hand point (radius hand_radius, ignores grasp targets); 0: link_radius */
    dsm_real f;   /* fraction j / P along the segment */
} dsm_control_point;

/* Caller-owned controller state. Every field is readable; write none of them. */
typedef struct dsm_controller {
    const dsm_model *model;
    dsm_controller_config cfg;
    uint32_t initialised;    /* DSM_CONTROLLER_INIT after init */
    int32_t k;               /* tick counter (ticks done) */
    dsm_real alpha, beta;    /* scaled per-tick gains: cfg.alpha·t_ref/T, cfg.beta·t_ref/T */
    dsm_real gamma;          /* γ of the last tick (0 in acceleration mode) */
    dsm_real phase;          /* s of the next tick (= k with the time clock) */
    dsm_real dphase;         /* Δs of the last tick (also of a failed one; s advances only on success) */
    dsm_real g1[DSM_MAX_OUT]; /* ξ̄_T */
    dsm_real g2[DSM_MAX_OUT]; /* current goal [x; θ] */
    dsm_real s1_xi[DSM_MAX_OUT], s1_v[DSM_MAX_OUT]; /* unmodulated replay (velocity mode) */
    dsm_real s2_v[DSM_MAX_OUT];                     /* reaching DS velocity */
    dsm_real path_xi[DSM_MAX_OUT];      /* ξ^o (acceleration mode) */
    dsm_real path_v_prev[DSM_MAX_OUT];  /* ξ̇^o_prev (acceleration mode) */
    dsm_real last_cmd[DSM_MAX_JOINTS];  /* last valid θ_cmd (reset: clamp(θ̄_0)) */
    dsm_real prev_theta[DSM_MAX_JOINTS]; /* θ* of the last successful tick (phase clock) */
    dsm_real prev_step[DSM_MAX_JOINTS];  /* θ̇*_out of the last successful tick (phase clock) */
    dsm_real phase_lag[DSM_MAX_JOINTS];  /* b: the standing following error the phase clock tolerates */
    dsm_real ik_residual;               /* of the last set_goal with an x goal, else 0 */
    int32_t last_status;                /* status of the last step */
    uint32_t error_count;               /* failed steps */
    /* intermediates of the last tick (also of a failed one, as far as it got) */
    dsm_real tau;                       /* min(k, T), or min(s, T) with the phase clock */
    dsm_real h[DSM_MAX_COMPONENTS];     /* GMR responsibilities */
    dsm_real xi_dot_o[DSM_MAX_OUT];     /* GMR mean ξ̇^o */
    dsm_real var[DSM_MAX_OUT];          /* GMR variance */
    dsm_real w[DSM_MAX_OUT];            /* normalised weights [W_x; W_θ] */
    dsm_real e[DSM_MAX_OUT];            /* modulation term e */
    dsm_real xi_meas[DSM_MAX_OUT];      /* ξ*_k = [FK(θ*_k); θ*_k] */
    dsm_real jac[DSM_MAX_TASK * DSM_MAX_JOINTS]; /* J(θ*_k), m×n row-major */
    dsm_real org[DSM_MAX_JOINTS][3];    /* joint origins o_i at θ*_k (FK; not written when m = 0) */
    dsm_real axes[DSM_MAX_JOINTS][3];   /* world joint axes a_i at θ*_k (FK; not written when m = 0) */
    dsm_real xi_dot_d[DSM_MAX_OUT];     /* ξ̇^d */
    dsm_real dtheta_raw[DSM_MAX_JOINTS]; /* Eq. 21 solution before the velocity clamp */
    dsm_real dtheta[DSM_MAX_JOINTS];    /* θ_cmd − θ*_k: θ̇* after the safety step (0 after a failed tick) */
    dsm_real theta_cmd[DSM_MAX_JOINTS]; /* output of the last tick (= last_cmd after a failed tick) */
    /* the avoidance stage (docs/numerics.md §8): the obstacle list, with cos ψ / sin ψ of each yaw */
    int32_t n_obstacles;                        /* obstacles set (0: none, the stage is skipped) */
    dsm_obstacle obstacles[DSM_MAX_OBSTACLES];  /* as given to dsm_controller_set_obstacles */
    dsm_real obs_cos[DSM_MAX_OBSTACLES], obs_sin[DSM_MAX_OBSTACLES];
    dsm_real obs_bound[DSM_MAX_OBSTACLES][6];   /* a ball around each obstacle: centre, radius, reach (link, hand) */
    int32_t obs_moving;                         /* 1 when some obstacle has a velocity */
    uint32_t obs_all_mask, obs_hand_mask;       /* bit k: obstacle k avoided by link points / by hand points */
    dsm_real goal_clear[DSM_MAX_EFFECTORS][DSM_MAX_OBSTACLES]; /* δ^g of each hand goal (set_goal, set_obstacles) */
    int8_t goal_approach[DSM_MAX_EFFECTORS]; /* 1: that hand's goal lies on a grasp target (the funnel acts) */
    dsm_real approach_c0, approach_c1;       /* cos of approach_angle and of approach_angle + the fade angle */
    dsm_real approach_r_out;                 /* (1 + DSM_APPROACH_FADE_RADIUS) approach_radius */
    dsm_real approach_contact[DSM_MAX_EFFECTORS]; /* ℓ_c of each hand goal on a grasp target (the funnel's) */
    int32_t avoid_run;                          /* 1 when the tick runs the stage: obstacles set */
    /* the stage and its goal check, set by dsm_controller_set_obstacles while obstacles are set (NULL
     * otherwise): reached only through these, so an image that never sets obstacles links neither */
    dsm_status (*avoid_stage)(struct dsm_controller *c);
    int (*avoid_goal)(struct dsm_controller *c);
    int32_t n_points;                           /* control points (from the model and avoid_links, at init) */
    dsm_control_point points[DSM_MAX_CONTROL_POINTS];
    /* intermediates of the last tick that ran the stage (obstacles set; also of a failed tick, as far as it
     * got). With no obstacles the tick does not touch them: avoid_active = 0 and min_clearance = +inf from
     * dsm_controller_set_obstacles / init / reset, dtheta_eq21 stale (θ̇⁰ is then dtheta_raw). */
    int32_t avoid_active;                 /* control points the stage modulated (0 with avoid = 0) */
    dsm_real min_clearance;               /* smallest δ = d − r_c − margin over points and their obstacles, m */
    dsm_real dtheta_eq21[DSM_MAX_JOINTS]; /* θ̇⁰, the Eq. 21 solution before the stage (dtheta_raw: after it) */
    /* the stage's scratch in size-optimised builds (-Os: the Cortex-M4F image; static rather than on the tick's
     * stack; other builds keep it on the stack and leave these untouched): S = Σ J_cᵀ J_c of the active points
     * (then the Cholesky factor of A + κ S, packed lower triangle), s = Σ J_cᵀ ũ_c, and which points got every δ
     * exactly */
    dsm_real avoid_S[DSM_MAX_JOINTS * (DSM_MAX_JOINTS + 1) / 2];
    dsm_real avoid_s[DSM_MAX_JOINTS];
    uint8_t avoid_done[DSM_MAX_CONTROL_POINTS];
    /* the learnt field of the autonomous mode (docs/numerics.md §9; dsm_controller_set_field; NULL: none) and
     * the guard's λ of the last tick that ran it (1: the step unchanged) */
    const struct dsm_field *field;
    dsm_real field_lambda;
} dsm_controller;

#define DSM_CONTROLLER_INIT 0x4354524Cu /* "CTRL" */

/* cfg from the blob: alpha, beta, gamma0 scalars, the modulation and clock flags and ρ_full; the avoidance
 * fields their DSM_AVOID_* defaults. */
DSM_NODISCARD dsm_status dsm_controller_config_default(const dsm_model *model, dsm_controller_config *cfg);

/* Bind to a loaded model (kept by pointer: it must outlive the controller), check cfg (NULL = default;
 * alpha, beta > 0, gamma0 >= 0, all finite, a modulation code of the table (dsm_modulation_get), clock 0/1,
 * 0 < rho_full <= 1; avoid 0/1,
 * avoid_links 0..DSM_MAX_JOINTS, avoid_margin, hand_radius, link_radius in [0, DSM_OBSTACLE_MAX_SIZE],
 * avoid_influence in (0, DSM_OBSTACLE_MAX_SIZE], avoid_gain in (0, DSM_AVOID_GAIN_MAX], all finite; else
 * DSM_E_ARG), place the control points, clear the obstacle list, reset, goal g2 = g1. */
DSM_NODISCARD dsm_status dsm_controller_init(dsm_controller *c, const dsm_model *model,
                                             const dsm_controller_config *cfg);

/* k = 0, s = 0, s1 = ξ̄_0, v1 = v2 = 0, ξ^o = ξ̄_0, ξ̇^o_prev = 0, last command = clamp(θ̄_0). The goal is kept. */
DSM_NODISCARD dsm_status dsm_controller_reset(dsm_controller *c);

/* g1 = ξ̄_T always; g2: both given → as given; θ only → x = FK(θ); x only → θ = IK(x); none → g1.
 * x has m values, theta n values. m = 0: x is ignored. Tick counter and states go on (target switch).
 * With obstacles set, a goal whose position of an effector with a hand point lies inside an obstacle inflated
 * by hand_radius + avoid_margin (δ < 0; grasp targets excepted) is applied and DSM_E_OBSTACLE returned
 * (DSM_E_WORKSPACE, when both hold). */
DSM_NODISCARD dsm_status dsm_controller_set_goal(dsm_controller *c, const dsm_real *x, const dsm_real *theta);

/* The obstacle list of the avoidance stage (docs/numerics.md §8), kept until the next call (count 0 clears;
 * the list is copied, obs may be NULL when count is 0). The whole list is checked first and refused as a
 * whole (nothing changes) on any bad entry: the status of dsm_obstacle_check (DSM_E_NONFINITE / DSM_E_ARG),
 * DSM_E_ARG for count < 0 or > DSM_MAX_OBSTACLES or for a model with m = 0 (no control points). The tick
 * and the goal check use the list from the next call on; nothing else of the state changes. */
DSM_NODISCARD dsm_status dsm_controller_set_obstacles(dsm_controller *c, const dsm_obstacle *obs, int32_t count);

/* The learnt field the autonomous mode runs on (dsm_field_load of the same blob; kept by pointer: it must
 * outlive the controller; NULL unbinds). DSM_E_ARG for c NULL or a field whose K, m, n are not the model's,
 * DSM_E_NOT_INIT for a controller or field not initialised. init leaves none bound; a tick of the autonomous
 * mode without one fails with DSM_E_NOT_INIT. While obstacles are set the avoidance stage runs on the field's
 * step as on every mode's (docs/numerics.md §9, step 5). */
struct dsm_field;
DSM_NODISCARD dsm_status dsm_controller_set_field(dsm_controller *c, const struct dsm_field *field);

/* The modulation factor γ0 of the following ticks (cfg.gamma0), e.g. sent with a new goal: the blob is not
 * touched; tick counter and states go on (call before the first tick of a movement for a clean run). Only
 * the velocity mode uses γ0. 0 <= gamma0 <= DSM_GAMMA0_MAX and finite, else DSM_E_ARG and γ0 is unchanged. */
DSM_NODISCARD dsm_status dsm_controller_set_gamma0(dsm_controller *c, dsm_real gamma0);

/* One tick with the measured joints θ*_k (n values): θ_cmd (n) and θ̇* (n, rad per tick) out. Either
 * output pointer may be NULL (then read c->theta_cmd / c->dtheta). See the error contract above. */
DSM_NODISCARD dsm_status dsm_controller_step(dsm_controller *c, const dsm_real *theta_measured, dsm_real *theta_cmd,
                                             dsm_real *dtheta);

/* The safety step of docs/numerics.md §5 step 7 for a measured posture θ (n values) and a wished step s
 * (n values, rad per tick; NULL = no step): cmd_i = clip(clip(θ_i + clip(s_i, ±v_i), lo_i, hi_i),
 * θ_i − v_i, θ_i + v_i), v_i = vmax_i·tick, [lo_i, hi_i] the joint limits shrunk by the margin. Non-finite
 * θ or s: DSM_E_NONFINITE, cmd untouched. dsm_controller_step applies exactly this to the Eq. 21 solution. */
DSM_NODISCARD dsm_status dsm_safety_step(const dsm_model *model, const dsm_real *theta, const dsm_real *step,
                                         dsm_real *cmd);

/* The plausibility of a measured joint state θ (n values) before it is given to dsm_controller_step:
 * every θ_i within [lower_i − limit_tol, upper_i + limit_tol] and, when ref (the last accepted posture, n
 * values) is given, |θ_i − ref_i| <= vmax_i·dt + jump_tol, dt the time in s since ref was measured.
 * DSM_OK; DSM_E_NONFINITE (θ or ref not finite); DSM_E_ARG (outside the widened limits, a jump, or dt /
 * a tolerance negative or not finite). */
DSM_NODISCARD dsm_status dsm_state_check(const dsm_model *model, const dsm_real *theta, const dsm_real *ref,
                                         dsm_real dt, dsm_real limit_tol, dsm_real jump_tol);

/* The goal IK of docs/numerics.md §5 (fixed cost: model->ik_iters damped Gauss-Newton steps started from θ̄_T).
 * theta_out (n); residual (may be NULL) = ‖g_x − FK(θ)‖₂ at the result. m = 0 → DSM_E_ARG. */
DSM_NODISCARD dsm_status dsm_ik(const dsm_model *model, const dsm_real *x_goal, dsm_real *theta_out,
                                dsm_real *residual);

#ifdef __cplusplus
}
#endif

#endif /* DSM_CONTROLLER_H */
