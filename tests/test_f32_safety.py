"""The orchestrator's safety check of a float node's commands (dsm_node_f32, an f32 blob): the node clamps in
float arithmetic, so a command at a bound lies a few float roundings beyond the double bound — no
violation — while anything farther is still one; a double node keeps the 1e-9 slack.

The oracle: the float node's own bound, float32(lower) + float32(margin) evaluated in float32 (what the C
runtime computes), against the double bound; the in-process LCM provider (memq), no network.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dsmod.loop.process import Children
from dsmod.loop.sim import LoopPlan, _Loop
from dsmod.loop.spec import SimSpec
from dsmod.msg.joint_command_t import joint_command_t


def _unsafe(tmp_path: Path, real: str, commands: list[np.ndarray]) -> int:
    spec = SimSpec.of(lcm_url="memq://")
    plan = LoopPlan(workdir=str(tmp_path), out=str(tmp_path / "r.json"), blob="", real=real, T=10,
                    model_tick=0.01, period_ms=10.0, clock="time", rho_full=1.0, node_argv=("dsm_node_f32",))
    loop = _Loop(spec, plan, Children(tmp_path))
    n = spec.robot.n_joints
    try:
        for k, p in enumerate(commands):
            utime = 1000 + k
            loop.recent_states[utime] = tuple(float(x) for x in p)  # the state it answers: no step at all
            msg = joint_command_t()
            msg.utime, msg.state_utime, msg.num_joints = utime, utime, n
            msg.position = [float(x) for x in p] + [0.0] * (16 - n)
            msg.velocity = [0.0] * 16
            loop._check_command(msg)
        assert loop.checked == len(commands)
        return int(loop.unsafe)
    finally:
        loop.lc.close()


def test_a_float_nodes_clamped_commands_are_not_unsafe(tmp_path: Path) -> None:
    rob = SimSpec.of().robot
    f = np.float32
    lo32 = np.array([f(a) + f(rob.limit_margin) for a in rob.lower], dtype=np.float32).astype(float)
    hi32 = np.array([f(a) - f(rob.limit_margin) for a in rob.upper], dtype=np.float32).astype(float)
    lo, hi = rob.lower + rob.limit_margin, rob.upper - rob.limit_margin
    assert np.max(np.maximum(lo - lo32, hi32 - hi)) > 1e-9  # the case: beyond the double bound (1e-7 measured)
    mid = (lo + hi) / 2
    at_bounds = []
    for j in range(rob.n_joints):
        for b in (lo32[j], hi32[j]):
            p = mid.copy()
            p[j] = b
            at_bounds.append(p)
    assert _unsafe(tmp_path / "f32", "f32", at_bounds) == 0
    assert _unsafe(tmp_path / "f64", "f64", at_bounds) > 0  # a double node has no such excuse
    beyond = []
    for j in range(rob.n_joints):
        for p_j in (lo[j] - 1e-5, hi[j] + 1e-5):
            p = mid.copy()
            p[j] = p_j
            beyond.append(p)
    assert _unsafe(tmp_path / "f32b", "f32", beyond) == len(beyond)
