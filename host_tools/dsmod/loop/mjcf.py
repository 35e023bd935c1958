"""The MuJoCo model (MJCF) of the Hoap2 and the bucket scene, for ``hoap2_sim --physics mujoco``.

The kinematics come from the robot description (``dsmod/core/robots/hoap2.json``, the one source of the
joint frames): body i sits at the joint's ``translation`` in its parent's frame and turns about ``axis``
(MuJoCo's body composition is the one of docs/numerics.md §4, so the MJCF's forward kinematics equal
:meth:`dsmod.core.robot.Robot.fk`; tests/test_mujoco_model.py checks that to 1e-9). An end-effector is a site
at its ``tip``.

Masses, centres of mass, inertia tensors, torque and velocity limits are those of the public Webots HOAP-2
model (:data:`WEBOTS_SOURCE`): for each joint, the ``Physics`` node of the Webots ``Solid`` that joint moves
(``mass``, ``centerOfMass``, ``inertiaMatrix`` = Ixx Iyy Izz, Ixy Ixz Iyz about the centre of mass, in the
Solid's frame, which at zero angles is the frame of the description), and ``maxTorque`` 9 N·m of every
``RotationalMotor``. The Webots chest (``BODY_JOINT1_PHYSICS``, the robot's root there) is the body the
waist joint turns here (the hips are the fixed world). Webots gives the shoulder-pitch Solids a mass but no
inertia (their bounding object is a placeholder): they get the inertia of a solid sphere of radius 2 cm. The
hand (``FINGER_PHYSICS``, 10 cm past the elbow) is welded to the forearm: the description has no wrist. The
Webots model gives no joint damping (HingeJointParameters default 0) and no servo gains; those here
(:class:`ServoGains`) are chosen, not cited: a stiff position servo with velocity feedback (critically damped
at the shoulder with the arm out) and a reflected rotor inertia (``armature``).

A robot description with only the left arm (``hoap2``) gets the right arm of ``hoap2_bimanual`` welded at its
rest posture, so the waist carries both arms.

The scene: a bucket as a free body whose origin is the handle point (the grasp target, z up, local x along
the handle bar): a bottom disc, a cylindrical wall of ``WALL_SEGMENTS`` boxes, the rim ``rim_drop`` below the
handle point, and a bail handle (the bar, ``handle_length`` long, and two side pieces down to the rim). It
stands on a table (a mocap body: ``hoap2_sim`` puts it under the bucket at every reset; a square, or with
``Scene.table_holds`` a rectangle that also holds the places a chain sets the bucket down at, its edge toward
the robot no nearer than ``Scene.table_near``), and a floor lies
``floor_depth`` below the waist (where the Webots robot stands), so a bucket knocked off the table comes to
rest instead of falling for ever. Collision classes:
the arm (upper arm, forearm) touches the bucket, its handle and the table; the hand (the last
``hand_length`` of the forearm segment: palm and fingers) touches the bucket wall and the table but passes
around the bar it closes on; the robot does not collide with itself. ``hoap2_sim`` reads the scene geometry
back from the model's ``<custom>`` numbers (``dsm_*``), so the grasp geometry it judges is the one simulated.

Extra objects (``obstacles``, ``--obstacle SPEC``: :class:`dsmod.core.obstacles.Obstacle`, the grammar of
:func:`~dsmod.core.obstacles.parse_obstacle`): the k-th is a static body ``dsm_obstacle<k>`` at the object's
``p`` (a box turned by its yaw about +z) with one geom of the same name and shape (a cylinder's geom centred
``H``/2 above its base, a capsule's from ``p`` to ``q``), colliding with the arm, the hand (not a grasp
target's: the hand passes around it, as around the bar) and the bucket; its record is the custom number
``dsm_obstacle<k>`` (shape, flags, p, q, size, yaw: 12 numbers), which ``hoap2_sim`` reads back, counts the
robot's contacts with the body as contacts and publishes the object on ``DSM_OBSTACLES``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..core.limits import MAX_OBSTACLES
from ..core.obstacles import FLAG_GRASP_TARGET, Obstacle, ObstacleError, Shape, parse_obstacle
from ..core.robot import Robot, load_robot
from .teacher import HANDLE, RIM_DROP

__all__ = [
    "BODY_INERTIALS",
    "BUCKET_OBJECTS",
    "HAND_INERTIALS",
    "WALL_SEGMENTS",
    "WEBOTS_SOURCE",
    "Inertial",
    "Scene",
    "ServoGains",
    "mjcf_xml",
    "write_mjcf",
]

WEBOTS_SOURCE = ("cyberbotics/webots, projects/robots/fujitsu/hoap2/protos/Hoap2.proto "
                 "(commit 089124cb11af2e5f98eaa427b789dfe3483b7004)")
WALL_SEGMENTS = 24
JOINT1_SPHERE_RADIUS = 0.02  # m: the inertia given to the shoulder-pitch Solids (Webots has none)


@dataclass(frozen=True)
class Inertial:
    """Mass [kg], centre of mass [m] and inertia about it (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) [kg m²] in the body
    frame; ``inertia`` None: a solid sphere of :data:`JOINT1_SPHERE_RADIUS`."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] | None = None

    def full_inertia(self) -> tuple[float, ...]:
        if self.inertia is not None:
            return self.inertia
        i = 0.4 * self.mass * JOINT1_SPHERE_RADIUS**2
        return (i, i, i, 0.0, 0.0, 0.0)


