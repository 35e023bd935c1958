"""The LCM channel names of the loop, by role (the names dsm_node and hoap2_sim use; tests/test_lcm_types.py
checks them against those sources)."""

from __future__ import annotations

__all__ = ["CHANNELS", "PROBE_CHANNEL"]

CHANNELS: dict[str, str] = {
    "state": "DSM_JOINT_STATE",
    "command": "DSM_JOINT_COMMAND",
    "goal": "DSM_GOAL",
    "status": "DSM_CONTROLLER_STATUS",
    "task": "DSM_TASK_STATUS",
    "control": "DSM_SIM_CONTROL",
    "perturbation": "DSM_PERTURBATION",
    "obstacles": "DSM_OBSTACLES",
    "teach": "DSM_TEACH",
    "marker": "DSM_DEMO_MARKER",
    "gate": "DSM_NODE_COMMAND",  # lockstep: node → orchestrator → joint server
    "sequence": "DSM_SEQUENCE",  # a chain of skills the node runs (sequence_t)
    "gripper": "DSM_GRIPPER",  # the hand: close / open (gripper_t)
    # persistent loops (dsmod.loop.workers): resets between runs and their acknowledgements
    "sim_reset": "DSM_SIM_RESET",  # hoap2_sim (lcm_server.hpp kSimResetChannel)
    "node_reset": "DSM_NODE_RESET",  # dsm_node with $DSM_NODE_RESET_CHANNEL (node_control.h)
    "reset_ack": "DSM_LOOP_ACK",  # both answer here (kResetAckChannel, NODE_CONTROL_ACK_CHANNEL)
}

PROBE_CHANNEL = "DSM_RECORD_PROBE"  # dsmod demos with lcm-logger: shows that the logger has written what came before
