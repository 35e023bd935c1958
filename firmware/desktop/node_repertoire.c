/* node_repertoire.c - dsm_node's motor repertoire (node_repertoire.h): skills, the switch, sequences. */
#define _POSIX_C_SOURCE 200809L

#include "node_repertoire.h"

#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "dsm_gripper_t.h"
#include "dsm_sequence_t.h"
#include "dsm_task_status_t.h"

#define REP_MAX_BLOB (1u << 20)

_Static_assert(NODE_MAX_STEPS == DSM_SEQUENCE_T_MAX, "a sequence_t carries NODE_MAX_STEPS steps");
_Static_assert(sizeof(((dsm_goal_t *)0)->skill) == NODE_SKILL_NAME_LEN, "goal_t.skill is NODE_SKILL_NAME_LEN bytes");
_Static_assert(sizeof(((dsm_sequence_t *)0)->skill[0]) == NODE_SKILL_NAME_LEN, "sequence_t.skill[i] too");

typedef struct rep_skill {
    char name[NODE_SKILL_NAME_LEN + 1];
    const char *path; /* --skill file (NULL: the --blob's) */
    dsm_model model;
    dsm_controller_config cfg;
    /* the learnt field of a version-3 blob (the autonomous mode), bound with the skill; the --blob's (skill 0)
     * is dsm_node.c's */
    int has_field;
    dsm_field field;
} rep_skill;

/* One step of a sequence, checked and converted. */
typedef struct rep_step {
    int32_t skill; /* index; -1: the skill in use when it starts */
    dsm_goal_t goal;
    int8_t until;
    int32_t timeout;
    double tolerance;
    int8_t gripper;
} rep_step;

typedef struct rep_sequence {
    int32_t id;
    int32_t count;
    rep_step steps[NODE_MAX_STEPS];
} rep_sequence;

static struct {
    int32_t count;  /* skills loaded */
    int32_t active; /* the one in use */
    int32_t n_opt;  /* --skill options given */
    const char *opt_name[NODE_MAX_SKILLS];
    const char *opt_path[NODE_MAX_SKILLS];
    char name0[NODE_SKILL_NAME_LEN + 1];
    rep_skill skills[NODE_MAX_SKILLS];
    int32_t switches;
    int quiet;
    /* the first tick after a handover */
    int limit_pending;
    dsm_real prev_step[DSM_MAX_JOINTS];
    /* bounds of a goal (as dsm_node checks goal_t): within xbound of the base, joints within the limits */
    double xbound;
    /* received (receiver thread) */
    pthread_mutex_t mutex;
    int seq_pending;
    rep_sequence pending;
    int32_t rejected_sequences;
    int64_t task_count; /* task statuses received */
    int task_grasp;     /* grasp flag of the newest */
    /* the sequence in use (tick thread) */
    rep_sequence seq;
    int8_t seq_state;
    int32_t seq_step;
    int32_t step_tick;
    int64_t step_task0; /* task_count when the step started: a grasp flag must come after it */
    /* UNTIL_SETTLED: the measured hand (joints) of the step's last tick, and the ticks in a row settled */
    dsm_real settle_prev[DSM_MAX_OUT];
    int settle_have;
    int32_t settle_ticks;
    lcm_subscription_t *sub_seq, *sub_task;
} R = {.count = 0, .name0 = "default", .mutex = PTHREAD_MUTEX_INITIALIZER};

/* ---- names and options ---------------------------------------------------------------------------- */

/* 1 if s (length len) is a skill name: 1..NODE_SKILL_NAME_LEN printable ASCII characters, no '=' or space */
static int name_ok(const char *s, size_t len)
{
    if (len == 0 || len > NODE_SKILL_NAME_LEN) return 0;
    for (size_t i = 0; i < len; ++i) {
        const unsigned char c = (unsigned char)s[i];
        if (c <= ' ' || c > '~' || c == '=') return 0;
    }
    return 1;
}

static int name_taken(const char *s, size_t len)
{
    if (strlen(R.name0) == len && memcmp(R.name0, s, len) == 0) return 1;
    for (int32_t i = 0; i < R.n_opt; ++i) {
        if (strlen(R.opt_name[i]) == len && memcmp(R.opt_name[i], s, len) == 0) return 1;
    }
    return 0;
}

