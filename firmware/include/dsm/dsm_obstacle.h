/* dsm_obstacle.h - the obstacles of the avoidance stage (docs/numerics.md §8): shapes, their signed distance
 * and outward normal, the validation of one obstacle, and the defaults of the stage's configuration.
 *
 * Positions are in the robot's base frame (the chest frame for the Hoap2), metres; velocities m/s. Per shape:
 *   sphere    p = centre, size = (r, -, -)
 *   box       p = centre, size = half sizes (hx, hy, hz), yaw = rotation about +z
 *   cylinder  p = centre of the base, size = (r, H, -), axis +z from p_z to p_z + H
 *   capsule   p = end a, q = end b, size = (r, -, -)
 * Unused fields are ignored by the distance but must be finite (dsm_obstacle_check). */
#ifndef DSM_OBSTACLE_H
#define DSM_OBSTACLE_H

#include "dsm/dsm_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum dsm_shape {
    DSM_SHAPE_SPHERE = 1,
    DSM_SHAPE_BOX = 2,
    DSM_SHAPE_CYLINDER = 3,
    DSM_SHAPE_CAPSULE = 4
} dsm_shape;

/* Flag bit 0: the object the hand grasps (the hand points ignore it, every other control point avoids it). */
#define DSM_OBSTACLE_GRASP_TARGET 0x1u

/* Validation bounds (dsm_obstacle_check): every used size in (0, DSM_OBSTACLE_MAX_SIZE], every used
 * coordinate (p; q of a capsule) within ±DSM_OBSTACLE_MAX_COORD, the speed ‖v‖ at most DSM_OBSTACLE_MAX_SPEED. */
#define DSM_OBSTACLE_MAX_SIZE DSM_R(10.0)   /* m */
#define DSM_OBSTACLE_MAX_COORD DSM_R(100.0) /* m */
#define DSM_OBSTACLE_MAX_SPEED DSM_R(10.0)  /* m/s */

/* Defaults of the avoidance stage's configuration (dsm_controller_config, filled by
 * dsm_controller_config_default; docs/numerics.md §8). */
#define DSM_AVOID_ON 1                      /* avoid: the stage runs whenever obstacles are set */
#define DSM_AVOID_LINKS 2                   /* avoid_links: distal link segments per effector with points */
#define DSM_AVOID_MARGIN DSM_R(0.003)       /* avoid_margin, m: safety margin added to every obstacle */
#define DSM_AVOID_INFLUENCE DSM_R(0.05)     /* avoid_influence δ_inf, m: the modulation acts within it */
#define DSM_AVOID_GAIN DSM_R(1e3)           /* avoid_gain κ: weight of the modulated velocities */
#define DSM_AVOID_HAND_RADIUS DSM_R(0.01)   /* hand_radius, m */
#define DSM_AVOID_LINK_RADIUS DSM_R(0.01)   /* link_radius, m */
#define DSM_APPROACH_RADIUS DSM_R(0.05)     /* approach_radius, m: the funnel acts fully within it of the goal */
#define DSM_APPROACH_ANGLE DSM_R(0.6108652381980153) /* approach_angle, rad (35°): the cone about +z */
/* The funnel fades out from approach_radius to (1 + DSM_APPROACH_FADE_RADIUS) times it, and in from the cone
 * over DSM_APPROACH_FADE_ANGLE; approach_angle may be at most DSM_APPROACH_ANGLE_MAX; below
 * DSM_APPROACH_AXIS_EPS the direction towards the cone's axis is +x (the point straight below the goal). */
#define DSM_APPROACH_FADE_RADIUS DSM_R(0.4)
#define DSM_APPROACH_FADE_ANGLE DSM_R(0.2617993877991494) /* rad (15°) */
/* Within a hand goal's contact distance ℓ_c (the hand sphere touches the grasp target there) the funnel stands
 * aside: fully from (1 − DSM_APPROACH_CONTACT_FADE) ℓ_c inwards, fading in up to ℓ_c. */
#define DSM_APPROACH_CONTACT_FADE DSM_R(0.5)
#define DSM_APPROACH_ANGLE_MAX DSM_R(1.3089969389957472)  /* rad: π/2 − the fade angle */
#define DSM_APPROACH_AXIS_EPS DSM_R(1e-9)
/* Fixed constants of the stage: control points per link segment (P), the norm below which a normal falls
 * back to its default direction. */
#define DSM_AVOID_POINTS_PER_LINK 3
#define DSM_AVOID_NORMAL_EPS DSM_R(1e-12) /* m */
/* Largest avoid_gain dsm_controller_init accepts. */
#define DSM_AVOID_GAIN_MAX DSM_R(1e9)

typedef struct dsm_obstacle {
    int32_t shape;  /* dsm_shape */
    uint32_t flags; /* DSM_OBSTACLE_* */
    dsm_real p[3], q[3], size[3], yaw, v[3]; /* as docs/numerics.md §8 and dsm.obstacles_t */
} dsm_obstacle;

/* DSM_OK when the avoidance stage accepts o; DSM_E_NONFINITE when any of its numbers (p, q, size, yaw, v,
 * used or not) is not finite; DSM_E_ARG for NULL, an unknown shape, a used size <= 0 or > DSM_OBSTACLE_MAX_SIZE,
 * a used coordinate beyond ±DSM_OBSTACLE_MAX_COORD or ‖v‖ > DSM_OBSTACLE_MAX_SPEED. Flag bits other than
 * DSM_OBSTACLE_* are ignored. */
DSM_NODISCARD dsm_status dsm_obstacle_check(const dsm_obstacle *o);

/* d = the signed distance of x to the obstacle (negative inside), n (may be NULL) = the unit outward normal
 * at x, both as docs/numerics.md §8 (a box's cos ψ and sin ψ computed here; the controller keeps them from
 * dsm_controller_set_obstacles). DSM_E_ARG for NULL o, x or d; the status of dsm_obstacle_check for a
 * refused obstacle; DSM_E_NONFINITE for a non-finite x. Nothing is written on failure. */
DSM_NODISCARD dsm_status dsm_obstacle_distance(const dsm_obstacle *o, const dsm_real x[3], dsm_real *d, dsm_real n[3]);

#ifdef __cplusplus
}
#endif

#endif /* DSM_OBSTACLE_H */
