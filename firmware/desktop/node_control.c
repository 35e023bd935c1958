/* node_control.c - see node_control.h. */
#define _POSIX_C_SOURCE 200809L

#include "node_control.h"

#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>

#include "dsm_node_reset_t.h"
#include "dsm_reset_ack_t.h"

#define ACK_ENV "DSM_NODE_RESET_ACK"
#define CHANNEL_ENV "DSM_NODE_RESET_CHANNEL"

static struct {
    lcm_t *lcm;
    dsm_node_reset_t_subscription_t *sub;
    const char *argv0;
    int pending;
    int64_t run_id;
    int argc;
    char args[NODE_CONTROL_MAX_ARGS][NODE_CONTROL_MAX_ARG + 1];
} g_ctl;

static int64_t wall_utime(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000LL + (int64_t)ts.tv_nsec / 1000;
}

static void publish_ack(lcm_t *lcm, int64_t run_id, int32_t status, const char *error)
{
    dsm_reset_ack_t ack;
    memset(&ack, 0, sizeof ack);
    ack.utime = wall_utime();
    ack.run_id = run_id;
    ack.source = DSM_RESET_ACK_T_SOURCE_NODE;
    ack.status = status;
    ack.error = (char *)(uintptr_t)error; /* the generated type's string is not const; it is only read */
    dsm_reset_ack_t_publish(lcm, NODE_CONTROL_ACK_CHANNEL, &ack);
}

static void on_reset(const lcm_recv_buf_t *rbuf, const char *channel, const dsm_node_reset_t *msg, void *user)
{
    (void)rbuf;
    (void)channel;
    (void)user;
    if (g_ctl.pending) return; /* the first one wins; the node is on its way out */
    const char *flat = (const char *)msg->args; /* the rows one after the other: one flat buffer */
    const size_t cap = sizeof msg->args;
    if (msg->argc < 1 || msg->argc > NODE_CONTROL_MAX_ARGS || msg->args_len < 1 || (size_t)msg->args_len > cap) {
        publish_ack(g_ctl.lcm, msg->run_id, 1, "argc outside 1..64 or args_len outside 1..16384");
        return;
    }
    size_t at = 0;
    for (int i = 0; i < msg->argc; ++i) {
        const char *end = memchr(flat + at, '\0', (size_t)msg->args_len - at);
        const size_t len = end == NULL ? 0 : (size_t)(end - (flat + at));
        if (end == NULL || len > NODE_CONTROL_MAX_ARG) {
            publish_ack(g_ctl.lcm, msg->run_id, 1, "an argument not NUL-ended within args_len, or longer than 4095");
            return;
        }
        memcpy(g_ctl.args[i], flat + at, len + 1);
        at += len + 1;
    }
    if (at != (size_t)msg->args_len) {
        publish_ack(g_ctl.lcm, msg->run_id, 1, "args_len is not the arguments' length");
        return;
    }
    g_ctl.argc = msg->argc;
    g_ctl.run_id = msg->run_id;
    g_ctl.pending = 1;
}

int node_control_start(lcm_t *lcm, int lockstep, const char *argv0)
{
    g_ctl.lcm = lcm;
    g_ctl.argv0 = argv0;
    const char *ack = getenv(ACK_ENV);
    if (ack != NULL) {
        /* started by a reset (execv of /proc/self/exe names the process "exe"): the program's name again */
        const char *base = argv0 != NULL ? strrchr(argv0, '/') : NULL;
        (void)prctl(PR_SET_NAME,
                    (unsigned long)(uintptr_t)(base != NULL ? base + 1 : (argv0 != NULL ? argv0 : "dsm_node")), 0UL,
                    0UL, 0UL);
        char *end = NULL;
        errno = 0;
        const long long id = strtoll(ack, &end, 10);
        if (errno == 0 && end != ack && *end == '\0') publish_ack(lcm, (int64_t)id, 0, "");
        unsetenv(ACK_ENV);
    }
    const char *channel = getenv(CHANNEL_ENV);
    if (channel == NULL || channel[0] == '\0' || !lockstep) return 0;
    g_ctl.sub = dsm_node_reset_t_subscribe(lcm, channel, on_reset, NULL);
    if (g_ctl.sub == NULL) {
        fprintf(stderr, "dsm_node: cannot subscribe the reset channel '%s'\n", channel);
        return -1;
    }
    return 0;
}

int node_control_pending(void) { return g_ctl.pending; }

void node_control_stop(lcm_t *lcm)
{
    if (g_ctl.sub != NULL) dsm_node_reset_t_unsubscribe(lcm, g_ctl.sub);
    g_ctl.sub = NULL;
    g_ctl.lcm = NULL;
}

int node_control_exec(void)
{
    if (!g_ctl.pending) return 0;
    static char *argv[NODE_CONTROL_MAX_ARGS + 2];
    argv[0] = (char *)(uintptr_t)(g_ctl.argv0 != NULL ? g_ctl.argv0 : "dsm_node");
    for (int i = 0; i < g_ctl.argc; ++i) argv[i + 1] = g_ctl.args[i];
    argv[g_ctl.argc + 1] = NULL;
    char id[32];
    snprintf(id, sizeof id, "%" PRId64, g_ctl.run_id);
    if (setenv(ACK_ENV, id, 1) != 0) {
        fprintf(stderr, "dsm_node: reset: setenv failed: %s\n", strerror(errno));
        return -1;
    }
    fflush(NULL);
    execv("/proc/self/exe", argv);
    fprintf(stderr, "dsm_node: reset: cannot re-execute the node: %s\n", strerror(errno));
    return -1;
}
