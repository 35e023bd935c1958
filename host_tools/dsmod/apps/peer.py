"""The peer of the bucket experiment: a DMP of the ``movement_primitives`` package, played through the scene.

Set-up (documented in docs/experiment.md):

* **Space**: joint space, the arm's n = 5 joints (the demonstrations' recorded joint angles).
* **Training**: :class:`movement_primitives.dmp.DMP` with the package's defaults (α_y = 25, β_y = 6.25,
  ``n_weights_per_dim`` = :data:`N_WEIGHTS` radial basis functions per joint, spread over the canonical phase
  by the package); each demonstration is resampled to the model's T ticks and imitated on its own, and the
  DMP keeps the mean of the forcing-term weights (the usual way to pool demonstrations into one DMP).
  Execution time: the model's T ticks.
* **Goal**: the joint posture the controller's own IK gives for the handle (:func:`dsmod.core.controller.ik`
  from the mean demonstrated final posture, as the dsmod node does), start: the measured start posture.
* **Playback**: the DMP's open-loop joint trajectory is streamed as joint commands (position, velocity of
  the way there) to ``hoap2_sim`` in lockstep — one command answers each joint state, as the recorder's
  teacher does — then the last posture is held for :data:`SETTLE_TICKS` ticks. The joint server judges
  contact and grasp exactly as for the dsmod runs.
* **Plant**: the kinematic joint server, or with ``physics="mujoco"`` its MuJoCo backend (the model of
  :mod:`dsmod.loop.mjcf` with the run's extra objects as bodies; the grasp judged physically, the bucket
  moved < 5 mm and tilted < 5°, as for the dsmod runs on that plant). The commands are the same open-loop
  samples: the physical servos follow them with their own lag (gravity feed-forward, integral action).

``movement_primitives`` is a test/bench-only dependency (the ``dev`` extra), imported only here, lazily.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["N_WEIGHTS", "SETTLE_TICKS", "DmpPeer", "fit_dmp", "run_joint_trajectory"]

N_WEIGHTS = 10  # the package's default number of basis functions per dimension
SETTLE_TICKS = 100  # the last posture held this long after the trajectory (the hand comes to rest)


class DmpPeer:
    """A joint-space DMP pooled over demonstrations (see the module text)."""

    def __init__(self, weights: NDArray[np.float64], n_joints: int, n_steps: int, tick: float) -> None:
        self.weights = weights
        self.n_joints = n_joints
        self.n_steps = n_steps
        self.tick = tick

    def trajectory(self, start: ArrayLike, goal: ArrayLike) -> NDArray[np.float64]:
        """(n_steps, n) joint positions from ``start`` to ``goal`` (open loop)."""
        from movement_primitives.dmp import DMP

        dmp = DMP(n_dims=self.n_joints, execution_time=(self.n_steps - 1) * self.tick, dt=self.tick,
                  n_weights_per_dim=N_WEIGHTS)
        dmp.set_weights(self.weights)
        dmp.configure(start_y=np.asarray(start, dtype=float), goal_y=np.asarray(goal, dtype=float))
        _t, y = dmp.open_loop(step_function="rk4")
        return np.asarray(y, dtype=float)[: self.n_steps]


def fit_dmp(demos: Sequence[Any], n_steps: int, tick: float) -> DmpPeer:
    """Imitate each demonstration (resampled to ``n_steps`` samples) and pool the weights (their mean)."""
    from movement_primitives.dmp import DMP

    n = int(np.asarray(demos[0].theta).shape[1])
    t = np.arange(n_steps) * tick
    ws = []
    for d in demos:
        th = np.asarray(d.theta, dtype=float)
        u = np.linspace(0.0, 1.0, th.shape[0])
        v = np.linspace(0.0, 1.0, n_steps)
        y = np.stack([np.interp(v, u, th[:, j]) for j in range(n)], axis=1)
        dmp = DMP(n_dims=n, execution_time=float(t[-1]), dt=tick, n_weights_per_dim=N_WEIGHTS)
        dmp.imitate(t, y)
        ws.append(dmp.get_weights())
    return DmpPeer(np.mean(ws, axis=0), n, n_steps, tick)


# ---- playback through the scene ---------------------------------------------------------------------------
def _inside(spec: dict[str, Any]) -> dict[str, Any]:
    """Stream the trajectory to hoap2_sim in lockstep (inside the namespace); the task status at the end."""
    from .. import msg as dsm
    from ..loop.process import Children, signals_raise
    from ..loop.sim import RESET_POSTURE_TOL_PHYSICS

    theta = np.asarray(spec["theta"], dtype=float)
    tick = float(spec["tick"])
    n = theta.shape[1]
    handle = [float(v) for v in spec["handle"]]
    posture = [float(v) for v in spec["posture"]]
    link = _SceneLink(handle, posture)
    latest = link.latest
    reset_tol = 1e-9 if spec.get("physics", "kinematic") == "kinematic" else RESET_POSTURE_TOL_PHYSICS

    with signals_raise(), Children(Path(spec["workdir"])) as children:
        children.start("hoap2_sim", spec["sim_argv"])
        link.wait(lambda: latest["n_states"] > 0, "the first joint state", children)
        n0 = latest["n_states"]

        def reset_done() -> bool:
            s, tk = latest["state"], latest["task"]
            return bool(latest["n_states"] > n0 and s is not None and tk is not None
                        and s.mode == dsm.joint_state_t.MODE_SERVO
                        and max(abs(a - b) for a, b in zip(s.position, posture, strict=False)) < reset_tol
                        and max(abs(a - b) for a, b in zip(tk.handle_position, handle, strict=True)) < 1e-12)

        link.control(dsm.sim_control_t.CMD_MODE, mode=dsm.joint_state_t.MODE_SERVO)
        link.control(dsm.sim_control_t.CMD_RESET)
        link.wait(reset_done, "the scene reset", children)
        samples = np.vstack([theta, np.repeat(theta[-1:], int(spec["settle"]), axis=0)])
        vel = np.vstack([np.zeros((1, n)), np.diff(samples, axis=0)]) / tick
        vel[theta.shape[0]:] = 0.0
        grasp_tick = link.stream(samples, vel, children)
        t_drain = time.monotonic() + 0.05
        while time.monotonic() < t_drain:
            link.lc.handle_timeout(5)
        tk = latest["task"]
        link.control(dsm.sim_control_t.CMD_QUIT)
    return {
        "success": bool(tk.grasp), "grasp_tick": grasp_tick, "ticks": int(samples.shape[0]),
        "final_error": float(tk.handle_distance), "contact_ticks": int(tk.contact_ticks),
        "max_penetration": float(tk.max_penetration), "at_handle": bool(tk.at_handle),
        "from_above": bool(tk.from_above), "orientation_ok": bool(tk.orientation_ok),
        "bucket_displacement": float(tk.bucket_displacement), "bucket_tilt": float(tk.bucket_tilt),
        "peak_contact_force": float(tk.peak_contact_force),
    }


class _SceneLink:
    """The LCM side of a playback (inside the namespace): the newest joint state and task status of the joint
    server, waits on them, its scene controls and the lockstep stream of joint commands."""

    def __init__(self, handle: list[float], posture: list[float]) -> None:
        from .. import msg as dsm
        from ..loop import lcmbus
        from ..loop.channels import CHANNELS

        self.ch = CHANNELS
        self.handle, self.posture = handle, posture
        self.lc = lcmbus.LCM("")
        self.latest: dict[str, Any] = {"state": None, "n_states": 0, "n_fresh": 0, "task": None}
        latest = self.latest

        def on_state(channel: str, data: bytes) -> None:
            s = dsm.joint_state_t.decode(data)
            prev = latest["state"]
            latest["state"] = s
            latest["n_states"] += 1
            if prev is None or s.utime != prev.utime:  # the start guard repeats a state with the same utime
                latest["n_fresh"] += 1

        def on_task(channel: str, data: bytes) -> None:
            latest["task"] = dsm.task_status_t.decode(data)

        self.lc.subscribe(self.ch["state"], on_state)
        self.lc.subscribe(self.ch["task"], on_task)

    def drain(self) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass

    def wait(self, cond: Any, what: str, children: Any) -> None:
        from ..loop.process import SimError
        from ..loop.sim import BOOT_TIMEOUT_S

        t_end = time.monotonic() + BOOT_TIMEOUT_S
        while not cond():
            if time.monotonic() > t_end:
                raise SimError(f"timed out waiting for {what} (hoap2_sim: {children.tail('hoap2_sim')})")
            children.check(["hoap2_sim"])
            self.lc.handle_timeout(20)

    def control(self, command: int, **kw: Any) -> None:
        from ..loop.sim import sim_control

        self.drain()
        m = sim_control(command, handle=self.handle, posture=self.posture, mode=kw.get("mode", 0))
        self.lc.publish(self.ch["control"], m.encode())

    def stream(self, samples: NDArray[np.float64], vel: NDArray[np.float64], children: Any) -> int | None:
        """Each sample as a joint command answering the newest joint state, then a wait for the next state; the
        index of the first sample after which the joint server reports a grasp (None: none)."""
        from .. import msg as dsm

        latest, n = self.latest, samples.shape[1]
        grasp_tick = None
        for j in range(samples.shape[0]):
            cmd = dsm.joint_command_t()
            cmd.utime = int(time.time() * 1e6)
            cmd.state_utime = int(latest["state"].utime)  # lockstep: answer the newest state
            cmd.num_joints = n
            cmd.position = list(samples[j]) + [0.0] * (16 - n)
            cmd.velocity = list(vel[j]) + [0.0] * (16 - n)
            self.drain()
            n_before = latest["n_fresh"]
            self.lc.publish(self.ch["command"], cmd.encode())
            self.wait(lambda n_before=n_before: latest["n_fresh"] > n_before, f"the joint state of sample {j}",
                      children)
            tk = latest["task"]
            if grasp_tick is None and tk is not None and tk.grasp:
                grasp_tick = j
        return grasp_tick


def run_joint_trajectory(theta: NDArray[np.float64], tick: float, handle: Sequence[float],
                         start_posture: Sequence[float], settle: int = SETTLE_TICKS,
                         timeout_s: float = 300.0, obstacles: Sequence[Any] = (), what: str = "DMP",
                         physics: str = "kinematic") -> dict[str, Any]:
    """Play ``theta`` (N, n) through hoap2_sim (lockstep, a private network namespace of its own); the joint
    server's verdict at the end: success (grasp flag), final_error, contact_ticks, max_penetration, at_handle,
    from_above, orientation_ok, grasp_tick, ticks, bucket_displacement, bucket_tilt, peak_contact_force (0
    on the kinematic plant). ``obstacles``: extra objects in the scene (:class:`dsmod.core.obstacles.Obstacle`,
    ``hoap2_sim --obstacle``), judged as contacts like the bucket. ``physics``: ``"kinematic"`` (default) or
    ``"mujoco"``, the joint server's plant (the MJCF written into the run's folder, with the extra objects as
    bodies). ``what`` names the trajectory in errors."""
    from ..core.robot import load_robot
    from ..loop import netns
    from ..loop.process import PARENT_ENV, SimError, find_binary, pythonpath
    from ..loop.sim import hoap2_sim_options

    if physics not in ("kinematic", "mujoco"):
        raise ValueError(f"physics must be kinematic or mujoco, got {physics!r}")
    robot = load_robot("hoap2")
    with tempfile.TemporaryDirectory(prefix="dsmod-peer-") as tmp:
        work = Path(tmp)
        plant: list[str] = []
        if physics == "mujoco":
            from ..loop.mjcf import write_mjcf

            plant = ["--physics", "mujoco", "--mjcf", str(write_mjcf(work / "hoap2.xml", robot, obstacles=obstacles))]
        spec = {
            "workdir": str(work), "theta": np.asarray(theta, dtype=float).tolist(), "tick": float(tick),
            "handle": [float(v) for v in handle], "posture": [float(v) for v in start_posture],
            "settle": int(settle), "out": str(work / "result.json"), "physics": physics,
            "sim_argv": [str(find_binary("hoap2_sim")), *hoap2_sim_options(robot, 1000.0 * tick, True, None),
                         *[a for ob in obstacles for a in ("--obstacle", ob.spec())], *plant],
        }
        spec_path = work / "spec.json"
        spec_path.write_text(json.dumps(spec))
        env = dict(os.environ)
        env["PYTHONPATH"] = pythonpath(env)
        env[PARENT_ENV] = str(os.getpid())
        argv = [sys.executable, "-m", "dsmod.apps.peer", "--inside", str(spec_path)]
        try:
            r = netns.run(argv, env=env, timeout=timeout_s, capture_output=True)
        except subprocess.TimeoutExpired:
            raise SimError(f"the {what} playback did not finish within {timeout_s:g} s") from None
        out = work / "result.json"
        if r.returncode != 0 or not out.exists():
            msg = (r.stderr or "").strip().splitlines()
            raise SimError(f"the {what} playback failed (exit {r.returncode}): {msg[-1] if msg else 'no message'}")
        return dict(json.loads(out.read_text()))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.apps.peer --inside SPEC.json`` (inside the namespace)."""
    from ..loop.process import inside_main

    return inside_main(argv, "dsmod.apps.peer", "dsmod experiment (DMP peer)", _inside)

if __name__ == "__main__":
    sys.exit(main())