# The Webots Physics nodes (WEBOTS_SOURCE) of the Solid each joint of the description moves.
BODY_INERTIALS: dict[str, Inertial] = {
    "waist_pitch": Inertial(2.37622, (-0.03, 0.000279815, 0.0671529),
                            (0.008602, 0.011272, 0.009781, -0.000016, 0.000478, -0.000003)),  # BODY_JOINT1
    "l_shoulder_pitch": Inertial(0.199031),  # LARM_JOINT1
    "l_shoulder_roll": Inertial(0.201439, (0.00991179, -0.00010261, -0.00228301),
                                (0.000258, 0.000278, 0.000086, 0.0, -0.00002, 0.0)),  # LARM_JOINT2
    "l_arm_yaw": Inertial(0.218287, (0.0683622, -0.00294852, -2.62609e-05),
                          (0.000056, 0.000105, 0.000117, 0.000002, 0.0, 0.0)),  # LARM_JOINT3
    "l_elbow_pitch": Inertial(0.167592, (0.0462509, -0.00506704, -0.00529933),
                              (0.000043, 0.000105, 0.000120, 0.000004, 0.000009, -0.000003)),  # LARM_JOINT4
    "r_shoulder_pitch": Inertial(0.199031),  # RARM_JOINT1
    "r_shoulder_roll": Inertial(0.201439, (0.00991179, -1.0018e-05, -0.00228428),
                                (0.000258, 0.000278, 0.000086, 0.0, -0.00002, 0.0)),  # RARM_JOINT2
    "r_arm_yaw": Inertial(0.220645, (0.0686287, 0.00296507, 7.84781e-05),
                          (0.000057, 0.000107, 0.000118, -0.000002, 0.0, 0.0)),  # RARM_JOINT3
    "r_elbow_pitch": Inertial(0.167552, (0.0462381, 0.00506243, -0.00529577),
                              (0.000043, 0.000105, 0.000119, -0.000004, 0.000009, 0.000003)),  # RARM_JOINT4
}
# The hands (FINGER_PHYSICS; the Webots wrist joint at 0.1 m past the elbow is welded here).
HAND_INERTIALS: dict[str, tuple[tuple[float, float, float], Inertial]] = {
    "l_elbow_pitch": ((0.1, 0.0, 0.0), Inertial(0.0472, (0.0, 0.0, 0.0),
                                                 (0.000006, 0.000027, 0.000031, -0.000007, 0.0, 0.0))),
    "r_elbow_pitch": ((0.1, 0.0, 0.0), Inertial(0.0472, (0.0, 0.0, 0.0),
                                                 (0.000006, 0.000027, 0.000031, 0.000007, 0.0, 0.0))),
}
WEBOTS_MAX_TORQUE = 9.0  # N·m, every RotationalMotor of the Webots model
CHEST_BOX = ((-0.021, 0.0, 0.056), (0.05, 0.067, 0.0675))  # Webots BODY_BO's main box: centre, half sizes