int node_rep_option_name(const char *arg)
{
    const size_t len = strlen(arg);
    if (!name_ok(arg, len)) {
        fprintf(stderr, "dsm_node: --skill-name must be 1..%d printable characters without '=' or spaces, got '%s'\n",
                NODE_SKILL_NAME_LEN, arg);
        return -1;
    }
    for (int32_t i = 0; i < R.n_opt; ++i) {
        if (strcmp(R.opt_name[i], arg) == 0) {
            fprintf(stderr, "dsm_node: --skill-name '%s' is the name of a --skill too\n", arg);
            return -1;
        }
    }
    memcpy(R.name0, arg, len + 1);
    return 0;
}

int node_rep_option_skill(const char *arg)
{
    static char names[NODE_MAX_SKILLS][NODE_SKILL_NAME_LEN + 1];
    const char *eq = strchr(arg, '=');
    if (eq == NULL || eq[1] == '\0') {
        fprintf(stderr, "dsm_node: --skill takes NAME=PATH, got '%s'\n", arg);
        return -1;
    }
    const size_t len = (size_t)(eq - arg);
    if (!name_ok(arg, len)) {
        fprintf(stderr, "dsm_node: --skill '%s': the name must be 1..%d printable characters without '=' or spaces\n",
                arg, NODE_SKILL_NAME_LEN);
        return -1;
    }
    if (name_taken(arg, len)) {
        fprintf(stderr, "dsm_node: --skill '%s': a skill of that name is loaded already\n", arg);
        return -1;
    }
    if (R.n_opt + 1 >= NODE_MAX_SKILLS) {
        fprintf(stderr,
                "dsm_node: --skill '%s': one skill too many: this node holds at most %d (NODE_MAX_SKILLS, "
                "the --blob's included)\n",
                arg, NODE_MAX_SKILLS);
        return -1;
    }
    memcpy(names[R.n_opt], arg, len);
    names[R.n_opt][len] = '\0';
    R.opt_name[R.n_opt] = names[R.n_opt];
    R.opt_path[R.n_opt] = eq + 1;
    R.n_opt++;
    return 0;
}

const char *node_rep_usage(void)
{
    return "  --skill NAME=PATH      one more skill (a parameter blob of the same robot) the goal or a sequence\n"
           "                         may name; repeatable, at most NODE_MAX_SKILLS skills with the --blob's\n"
           "  --skill-name NAME      the name of the --blob's skill (default 'default')\n"
           "  --channel-sequence CH  sequence of skills in (DSM_SEQUENCE)\n"
           "  --channel-task CH      task status in, for a step that moves on at the grasp (DSM_TASK_STATUS)\n"
           "  --channel-gripper CH   gripper command out, at a step's start (DSM_GRIPPER)\n";
}

/* ---- loading -------------------------------------------------------------------------------------- */

static int load_file(const char *path, dsm_model *model, dsm_field *field, int *has_field)
{
    static uint8_t buf[REP_MAX_BLOB];
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "dsm_node: cannot open skill blob '%s': %s\n", path, strerror(errno));
        return -1;
    }
    const size_t len = fread(buf, 1, sizeof buf, f);
    const int too_big = !feof(f);
    fclose(f);
    if (too_big) {
        fprintf(stderr, "dsm_node: skill blob '%s' is larger than %u bytes\n", path, REP_MAX_BLOB);
        return -1;
    }
    const dsm_status st = dsm_model_load(model, buf, len);
    if (st != DSM_OK) {
        fprintf(stderr, "dsm_node: skill blob '%s' rejected: %s (status %d)\n", path, dsm_status_name(st), (int)st);
        return -1;
    }
    *has_field = 0;
    if (len >= 8u && buf[4] >= (uint8_t)DSM_FIELD_BLOB_VERSION) {
        const dsm_status fs = dsm_field_load(field, buf, len);
        if (fs != DSM_OK) {
            fprintf(stderr, "dsm_node: skill blob '%s': field section rejected: %s (status %d)\n", path,
                    dsm_status_name(fs), (int)fs);
            return -1;
        }
        *has_field = 1;
    }
    return 0;
}

#define SAME(field) (memcmp(&a->field, &b->field, sizeof a->field) == 0)

