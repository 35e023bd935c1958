"""Renders the physics backend's grasp: docs/figures/physics_grasp.png.

Runs Fig. 8's scene (the moved handle, the start away from rest, γ0 = 2 and 0) through the loop with
``hoap2_sim --physics mujoco`` (dsmod.loop.sim.run_compare, lockstep, recorded), then draws the model of
dsmod.loop.mjcf with MuJoCo's offscreen renderer at the postures the joint server published: the modulated
run at its first grasp flag and at its end. Needs EGL (Mesa's libEGL from Debian) and PyOpenGL
(``pip install pyopengl``, not a dependency of dsmod): ``MUJOCO_GL=egl python scripts/render_physics_grasp.py``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco
    from dsmod.apps.figures import DEFAULT_GAMMA0, SCENE_START_OFFSET
    from dsmod.core.robot import load_robot
    from dsmod.loop.mjcf import Scene, mjcf_xml
    from dsmod.loop.sim import DEFAULT_BUCKET_YAW, run_compare

    rob = load_robot("hoap2")
    start = rob.clamp(rob.rest + np.asarray(SCENE_START_OFFSET))
    cmp = run_compare(gamma0=DEFAULT_GAMMA0, start_posture=start.tolist(), physics="mujoco", record=True)
    mod, flat = cmp["modulated"], cmp["unmodulated"]
    handle = tuple(float(v) for v in cmp["handle"])
    m = mujoco.MjModel.from_xml_string(mjcf_xml(rob, Scene(handle=handle, yaw=DEFAULT_BUCKET_YAW)))
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(j).id] for j in rob.joint_names]
    states = np.asarray(mod.trace["state_position"], dtype=float)
    k_grasp = max(0, min(len(states) - 1, int(mod.grasp_tick or len(states)) - 1))
    cam = mujoco.MjvCamera()
    cam.lookat[:] = np.asarray(handle) + [-0.03, -0.03, 0.0]
    cam.distance, cam.azimuth, cam.elevation = 0.42, 215.0, -28.0
    r = mujoco.Renderer(m, 480, 640)
    frames = []
    for k in (k_grasp, len(states) - 1):
        d.qpos[qadr] = states[k][: rob.n_joints]
        mujoco.mj_forward(m, d)
        r.update_scene(d, camera=cam)
        frames.append(r.render())
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    titles = [f"first grasp flag (tick {mod.grasp_tick})",
              f"end (tick {mod.ticks}): bucket moved {1000 * mod.bucket_displacement:.2f} mm"]
    for ax, img, title in zip(axes, frames, titles, strict=True):
        ax.imshow(img)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.suptitle(f"hoap2_sim --physics mujoco, Fig. 8's scene, γ0 = {DEFAULT_GAMMA0:g}: grasp "
                 f"{'yes' if mod.success else 'no'}, peak contact force {mod.peak_contact_force:.1f} N — "
                 f"γ0 = 0: grasp {'yes' if flat.success else 'no'}, bucket shoved "
                 f"{1000 * flat.bucket_displacement:.0f} mm", fontsize=10)
    out = REPO / "docs" / "figures" / "physics_grasp.png"
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