@dataclass(frozen=True)
class ServoGains:
    """Position servo per joint: torque = kp·(r − q) + kv·(ṙ − q̇), limited to ±``torque`` [N·m]."""

    kp: float = 200.0  # N·m/rad
    kv: float = 2.0  # N·m·s/rad
    torque: float = WEBOTS_MAX_TORQUE
    armature: float = 0.001  # kg m², reflected rotor inertia
    damping: float = 0.02  # N·m·s/rad, joint friction (viscous)


@dataclass(frozen=True)
class Scene:
    """Bucket, table and contact geometry [m, kg] (the bucket's defaults are the kinematic scene's)."""

    bucket_radius: float = 0.04
    bucket_height: float = 0.06
    rim_drop: float = RIM_DROP
    wall_thickness: float = 0.003
    handle_length: float = 0.05
    handle_radius: float = 0.004
    bail_radius: float = 0.002
    bucket_mass: float = 0.3  # wall 0.18, bottom 0.09, bail 0.03
    friction: float = 0.8  # sliding friction, bucket and table
    table_half: float = 0.07  # half side of the square table top
    table_thickness: float = 0.02
    # (x, y) places the table also holds (a chain's place, chest frame): the top is then the smallest rectangle
    # holding the table_half square around the handle and the one around each place; hoap2_sim puts it under
    # the bucket at every reset, so it holds each place as seen from ``handle``
    table_holds: tuple[tuple[float, float], ...] = ()
    # with table_holds: the top's edge toward the robot (-x) no nearer than this x (None: the rectangle's)
    table_near: float | None = None
    hand_radius: float = 0.01
    hand_length: float = 0.03
    forearm_radius: float = 0.01
    upper_arm_radius: float = 0.012
    handle: tuple[float, float, float] = HANDLE  # the default pose; hoap2_sim resets it
    yaw: float = math.pi / 2
    timestep: float = 0.001  # s, the physics step = the joint server's internal step
    # m, the floor below the chest frame's origin (the waist): the Webots HOAP-2 stands with it 0.29 m above the
    # ground (Hoap2.proto, translation 0 0 0.29); a bucket knocked off the table lands there
    floor_depth: float = 0.29
    gains: ServoGains = field(default_factory=ServoGains)


# collision classes (contype / conaffinity bits)
ARM, HAND, BUCKET, BAIL, TABLE, OBSTACLE = 1, 2, 4, 8, 16, 32
#: The objects of the bucket scene itself (body and bar) that hoap2_sim publishes before the extra ones.
BUCKET_OBJECTS = 2


def _f(x: float) -> str:
    return repr(float(x))


def _v(v: Sequence[float] | np.ndarray) -> str:
    return " ".join(_f(x) for x in v)