/* NULL if b is a model of a's robot (the kinematics, limits, margin and tick bit for bit), else what differs */
static const char *other_robot(const dsm_model *a, const dsm_model *b)
{
    if (a->n != b->n || a->E != b->E || a->m != b->m) return "joint or end-effector count";
    if (!SAME(parent) || !SAME(eff_joint)) return "joint tree";
    if (!SAME(trans) || !SAME(axis) || !SAME(tip)) return "kinematics (offsets, axes, tips)";
    if (!SAME(lower) || !SAME(upper) || !SAME(limit_margin)) return "joint limits";
    if (!SAME(vmax)) return "velocity limits";
    if (!SAME(tick)) return "tick";
    return NULL;
}

static void make_cfg(const dsm_model *m, const node_rep_overrides *ov, dsm_controller_config *cfg, dsm_status *st)
{
    *st = dsm_controller_config_default(m, cfg);
    if (*st != DSM_OK) return;
    if (ov->gamma0 >= 0.0) cfg->gamma0 = (dsm_real)ov->gamma0;
    if (ov->modulation >= 0) cfg->modulation = ov->modulation;
    cfg->avoid = ov->avoid;
}

int node_rep_load(const dsm_model *model0, const dsm_controller_config *cfg0, const node_rep_overrides *ov, int quiet)
{
    rep_skill *s0 = &R.skills[0];
    memcpy(s0->name, R.name0, sizeof s0->name);
    s0->path = NULL;
    s0->model = *model0;
    s0->cfg = *cfg0;
    s0->has_field = 0;
    R.count = 1;
    R.active = 0;
    R.quiet = quiet;
    for (int32_t i = 0; i < R.n_opt; ++i) {
        rep_skill *s = &R.skills[R.count];
        memcpy(s->name, R.opt_name[i], strlen(R.opt_name[i]) + 1);
        s->path = R.opt_path[i];
        if (load_file(s->path, &s->model, &s->field, &s->has_field) != 0) return -1;
        const char *why = other_robot(model0, &s->model);
        if (why != NULL) {
            fprintf(stderr, "dsm_node: skill '%s' (%s) is for another robot than the --blob's: its %s differ\n",
                    s->name, s->path, why);
            return -1;
        }
        dsm_status st;
        make_cfg(&s->model, ov, &s->cfg, &st);
        if (st == DSM_OK) {
            static dsm_controller probe; /* the configuration is one the controller takes */
            st = dsm_controller_init(&probe, &s->model, &s->cfg);
            if (st == DSM_OK && s->has_field) st = dsm_controller_set_field(&probe, &s->field);
        }
        if (st != DSM_OK) {
            fprintf(stderr, "dsm_node: skill '%s': controller configuration failed: %s\n", s->name,
                    dsm_status_name(st));
            return -1;
        }
        R.count++;
    }
    double chain = 0.0, tip = 0.0;
    for (int32_t i = 0; i < model0->n; ++i) {
        const dsm_real *t = model0->trans[i];
        chain += sqrt((double)(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]));
    }
    for (int32_t e = 0; e < model0->E; ++e) {
        const dsm_real *t = model0->tip[e];
        const double l = sqrt((double)(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]));
        if (l > tip) tip = l;
    }
    R.xbound = 2.0 * (chain + tip);
    if (!quiet && R.count > 1) {
        fprintf(stderr, "dsm_node: %d skills:", (int)R.count);
        for (int32_t i = 0; i < R.count; ++i) {
            fprintf(stderr, " %s (K=%d T=%d)", R.skills[i].name, (int)R.skills[i].model.K, (int)R.skills[i].model.T);
        }
        fputc('\n', stderr);
    }
    return 0;
}

const dsm_model *node_rep_model0(void) { return &R.skills[0].model; }
int32_t node_rep_count(void) { return R.count; }
int32_t node_rep_active(void) { return R.active; }
const char *node_rep_name(int32_t index) { return index >= 0 && index < R.count ? R.skills[index].name : "?"; }

int32_t node_rep_find(const int8_t name[NODE_SKILL_NAME_LEN])
{
    size_t len = 0;
    while (len < NODE_SKILL_NAME_LEN && name[len] != 0) len++;
    for (size_t i = len; i < NODE_SKILL_NAME_LEN; ++i) {
        if (name[i] != 0) return -1; /* not NUL-padded */
    }
    if (len == 0) return R.active;
    if (!name_ok((const char *)name, len)) return -1;
    for (int32_t i = 0; i < R.count; ++i) {
        if (strlen(R.skills[i].name) == len && memcmp(R.skills[i].name, name, len) == 0) return i;
    }
    return -1;
}

