/* node_repertoire.h - dsm_node's motor repertoire: several skills (parameter blobs of one robot) on one node,
 * a switch of skill mid-motion that hands the controller state over, and a sequence of skills the node runs
 * by itself from one dsm.sequence_t (DSM_SEQUENCE), moving on at a condition (the task status's grasp flag,
 * the hand at the step's goal, the hand settled near it, a number of ticks).
 *
 * Memory is static: at most NODE_MAX_SKILLS skills (the --blob's included; a build-time constant,
 * -DNODE_MAX_SKILLS=N), each a dsm_model held here, the one in use copied into the node's model; at most
 * NODE_MAX_STEPS steps of a sequence. Every blob is checked by dsm_model_load (sizes against the runtime's
 * maxima, CRC, values) and against the first one's robot (joints, effectors, tree, offsets, axes, limits,
 * velocity limits, margin and tick: bit for bit), so that a skill for another robot is refused at load.
 *
 * The switch (docs/repertoire.md): the new skill's controller is initialised (k = 0, its DS states at its
 * demonstrated start) and then given the motion in progress: the reaching DS velocity v^s2 = [J(θ*)·Δθ; Δθ]
 * with Δθ the step the old skill last commanded for the measured θ* (the task part the hand velocity it
 * asks for), the held command, and the phase clock's previous posture and step. On the first tick after the
 * switch the commanded step is limited to within vmax_i·tick of the step before it (then the safety step of
 * dsm_controller.h again), so that the commanded velocity changes by at most vmax_i, the node's step bound,
 * whenever the measured posture is within the limits with margin. */
#ifndef DSM_NODE_REPERTOIRE_H
#define DSM_NODE_REPERTOIRE_H

#include <stddef.h>
#include <stdint.h>

#include <lcm/lcm.h>

#include "dsm/dsm.h"
#include "dsm_controller_status_t.h"
#include "dsm_goal_t.h"

#ifndef NODE_MAX_SKILLS
#define NODE_MAX_SKILLS 4
#endif
#define NODE_SKILL_NAME_LEN 16 /* bytes of goal_t.skill / sequence_t.skill[i]: names of 1..16 characters */
#define NODE_MAX_STEPS 16      /* sequence_t.MAX */

/* UNTIL_SETTLED: a step moves on when, on NODE_SETTLE_TICKS consecutive successful ticks of the step, the
 * hand is within the step's tolerance of its goal (|x* - g2_x|inf, the at-goal error; a joint-only model:
 * |theta* - g2_theta|inf) and still: every coordinate of x* (theta*) moved at most NODE_SETTLE_SPEED times the
 * model's tick since the tick before. The first tick of a step has no tick before and does not count; a tick
 * that fails or breaks either bound starts the count again. The arm that comes to rest short of its goal
 * (a servo carrying a load) moves on there; one that stops farther than the tolerance fails at the timeout. */
#ifndef NODE_SETTLE_TICKS
#define NODE_SETTLE_TICKS 20
#endif
#ifndef NODE_SETTLE_SPEED
#define NODE_SETTLE_SPEED 0.005 /* m/s (rad/s for a joint-only model) */
#endif
_Static_assert(NODE_SETTLE_TICKS >= 1, "NODE_SETTLE_TICKS: at least one tick");

_Static_assert(NODE_MAX_SKILLS >= 1 && NODE_MAX_SKILLS <= 127, "NODE_MAX_SKILLS: 1..127 (an int8_t index)");

/* What the node's options change in every skill's controller configuration. */
typedef struct node_rep_overrides {
    double gamma0;  /* < 0: the blob's */
    int modulation; /* < 0: the blob's */
    int avoid;
} node_rep_overrides;

/* --skill NAME=PATH (repeatable): 0, or -1 with a message (a bad name, a repeated name, one skill too many). */
int node_rep_option_skill(const char *arg);
/* --skill-name NAME: the name of the --blob's skill (default "default"). */
int node_rep_option_name(const char *arg);
/* usage lines of the options above */
const char *node_rep_usage(void);

/* Skill 0 is the loaded --blob model (copied) with the configuration the node made for it; then every --skill
 * file is loaded and checked (sizes, values, the same robot). 0, or -1 with a message on stderr. */
int node_rep_load(const dsm_model *model0, const dsm_controller_config *cfg0, const node_rep_overrides *ov, int quiet);
/* skill 0's model (the --blob's): the robot every skill shares, for the checks of a measured state */
const dsm_model *node_rep_model0(void);
int32_t node_rep_count(void);
int32_t node_rep_active(void);
const char *node_rep_name(int32_t index);

/* Index of the skill a goal or a step names: a name of all zero bytes is the skill in use; -1 when unknown
 * (also a name that is not NUL-padded ASCII). */
int32_t node_rep_find(const int8_t name[NODE_SKILL_NAME_LEN]);

/* Make skill j the one in use: its model copied into *work, *ctrl initialised on it (its configuration) and,
 * for a --skill of a version-3 blob, given that blob's learnt field (skill 0's is the caller's to bind),
 * *gamma0_default its γ0. handover = 1: a switch mid-motion: the motion in progress handed over (see above)
 * and the next tick's step limited (node_rep_limit). The obstacle list and the goal are the caller's to set
 * again. The old model and controller are read before they are overwritten. */
dsm_status node_rep_activate(int32_t j, dsm_model *work, dsm_controller *ctrl, int handover, dsm_real *gamma0_default);

/* The first successful tick after a handover: the step cmd − th limited to within vmax_i·tick of the step
 * commanded before the switch, then the safety step; cmd and dth rewritten. Any other tick: nothing. */
void node_rep_limit(const dsm_model *model, const dsm_real *th, dsm_real *cmd, dsm_real *dth);

/* Subscribe the sequence (raw datagrams, decoded here without the heap) and the task status. 0 or -1. */
int node_rep_subscribe(lcm_t *lcm, const char *ch_sequence, const char *ch_task);
void node_rep_unsubscribe(lcm_t *lcm);

/* A new accepted sequence: its step 0 as a start goal in *goal (returns 1; its gripper action published on
 * ch_gripper); else 0. */
int node_seq_take(lcm_t *lcm, const char *ch_gripper, dsm_goal_t *goal);
/* 1 if *goal is the start goal of the sequence in use (node_seq_take's, come back after a deferred start). */
int node_seq_owns(const dsm_goal_t *goal);
/* A goal from outside the sequence (DSM_GOAL) ends the sequence in use (SEQ_NONE). */
void node_seq_cancel(void);
/* After a tick that answered a state during a movement (ok: the tick succeeded; err: the node's
 * max_abs_error; ctrl: the controller of that tick, whose xi_meas is the measured state): the step's tick
 * count and its condition. Returns 1 when the next step starts, its goal (a target switch, start = 0,
 * naming its skill) in *next and its gripper action published. */
int node_seq_after_tick(lcm_t *lcm, const char *ch_gripper, int ok, double err, const dsm_controller *ctrl,
                        dsm_goal_t *next);

/* The repertoire's fields of the controller status. */
void node_rep_status(dsm_controller_status_t *s);
/* refused sequences (for the exit line) */
int32_t node_rep_rejected_sequences(void);

#endif /* DSM_NODE_REPERTOIRE_H */
