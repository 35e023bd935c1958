"""``dsmod view LOG --mcap OUT.mcap``: a recording as MCAP with Foxglove schemas (foxglove-sdk), for Foxglove's
3-D and plot panels.

Topics, one message per frame (log time = the frame's time, ns):

* ``/dsmod/robot`` — ``foxglove.SceneUpdate``: entity ``robot``, the links as cylinders between the joint
  origins (radius :data:`~dsmod.apps.view.geometry.LINK_RADIUS`), the joints and the hand as spheres (the hand
  magenta), the base solids; frame ``chest``.
* ``/dsmod/status`` — JSON: frame, t, the joint angles, the hand position(s) by FK, and where the recording has
  them the controller's tick, γ, phase, following error, min clearance and state, the joint server's contact
  and grasp flags.
* ``/dsmod/scene`` — ``foxglove.SceneUpdate`` when the scene or the obstacle list changes: entity ``scene``
  (bucket, handle bar, table, or the tray) and entity ``obstacles`` (every obstacle of ``DSM_OBSTACLES``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ...core.robot import Robot
from .geometry import (
    JOINT_RADIUS,
    LINK_RADIUS,
    Solid,
    bucket_solids,
    link_points,
    links,
    obstacle_solids,
    robot_base_solids,
    tray_solids,
)
from .record import Recording

__all__ = ["TOPICS", "export_mcap"]

TOPICS = ("/dsmod/robot", "/dsmod/status", "/dsmod/scene")
FRAME_ID = "chest"


def _fg() -> Any:
    try:
        import foxglove.messages as fgm
    except ImportError:
        raise OSError("MCAP export needs foxglove-sdk: pip install -e .[mcap]") from None
    return fgm


def _pose(fgm: Any, p: Any, q: Any = (1.0, 0.0, 0.0, 0.0)) -> Any:
    return fgm.Pose(position=fgm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    orientation=fgm.Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))


def _color(fgm: Any, rgb: tuple[int, int, int], a: float = 1.0) -> Any:
    return fgm.Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=float(a))


def _solids(fgm: Any, sols: list[Solid]) -> dict[str, list[Any]]:
    from .server import _quat_yaw, _quat_z_to

    out: dict[str, list[Any]] = {"cubes": [], "spheres": [], "cylinders": []}
    for s in sols:
        c = _color(fgm, s.color, s.opacity)
        if s.kind == "box":
            out["cubes"].append(fgm.CubePrimitive(pose=_pose(fgm, s.p, _quat_yaw(s.yaw)), color=c, size=fgm.Vector3(
                x=2 * s.size[0], y=2 * s.size[1], z=2 * s.size[2])))
        elif s.kind == "sphere":
            d = 2 * s.size[0]
            out["spheres"].append(fgm.SpherePrimitive(pose=_pose(fgm, s.p), color=c, size=fgm.Vector3(x=d, y=d, z=d)))
        elif s.kind == "cylinder":
            r, h = s.size[0], s.size[1]
            out["cylinders"].append(fgm.CylinderPrimitive(
                pose=_pose(fgm, (s.p[0], s.p[1], s.p[2] + 0.5 * h)), size=fgm.Vector3(x=2 * r, y=2 * r, z=h),
                bottom_scale=1.0, top_scale=1.0, color=c))
        else:  # capsule: a cylinder and a ball at each end
            a, b = np.asarray(s.p), np.asarray(s.q)
            r = s.size[0]
            q = _quat_z_to((b - a)[None, :])[0]
            out["cylinders"].append(fgm.CylinderPrimitive(
                pose=_pose(fgm, 0.5 * (a + b), q), size=fgm.Vector3(x=2 * r, y=2 * r, z=float(np.linalg.norm(b - a))),
                bottom_scale=1.0, top_scale=1.0, color=c))
            for e in (a, b):
                out["spheres"].append(fgm.SpherePrimitive(pose=_pose(fgm, e), color=c,
                                                          size=fgm.Vector3(x=2 * r, y=2 * r, z=2 * r)))
    return out


def export_mcap(rec: Recording, robot: Robot, path: str | os.PathLike[str], scene: str | None) -> int:
    """Write ``rec`` to the MCAP file ``path`` (replaced); returns the number of frames written."""
    fgm = _fg()
    import foxglove

    from .server import HAND_COLOR, HAND_MARKER_RADIUS, JOINT_COLOR, LINK_COLOR, _quat_z_to

    lks = links(robot)
    base = _solids(fgm, robot_base_solids(robot))
    out = Path(path)
    last_scene: Any = "unset"
    with foxglove.open_mcap(str(out), allow_overwrite=True):
        for f in range(len(rec)):
            ns = int(round(1e9 * rec.t[f]))
            stamp = fgm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
            theta = rec.theta[f]
            A, B, origins = link_points(robot, theta, lks)
            qs = _quat_z_to(B - A)
            cyl = [fgm.CylinderPrimitive(pose=_pose(fgm, 0.5 * (a + b), q), bottom_scale=1.0, top_scale=1.0,
                                         size=fgm.Vector3(x=2 * LINK_RADIUS, y=2 * LINK_RADIUS,
                                                          z=float(np.linalg.norm(b - a))),
                                         color=_color(fgm, LINK_COLOR)) for a, b, q in zip(A, B, qs, strict=True)]
            d = 2 * JOINT_RADIUS
            sph = [fgm.SpherePrimitive(pose=_pose(fgm, o), size=fgm.Vector3(x=d, y=d, z=d),
                                       color=_color(fgm, JOINT_COLOR)) for o in origins]
            hands = robot.fk(theta).reshape(-1, 3) if robot.n_effectors else np.zeros((0, 3))
            h = 2 * HAND_MARKER_RADIUS
            sph += [fgm.SpherePrimitive(pose=_pose(fgm, x), size=fgm.Vector3(x=h, y=h, z=h),
                                        color=_color(fgm, HAND_COLOR)) for x in hands]
            foxglove.log(TOPICS[0], fgm.SceneUpdate(entities=[fgm.SceneEntity(
                timestamp=stamp, frame_id=FRAME_ID, id="robot", cylinders=cyl, spheres=sph + base["spheres"],
                cubes=base["cubes"])]), log_time=ns)
            status: dict[str, Any] = {"frame": f, "t": rec.t[f], "theta": [float(v) for v in theta],
                                      "hands": hands.tolist()}
            st, task = rec.status(f), rec.task(f)
            if st is not None:
                status.update({k: (v if math.isfinite(v) else None) for k, v in st.items()})
            if task is not None:
                status.update({"contact": task["in_contact"], "grasp": task["grasp"],
                               "handle_distance": task["handle_distance"]})
            foxglove.log(TOPICS[1], status, log_time=ns)
            sr = rec.scene(f)
            key = (None if sr is None else (sr.handle, sr.yaw), rec.obstacles_of[f])
            if key != last_scene:
                ents = []
                if sr is not None and scene in ("bucket", "tray"):
                    sols = (tray_solids(sr.handle, sr.yaw) if scene == "tray" else
                            bucket_solids(sr.handle, sr.yaw))
                    ents.append(fgm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="scene", **_solids(fgm, sols)))
                ents.append(fgm.SceneEntity(timestamp=stamp, frame_id=FRAME_ID, id="obstacles",
                                            **_solids(fgm, obstacle_solids(rec.obstacles(f)))))
                foxglove.log(TOPICS[2], fgm.SceneUpdate(entities=ents), log_time=ns)
                last_scene = key
    return len(rec)