/* ---- the switch ----------------------------------------------------------------------------------- */

dsm_status node_rep_activate(int32_t j, dsm_model *work, dsm_controller *ctrl, int handover, dsm_real *gamma0_default)
{
    if (j < 0 || j >= R.count) return DSM_E_ARG;
    const int32_t n = work->n, m = work->m;
    dsm_real th[DSM_MAX_JOINTS], step[DSM_MAX_JOINTS], held[DSM_MAX_JOINTS], jac[DSM_MAX_TASK * DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) {
        th[i] = ctrl->xi_meas[m + i];
        step[i] = ctrl->dtheta[i];
        held[i] = ctrl->last_cmd[i];
    }
    for (int32_t i = 0; i < m * n; ++i) jac[i] = ctrl->jac[i];
    const int moving = handover && ctrl->k > 0; /* the old skill ticked: its last tick is the motion */
    *work = R.skills[j].model;
    dsm_status st = dsm_controller_init(ctrl, work, &R.skills[j].cfg);
    if (st == DSM_OK && R.skills[j].has_field) st = dsm_controller_set_field(ctrl, &R.skills[j].field);
    if (st != DSM_OK) return st;
    R.active = j;
    *gamma0_default = R.skills[j].cfg.gamma0;
    R.limit_pending = 0;
    if (!handover) return DSM_OK;
    R.switches++;
    /* the robot is the same (checked at load): n, m and the joint order agree */
    for (int32_t i = 0; i < n; ++i) {
        ctrl->last_cmd[i] = held[i];
        ctrl->theta_cmd[i] = held[i];
    }
    if (moving) {
        for (int32_t r = 0; r < m; ++r) {
            dsm_real v = 0;
            for (int32_t i = 0; i < n; ++i) v += jac[r * n + i] * step[i];
            ctrl->s2_v[r] = v;
        }
        for (int32_t i = 0; i < n; ++i) {
            ctrl->s2_v[m + i] = step[i];
            ctrl->prev_theta[i] = th[i];
            ctrl->prev_step[i] = step[i];
            R.prev_step[i] = step[i];
        }
        R.limit_pending = 1;
    }
    return DSM_OK;
}

void node_rep_limit(const dsm_model *model, const dsm_real *th, dsm_real *cmd, dsm_real *dth)
{
    if (!R.limit_pending) return;
    R.limit_pending = 0;
    const int32_t n = model->n;
    dsm_real s[DSM_MAX_JOINTS] = {0}, out[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) {
        const dsm_real v = model->vmax[i] * model->tick, lo = R.prev_step[i] - v, hi = R.prev_step[i] + v;
        const dsm_real d = cmd[i] - th[i];
        s[i] = d < lo ? lo : (d > hi ? hi : d);
    }
    if (dsm_safety_step(model, th, s, out) != DSM_OK) return;
    for (int32_t i = 0; i < n; ++i) {
        cmd[i] = out[i];
        dth[i] = out[i] - th[i];
    }
}

/* ---- sequences ------------------------------------------------------------------------------------ */

