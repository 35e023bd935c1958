/* dsm_node.c - the desktop "board": the dsmod runtime behind LCM.
 *
 * Loads a parameter blob, subscribes the joint state and the goal, and publishes the joint command and the
 * controller status at a fixed tick with absolute deadlines (clock_nanosleep TIMER_ABSTIME on
 * CLOCK_MONOTONIC). In --lockstep mode it answers every accepted joint state with one command instead (no
 * timer): the pair joint server + node then runs deterministically, as fast as it can.
 *
 * Safety: every message is validated and a rejected one is only counted (status rejected_states /
 * rejected_goals). A joint state: joint count = the model's n, finite values, every position within the
 * joint limits widened by --state-tolerance (0.1 rad) and every speed within 10 vmax (a huge but finite
 * reading such as 1e300 is as wrong as a NaN: accepted, it would drive the command to a joint limit in one
 * tick), utime going forward, and during a movement no joint farther from the last accepted state than
 * vmax·dt + --jump-tolerance (0.2 rad; dsm_state_check): a state that jumps is a glitch or a forgery, not
 * the arm. It is not answered: the node keeps publishing its last command (real time) or waits (lockstep);
 * a jump that persists ends in the state timeout, and after a timeout the next valid state is accepted
 * wherever it is. A goal: the model's counts, finite values, every end-effector target within
 * twice the robot's longest chain of the base (farther is a unit or frame error, not a goal), a joint target
 * within the joint limits; a sane goal the arm cannot reach is applied (the nearest reachable posture,
 * last_status DSM_E_WORKSPACE), as the runtime's contract says. Tested by tests/test_faults.py. An exact repeat of the newest state (same utime, same positions: a
 * lockstep server republishes its state until it gets a command) only proves the source alive; before a
 * movement a state with the same utime but new positions (a scene reset) replaces the newest one. After a
 * timeout the next valid state is accepted whatever its utime (the source may have restarted). Nothing is commanded before a valid joint state AND a goal with start = 1
 * have arrived; the controller is then reset and the first command is computed from the measured state.
 * When joint state goes missing for longer than --timeout-ms the node holds (publishes the last valid
 * command, state HOLDING) and resumes when joint state comes back. Every command is within vmax·tick of the
 * state it answers and within the joint limits shrunk by the margin, except that a joint measured farther
 * than vmax·tick outside them is commanded back towards them by vmax·tick per tick (the step bound of
 * dsm_controller.h); a command that breaks this is never published: the last valid one is published
 * instead (FAULT), or, when that is not within vmax·tick of the state, the state itself (one safety step
 * back towards the limits if it is outside them).
 *
 * Obstacles (docs/numerics.md §8): the node subscribes dsm.obstacles_t (DSM_OBSTACLES, --channel-obstacles)
 * and decodes each datagram itself (node_obstacles.h: the generated C type on the stack, no heap). A list is
 * taken or refused as a whole: garbled bytes (not exactly one obstacles_t), a count outside
 * 0..DSM_MAX_OBSTACLES, an entry dsm_obstacle_check refuses (non-finite, unknown shape, a size <= 0 or > 10 m,
 * ...) or a list dsm_controller_set_obstacles refuses is counted (status rejected_obstacles) and changes
 * nothing. The newest valid list is handed to the controller when it differs from the one in use, before a
 * goal that arrived with it is applied; an empty list (count 0) is a valid list: nothing in the way. Stale
 * list: once a list is in use, a list older than --obstacle-timeout-ms (500 ms; node clock since the newest
 * valid list arrived) makes the node hold its last valid command (state BLIND, entries counted and reported
 * at exit) until a fresh list arrives: a robot does not move blind through a scene it was told about. A node
 * that never received a list runs without avoidance. Lockstep: a list that arrived since the last answered
 * state (the joint server publishes one before each state) is fresh whatever the clock says, so a loaded
 * machine cannot make it stale; a server that stops sending lists is judged by the clock as in real time.
 * --avoid off: the controller's avoidance is off and no list is handed to it or judged stale (today's
 * behaviour exactly); lists are still checked and refusals counted. A goal that set_goal applies with
 * DSM_E_OBSTACLE (a hand goal inside an inflated obstacle) is applied like a DSM_E_WORKSPACE one, never
 * counted as rejected; either warning is the last_status of the first status published after the goal was
 * applied (unless that tick failed). Every status carries num_obstacles (of the list in use; 0 without one
 * or with --avoid off), obstacle_age_ms (-1 without one), rejected_obstacles and the controller's
 * avoid_active and min_clearance of its last tick (+inf while no obstacles are set).
 *
 * Threads (real-time mode): one receives LCM messages into a latest-only inbox under a mutex; the main
 * thread sleeps to each absolute deadline and runs the tick. Lockstep mode runs everything in one thread. */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <float.h>
#include <getopt.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include <lcm/lcm.h>

#include "dsm/dsm.h"
#include "dsm_controller_status_t.h"
#include "dsm_goal_t.h"
#include "dsm_joint_command_t.h"
#include "dsm_joint_state_t.h"
#include "node_control.h"
#include "node_obstacles.h"
#include "node_repertoire.h"

#define NODE_MAX_BLOB (1u << 20)

/* The messages carry joints and task coordinates in fixed arrays: every model this build loads fits them. */
#define NODE_LEN(type, field) (sizeof(((type *)0)->field) / sizeof(((type *)0)->field[0]))
_Static_assert(DSM_MAX_JOINTS <= NODE_LEN(dsm_joint_state_t, position) &&
                   DSM_MAX_JOINTS <= NODE_LEN(dsm_joint_state_t, velocity) &&
                   DSM_MAX_JOINTS <= NODE_LEN(dsm_joint_command_t, position) &&
                   DSM_MAX_JOINTS <= NODE_LEN(dsm_joint_command_t, velocity) &&
                   DSM_MAX_JOINTS <= NODE_LEN(dsm_goal_t, theta),
               "a joint array of the LCM messages is shorter than DSM_MAX_JOINTS");
_Static_assert(DSM_MAX_TASK <= NODE_LEN(dsm_goal_t, x), "the goal's x is shorter than DSM_MAX_TASK");
#define NS_PER_S 1000000000LL
#define NS_PER_MS 1000000LL

/* ---- options --------------------------------------------------------------------------------------- */

typedef struct node_options {
    const char *blob_path;
    const char *lcm_url;
    const char *ch_state, *ch_goal, *ch_command, *ch_status, *ch_obstacles;
    const char *ch_sequence, *ch_task, *ch_gripper; /* the repertoire (node_repertoire.h) */
    double period_ms;   /* 0 = the blob's tick */
    double timeout_ms;
    double gamma0;      /* < 0 = the blob's */
    int modulation;     /* -1 = the blob's; 0 velocity, 1 acceleration */
    long max_ticks;     /* 0 = unlimited: controller steps after start */
    double state_tol;   /* rad: a measured joint farther than this outside its limits is rejected */
    double jump_tol;    /* rad: during a movement, a joint that moved farther than vmax·dt + this since the
                         * last accepted state is rejected */
    int lockstep;
    int quiet;
    int rt_priority;    /* --realtime: SCHED_FIFO priority, 0 = the default scheduler */
    int avoid;          /* --avoid: 1 on (the controller's avoidance stage), 0 off */
    double obstacle_timeout_ms; /* a list in use older than this: BLIND */
} node_options;