def _quat(m: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = float(np.trace(m))
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        return (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[0] = (m[k, j] - m[j, k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (m[j, i] + m[i, j]) / s
    q[1 + k] = (m[k, i] + m[i, k]) / s
    return (q[0], q[1], q[2], q[3])


def _inertial(i: Inertial) -> str:
    return f'<inertial pos="{_v(i.com)}" mass="{_f(i.mass)}" fullinertia="{_v(i.full_inertia())}"/>'


def _capsule(name: str, a: np.ndarray, b: np.ndarray, radius: float, cls: int, rgba: str) -> str:
    return (f'<geom name={quoteattr(name)} type="capsule" fromto="{_v(a)} {_v(b)}" size="{_f(radius)}" '
            f'contype="{cls}" conaffinity="0" rgba="{rgba}"/>')


class _Writer:
    def __init__(self, robot: Robot, scene: Scene, welded: Robot | None, obstacles: Sequence[Obstacle] = ()) -> None:
        self.robot, self.scene, self.welded = robot, scene, welded
        self.obstacles = tuple(obstacles)
        self.lines: list[str] = []

    def out(self, depth: int, text: str) -> None:
        self.lines.append("  " * depth + text)

    def link_geoms(self, r: Robot, i: int, depth: int) -> None:
        """Capsules from joint i's origin to each child joint (or to the tip: forearm and hand)."""
        s = self.scene
        name = r.joint_names[i]
        if r.parents[i] < 0:
            c, h = CHEST_BOX
            self.out(depth, f'<geom name="chest" type="box" pos="{_v(c)}" size="{_v(h)}" contype="{ARM}" '
                            f'conaffinity="0" rgba="0.75 0.75 0.8 1"/>')
            return
        zero = np.zeros(3)
        for j in range(r.n_joints):
            t = np.asarray(r.translations[j], dtype=float)
            if r.parents[j] == i and np.linalg.norm(t) > 1e-9:
                self.out(depth, _capsule(f"{name}_link", zero, t, s.upper_arm_radius, ARM, "0.8 0.8 0.85 1"))
        for e in range(r.n_effectors):
            if r.effector_joints[e] != i:
                continue
            tip = np.asarray(r.tips[e], dtype=float)
            length = float(np.linalg.norm(tip))
            wrist = tip * max(length - s.hand_length, 0.0) / length
            en = r.effector_names[e]
            self.out(depth, _capsule(f"{en}_forearm", zero, wrist, s.forearm_radius, ARM, "0.8 0.8 0.85 1"))
            self.out(depth, _capsule(f"{en}_palm", wrist, tip, s.hand_radius, HAND, "0.95 0.75 0.3 1"))
            rot = np.eye(3) if r.tool_rotations is None else np.asarray(r.tool_rotations[e], dtype=float)
            self.out(depth, f'<site name={quoteattr(en)} pos="{_v(tip)}" quat="{_v(_quat(rot))}" size="0.004"/>')

    def body(self, r: Robot, i: int, depth: int, welded: bool) -> None:
        name = r.joint_names[i]
        t = _v(r.translations[i])
        if welded:  # held at its rest angle: a fixed rotation instead of a joint
            ax = np.asarray(r.axes[i], dtype=float)
            self.out(depth, f'<body name={quoteattr(name)} pos="{t}" axisangle="{_v(ax)} {_f(r.rest[i])}">')
        else:
            self.out(depth, f'<body name={quoteattr(name)} pos="{t}">')
            self.out(depth + 1, f'<joint name={quoteattr(name)} type="hinge" axis="{_v(r.axes[i])}" '
                                f'range="{_f(r.lower[i])} {_f(r.upper[i])}"/>')
        self.out(depth + 1, _inertial(BODY_INERTIALS[name]) if name in BODY_INERTIALS
                 else '<inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 1e-5"/>')
        self.link_geoms(r, i, depth + 1)
        if name in HAND_INERTIALS:
            pos, inert = HAND_INERTIALS[name]
            self.out(depth + 1, f'<body name={quoteattr(name + "_hand")} pos="{_v(pos)}">')
            self.out(depth + 2, _inertial(inert))
            self.out(depth + 1, "</body>")
        for j in range(r.n_joints):
            if r.parents[j] == i:
                self.body(r, j, depth + 1, welded)
        if self.welded is not None and not welded:  # the other arm hangs on the same parent, welded
            for j in range(self.welded.n_joints):
                wp = self.welded.parents[j]
                if (wp >= 0 and self.welded.joint_names[wp] == name
                        and self.welded.joint_names[j] not in r.joint_names):
                    self.body(self.welded, j, depth + 1, True)
        self.out(depth, "</body>")

    def bucket(self, depth: int) -> None:
        s = self.scene
        rim = -s.rim_drop
        bottom = rim - s.bucket_height
        pos = _v(s.handle)
        self.out(depth, f'<body name="bucket" pos="{pos}" quat="{_f(math.cos(s.yaw / 2))} 0 0 '
                        f'{_f(math.sin(s.yaw / 2))}">')
        self.out(depth + 1, '<freejoint name="bucket"/>')
        fr = f'friction="{_f(s.friction)} 0.005 0.0001"'
        bottom_t = s.wall_thickness
        self.out(depth + 1, f'<geom name="bucket_bottom" type="cylinder" size="{_f(s.bucket_radius)} '
                            f'{_f(bottom_t / 2)}" pos="0 0 {_f(bottom + bottom_t / 2)}" mass="0.09" {fr} '
                            f'contype="{BUCKET}" conaffinity="{ARM | HAND | TABLE}" rgba="0.2 0.45 0.8 1"/>')
        n = WALL_SEGMENTS
        half_w = s.bucket_radius * math.tan(math.pi / n) * 1.02
        rc = s.bucket_radius - s.wall_thickness / 2
        wall_h = s.bucket_height - bottom_t  # the wall stands on the bottom disc: only the disc touches the table
        zc = bottom + bottom_t + wall_h / 2
        for k in range(n):
            a = 2 * math.pi * k / n
            self.out(depth + 1, f'<geom name="bucket_wall{k}" type="box" size="{_f(s.wall_thickness / 2)} '
                                f'{_f(half_w)} {_f(wall_h / 2)}" pos="{_f(rc * math.cos(a))} '
                                f'{_f(rc * math.sin(a))} {_f(zc)}" axisangle="0 0 1 {_f(a)}" '
                                f'mass="{_f(0.18 / n)}" {fr} contype="{BUCKET}" '
                                f'conaffinity="{ARM | HAND | TABLE}" rgba="0.2 0.45 0.8 1"/>')
        hl = s.handle_length / 2
        self.out(depth + 1, f'<geom name="handle_bar" type="capsule" fromto="{_f(-hl)} 0 0 {_f(hl)} 0 0" '
                            f'size="{_f(s.handle_radius)}" mass="0.01" {fr} contype="{BAIL}" '
                            f'conaffinity="{ARM}" rgba="0.3 0.3 0.3 1"/>')
        for side, sign in (("a", -1.0), ("b", 1.0)):
            self.out(depth + 1, f'<geom name="bail_{side}" type="capsule" fromto="{_f(sign * hl)} 0 0 '
                                f'{_f(sign * rc)} 0 {_f(rim)}" size="{_f(s.bail_radius)}" mass="0.01" {fr} '
                                f'contype="{BAIL}" conaffinity="{ARM}" rgba="0.3 0.3 0.3 1"/>')
        self.out(depth, "</body>")

    def table(self, depth: int) -> None:
        s = self.scene
        top = s.handle[2] - s.rim_drop - s.bucket_height
        size, at = f"{_f(s.table_half)} {_f(s.table_half)}", "0 0"
        if s.table_holds:  # the rectangle holding the square around the handle and around every place
            pts = np.array([s.handle[:2], *s.table_holds], dtype=float)
            lo, hi = pts.min(axis=0) - s.table_half, pts.max(axis=0) + s.table_half
            if s.table_near is not None:
                lo[0] = max(float(lo[0]), float(s.table_near))
            size, at = _v((hi - lo) / 2), _v((hi + lo) / 2 - np.asarray(s.handle[:2], dtype=float))
        self.out(depth, f'<body name="table" mocap="true" pos="{_f(s.handle[0])} {_f(s.handle[1])} {_f(top)}">')
        self.out(depth + 1, f'<geom name="table_top" type="box" size="{size} '
                            f'{_f(s.table_thickness / 2)}" pos="{at} {_f(-s.table_thickness / 2)}" '
                            f'friction="{_f(s.friction)} 0.005 0.0001" contype="{TABLE}" '
                            f'conaffinity="{ARM | HAND | BUCKET}" rgba="0.55 0.4 0.25 1"/>')
        self.out(depth, "</body>")

    def extra_objects(self, depth: int) -> None:
        for k, ob in enumerate(self.obstacles):
            name = f"dsm_obstacle{k}"
            hand = 0 if ob.flags & FLAG_GRASP_TARGET else HAND  # a grasp target: the hand passes around it
            cls = f'contype="{OBSTACLE}" conaffinity="{ARM | hand | BUCKET}" rgba="0.75 0.3 0.3 1"'
            turn = f' axisangle="0 0 1 {_f(ob.yaw)}"' if ob.shape == Shape.BOX else ""
            self.out(depth, f'<body name="{name}" pos="{_v(ob.p)}"{turn}>')
            r = ob.size[0]
            if ob.shape == Shape.SPHERE or (ob.shape == Shape.CAPSULE and ob.p == ob.q):
                geom = f'type="sphere" size="{_f(r)}"'
            elif ob.shape == Shape.BOX:
                geom = f'type="box" size="{_v(ob.size)}"'
            elif ob.shape == Shape.CYLINDER:
                geom = f'type="cylinder" size="{_f(r)} {_f(ob.size[1] / 2)}" pos="0 0 {_f(ob.size[1] / 2)}"'
            else:
                b = np.asarray(ob.q, dtype=float) - np.asarray(ob.p, dtype=float)
                geom = f'type="capsule" fromto="0 0 0 {_v(b)}" size="{_f(r)}"'
            self.out(depth + 1, f'<geom name="{name}" {geom} {cls}/>')
            self.out(depth, "</body>")

    def xml(self) -> str:
        r, s, g = self.robot, self.scene, self.scene.gains
        self.out(0, f"<mujoco model={quoteattr(r.name)}>")
        self.out(1, f"<!-- generated by dsmod.loop.mjcf from the robot description {r.name!r}; masses and "
                    f"inertias: {WEBOTS_SOURCE} -->")
        self.out(1, '<compiler angle="radian" autolimits="true"/>')
        self.out(1, f'<option timestep="{_f(s.timestep)}" integrator="implicitfast" gravity="0 0 -9.81"/>')
        self.out(1, f'<default><joint armature="{_f(g.armature)}" damping="{_f(g.damping)}"/></default>')
        self.out(1, "<worldbody>")
        self.out(2, '<light pos="0.3 -0.4 0.8" dir="-0.3 0.4 -0.8"/>')
        for i in range(r.n_joints):
            if r.parents[i] < 0:
                self.body(r, i, 2, False)
        self.out(2, f'<geom name="floor" type="plane" pos="0 0 {_f(-s.floor_depth)}" size="1 1 0.05" '
                    f'friction="{_f(s.friction)} 0.005 0.0001" contype="{TABLE}" conaffinity="{ARM | HAND | BUCKET}" '
                    f'rgba="0.85 0.85 0.8 1"/>')
        self.table(2)
        self.bucket(2)
        self.extra_objects(2)
        self.out(1, "</worldbody>")
        self.out(1, "<actuator>")
        for name in r.joint_names:
            self.out(2, f'<position name={quoteattr(name)} joint={quoteattr(name)} kp="{_f(g.kp)}" '
                        f'kv="{_f(g.kv)}" forcerange="{_f(-g.torque)} {_f(g.torque)}"/>')
        self.out(1, "</actuator>")
        self.out(1, "<equality>")  # a hold (perturbation_t KIND_HOLD): the joint welded where it is
        for name in r.joint_names:
            self.out(2, f'<joint name={quoteattr("hold_" + name)} joint1={quoteattr(name)} '
                        f'polycoef="0 1 0 0 0" active="false" solref="0.002 1" solimp="0.999 0.9999 0.001"/>')
        # the closed hand holding the bucket (dsm.gripper_t): hoap2_sim switches it on at a grasp, the bucket's
        # handle point held at the body of the grasping hand (effector 0) where it is then (a ball joint there:
        # hoap2_sim sets torquescale 0, the bucket hangs from its bail)
        hand = r.joint_names[int(r.effector_joints[0])]
        self.out(2, f'<weld name="grasp_hold" body1={quoteattr(hand)} body2="bucket" active="false" '
                    f'solref="0.004 1"/>')
        self.out(1, "</equality>")
        self.out(1, "<custom>")
        for key in ("bucket_radius", "bucket_height", "rim_drop", "handle_length", "handle_radius", "hand_radius",
                    "hand_length", "forearm_radius", "kp", "kv"):
            value = getattr(g, key) if key in ("kp", "kv") else getattr(s, key)
            self.out(2, f'<numeric name="dsm_{key}" data="{_f(value)}"/>')
        for k, ob in enumerate(self.obstacles):  # the record hoap2_sim reads back (shape, flags, p, q, size, yaw)
            rec = (float(int(ob.shape)), float(ob.flags), *ob.p, *ob.q, *ob.size, ob.yaw)
            self.out(2, f'<numeric name="dsm_obstacle{k}" data="{_v(rec)}"/>')
        self.out(1, "</custom>")
        self.out(0, "</mujoco>")
        return "\n".join(self.lines) + "\n"


def mjcf_xml(robot: str | Robot = "hoap2", scene: Scene | None = None, obstacles: Sequence[Obstacle] = ()) -> str:
    """The MJCF of ``robot`` (a name in the description file or a :class:`Robot`) and the bucket scene, with
    the extra objects ``obstacles`` as static bodies (at most ``MAX_OBSTACLES`` − :data:`BUCKET_OBJECTS`;
    ObstacleError otherwise or for an invalid one). A one-armed Hoap2 description gets the other arm of
    ``hoap2_bimanual`` welded at its rest posture."""
    obs = tuple(obstacles)
    if len(obs) > MAX_OBSTACLES - BUCKET_OBJECTS:
        raise ObstacleError(f"{len(obs)} extra objects: the bucket scene has {BUCKET_OBJECTS} of its own and the "
                            f"controller takes at most {MAX_OBSTACLES} obstacles")
    for ob in obs:
        ob.validate()
    r = load_robot(robot) if not isinstance(robot, Robot) else robot
    welded = None
    if r.name == "hoap2":
        welded = load_robot("hoap2_bimanual")
    return _Writer(r, scene or Scene(), welded, obs).xml()


def write_mjcf(path: str | Path, robot: str | Robot = "hoap2", scene: Scene | None = None,
               obstacles: Sequence[Obstacle] = ()) -> Path:
    """Writes :func:`mjcf_xml` to ``path`` and returns it."""
    p = Path(path)
    p.write_text(mjcf_xml(robot, scene, obstacles))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmod.loop.mjcf OUT.xml [--robot NAME] [--obstacle SPEC ...]``: writes the model (for
    ``hoap2_sim --mjcf``)."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m dsmod.loop.mjcf", description=main.__doc__)
    p.add_argument("out", help="MJCF file to write")
    p.add_argument("--robot", default="hoap2", help="robot of the description file (default hoap2)")
    p.add_argument("--obstacle", action="append", default=[], metavar="SPEC",
                   help="an extra object (repeatable): sphere:X,Y,Z,R | box:X,Y,Z,HX,HY,HZ[,YAW] | "
                        "cylinder:X,Y,Z,R,H | capsule:X1,Y1,Z1,X2,Y2,Z2,R, each optionally :grasp (chest frame, m)")
    args = p.parse_args(argv)
    try:
        write_mjcf(args.out, args.robot, obstacles=[parse_obstacle(s) for s in args.obstacle])
    except (OSError, ValueError, KeyError) as exc:
        print(f"dsmod.loop.mjcf: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