static int finite_all(const double *v, int32_t count)
{
    for (int32_t i = 0; i < count; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* A decoded sequence to a checked one: 0, or -1 (*why says what is wrong). */
static int sequence_from_msg(const dsm_sequence_t *msg, rep_sequence *out, const char **why)
{
    const dsm_model *md = &R.skills[0].model;
    const int32_t n = md->n, m = md->m;
    if (msg->num_steps < 1 || msg->num_steps > NODE_MAX_STEPS) {
        *why = "num_steps outside 1..16";
        return -1;
    }
    memset(out, 0, sizeof *out);
    out->id = msg->sequence_id;
    out->count = msg->num_steps;
    for (int32_t k = 0; k < msg->num_steps; ++k) {
        rep_step *s = &out->steps[k];
        int8_t name[NODE_SKILL_NAME_LEN];
        memcpy(name, msg->skill[k], sizeof name);
        int all_zero = 1;
        for (int i = 0; i < NODE_SKILL_NAME_LEN; ++i) all_zero = all_zero && name[i] == 0;
        s->skill = all_zero ? -1 : node_rep_find(name);
        if (!all_zero && s->skill < 0) {
            *why = "a step names a skill this node does not hold";
            return -1;
        }
        dsm_goal_t *g = &s->goal;
        g->utime = msg->utime;
        g->goal_id = msg->sequence_id;
        memcpy(g->skill, msg->skill[k], sizeof g->skill);
        if (msg->has_x[k]) {
            if (m == 0 || msg->num_x != m || !finite_all(msg->x[k], m)) {
                *why = "a step's x: wrong count or not finite";
                return -1;
            }
            for (int32_t e = 0; 3 * e + 2 < m; ++e) {
                const double *p = msg->x[k] + 3 * e;
                if (sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) > R.xbound) {
                    *why = "a step's x is farther from the base than this robot reaches twice over";
                    return -1;
                }
            }
            g->has_x = 1;
            g->num_x = (int16_t)m;
            memcpy(g->x, msg->x[k], sizeof(double) * (size_t)m);
        }
        if (msg->has_theta[k]) {
            if (msg->num_joints != n) {
                *why = "a step's theta: wrong count";
                return -1;
            }
            for (int32_t i = 0; i < n; ++i) {
                const double v = msg->theta[k][i];
                if (!isfinite(v) || v < (double)md->lower[i] || v > (double)md->upper[i]) {
                    *why = "a step's theta: not finite or outside the joint limits";
                    return -1;
                }
            }
            g->has_theta = 1;
            g->num_joints = (int16_t)n;
            memcpy(g->theta, msg->theta[k], sizeof(double) * (size_t)n);
        }
        if (msg->has_gamma0[k]) {
            const double v = msg->gamma0[k];
            if (!(isfinite(v) && v >= 0.0 && v <= (double)DSM_GAMMA0_MAX)) {
                *why = "a step's gamma0: not finite or outside 0..DSM_GAMMA0_MAX";
                return -1;
            }
            g->has_gamma0 = 1;
            g->gamma0 = v;
        }
        g->start = k == 0 ? 1 : 0;
        s->until = msg->until[k];
        if (s->until != DSM_SEQUENCE_T_UNTIL_TIMEOUT && s->until != DSM_SEQUENCE_T_UNTIL_AT_GOAL &&
            s->until != DSM_SEQUENCE_T_UNTIL_GRASPED && s->until != DSM_SEQUENCE_T_UNTIL_SETTLED) {
            *why = "a step's condition is none of timeout, at goal, grasped, settled";
            return -1;
        }
        s->timeout = msg->timeout_ticks[k];
        if (s->timeout < 1) {
            *why = "a step has no timeout (timeout_ticks < 1): it could wait for ever";
            return -1;
        }
        s->tolerance = msg->tolerance[k];
        if ((s->until == DSM_SEQUENCE_T_UNTIL_AT_GOAL || s->until == DSM_SEQUENCE_T_UNTIL_SETTLED) &&
            !(isfinite(s->tolerance) && s->tolerance > 0.0)) {
            *why = "an at-goal or settled step's tolerance is not a positive number";
            return -1;
        }
        s->gripper = msg->gripper[k];
        if (s->gripper != DSM_SEQUENCE_T_GRIPPER_KEEP && s->gripper != DSM_SEQUENCE_T_GRIPPER_CLOSE &&
            s->gripper != DSM_SEQUENCE_T_GRIPPER_OPEN) {
            *why = "a step's gripper action is none of keep, close, open";
            return -1;
        }
    }
    return 0;
}

static size_t sequence_wire_size(void)
{
    static dsm_sequence_t zero; /* large: not on the receiver's stack */
    return (size_t)dsm_sequence_t_encoded_size(&zero);
}

static void on_sequence(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    (void)channel;
    (void)user;
    static dsm_sequence_t msg; /* the receiver thread only */
    static rep_sequence seq;
    const char *why = "garbled (not exactly one dsm.sequence_t)";
    int ok = rbuf->data_size <= (uint32_t)INT_MAX && (size_t)rbuf->data_size == sequence_wire_size();
    if (ok) {
        const int used = dsm_sequence_t_decode(rbuf->data, 0, (int)rbuf->data_size, &msg);
        ok = used >= 0 && (size_t)used == (size_t)rbuf->data_size;
        if (ok) {
            ok = sequence_from_msg(&msg, &seq, &why) == 0;
            (void)dsm_sequence_t_decode_cleanup(&msg); /* fixed arrays: frees nothing */
        }
    }
    pthread_mutex_lock(&R.mutex);
    if (ok) {
        R.pending = seq;
        R.seq_pending = 1;
    } else {
        R.rejected_sequences++;
    }
    pthread_mutex_unlock(&R.mutex);
    if (!ok) fprintf(stderr, "dsm_node: sequence refused: %s\n", why);
}

static void on_task(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    (void)channel;
    (void)user;
    static dsm_task_status_t msg;
    if (rbuf->data_size > (uint32_t)INT_MAX) return;
    const int used = dsm_task_status_t_decode(rbuf->data, 0, (int)rbuf->data_size, &msg);
    if (used < 0 || (size_t)used != (size_t)rbuf->data_size) return;
    pthread_mutex_lock(&R.mutex);
    R.task_count++;
    R.task_grasp = msg.grasp != 0;
    pthread_mutex_unlock(&R.mutex);
    (void)dsm_task_status_t_decode_cleanup(&msg);
}

int node_rep_subscribe(lcm_t *lcm, const char *ch_sequence, const char *ch_task)
{
    R.sub_seq = lcm_subscribe(lcm, ch_sequence, on_sequence, NULL);
    R.sub_task = lcm_subscribe(lcm, ch_task, on_task, NULL);
    return R.sub_seq != NULL && R.sub_task != NULL ? 0 : -1;
}

void node_rep_unsubscribe(lcm_t *lcm)
{
    if (R.sub_seq != NULL) lcm_unsubscribe(lcm, R.sub_seq);
    if (R.sub_task != NULL) lcm_unsubscribe(lcm, R.sub_task);
    R.sub_seq = R.sub_task = NULL;
}

static int64_t now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000LL + (int64_t)ts.tv_nsec / 1000;
}