static void usage(FILE *f)
{
    fputs("usage: dsm_node --blob PARAMS.bin [options]\n"
          "  --lcm-url URL          LCM provider (default: LCM's default / $LCM_DEFAULT_URL)\n"
          "  --channel-state CH     joint state in      (DSM_JOINT_STATE)\n"
          "  --channel-goal CH      goal in             (DSM_GOAL)\n"
          "  --channel-command CH   joint command out   (DSM_JOINT_COMMAND)\n"
          "  --channel-status CH    controller status   (DSM_CONTROLLER_STATUS)\n"
          "  --channel-obstacles CH obstacle list in    (DSM_OBSTACLES; also --obstacles-channel)\n"
          "  --period-ms P          tick period (default: the blob's tick)\n"
          "  --timeout-ms T         joint state missing longer than T -> HOLDING (default 100)\n"
          "  --gamma0 G             modulation gain (0 = no modulation; default: the blob's)\n"
          "  --modulation M         velocity | acceleration (default: the blob's)\n"
          "  --max-ticks N          exit after N controller ticks (default: run until SIGINT/SIGTERM)\n"
          "  --state-tolerance R    reject joint states more than R rad outside the joint limits (default 0.1)\n"
          "  --jump-tolerance R     during a movement, reject joint states that moved more than vmax*dt + R rad\n"
          "                         since the last accepted one (default 0.2)\n"
          "  --lockstep             one command per received joint state, no timer\n"
          "  --avoid on|off         obstacle avoidance of the controller (default on); off: lists are checked\n"
          "                         and counted, never used\n"
          "  --obstacle-timeout-ms T  once an obstacle list was received, a list older than T ms makes the node\n"
          "                         hold its last valid command (state BLIND) until a fresh list arrives: it does\n"
          "                         not move blind through a scene it was told about (default 500); a node that\n"
          "                         never received a list runs without avoidance; an empty list is a valid list\n"
          "  --realtime[=PRIO]      lock all memory (mlockall) and run under SCHED_FIFO at PRIO (1..99, default\n"
          "                         50); exits with the reason when the system does not permit it\n"
          "  --quiet                no messages on stderr except errors\n",
          f);
    fputs(node_rep_usage(), f);
}

static int parse_double(const char *s, double *out)
{
    char *end = NULL;
    errno = 0;
    double v = strtod(s, &end);
    if (errno != 0 || end == s || *end != '\0' || !isfinite(v)) return -1;
    *out = v;
    return 0;
}

/* --realtime: every page locked (no page fault inside a tick: MCL_FUTURE covers later allocations, the stack
 * the loop uses is touched now), then SCHED_FIFO for this thread and the threads it starts. Either refusal is
 * fatal, with the reason and what grants it: RLIMIT_MEMLOCK (ulimit -l) or CAP_IPC_LOCK for the lock,
 * RLIMIT_RTPRIO (ulimit -r) >= the priority or CAP_SYS_NICE for the scheduler. */
static int enter_realtime(int priority)
{
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        fprintf(stderr,
                "dsm_node: --realtime: memory lock not permitted (mlockall: %s); it needs RLIMIT_MEMLOCK "
                "above the process size (ulimit -l) or CAP_IPC_LOCK\n",
                strerror(errno));
        return -1;
    }
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = priority;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
        const int e = errno;
        (void)munlockall();
        fprintf(stderr,
                "dsm_node: --realtime: SCHED_FIFO at priority %d not permitted (sched_setscheduler: %s); "
                "it needs RLIMIT_RTPRIO >= %d (ulimit -r) or CAP_SYS_NICE\n",
                priority, strerror(e), priority);
        return -1;
    }
    volatile unsigned char stack[64 * 1024];
    for (size_t i = 0; i < sizeof stack; i += 4096) stack[i] = 0;
    return 0;
}

