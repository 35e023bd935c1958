/* node_control.h - dsm_node's reset between the runs of a persistent loop (dsmod.loop.workers).
 *
 * A lockstep node started with $DSM_NODE_RESET_CHANNEL set (the channel name) subscribes dsm.node_reset_t
 * there. A reset names the node's arguments for the next run (a blob, a modulation, avoidance on or off, ...):
 * the node leaves its loop, closes LCM and re-executes itself in place (execv of /proc/self/exe: the same
 * process, its parent, group and network namespace), so the node of the next run is exactly a node started
 * with those arguments, whatever it ran before. The new image acknowledges with a dsm.reset_ack_t
 * (SOURCE_NODE, the reset's run id) on DSM_LOOP_ACK once it has subscribed its channels. A reset with a bad
 * argument list (argc outside 1..NODE_CONTROL_MAX_ARGS, an argument too long) is refused at once with
 * status 1 and changes nothing. Without $DSM_NODE_RESET_CHANNEL nothing here subscribes or publishes. */
#ifndef DSM_NODE_CONTROL_H
#define DSM_NODE_CONTROL_H

#include <lcm/lcm.h>

#define NODE_CONTROL_MAX_ARGS 64
#define NODE_CONTROL_MAX_ARG 4095
#define NODE_CONTROL_ACK_CHANNEL "DSM_LOOP_ACK"

/* After the node has subscribed its own channels: subscribes the reset channel (lockstep only) and, when
 * this image was started by a reset, publishes its acknowledgement. argv0 is the node's program name.
 * Returns 0, or -1 when the subscription failed (the reason printed). */
int node_control_start(lcm_t *lcm, int lockstep, const char *argv0);

/* 1 once a valid reset has arrived: the node's loop ends, it cleans up and calls node_control_exec. */
int node_control_pending(void);

/* Unsubscribes the reset channel (before lcm_destroy). */
void node_control_stop(lcm_t *lcm);

/* After lcm_destroy: re-executes the node with the pending reset's arguments. Returns only on failure
 * (-1, the reason printed), or 0 at once when no reset is pending. */
int node_control_exec(void);

#endif /* DSM_NODE_CONTROL_H */