static void gripper(lcm_t *lcm, const char *ch, int32_t step)
{
    const int8_t g = R.seq.steps[step].gripper;
    if (g == DSM_SEQUENCE_T_GRIPPER_KEEP) return;
    dsm_gripper_t msg;
    memset(&msg, 0, sizeof msg);
    msg.utime = now_us();
    msg.command = g == DSM_SEQUENCE_T_GRIPPER_CLOSE ? DSM_GRIPPER_T_CLOSE : DSM_GRIPPER_T_OPEN;
    msg.sequence_id = R.seq.id;
    msg.step = (int16_t)step;
    dsm_gripper_t_publish(lcm, ch, &msg);
}

static void begin_step(lcm_t *lcm, const char *ch_gripper, int32_t k)
{
    R.seq_step = k;
    R.step_tick = 0;
    R.settle_have = 0;
    R.settle_ticks = 0;
    pthread_mutex_lock(&R.mutex);
    R.step_task0 = R.task_count;
    pthread_mutex_unlock(&R.mutex);
    gripper(lcm, ch_gripper, k);
}

int node_seq_take(lcm_t *lcm, const char *ch_gripper, dsm_goal_t *goal)
{
    pthread_mutex_lock(&R.mutex);
    const int pending = R.seq_pending;
    if (pending) R.seq = R.pending;
    R.seq_pending = 0;
    pthread_mutex_unlock(&R.mutex);
    if (!pending) return 0;
    R.seq_state = DSM_CONTROLLER_STATUS_T_SEQ_RUNNING;
    begin_step(lcm, ch_gripper, 0);
    *goal = R.seq.steps[0].goal;
    if (!R.quiet)
        fprintf(stderr, "dsm_node: sequence %d: %d steps, step 1 on skill '%s'\n", (int)R.seq.id, (int)R.seq.count,
                node_rep_name(R.seq.steps[0].skill < 0 ? R.active : R.seq.steps[0].skill));
    return 1;
}

int node_seq_owns(const dsm_goal_t *goal)
{
    return R.seq_state == DSM_CONTROLLER_STATUS_T_SEQ_RUNNING && R.seq_step == 0 &&
           memcmp(goal, &R.seq.steps[0].goal, sizeof *goal) == 0;
}