static int parse_options(int argc, char **argv, node_options *o)
{
    enum {
        O_BLOB = 1,
        O_URL,
        O_CST,
        O_CGO,
        O_CCM,
        O_CSS,
        O_PER,
        O_TMO,
        O_GAM,
        O_MOD,
        O_MAX,
        O_LCK,
        O_QUI,
        O_HLP,
        O_TOL,
        O_JMP,
        O_RT,
        O_COB,
        O_AVO,
        O_OTM,
        O_SKL,
        O_SKN,
        O_CSQ,
        O_CTK,
        O_CGR
    };
    static const struct option longopts[] = {{"blob", required_argument, NULL, O_BLOB},
                                             {"lcm-url", required_argument, NULL, O_URL},
                                             {"channel-state", required_argument, NULL, O_CST},
                                             {"channel-goal", required_argument, NULL, O_CGO},
                                             {"channel-command", required_argument, NULL, O_CCM},
                                             {"channel-status", required_argument, NULL, O_CSS},
                                             {"period-ms", required_argument, NULL, O_PER},
                                             {"timeout-ms", required_argument, NULL, O_TMO},
                                             {"gamma0", required_argument, NULL, O_GAM},
                                             {"modulation", required_argument, NULL, O_MOD},
                                             {"max-ticks", required_argument, NULL, O_MAX},
                                             {"lockstep", no_argument, NULL, O_LCK},
                                             {"quiet", no_argument, NULL, O_QUI},
                                             {"help", no_argument, NULL, O_HLP},
                                             {"state-tolerance", required_argument, NULL, O_TOL},
                                             {"jump-tolerance", required_argument, NULL, O_JMP},
                                             {"realtime", optional_argument, NULL, O_RT},
                                             {"channel-obstacles", required_argument, NULL, O_COB},
                                             {"obstacles-channel", required_argument, NULL, O_COB},
                                             {"avoid", required_argument, NULL, O_AVO},
                                             {"obstacle-timeout-ms", required_argument, NULL, O_OTM},
                                             {"skill", required_argument, NULL, O_SKL},
                                             {"skill-name", required_argument, NULL, O_SKN},
                                             {"channel-sequence", required_argument, NULL, O_CSQ},
                                             {"channel-task", required_argument, NULL, O_CTK},
                                             {"channel-gripper", required_argument, NULL, O_CGR},
                                             {NULL, 0, NULL, 0}};
    *o = (node_options){.blob_path = NULL,
                        .lcm_url = NULL,
                        .ch_state = "DSM_JOINT_STATE",
                        .ch_goal = "DSM_GOAL",
                        .ch_command = "DSM_JOINT_COMMAND",
                        .ch_status = "DSM_CONTROLLER_STATUS",
                        .ch_obstacles = "DSM_OBSTACLES",
                        .ch_sequence = "DSM_SEQUENCE",
                        .ch_task = "DSM_TASK_STATUS",
                        .ch_gripper = "DSM_GRIPPER",
                        .period_ms = 0.0,
                        .timeout_ms = 100.0,
                        .gamma0 = -1.0,
                        .modulation = -1,
                        .max_ticks = 0,
                        .state_tol = 0.1,
                        .jump_tol = 0.2,
                        .lockstep = 0,
                        .quiet = 0,
                        .rt_priority = 0,
                        .avoid = 1,
                        .obstacle_timeout_ms = 500.0};
    int c;
    while ((c = getopt_long(argc, argv, "h", longopts, NULL)) != -1) {
        switch (c) {
        case O_BLOB: o->blob_path = optarg; break;
        case O_URL: o->lcm_url = optarg; break;
        case O_CST: o->ch_state = optarg; break;
        case O_CGO: o->ch_goal = optarg; break;
        case O_CCM: o->ch_command = optarg; break;
        case O_CSS: o->ch_status = optarg; break;
        case O_COB: o->ch_obstacles = optarg; break;
        case O_CSQ: o->ch_sequence = optarg; break;
        case O_CTK: o->ch_task = optarg; break;
        case O_CGR: o->ch_gripper = optarg; break;
        case O_SKL:
            if (node_rep_option_skill(optarg) != 0) return -1;
            break;
        case O_SKN:
            if (node_rep_option_name(optarg) != 0) return -1;
            break;
        case O_AVO:
            if (strcmp(optarg, "on") == 0) {
                o->avoid = 1;
            } else if (strcmp(optarg, "off") == 0) {
                o->avoid = 0;
            } else {
                fprintf(stderr, "dsm_node: --avoid must be on or off, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_OTM:
            if (parse_double(optarg, &o->obstacle_timeout_ms) != 0 || o->obstacle_timeout_ms <= 0.0) {
                fprintf(stderr, "dsm_node: --obstacle-timeout-ms must be a positive number, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_PER:
            if (parse_double(optarg, &o->period_ms) != 0 || o->period_ms <= 0.0) {
                fprintf(stderr, "dsm_node: --period-ms must be a positive number, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_TMO:
            if (parse_double(optarg, &o->timeout_ms) != 0 || o->timeout_ms <= 0.0) {
                fprintf(stderr, "dsm_node: --timeout-ms must be a positive number, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_GAM:
            if (parse_double(optarg, &o->gamma0) != 0 || o->gamma0 < 0.0) {
                fprintf(stderr, "dsm_node: --gamma0 must be a number >= 0, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_MOD: { /* a mode's name or code, from the runtime's table (dsm/dsm_modulation.h) */
            const dsm_modulation_mode *mode = NULL;
            char *end = NULL;
            const long code = strtol(optarg, &end, 10);
            int32_t named = -1;
            if (dsm_modulation_code(optarg, &named) == DSM_OK) {
                o->modulation = named;
            } else if (end != optarg && *end == '\0' && code >= 0 && code < DSM_MODULATION_CODES &&
                       dsm_modulation_get((int32_t)code, &mode) == DSM_OK) {
                o->modulation = (int)code;
            } else {
                fprintf(stderr, "dsm_node: --modulation must be ");
                int shown = 0;
                for (int32_t k = 0; k < DSM_MODULATION_CODES; ++k) {
                    if (dsm_modulation_get(k, &mode) == DSM_OK) {
                        fprintf(stderr, "%s%s", shown == 0 ? "" : " or ", mode->name);
                        shown += 1;
                    }
                }
                fprintf(stderr, ", got '%s'\n", optarg);
                return -1;
            }
            break;
        }
        case O_MAX: {
            char *end = NULL;
            errno = 0;
            long v = strtol(optarg, &end, 10);
            if (errno != 0 || end == optarg || *end != '\0' || v < 0) {
                fprintf(stderr, "dsm_node: --max-ticks must be an integer >= 0, got '%s'\n", optarg);
                return -1;
            }
            o->max_ticks = v;
            break;
        }
        case O_TOL:
            if (parse_double(optarg, &o->state_tol) != 0 || o->state_tol < 0.0) {
                fprintf(stderr, "dsm_node: --state-tolerance must be a number >= 0, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_JMP:
            if (parse_double(optarg, &o->jump_tol) != 0 || o->jump_tol < 0.0) {
                fprintf(stderr, "dsm_node: --jump-tolerance must be a number >= 0, got '%s'\n", optarg);
                return -1;
            }
            break;
        case O_RT: {
            char *end = NULL;
            long v = optarg == NULL ? 50 : strtol(optarg, &end, 10);
            if (optarg != NULL && (end == optarg || *end != '\0' || v < 1 || v > 99)) {
                fprintf(stderr, "dsm_node: --realtime priority must be an integer in 1..99, got '%s'\n", optarg);
                return -1;
            }
            o->rt_priority = (int)v;
            break;
        }
        case O_LCK: o->lockstep = 1; break;
        case O_QUI: o->quiet = 1; break;
        case 'h':
        case O_HLP: usage(stdout); exit(0);
        default: usage(stderr); return -1;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "dsm_node: unexpected argument '%s'\n", argv[optind]);
        return -1;
    }
    if (o->blob_path == NULL) {
        fprintf(stderr, "dsm_node: --blob PARAMS.bin is required\n");
        return -1;
    }
    return 0;
}

/* ---- clocks ---------------------------------------------------------------------------------------- */

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * NS_PER_S + (int64_t)ts.tv_nsec;
}

static int64_t wall_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000LL + (int64_t)ts.tv_nsec / 1000;
}

static struct timespec ns_to_timespec(int64_t ns)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / NS_PER_S);
    ts.tv_nsec = (long)(ns % NS_PER_S);
    return ts;
}

/* ---- signals --------------------------------------------------------------------------------------- */

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void install_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = 0; /* no SA_RESTART: clock_nanosleep and poll return EINTR */
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
}

/* ---- the inbox: latest-only joint state, latest goal, counters (shared with the receiver thread) ----- */

typedef struct inbox {
    pthread_mutex_t mutex;
    int32_t n, m;              /* the model's sizes, for validation */
    const dsm_model *model;    /* positions: dsm_state_check (limits widened by state_tol, jumps) */
    double state_tol, jump_tol;
    double min_dt_s;           /* one tick (the longer of the blob's tick and the period): the least time a
                                * state is allowed to have moved for */
    /* plausibility bounds, from the model: a speed at most vbound (10 vmax), a goal position within xbound
     * of the base (twice the longest chain: anything farther is no goal for this robot but a unit or frame
     * error) */
    double vbound[DSM_MAX_JOINTS];
    double glo[DSM_MAX_JOINTS], ghi[DSM_MAX_JOINTS]; /* joint goals: within the limits */
    double xbound;
    /* joint state */
    int have_state;            /* a valid state was ever accepted */
    uint64_t state_seq;        /* incremented per accepted state */
    int64_t state_utime;       /* utime of the newest accepted state */
    int64_t state_rx_ns;       /* monotonic time it (or an exact repeat of it) last arrived */
    int64_t accepted_rx_ns;    /* monotonic time the newest accepted state first arrived */
    double position[DSM_MAX_JOINTS];
    int resync;                /* accept the next state whatever its utime (source restarted) */
    int strict;                /* a movement runs: a same-utime state must be an exact repeat */
    int32_t rejected_states;
    /* the newest state rejected only for jumping (taken as the posture after a timeout) */
    int jump_pending;
    int64_t jump_utime;
    double jump_position[DSM_MAX_JOINTS];
    /* goal */
    int goal_pending;
    int goal_start;            /* a pending goal asked for a (re)start */
    dsm_goal_t goal;
    int32_t rejected_goals;
    /* obstacle list: the newest valid one, pending until a tick takes it */
    int obstacles_pending;
    int64_t obstacles_rx_ns;   /* monotonic time it arrived */
    node_obstacle_list obstacles;
    int32_t rejected_obstacles; /* lists refused here (garbled, count, dsm_obstacle_check) */
} inbox;

static int all_finite(const double *v, int count)
{
    for (int i = 0; i < count; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* 1 if every v[i] is finite and within [lo[i], hi[i]] (joint goals) */
static int all_within(const double *v, const double *lo, const double *hi, int count)
{
    for (int i = 0; i < count; ++i) {
        if (!isfinite(v[i]) || v[i] < lo[i] || v[i] > hi[i]) return 0;
    }
    return 1;
}

/* A received double as dsm_real: a value outside the dsm_real range (a float build) becomes NaN, which every
 * check rejects, instead of an out-of-range conversion. */
static dsm_real to_real(double v)
{
#ifdef DSM_REAL_FLOAT
    if (!(fabs(v) <= (double)FLT_MAX)) return (dsm_real)NAN;
#endif
    return (dsm_real)v;
}

static int speeds_plausible(const double *v, const double *bound, int count)
{
    for (int i = 0; i < count; ++i) {
        if (!isfinite(v[i]) || fabs(v[i]) > bound[i]) return 0;
    }
    return 1;
}

static void on_state(const lcm_recv_buf_t *rbuf, const char *channel, const dsm_joint_state_t *msg, void *user)
{
    (void)rbuf;
    (void)channel;
    inbox *ib = (inbox *)user;
    int64_t now = mono_ns();
    pthread_mutex_lock(&ib->mutex);
    /* the joint count, plausible speeds (a huge but finite reading, 1e300, is as wrong as a NaN) and
     * positions finite and within the limits widened by the state tolerance */
    dsm_real th[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < ib->n && i < DSM_MAX_JOINTS; ++i) th[i] = to_real(msg->position[i]);
    int ok = msg->num_joints == ib->n && speeds_plausible(msg->velocity, ib->vbound, ib->n) &&
             dsm_state_check(ib->model, th, NULL, 0, (dsm_real)ib->state_tol, 0) == DSM_OK;
    if (ok && ib->have_state && !ib->resync && msg->utime <= ib->state_utime) {
        if (msg->utime < ib->state_utime) {
            ok = 0; /* time going back */
        } else if (memcmp(msg->position, ib->position, sizeof(double) * (size_t)ib->n) == 0) {
            /* the same state again (a lockstep server republishes it until it gets a command): proof of
             * life, nothing new to answer */
            ib->state_rx_ns = now;
            pthread_mutex_unlock(&ib->mutex);
            return;
        } else if (ib->strict) {
            ok = 0; /* a different state with the same time, during a movement */
        }
        /* else: before a movement, a state re-published with the same time after a scene reset
         * replaces the previous one */
    }
    /* During a movement, no joint farther from the last accepted state than vmax·dt + the jump tolerance.
     * dt is the time between the two states by their utimes, but never more than the node saw pass between
     * their arrivals (a forged utime does not widen the bound) and never less than one tick (a state may
     * always have moved one tick's worth). Not before a movement (nothing is commanded; a scene reset may
     * move the arm) nor after a timeout (resync: the source may have restarted). A state rejected only for
     * its jump is kept aside: if no acceptable state comes for the timeout, the node takes it as the arm's
     * posture (node_tick), so a real push beyond the tolerance costs a hold, not a dead loop. Its exact
     * repeats are neither counted again nor proof of life. */
    if (ok && ib->have_state && ib->strict && !ib->resync) {
        const double du = 1e-6 * (double)(msg->utime - ib->state_utime);
        const double drx = 1e-9 * (double)(now - ib->accepted_rx_ns);
        double dt = du < drx ? du : drx;
        if (dt < ib->min_dt_s) dt = ib->min_dt_s;
        dsm_real ref[DSM_MAX_JOINTS];
        for (int32_t i = 0; i < ib->n; ++i) ref[i] = (dsm_real)ib->position[i];
        if (dsm_state_check(ib->model, th, ref, (dsm_real)dt, (dsm_real)ib->state_tol, (dsm_real)ib->jump_tol) !=
            DSM_OK) {
            const int repeat = ib->jump_pending && msg->utime == ib->jump_utime &&
                               memcmp(msg->position, ib->jump_position, sizeof(double) * (size_t)ib->n) == 0;
            if (!repeat) {
                ib->rejected_states++;
                if (!ib->jump_pending || msg->utime > ib->jump_utime) {
                    ib->jump_pending = 1;
                    ib->jump_utime = msg->utime;
                    memcpy(ib->jump_position, msg->position, sizeof(double) * (size_t)ib->n);
                }
            }
            pthread_mutex_unlock(&ib->mutex);
            return;
        }
    }
    if (!ok) {
        ib->rejected_states++;
    } else {
        memcpy(ib->position, msg->position, sizeof(double) * (size_t)ib->n);
        ib->state_utime = msg->utime;
        ib->state_rx_ns = now;
        ib->accepted_rx_ns = now;
        ib->state_seq++;
        ib->have_state = 1;
        ib->resync = 0;
        ib->jump_pending = 0;
    }
    pthread_mutex_unlock(&ib->mutex);
}

static void on_goal(const lcm_recv_buf_t *rbuf, const char *channel, const dsm_goal_t *msg, void *user)
{
    (void)rbuf;
    (void)channel;
    inbox *ib = (inbox *)user;
    pthread_mutex_lock(&ib->mutex);
    int ok = 1;
    if (msg->has_x && (ib->m == 0 || msg->num_x != ib->m || !all_finite(msg->x, ib->m))) ok = 0;
    for (int32_t e = 0; ok && msg->has_x && 3 * e + 2 < ib->m; ++e) {
        const double *p = msg->x + 3 * e;
        if (sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) > ib->xbound) ok = 0; /* no goal for this robot */
    }
    if (msg->has_theta && (msg->num_joints != ib->n || !all_within(msg->theta, ib->glo, ib->ghi, ib->n))) ok = 0;
    if (msg->has_gamma0 && !(isfinite(msg->gamma0) && msg->gamma0 >= 0.0 && msg->gamma0 <= (double)DSM_GAMMA0_MAX)) {
        ok = 0;
    }
    if (node_rep_find(msg->skill) < 0) ok = 0; /* a skill this node does not hold */
    if (!ok) {
        ib->rejected_goals++;
    } else {
        ib->goal = *msg;
        ib->goal_pending = 1;
        if (msg->start) ib->goal_start = 1; /* a start is never lost to a later target switch */
    }
    pthread_mutex_unlock(&ib->mutex);
}

/* An obstacle list (DSM_OBSTACLES): decoded from the raw datagram (a garbled one is counted, which the
 * generated subscription would only print), checked as a whole (node_obstacles.h) outside the mutex. */
static void on_obstacles(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    (void)channel;
    inbox *ib = (inbox *)user;
    const int64_t now = mono_ns();
    node_obstacle_list l;
    const dsm_status st = node_obstacles_decode(rbuf->data, (size_t)rbuf->data_size, &l);
    pthread_mutex_lock(&ib->mutex);
    if (st != DSM_OK) {
        ib->rejected_obstacles++;
    } else {
        ib->obstacles = l;
        ib->obstacles_rx_ns = now;
        ib->obstacles_pending = 1;
    }
    pthread_mutex_unlock(&ib->mutex);
}

/* ---- the node --------------------------------------------------------------------------------------- */

typedef struct node {
    node_options opt;
    lcm_t *lcm;
    inbox ib;
    dsm_model model;
    dsm_controller ctrl;
    dsm_real gamma0_default; /* γ0 of a start goal without has_gamma0: --gamma0 or the blob's */
    int64_t period_ns, timeout_ns;
    int8_t state;                       /* dsm_controller_status_t STATE_* */
    int started;                        /* a movement was started (RUNNING, HOLDING or FAULT) */
    uint64_t stepped_seq;               /* state_seq of the state last answered */
    int64_t answered_utime;             /* its utime */
    int32_t goal_id;
    int32_t last_status;
    int32_t timeouts, deadline_misses;
    double max_abs_error;
    double last_cmd[DSM_MAX_JOINTS];    /* last valid command: finite, safe for the state it answered */
    double last_vel[DSM_MAX_JOINTS];    /* rad/s of that command */
    long steps;                         /* controller steps since the first start */
    int64_t last_hold_pub_ns;           /* lockstep: when the hold command was last published */
    int64_t last_step_pub_ns;           /* when the last computed command was published */
    int32_t goal_warning;               /* DSM_E_WORKSPACE / DSM_E_OBSTACLE of a goal applied since the last
                                         * status (reported as its last_status), else DSM_OK */
    /* the obstacle list in use (the controller's, --avoid on) */
    int64_t obstacle_timeout_ns;
    int have_obstacles;                 /* a list is in use */
    node_obstacle_list obstacles;       /* as handed to dsm_controller_set_obstacles */
    int64_t obstacles_rx_ns;            /* when it (or the same list again) last arrived */
    uint64_t obstacle_arrivals;         /* valid lists taken from the inbox */
    uint64_t obstacle_arrivals_answered; /* obstacle_arrivals when the last state was answered */
    int32_t rejected_obstacles;         /* lists dsm_controller_set_obstacles refused */
    int32_t blind_entries;              /* entries into BLIND */
} node;

/* the learnt field of a version-3 blob (the autonomous mode; docs/numerics.md §9), bound to the controller of
 * the --blob's skill */
static dsm_field node_field;
static int node_has_field;

static int load_blob(const char *path, dsm_model *model)
{
    static uint8_t buf[NODE_MAX_BLOB];
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "dsm_node: cannot open blob '%s': %s\n", path, strerror(errno));
        return -1;
    }
    size_t len = fread(buf, 1, sizeof buf, f);
    int too_big = !feof(f);
    fclose(f);
    if (too_big) {
        fprintf(stderr, "dsm_node: blob '%s' is larger than %u bytes\n", path, NODE_MAX_BLOB);
        return -1;
    }
    dsm_status st = dsm_model_load(model, buf, len);
    if (st != DSM_OK) {
        fprintf(stderr, "dsm_node: blob '%s' rejected: %s (status %d)\n", path, dsm_status_name(st), (int)st);
        return -1;
    }
    node_has_field = 0;
    if (len >= 8u && buf[4] >= (uint8_t)DSM_FIELD_BLOB_VERSION) {
        st = dsm_field_load(&node_field, buf, len);
        if (st != DSM_OK) {
            fprintf(stderr, "dsm_node: blob '%s': field section rejected: %s (status %d)\n", path, dsm_status_name(st),
                    (int)st);
            return -1;
        }
        node_has_field = 1;
    }
    return 0;
}

static void publish_status(node *nd)
{
    dsm_controller_status_t s;
    memset(&s, 0, sizeof s);
    pthread_mutex_lock(&nd->ib.mutex);
    s.rejected_states = nd->ib.rejected_states;
    s.rejected_goals = nd->ib.rejected_goals;
    s.last_state_utime = nd->ib.state_utime;
    s.rejected_obstacles = nd->ib.rejected_obstacles;
    pthread_mutex_unlock(&nd->ib.mutex);
    s.rejected_obstacles += nd->rejected_obstacles;
    if (nd->have_obstacles) {
        const int64_t age_ms = (mono_ns() - nd->obstacles_rx_ns) / NS_PER_MS;
        s.num_obstacles = nd->obstacles.count;
        s.obstacle_age_ms = age_ms < 0 ? 0 : (age_ms > INT32_MAX ? INT32_MAX : (int32_t)age_ms);
    } else {
        s.num_obstacles = 0;
        s.obstacle_age_ms = -1;
    }
    s.avoid_active = nd->ctrl.avoid_active;
    s.min_clearance = (double)nd->ctrl.min_clearance;
    s.utime = wall_us();
    s.state = nd->state;
    s.tick = nd->ctrl.k;
    s.goal_id = nd->goal_id;
    s.gamma = (double)nd->ctrl.gamma;
    s.last_status = nd->last_status;
    s.timeouts = nd->timeouts;
    s.deadline_misses = nd->deadline_misses;
    s.max_abs_error = nd->max_abs_error;
    s.phase = (double)nd->ctrl.phase; /* s of the next tick: = tick with the time clock */
    node_rep_status(&s);
    dsm_controller_status_t_publish(nd->lcm, nd->opt.ch_status, &s);
    nd->goal_warning = (int32_t)DSM_OK; /* reported once */
}

static void publish_command(node *nd, int64_t state_utime)
{
    dsm_joint_command_t cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.utime = wall_us();
    cmd.state_utime = state_utime;
    cmd.num_joints = (int16_t)nd->model.n;
    memcpy(cmd.position, nd->last_cmd, sizeof(double) * (size_t)nd->model.n);
    memcpy(cmd.velocity, nd->last_vel, sizeof(double) * (size_t)nd->model.n);
    dsm_joint_command_t_publish(nd->lcm, nd->opt.ch_command, &cmd);
}

/* 1 if cmd answers the measured posture th safely (the step bound of dsm_controller.h, checked here again
 * in double): every joint finite, within vmax·tick of th (up to the round-off of th ± vmax·tick), and no
 * farther outside [lower + margin, upper - margin] than max(0, th's distance outside - vmax·tick) (inside
 * whenever th is; a joint measured outside moves back towards the limits). */
static int command_safe(const dsm_model *m, const dsm_real *th, const dsm_real *cmd)
{
    const double eps = sizeof(dsm_real) == sizeof(float) ? (double)FLT_EPSILON : DBL_EPSILON;
    for (int32_t i = 0; i < m->n; ++i) {
        const double lo = (double)(m->lower[i] + m->limit_margin), hi = (double)(m->upper[i] - m->limit_margin);
        const double v = (double)(m->vmax[i] * m->tick), t = (double)th[i], c = (double)cmd[i];
        const double slack = 2.0 * eps * (fabs(t) + v);
        if (!isfinite(c) || fabs(c - t) > v + slack) return 0;
        const double out_t = t < lo ? lo - t : (t > hi ? t - hi : 0.0);
        const double out_c = c < lo ? lo - c : (c > hi ? c - hi : 0.0);
        const double allowed = out_t > v ? out_t - v + slack : 0.0;
        if (out_c > allowed) return 0;
        if (out_c > 0.0 && (c < lo) != (t < lo)) return 0; /* never across to the other side */
    }
    return 1;
}

static void apply_goal(node *nd, const dsm_goal_t *g)
{
    dsm_real x[DSM_MAX_TASK], th[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < nd->model.m && g->has_x; ++i) x[i] = (dsm_real)g->x[i];
    for (int32_t i = 0; i < nd->model.n && g->has_theta; ++i) th[i] = (dsm_real)g->theta[i];
    dsm_status st =
        dsm_controller_set_goal(&nd->ctrl, (g->has_x && nd->model.m > 0) ? x : NULL, g->has_theta ? th : NULL);
    const int applied = st == DSM_OK || st == DSM_E_WORKSPACE || st == DSM_E_OBSTACLE;
    if (applied) {
        /* γ0 of the goal; a start without one runs at the node's, a target switch keeps the one in use */
        const dsm_status sg = g->has_gamma0 ? dsm_controller_set_gamma0(&nd->ctrl, (dsm_real)g->gamma0)
                              : g->start    ? dsm_controller_set_gamma0(&nd->ctrl, nd->gamma0_default)
                                            : DSM_OK;
        if (sg != DSM_OK) st = sg;
    }
    nd->last_status = (int32_t)st;
    nd->goal_id = g->goal_id;
    nd->goal_warning = (int32_t)((st == DSM_E_WORKSPACE || st == DSM_E_OBSTACLE) ? st : DSM_OK);
    if (!nd->opt.quiet) {
        if (st == DSM_E_OBSTACLE) {
            fprintf(stderr, "dsm_node: goal %d applied: inside an obstacle (the arm ends at its surface)\n",
                    (int)g->goal_id);
        } else if (st != DSM_OK && st != DSM_E_WORKSPACE) {
            fprintf(stderr, "dsm_node: goal %d not applied: %s\n", (int)g->goal_id, dsm_status_name(st));
        }
    }
}

/* 1 if the status of apply_goal means the goal is in use (DSM_E_WORKSPACE, DSM_E_OBSTACLE: applied, with a
 * warning) */
static int goal_applied(int32_t st)
{
    return st == (int32_t)DSM_OK || st == (int32_t)DSM_E_WORKSPACE || st == (int32_t)DSM_E_OBSTACLE;
}

static void update_error(node *nd)
{
    const dsm_model *m = &nd->model;
    double e = 0.0;
    int32_t lo = 0, hi = m->m > 0 ? m->m : m->d; /* x error, or the joint error of a joint-only model */
    for (int32_t i = lo; i < hi; ++i) {
        double v = fabs((double)(nd->ctrl.xi_meas[i] - nd->ctrl.g2[i]));
        if (v > e) e = v;
    }
    nd->max_abs_error = e;
}

/* What a tick takes from the inbox: the newest accepted joint state and a pending goal. */
typedef struct tick_input {
    int have_state, goal_pending, goal_start;
    uint64_t seq;
    int64_t utime, rx_ns;
    double pos[DSM_MAX_JOINTS];
    dsm_goal_t goal;
    int obstacles_pending;
    int64_t obstacles_rx_ns;
    node_obstacle_list obstacles;
} tick_input;

/* Receive: copy the inbox under its mutex and consume the pending goal. */
static void take_inbox(inbox *ib, tick_input *in)
{
    pthread_mutex_lock(&ib->mutex);
    in->have_state = ib->have_state;
    in->seq = ib->state_seq;
    in->utime = ib->state_utime;
    in->rx_ns = ib->state_rx_ns;
    memcpy(in->pos, ib->position, sizeof in->pos);
    in->goal_pending = ib->goal_pending;
    in->goal_start = ib->goal_start;
    in->goal = ib->goal;
    ib->goal_pending = 0;
    ib->goal_start = 0;
    in->obstacles_pending = ib->obstacles_pending;
    if (in->obstacles_pending) {
        in->obstacles_rx_ns = ib->obstacles_rx_ns;
        in->obstacles = ib->obstacles;
    }
    ib->obstacles_pending = 0;
    pthread_mutex_unlock(&ib->mutex);
}

/* A new valid list (--avoid on): handed to the controller when it differs from the one in use (refused:
 * counted, the list in use stays, its age goes on); the same list again only renews the age. */
static void take_obstacles(node *nd, const tick_input *in)
{
    if (!in->obstacles_pending || !nd->opt.avoid) return;
    const node_obstacle_list *l = &in->obstacles;
    if (!nd->have_obstacles || memcmp(l, &nd->obstacles, sizeof *l) != 0) {
        const dsm_status st = dsm_controller_set_obstacles(&nd->ctrl, l->obs, l->count);
        if (st != DSM_OK) {
            nd->rejected_obstacles++;
            if (!nd->opt.quiet)
                fprintf(stderr, "dsm_node: obstacle list refused by the controller: %s\n", dsm_status_name(st));
            return;
        }
        if (!nd->opt.quiet && (!nd->have_obstacles || l->count != nd->obstacles.count))
            fprintf(stderr, "dsm_node: %d obstacles in use\n", (int)l->count);
        nd->obstacles = *l;
        nd->have_obstacles = 1;
    }
    nd->obstacles_rx_ns = in->obstacles_rx_ns;
    nd->obstacle_arrivals++;
}

/* The list in use is stale: older than --obstacle-timeout-ms on the node's clock (the one of the joint-state
 * timeout). Lockstep: a list that arrived since the last answered state is fresh (the server publishes one
 * before each state; the time the node itself was descheduled never counts). */
static int obstacles_stale(const node *nd, int64_t now)
{
    if (!nd->opt.avoid || !nd->have_obstacles) return 0;
    if (nd->opt.lockstep && nd->obstacle_arrivals != nd->obstacle_arrivals_answered) return 0;
    return now - nd->obstacles_rx_ns > nd->obstacle_timeout_ns;
}

/* Entering BLIND: counted, the velocity feed-forward dropped. */
static void enter_blind(node *nd)
{
    if (nd->state == DSM_CONTROLLER_STATUS_T_STATE_BLIND) return;
    nd->state = DSM_CONTROLLER_STATUS_T_STATE_BLIND;
    nd->blind_entries++;
    for (int32_t i = 0; i < nd->model.n; ++i) nd->last_vel[i] = 0.0;
    if (!nd->opt.quiet) fprintf(stderr, "dsm_node: obstacle list stale: BLIND\n");
}

/* BLIND, a new state: answered with the last valid command, without a controller tick (k and the DS states
 * stay); when that command is not within reach of the state, the state's safety step instead. */
static void answer_blind(node *nd, const tick_input *in)
{
    const int32_t n = nd->model.n;
    enter_blind(nd);
    dsm_real th[DSM_MAX_JOINTS], held[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) {
        th[i] = (dsm_real)in->pos[i];
        held[i] = (dsm_real)nd->last_cmd[i];
    }
    if (!command_safe(&nd->model, th, held) && dsm_safety_step(&nd->model, th, NULL, held) == DSM_OK) {
        for (int32_t i = 0; i < n; ++i) nd->last_cmd[i] = (double)held[i];
    }
    for (int32_t i = 0; i < n; ++i) nd->last_vel[i] = 0.0;
    nd->stepped_seq = in->seq;
    nd->answered_utime = in->utime;
}

/* Real time: joint state is fresh when it arrived within the timeout. Lockstep: the server answers
 * commands, so the clock of the timeout starts at the later of the last state and the last command. */
static int state_fresh(const node *nd, const tick_input *in, int64_t now)
{
    int64_t since = in->rx_ns;
    if (nd->opt.lockstep && nd->last_step_pub_ns > since) since = nd->last_step_pub_ns;
    return in->have_state && (now - since) <= nd->timeout_ns;
}

/* A start goal with a usable state: reset the controller, apply the goal and, when it is applied, hold the
 * measured posture (or, outside the limits, one safety step back towards them) until the first tick
 * succeeds. Returns 1 if the movement started. */
static int start_movement(node *nd, const tick_input *in)
{
    const int32_t n = nd->model.n;
    dsm_status rs = dsm_controller_reset(&nd->ctrl);
    if (rs == DSM_OK && nd->have_obstacles && nd->ctrl.n_obstacles != nd->obstacles.count) {
        rs = dsm_controller_set_obstacles(&nd->ctrl, nd->obstacles.obs, nd->obstacles.count); /* kept in use */
    }
    if (rs != DSM_OK) {
        nd->last_status = (int32_t)rs;
        if (!nd->opt.quiet)
            fprintf(stderr, "dsm_node: goal %d: reset failed: %s\n", (int)in->goal.goal_id, dsm_status_name(rs));
        return 0;
    }
    apply_goal(nd, &in->goal);
    if (!goal_applied(nd->last_status)) return 0;
    dsm_real th[DSM_MAX_JOINTS], cl[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) th[i] = (dsm_real)in->pos[i];
    const dsm_status hs = dsm_safety_step(&nd->model, th, NULL, cl);
    if (hs != DSM_OK) {
        nd->last_status = (int32_t)hs;
        if (!nd->opt.quiet)
            fprintf(stderr, "dsm_node: goal %d: no hold command: %s\n", (int)in->goal.goal_id, dsm_status_name(hs));
        return 0;
    }
    for (int32_t i = 0; i < n; ++i) {
        nd->last_cmd[i] = (double)cl[i];
        nd->last_vel[i] = 0.0;
    }
    nd->started = 1;
    pthread_mutex_lock(&nd->ib.mutex);
    nd->ib.strict = 1;
    pthread_mutex_unlock(&nd->ib.mutex);
    nd->state = DSM_CONTROLLER_STATUS_T_STATE_RUNNING;
    nd->stepped_seq = in->seq - 1; /* the measured state is answered by the first tick */
    if (!nd->opt.quiet) fprintf(stderr, "dsm_node: goal %d: start\n", (int)in->goal.goal_id);
    return 1;
}

/* The skill a goal names (node_repertoire.h), made the one in use when it is another: handover = 1 for a
 * switch mid-motion (the controller state handed over), 0 before a start. 0, or -1 (not switched). */
static int use_skill(node *nd, const dsm_goal_t *g, int handover)
{
    const int32_t j = node_rep_find(g->skill);
    if (j < 0 || j == node_rep_active()) return j < 0 ? -1 : 0;
    dsm_status st = node_rep_activate(j, &nd->model, &nd->ctrl, handover, &nd->gamma0_default);
    if (st == DSM_OK && j == 0 && node_has_field) st = dsm_controller_set_field(&nd->ctrl, &node_field);
    if (st == DSM_OK && nd->have_obstacles) {
        st = dsm_controller_set_obstacles(&nd->ctrl, nd->obstacles.obs, nd->obstacles.count);
    }
    if (st != DSM_OK) {
        nd->last_status = (int32_t)st;
        fprintf(stderr, "dsm_node: goal %d: skill '%s' not taken: %s\n", (int)g->goal_id, node_rep_name(j),
                dsm_status_name(st));
        return -1;
    }
    if (!nd->opt.quiet)
        fprintf(stderr, "dsm_node: goal %d: skill '%s'%s\n", (int)g->goal_id, node_rep_name(j),
                handover ? ", switched mid-motion" : "");
    return 0;
}

/* A pending goal: a start (a start needs a fresh state in real time, only a state in lockstep, where the
 * server waits for the first command; otherwise the request is kept until one arrives) or a target switch
 * (tick counter and states go on). Returns 1 if a movement started. */
static int handle_goal(node *nd, const tick_input *in, int fresh)
{
    if (!in->goal_pending) return 0;
    if (in->goal_start) {
        const int startable = nd->opt.lockstep ? in->have_state : fresh;
        if (startable) return use_skill(nd, &in->goal, 0) == 0 && start_movement(nd, in);
        inbox *ib = &nd->ib;
        pthread_mutex_lock(&ib->mutex);
        if (!ib->goal_pending) ib->goal = in->goal;
        ib->goal_pending = 1;
        ib->goal_start = 1;
        pthread_mutex_unlock(&ib->mutex);
    } else if (nd->started) {
        if (use_skill(nd, &in->goal, 1) == 0) apply_goal(nd, &in->goal);
    }
    return 0;
}

/* Before the first start: WAITING, the status once per tick (lockstep: once per new state). */
static int tick_waiting(node *nd, uint64_t seq)
{
    nd->state = DSM_CONTROLLER_STATUS_T_STATE_WAITING;
    if (!nd->opt.lockstep || seq != nd->stepped_seq) {
        nd->stepped_seq = seq;
        publish_status(nd);
    }
    return 0;
}

/* Joint state missing: HOLDING, the last valid command without velocity (lockstep: once per timeout). */
static int tick_holding(node *nd, int64_t now)
{
    inbox *ib = &nd->ib;
    if (nd->state != DSM_CONTROLLER_STATUS_T_STATE_HOLDING) {
        nd->state = DSM_CONTROLLER_STATUS_T_STATE_HOLDING;
        nd->timeouts++;
        pthread_mutex_lock(&ib->mutex);
        ib->resync = 1; /* the source may come back with a restarted clock */
        if (ib->jump_pending && ib->jump_utime > ib->state_utime) {
            /* a jump that stood for the whole timeout is the arm's posture: answered next tick (a
             * lockstep server waits for that answer; it republishes nothing new) */
            memcpy(ib->position, ib->jump_position, sizeof ib->position);
            ib->state_utime = ib->jump_utime;
            ib->state_rx_ns = now;
            ib->accepted_rx_ns = now;
            ib->state_seq++;
        }
        ib->jump_pending = 0;
        pthread_mutex_unlock(&ib->mutex);
        for (int32_t i = 0; i < nd->model.n; ++i) nd->last_vel[i] = 0.0;
        if (!nd->opt.quiet) fprintf(stderr, "dsm_node: joint state missing: HOLDING\n");
    } else if (nd->opt.lockstep && now - nd->last_hold_pub_ns < nd->timeout_ns) {
        return 0; /* lockstep: the hold command is repeated once per timeout */
    }
    nd->last_hold_pub_ns = now;
    publish_command(nd, nd->answered_utime);
    publish_status(nd);
    return 1;
}

/* Real time, no new state this tick: the last command again, without its velocity feed-forward (a servo
 * that replays a (position, velocity) segment would otherwise step back by one tick). */
static int tick_repeat(node *nd)
{
    for (int32_t i = 0; i < nd->model.n; ++i) nd->last_vel[i] = 0.0;
    publish_command(nd, nd->answered_utime);
    publish_status(nd);
    return 1;
}

/* Step: one controller tick on the new state; a command that is not safe for it is never published: the
 * last valid one is held instead (FAULT), or the state's safety step when that is not within reach. */
static void step_controller(node *nd, const tick_input *in)
{
    const int32_t n = nd->model.n;
    if (nd->state == DSM_CONTROLLER_STATUS_T_STATE_HOLDING && !nd->opt.quiet) {
        fprintf(stderr, "dsm_node: joint state back: RUNNING\n");
    }
    if (nd->state == DSM_CONTROLLER_STATUS_T_STATE_BLIND && !nd->opt.quiet) {
        fprintf(stderr, "dsm_node: obstacle list fresh again: RUNNING\n");
    }
    dsm_real th[DSM_MAX_JOINTS], cmd[DSM_MAX_JOINTS], dth[DSM_MAX_JOINTS];
    for (int32_t i = 0; i < n; ++i) th[i] = (dsm_real)in->pos[i];
    dsm_status st = dsm_controller_step(&nd->ctrl, th, cmd, dth);
    if (st == DSM_OK) node_rep_limit(&nd->model, th, cmd, dth); /* the first tick after a skill switch */
    nd->last_status = (int32_t)(st == DSM_OK && nd->goal_warning != (int32_t)DSM_OK ? nd->goal_warning : (int32_t)st);
    nd->stepped_seq = in->seq;
    nd->answered_utime = in->utime;
    nd->steps++;
    if (st == DSM_OK && command_safe(&nd->model, th, cmd)) {
        double tick_s = (double)nd->model.tick;
        for (int32_t i = 0; i < n; ++i) {
            nd->last_cmd[i] = (double)cmd[i];
            nd->last_vel[i] = (double)dth[i] / tick_s;
        }
        nd->state = DSM_CONTROLLER_STATUS_T_STATE_RUNNING;
        update_error(nd);
    } else {
        if (st == DSM_OK) nd->last_status = (int32_t)DSM_E_NONFINITE; /* unsafe output */
        /* the held command answers this state: if the arm moved too far from it, hold where the arm is */
        dsm_real held[DSM_MAX_JOINTS];
        for (int32_t i = 0; i < n; ++i) held[i] = (dsm_real)nd->last_cmd[i];
        if (!command_safe(&nd->model, th, held) && dsm_safety_step(&nd->model, th, NULL, held) == DSM_OK) {
            for (int32_t i = 0; i < n; ++i) nd->last_cmd[i] = (double)held[i];
        }
        for (int32_t i = 0; i < n; ++i) nd->last_vel[i] = 0.0;
        nd->state = DSM_CONTROLLER_STATUS_T_STATE_FAULT;
    }
}

/* One tick: receive, apply a pending goal, then wait, hold, repeat or step and publish. lockstep: called
 * after every lcm_handle (returns 1 if a command was published). */
static int node_tick(node *nd, int64_t now)
{
    tick_input in;
    take_inbox(&nd->ib, &in);
    take_obstacles(nd, &in); /* before a goal that came with it: set_goal checks against the new list */
    if (in.goal_pending && !node_seq_owns(&in.goal)) node_seq_cancel(); /* a goal from outside */
    if (node_seq_take(nd->lcm, nd->opt.ch_gripper, &in.goal)) in.goal_pending = in.goal_start = 1; /* step 1 */
    int fresh = state_fresh(nd, &in, now);
    if (handle_goal(nd, &in, fresh)) fresh = 1;
    if (!nd->started) return tick_waiting(nd, in.seq);
    if (!fresh) return tick_holding(nd, now);
    const int blind = obstacles_stale(nd, now);
    if (in.seq == nd->stepped_seq) {
        if (nd->opt.lockstep) return 0; /* nothing new to answer */
        if (blind) enter_blind(nd);
        return tick_repeat(nd);
    }
    if (blind) {
        answer_blind(nd, &in);
    } else {
        step_controller(nd, &in);
        dsm_goal_t next; /* a sequence moving on: the next step's skill and goal from the next tick on */
        if (node_seq_after_tick(nd->lcm, nd->opt.ch_gripper, nd->state == DSM_CONTROLLER_STATUS_T_STATE_RUNNING,
                                nd->max_abs_error, &nd->ctrl, &next) &&
            use_skill(nd, &next, 1) == 0)
            apply_goal(nd, &next);
    }
    publish_command(nd, in.utime);
    nd->last_step_pub_ns = now;
    nd->obstacle_arrivals_answered = nd->obstacle_arrivals;
    publish_status(nd);
    return 1;
}

static void *receiver(void *arg)
{
    node *nd = (node *)arg;
    while (!g_stop) {
        if (lcm_handle_timeout(nd->lcm, 20) < 0) {
            fprintf(stderr, "dsm_node: lcm_handle failed\n");
            g_stop = 1;
        }
    }
    return NULL;
}

static int done(const node *nd) { return nd->opt.max_ticks > 0 && nd->steps >= nd->opt.max_ticks; }

static void run_realtime(node *nd)
{
    pthread_t th;
    if (pthread_create(&th, NULL, receiver, nd) != 0) {
        fprintf(stderr, "dsm_node: cannot start the receiver thread\n");
        return;
    }
    int64_t deadline = mono_ns() + nd->period_ns;
    while (!g_stop && !done(nd)) {
        struct timespec ts = ns_to_timespec(deadline);
        int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        if (rc == EINTR) continue; /* a signal: g_stop is checked, the same deadline is kept */
        int64_t now = mono_ns();
        if (now - deadline > nd->period_ns) {
            nd->deadline_misses++;
            /* skip the missed deadlines instead of bursting to catch up */
            int64_t behind = (now - deadline) / nd->period_ns;
            deadline += behind * nd->period_ns;
        }
        node_tick(nd, now);
        deadline += nd->period_ns;
    }
    g_stop = 1;
    pthread_join(th, NULL);
}

static void run_lockstep(node *nd)
{
    int wait_ms = (int)(nd->timeout_ns / NS_PER_MS / 4);
    if (wait_ms < 1) wait_ms = 1;
    if (wait_ms > 20) wait_ms = 20;
    while (!g_stop && !done(nd)) {
        int rc = lcm_handle_timeout(nd->lcm, wait_ms);
        if (rc < 0) {
            if (g_stop) break;
            fprintf(stderr, "dsm_node: lcm_handle failed\n");
            break;
        }
        node_tick(nd, mono_ns());
        if (node_control_pending()) break; /* a persistent loop's reset: re-executed in main */
    }
}

int main(int argc, char **argv)
{
    static node nd; /* large: keep it off the stack */
    if (parse_options(argc, argv, &nd.opt) != 0) return 2;
    if (load_blob(nd.opt.blob_path, &nd.model) != 0) return 1;

    dsm_controller_config cfg;
    dsm_status st = dsm_controller_config_default(&nd.model, &cfg);
    if (st != DSM_OK) {
        fprintf(stderr, "dsm_node: controller configuration failed: %s\n", dsm_status_name(st));
        return 1;
    }
    if (nd.opt.gamma0 >= 0.0) cfg.gamma0 = (dsm_real)nd.opt.gamma0;
    if (nd.opt.modulation >= 0) cfg.modulation = nd.opt.modulation;
    cfg.avoid = nd.opt.avoid;
    nd.gamma0_default = cfg.gamma0;
    const node_rep_overrides rep_ov = {nd.opt.gamma0, nd.opt.modulation, nd.opt.avoid};
    if (node_rep_load(&nd.model, &cfg, &rep_ov, nd.opt.quiet) != 0) return 1;
    st = dsm_controller_init(&nd.ctrl, &nd.model, &cfg);
    if (st == DSM_OK && node_has_field) st = dsm_controller_set_field(&nd.ctrl, &node_field);
    if (st != DSM_OK) {
        fprintf(stderr, "dsm_node: controller init failed: %s\n", dsm_status_name(st));
        return 1;
    }

    double period_ms = nd.opt.period_ms > 0.0 ? nd.opt.period_ms : 1000.0 * (double)nd.model.tick;
    nd.period_ns = (int64_t)llround(period_ms * 1e6);
    nd.timeout_ns = (int64_t)llround(nd.opt.timeout_ms * 1e6);
    nd.obstacle_timeout_ns = (int64_t)llround(nd.opt.obstacle_timeout_ms * 1e6);
    if (nd.period_ns <= 0) {
        fprintf(stderr, "dsm_node: tick period must be positive\n");
        return 1;
    }

    pthread_mutex_init(&nd.ib.mutex, NULL);
    nd.ib.n = nd.model.n;
    nd.ib.m = nd.model.m;
    nd.ib.model = node_rep_model0(); /* the robot of every skill: never rewritten by a skill switch */
    nd.ib.state_tol = nd.opt.state_tol;
    nd.ib.jump_tol = nd.opt.jump_tol;
    nd.ib.min_dt_s = 1e-9 * (double)nd.period_ns;
    if ((double)nd.model.tick > nd.ib.min_dt_s) nd.ib.min_dt_s = (double)nd.model.tick;
    {
        double chain = 0.0, tip = 0.0;
        for (int32_t i = 0; i < nd.model.n; ++i) {
            const dsm_real *t = nd.model.trans[i];
            chain += sqrt((double)(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]));
            nd.ib.glo[i] = (double)nd.model.lower[i];
            nd.ib.ghi[i] = (double)nd.model.upper[i];
            nd.ib.vbound[i] = 10.0 * (double)nd.model.vmax[i];
        }
        for (int32_t e = 0; e < nd.model.E; ++e) {
            const dsm_real *t = nd.model.tip[e];
            double l = sqrt((double)(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]));
            if (l > tip) tip = l;
        }
        nd.ib.xbound = 2.0 * (chain + tip);
    }
    nd.state = DSM_CONTROLLER_STATUS_T_STATE_WAITING;
    for (int32_t i = 0; i < nd.model.n; ++i) nd.last_cmd[i] = (double)nd.ctrl.last_cmd[i];

    install_signals();
    nd.lcm = lcm_create(nd.opt.lcm_url);
    if (nd.lcm == NULL) {
        fprintf(stderr, "dsm_node: cannot open LCM '%s'\n", nd.opt.lcm_url ? nd.opt.lcm_url : "(default)");
        return 1;
    }
    dsm_joint_state_t_subscription_t *sub_state =
        dsm_joint_state_t_subscribe(nd.lcm, nd.opt.ch_state, on_state, &nd.ib);
    dsm_goal_t_subscription_t *sub_goal = dsm_goal_t_subscribe(nd.lcm, nd.opt.ch_goal, on_goal, &nd.ib);
    lcm_subscription_t *sub_obstacles = lcm_subscribe(nd.lcm, nd.opt.ch_obstacles, on_obstacles, &nd.ib);
    if (sub_state == NULL || sub_goal == NULL || sub_obstacles == NULL ||
        node_rep_subscribe(nd.lcm, nd.opt.ch_sequence, nd.opt.ch_task) != 0) {
        fprintf(stderr, "dsm_node: cannot subscribe\n");
        lcm_destroy(nd.lcm);
        return 1;
    }
    if (node_control_start(nd.lcm, nd.opt.lockstep, argv[0]) != 0) { /* $DSM_NODE_RESET_CHANNEL */
        lcm_destroy(nd.lcm);
        return 1;
    }
    if (!nd.opt.quiet) {
        fprintf(stderr,
                "dsm_node: model K=%d n=%d m=%d T=%d, gamma0=%g, %s, period %.3f ms, timeout %.1f ms, "
                "avoidance %s (obstacle timeout %.1f ms)\n",
                (int)nd.model.K, (int)nd.model.n, (int)nd.model.m, (int)nd.model.T, (double)cfg.gamma0,
                nd.opt.lockstep ? "lockstep" : "real time", period_ms, nd.opt.timeout_ms, nd.opt.avoid ? "on" : "off",
                nd.opt.obstacle_timeout_ms);
    }

    if (nd.opt.rt_priority > 0) {
        if (enter_realtime(nd.opt.rt_priority) != 0) {
            dsm_joint_state_t_unsubscribe(nd.lcm, sub_state);
            dsm_goal_t_unsubscribe(nd.lcm, sub_goal);
            lcm_unsubscribe(nd.lcm, sub_obstacles);
            node_rep_unsubscribe(nd.lcm);
            lcm_destroy(nd.lcm);
            return 1;
        }
        if (!nd.opt.quiet) fprintf(stderr, "dsm_node: SCHED_FIFO priority %d, memory locked\n", nd.opt.rt_priority);
    }
    if (nd.opt.lockstep) {
        run_lockstep(&nd);
    } else {
        run_realtime(&nd);
    }

    if (!nd.opt.quiet) {
        fprintf(stderr,
                "dsm_node: exit after %ld ticks: rejected states %d, rejected goals %d, timeouts %d, "
                "deadline misses %d, rejected obstacle lists %d, blind %d\n",
                nd.steps, (int)nd.ib.rejected_states, (int)nd.ib.rejected_goals, (int)nd.timeouts,
                (int)nd.deadline_misses, (int)(nd.ib.rejected_obstacles + nd.rejected_obstacles),
                (int)nd.blind_entries);
    }
    dsm_joint_state_t_unsubscribe(nd.lcm, sub_state);
    dsm_goal_t_unsubscribe(nd.lcm, sub_goal);
    lcm_unsubscribe(nd.lcm, sub_obstacles);
    node_rep_unsubscribe(nd.lcm);
    node_control_stop(nd.lcm);
    lcm_destroy(nd.lcm);
    pthread_mutex_destroy(&nd.ib.mutex);
    return node_control_exec() == 0 ? 0 : 1; /* a pending reset re-executes the node: no return */
}