void node_seq_cancel(void)
{
    if (R.seq_state == DSM_CONTROLLER_STATUS_T_SEQ_RUNNING) R.seq_state = DSM_CONTROLLER_STATUS_T_SEQ_NONE;
}

/* UNTIL_SETTLED after a tick (node_repertoire.h): 1 when the hand has been within tol of the goal and still
 * for NODE_SETTLE_TICKS ticks in a row. */
static int settled(int ok, double err, double tol, const dsm_controller *ctrl)
{
    const dsm_model *md = ctrl->model;
    const int32_t count = md->m > 0 ? md->m : md->d; /* the coordinates of the at-goal error */
    const double step = NODE_SETTLE_SPEED * (double)md->tick;
    int still = ok && R.settle_have;
    for (int32_t i = 0; still && i < count; ++i) {
        still = fabs((double)(ctrl->xi_meas[i] - R.settle_prev[i])) <= step;
    }
    R.settle_have = ok;
    for (int32_t i = 0; ok && i < count; ++i) R.settle_prev[i] = ctrl->xi_meas[i];
    R.settle_ticks = still && err <= tol ? R.settle_ticks + 1 : 0;
    return R.settle_ticks >= NODE_SETTLE_TICKS;
}

int node_seq_after_tick(lcm_t *lcm, const char *ch_gripper, int ok, double err, const dsm_controller *ctrl,
                        dsm_goal_t *next)
{
    if (R.seq_state != DSM_CONTROLLER_STATUS_T_SEQ_RUNNING) return 0;
    const rep_step *s = &R.seq.steps[R.seq_step];
    R.step_tick++;
    int met = 0;
    if (s->until == DSM_SEQUENCE_T_UNTIL_TIMEOUT) {
        met = R.step_tick >= s->timeout;
    } else if (s->until == DSM_SEQUENCE_T_UNTIL_AT_GOAL) {
        met = ok && err <= s->tolerance;
    } else if (s->until == DSM_SEQUENCE_T_UNTIL_SETTLED) {
        met = settled(ok, err, s->tolerance, ctrl);
    } else {
        pthread_mutex_lock(&R.mutex);
        met = R.task_grasp && R.task_count > R.step_task0;
        pthread_mutex_unlock(&R.mutex);
    }
    if (!met) {
        if (R.step_tick >= s->timeout) {
            R.seq_state = DSM_CONTROLLER_STATUS_T_SEQ_FAILED;
            if (!R.quiet)
                fprintf(stderr,
                        "dsm_node: sequence %d: step %d timed out after %d ticks without its condition: FAILED\n",
                        (int)R.seq.id, (int)R.seq_step + 1, (int)R.step_tick);
        }
        return 0;
    }
    if (R.seq_step + 1 >= R.seq.count) {
        R.seq_state = DSM_CONTROLLER_STATUS_T_SEQ_DONE;
        if (!R.quiet) fprintf(stderr, "dsm_node: sequence %d: done\n", (int)R.seq.id);
        return 0;
    }
    begin_step(lcm, ch_gripper, R.seq_step + 1);
    *next = R.seq.steps[R.seq_step].goal;
    if (!R.quiet)
        fprintf(stderr, "dsm_node: sequence %d: step %d on skill '%s'\n", (int)R.seq.id, (int)R.seq_step + 1,
                node_rep_name(R.seq.steps[R.seq_step].skill < 0 ? R.active : R.seq.steps[R.seq_step].skill));
    return 1;
}

void node_rep_status(dsm_controller_status_t *s)
{
    s->num_skills = (int8_t)R.count;
    s->skill_index = (int8_t)R.active;
    s->skill_switches = R.switches;
    pthread_mutex_lock(&R.mutex);
    s->rejected_sequences = R.rejected_sequences;
    pthread_mutex_unlock(&R.mutex);
    s->sequence_id = R.seq_state == DSM_CONTROLLER_STATUS_T_SEQ_NONE && R.seq.count == 0 ? 0 : R.seq.id;
    s->sequence_state = R.seq_state;
    s->sequence_step = (int16_t)R.seq_step;
    s->sequence_steps = (int16_t)R.seq.count;
    s->step_tick = R.step_tick;
}

int32_t node_rep_rejected_sequences(void)
{
    pthread_mutex_lock(&R.mutex);
    const int32_t r = R.rejected_sequences;
    pthread_mutex_unlock(&R.mutex);
    return r;
}
