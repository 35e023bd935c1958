"""Obstacles: the objects in the robot's way, one data type for the avoidance stage (docs/numerics.md §8),
the command line (``--obstacle``), the LCM message ``dsm.obstacles_t`` and the joint server's scenes.

Shapes (codes as ``dsm_shape`` of ``firmware/include/dsm/dsm_obstacle.h`` and ``obstacles_t.SHAPE_*``),
robot base frame (the chest frame for the Hoap2), metres:

    sphere    p = centre, size = (r, 0, 0)
    box       p = centre, size = half sizes (hx, hy, hz), yaw about +z
    cylinder  p = centre of the base, size = (r, H, 0), axis +z from p_z to p_z + H
    capsule   p = end a, q = end b, size = (r, 0, 0)

The command-line grammar (``dsmod sim``, ``dsmod reproduce``, ``dsmod tune-gamma``, the experiment;
repeatable; :func:`parse_obstacle`)::

    sphere:X,Y,Z,R
    box:X,Y,Z,HX,HY,HZ[,YAW]
    cylinder:X,Y,Z,R,H
    capsule:X1,Y1,Z1,X2,Y2,Z2,R

each optionally followed by ``:grasp`` (the grasp target, :data:`FLAG_GRASP_TARGET`).

The avoidance stage itself, as plain functions that tests and the C parity tests check one by one:
:func:`distance` and :func:`normal` (the signed distance function and its gradient per shape),
:func:`control_point_layout` / :func:`control_points` (the points on the distal links, their positions and
Jacobians), :func:`modulate_point` (Khansari's modulation of one point's velocity) and :func:`avoid` (the
second, weighted Eq. 21 solve). Only ``+ − × ÷``, ``sqrt``, ``min``, ``max`` enter, plus the sine and cosine
of a box's yaw, as in the C runtime.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from .limits import MAX_OBSTACLES, OBSTACLE_MAX_COORD, OBSTACLE_MAX_SIZE, OBSTACLE_MAX_SPEED
from .status import Status

__all__ = [
    "AVOID_POINTS_PER_LINK",
    "AvoidResult",
    "ControlPoint",
    "ControlPoints",
    "FLAG_GRASP_TARGET",
    "Obstacle",
    "ObstacleError",
    "ObstacleGoalWarning",
    "PointModulation",
    "Shape",
    "approach_contact",
    "approach_funnel",
    "approach_goal",
    "avoid",
    "control_point_kinematics",
    "control_point_layout",
    "control_points",
    "distance",
    "khansari_weights",
    "modulate_point",
    "modulation_step",
    "normal",
    "parse_obstacle",
    "proximity",
    "validate_obstacles",
]

#: Flag bit 0: the object the hand grasps (the hand points ignore it, the links avoid it).
FLAG_GRASP_TARGET = 0x1


class Shape(IntEnum):
    """``dsm_shape``: the obstacle shapes of the avoidance stage."""

    SPHERE = 1
    BOX = 2
    CYLINDER = 3
    CAPSULE = 4


class ObstacleError(ValueError):
    """An obstacle (or list) that the avoidance stage refuses; ``status`` is the firmware's dsm_status code
    (``DSM_E_ARG`` or ``DSM_E_NONFINITE``), the message one line."""

    def __init__(self, message: str, status: int = Status.DSM_E_ARG) -> None:
        super().__init__(message)
        self.status = status


class ObstacleGoalWarning(UserWarning):
    """A goal whose hand position lies inside an inflated obstacle (δ < 0 for a hand point, grasp targets
    excepted): the goal is applied and the arm ends at the obstacle's surface (``DSM_E_OBSTACLE`` in C)."""


_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Obstacle:
    """One obstacle (see the module docstring for what p, q and size mean per shape); velocity in m/s."""

    shape: Shape
    p: tuple[float, float, float]
    size: tuple[float, float, float]
    q: tuple[float, float, float] = _ZERO3
    yaw: float = 0.0
    velocity: tuple[float, float, float] = _ZERO3
    flags: int = 0
    id: int = 0
    name: str = field(default="", compare=False)

    def __repr__(self) -> str:
        return f"Obstacle({self.spec()})"

    @property
    def grasp_target(self) -> bool:
        """Flag bit 0: the hand points ignore this obstacle (they close on it); the links avoid it."""
        return bool(self.flags & FLAG_GRASP_TARGET)

    # ---- constructors in the units of the command line ------------------------------------------
    @classmethod
    def sphere(cls, centre: tuple[float, float, float], r: float, **kw: object) -> Obstacle:
        return cls(Shape.SPHERE, _v3(centre), (float(r), 0.0, 0.0), **kw)  # type: ignore[arg-type]

    @classmethod
    def box(cls, centre: tuple[float, float, float], half: tuple[float, float, float], yaw: float = 0.0,
            **kw: object) -> Obstacle:
        return cls(Shape.BOX, _v3(centre), _v3(half), yaw=float(yaw), **kw)  # type: ignore[arg-type]

    @classmethod
    def cylinder(cls, base: tuple[float, float, float], r: float, height: float, **kw: object) -> Obstacle:
        return cls(Shape.CYLINDER, _v3(base), (float(r), float(height), 0.0), **kw)  # type: ignore[arg-type]

    @classmethod
    def capsule(cls, a: tuple[float, float, float], b: tuple[float, float, float], r: float,
                **kw: object) -> Obstacle:
        return cls(Shape.CAPSULE, _v3(a), (float(r), 0.0, 0.0), q=_v3(b), **kw)  # type: ignore[arg-type]

    def spec(self) -> str:
        """The command-line form (``sphere:X,Y,Z,R`` ..., ``:grasp`` for a grasp target) that
        :func:`parse_obstacle` reads back (velocity and id are not part of it)."""
        def f(vals: tuple[float, ...]) -> str:
            return ",".join(repr(float(v)) for v in vals)  # shortest form that reads back to the same float
        flag = ":grasp" if self.grasp_target else ""
        if self.shape == Shape.SPHERE:
            return f"sphere:{f(self.p + self.size[:1])}{flag}"
        if self.shape == Shape.BOX:
            extra = (self.yaw,) if self.yaw != 0.0 else ()
            return f"box:{f(self.p + self.size + extra)}{flag}"
        if self.shape == Shape.CYLINDER:
            return f"cylinder:{f(self.p + self.size[:2])}{flag}"
        return f"capsule:{f(self.p + self.q + self.size[:1])}{flag}"

    def validate(self) -> None:
        """ObstacleError (one line) unless the obstacle is one the avoidance stage accepts
        (docs/numerics.md §8: finite, known shape, sizes in (0, 10 m], coordinates within ±100 m, speed ≤ 10 m/s)."""
        nums = self.p + self.q + self.size + (self.yaw,) + self.velocity
        if not all(math.isfinite(v) for v in nums):
            raise ObstacleError(f"obstacle {self.spec()}: a number is not finite", status=Status.DSM_E_NONFINITE)
        try:
            shape = Shape(int(self.shape))
        except ValueError:
            raise ObstacleError(f"obstacle shape {int(self.shape)} is none of sphere, box, cylinder, capsule") from None
        used = {Shape.SPHERE: 1, Shape.BOX: 3, Shape.CYLINDER: 2, Shape.CAPSULE: 1}[shape]
        for v in self.size[:used]:
            if not 0.0 < v <= OBSTACLE_MAX_SIZE:
                raise ObstacleError(f"obstacle {self.spec()}: size {v:g} m is not in (0, {OBSTACLE_MAX_SIZE:g}] m")
        coords = self.p + (self.q if shape == Shape.CAPSULE else ())
        if any(abs(v) > OBSTACLE_MAX_COORD for v in coords):
            raise ObstacleError(f"obstacle {self.spec()}: a coordinate is beyond ±{OBSTACLE_MAX_COORD:g} m")
        if math.sqrt(sum(v * v for v in self.velocity)) > OBSTACLE_MAX_SPEED:
            raise ObstacleError(f"obstacle {self.spec()}: speed above {OBSTACLE_MAX_SPEED:g} m/s")


def _v3(v: object) -> tuple[float, float, float]:
    t = tuple(float(x) for x in v)  # type: ignore[attr-defined]
    if len(t) != 3:
        raise ObstacleError(f"expected 3 coordinates, got {len(t)}")
    return (t[0], t[1], t[2])


_GRAMMAR = {
    "sphere": (4, 4, "sphere:X,Y,Z,R"),
    "box": (6, 7, "box:X,Y,Z,HX,HY,HZ[,YAW]"),
    "cylinder": (5, 5, "cylinder:X,Y,Z,R,H"),
    "capsule": (7, 7, "capsule:X1,Y1,Z1,X2,Y2,Z2,R"),
}


def parse_obstacle(text: str) -> Obstacle:
    """One ``--obstacle`` argument → :class:`Obstacle`, validated; ObstacleError with one line naming the
    form expected otherwise. A trailing ``:grasp`` flags the grasp target."""
    kind, sep, body = text.strip().partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in _GRAMMAR:
        forms = ", ".join(g[2] for g in _GRAMMAR.values())
        raise ObstacleError(f"--obstacle {text!r}: expected one of {forms} (each optionally :grasp)")
    lo, hi, form = _GRAMMAR[kind]
    body, _, flag = body.partition(":")
    if flag.strip().lower() not in ("", "grasp"):
        raise ObstacleError(f"--obstacle {text!r}: unknown flag {flag!r} (expected {form} or {form}:grasp)")
    flags = FLAG_GRASP_TARGET if flag.strip() else 0
    try:
        vals = [float(v) for v in body.split(",") if v.strip() != ""]
    except ValueError:
        raise ObstacleError(f"--obstacle {text!r}: not a list of numbers (expected {form})") from None
    if not lo <= len(vals) <= hi:
        raise ObstacleError(f"--obstacle {text!r}: {len(vals)} numbers, expected {form}")
    if kind == "sphere":
        ob = Obstacle.sphere((vals[0], vals[1], vals[2]), vals[3], flags=flags)
    elif kind == "box":
        ob = Obstacle.box((vals[0], vals[1], vals[2]), (vals[3], vals[4], vals[5]), vals[6] if len(vals) > 6 else 0.0,
                          flags=flags)
    elif kind == "cylinder":
        ob = Obstacle.cylinder((vals[0], vals[1], vals[2]), vals[3], vals[4], flags=flags)
    else:
        ob = Obstacle.capsule((vals[0], vals[1], vals[2]), (vals[3], vals[4], vals[5]), vals[6], flags=flags)
    ob.validate()
    return ob


def validate_obstacles(obstacles: list[Obstacle] | tuple[Obstacle, ...], limit: int = MAX_OBSTACLES) -> None:
    """ObstacleError unless every obstacle is valid and there are at most ``limit`` of them."""
    if len(obstacles) > limit:
        raise ObstacleError(f"{len(obstacles)} obstacles: the controller takes at most {limit}")
    for ob in obstacles:
        ob.validate()


# ---- the avoidance stage (docs/numerics.md §8) -----------------------------------------------------
#: The stage's defaults (``dsm_controller_config``; ``ControllerConfig`` imports them from here).
DEFAULT_AVOID = True
DEFAULT_AVOID_LINKS = 2  # the last link segments of each chain that carry control points
DEFAULT_AVOID_MARGIN = 0.003  # m, safety margin added to every obstacle (numerics.md §8: why 3 mm)
DEFAULT_AVOID_INFLUENCE = 0.05  # m, δ from which an obstacle has no effect (η = 0)
DEFAULT_AVOID_GAIN = 1e3  # κ, the weight of the modulated velocities in the second solve
DEFAULT_HAND_RADIUS = 0.01  # m
DEFAULT_LINK_RADIUS = 0.01  # m
#: The approach funnel of a hand whose goal is on a grasp target (numerics.md §8, "The approach funnel"):
#: full within DEFAULT_APPROACH_RADIUS of the goal, fading out to (1 + APPROACH_FADE_RADIUS) times it; outside
#: the cone of half-angle DEFAULT_APPROACH_ANGLE about +z, fading in over APPROACH_FADE_ANGLE beyond it.
DEFAULT_APPROACH_RADIUS = 0.05  # m; 0 switches the funnel off
DEFAULT_APPROACH_ANGLE = math.radians(35.0)  # rad
APPROACH_FADE_RADIUS = 0.4  # of the approach radius
APPROACH_FADE_ANGLE = math.radians(15.0)  # rad
#: Within the contact distance ℓ_c of the goal (the hand touches the grasp target there) the funnel stands
#: aside: fully from (1 − APPROACH_CONTACT_FADE) ℓ_c inwards, fading in up to ℓ_c.
APPROACH_CONTACT_FADE = 0.5  # of the contact distance
#: Largest approach_angle (the cone and its fade stay within the upper half-space).
APPROACH_ANGLE_MAX = 0.5 * math.pi - APPROACH_FADE_ANGLE
#: Below this norm the direction towards the cone's axis is undefined (the point straight below the goal): +x.
APPROACH_AXIS_EPS = 1e-9
#: DSM_AVOID_POINTS_PER_LINK: control points per link segment, at f = j/P, j = 1..P.
AVOID_POINTS_PER_LINK = 3
#: Below this norm (m) a sphere's, capsule's or cylinder's direction is undefined: a fixed axis is taken.
NORMAL_EPS = 1e-12

Vec3 = tuple[float, float, float]


def _xyz(x: ArrayLike) -> Vec3:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"a point needs 3 coordinates, got {a.size}")
    return (float(a[0]), float(a[1]), float(a[2]))


def yaw_cos_sin(ob: Obstacle) -> tuple[float, float]:
    """cψ, sψ of a box's yaw (computed once when the obstacles are set; (1, 0) for the other shapes)."""
    if ob.shape != Shape.BOX or ob.yaw == 0.0:
        return 1.0, 0.0
    return math.cos(ob.yaw), math.sin(ob.yaw)


def _box_local(ob: Obstacle, x: Vec3) -> Vec3:
    """w = Rz(ψ)ᵀ(x − p) = (cψ·dx + sψ·dy, −sψ·dx + cψ·dy, dz)."""
    c, s = yaw_cos_sin(ob)
    dx, dy, dz = x[0] - ob.p[0], x[1] - ob.p[1], x[2] - ob.p[2]
    return (c * dx + s * dy, -s * dx + c * dy, dz)


def _capsule_closest(ob: Obstacle, x: Vec3) -> Vec3:
    """k = a + t(b − a), t = clamp(⟨x − a, b − a⟩ / ‖b − a‖², 0, 1) (t = 0 if a = b)."""
    a, b = ob.p, ob.q
    e = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    t = 0.0
    if ee > 0.0:
        t = ((x[0] - a[0]) * e[0] + (x[1] - a[1]) * e[1] + (x[2] - a[2]) * e[2]) / ee
        t = min(max(t, 0.0), 1.0)
    return (a[0] + t * e[0], a[1] + t * e[1], a[2] + t * e[2])


def distance(ob: Obstacle, x: ArrayLike) -> float:
    """d(x): the signed Euclidean distance of point ``x`` (3,) to the obstacle's surface, negative inside
    (docs/numerics.md §8, "Shapes and distance")."""
    p = _xyz(x)
    if ob.shape == Shape.SPHERE:
        dx, dy, dz = p[0] - ob.p[0], p[1] - ob.p[1], p[2] - ob.p[2]
        return math.sqrt(dx * dx + dy * dy + dz * dz) - ob.size[0]
    if ob.shape == Shape.BOX:
        w = _box_local(ob, p)
        u0, u1, u2 = abs(w[0]) - ob.size[0], abs(w[1]) - ob.size[1], abs(w[2]) - ob.size[2]
        c0, c1, c2 = max(u0, 0.0), max(u1, 0.0), max(u2, 0.0)
        return min(max(u0, u1, u2), 0.0) + math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if ob.shape == Shape.CYLINDER:
        r, h = ob.size[0], ob.size[1]
        wx, wy, wz = p[0] - ob.p[0], p[1] - ob.p[1], p[2] - ob.p[2]
        dr = math.sqrt(wx * wx + wy * wy) - r
        dz = abs(wz - 0.5 * h) - 0.5 * h
        a, b = max(dr, 0.0), max(dz, 0.0)
        return min(max(dr, dz), 0.0) + math.sqrt(a * a + b * b)
    if ob.shape == Shape.CAPSULE:
        k = _capsule_closest(ob, p)
        dx, dy, dz = p[0] - k[0], p[1] - k[1], p[2] - k[2]
        return math.sqrt(dx * dx + dy * dy + dz * dz) - ob.size[0]
    raise ObstacleError(f"obstacle shape {int(ob.shape)} is none of sphere, box, cylinder, capsule")


def _unit_or_z(dx: float, dy: float, dz: float) -> NDArray[np.float64]:
    nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if nrm < NORMAL_EPS:
        return np.array([0.0, 0.0, 1.0])
    return np.array([dx / nrm, dy / nrm, dz / nrm])


def normal(ob: Obstacle, x: ArrayLike) -> NDArray[np.float64]:
    """n(x): the outward unit normal, the gradient of :func:`distance` (3,), with the conventions of
    docs/numerics.md §8 where the gradient is not defined (centre, axis, medial surfaces)."""
    p = _xyz(x)
    if ob.shape == Shape.SPHERE:
        return _unit_or_z(p[0] - ob.p[0], p[1] - ob.p[1], p[2] - ob.p[2])
    if ob.shape == Shape.CAPSULE:
        k = _capsule_closest(ob, p)
        return _unit_or_z(p[0] - k[0], p[1] - k[1], p[2] - k[2])
    if ob.shape == Shape.CYLINDER:
        r, h = ob.size[0], ob.size[1]
        wx, wy, wz = p[0] - ob.p[0], p[1] - ob.p[1], p[2] - ob.p[2]
        rho = math.sqrt(wx * wx + wy * wy)
        rx, ry = (1.0, 0.0) if rho < NORMAL_EPS else (wx / rho, wy / rho)
        sigma = 1.0 if wz >= 0.5 * h else -1.0
        dr = rho - r
        dz = abs(wz - 0.5 * h) - 0.5 * h
        a, b = max(dr, 0.0), max(dz, 0.0)
        if a + b > 0.0:
            nrm = math.sqrt(a * a + b * b)
            return np.array([a * rx / nrm, a * ry / nrm, b * sigma / nrm])
        if dr >= dz:
            return np.array([rx, ry, 0.0])
        return np.array([0.0, 0.0, sigma])
    if ob.shape == Shape.BOX:
        w = _box_local(ob, p)
        u = (abs(w[0]) - ob.size[0], abs(w[1]) - ob.size[1], abs(w[2]) - ob.size[2])
        s = tuple(1.0 if wi >= 0.0 else -1.0 for wi in w)
        c = (max(u[0], 0.0), max(u[1], 0.0), max(u[2], 0.0))
        if c[0] > 0.0 or c[1] > 0.0 or c[2] > 0.0:
            nrm = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
            nl = (c[0] * s[0] / nrm, c[1] * s[1] / nrm, c[2] * s[2] / nrm)
        else:
            j = 0
            for i in (1, 2):
                if u[i] > u[j]:
                    j = i
            nl_list = [0.0, 0.0, 0.0]
            nl_list[j] = s[j]
            nl = (nl_list[0], nl_list[1], nl_list[2])
        cy, sy = yaw_cos_sin(ob)
        return np.array([cy * nl[0] - sy * nl[1], sy * nl[0] + cy * nl[1], nl[2]])
    raise ObstacleError(f"obstacle shape {int(ob.shape)} is none of sphere, box, cylinder, capsule")


# ---- control points ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlPoint:
    """One control point of the layout: on the segment A → B of effector ``effector``, A the origin of joint
    ``start``, B the origin of joint ``end`` (or the effector's position x_e when ``end`` = −1, the tip
    segment), at p = A + f·(B − A); rigid in the frame of joint ``carrier`` (its Jacobian has columns for
    ``carrier`` and every joint above it). ``hand``: f = 1 on the tip segment."""

    effector: int
    start: int
    end: int
    carrier: int
    f: float
    hand: bool


def _chain(robot: Any, joint: int) -> list[int]:
    return list(reversed(robot.ancestors(int(joint))))  # root .. joint


def control_point_layout(robot: Any, links: int = DEFAULT_AVOID_LINKS,
                         points_per_link: int = AVOID_POINTS_PER_LINK) -> tuple[ControlPoint, ...]:
    """The control points of ``robot`` (a :class:`~dsmod.core.robot.Robot`), once per model
    (docs/numerics.md §8, "Control points"): per end-effector in file order, its chain's link segments
    (o_{c_{i−1}} → o_{c_i}) for i = 2..L with a translation not exactly zero, then (o_{c_L} → x_e) if the tip
    offset is not zero; on the last ``links`` of them, ``points_per_link`` points at f = j/P, in segment order."""
    if not 0 <= int(links):
        raise ObstacleError(f"avoid_links must be >= 0, got {links}")
    out: list[ControlPoint] = []
    P = int(points_per_link)
    for e, je in enumerate(robot.effector_joints):
        chain = _chain(robot, int(je))
        segs: list[tuple[int, int, int]] = []  # (start, end, carrier)
        for i in range(1, len(chain)):
            if np.any(robot.translations[chain[i]] != 0.0):
                segs.append((chain[i - 1], chain[i], chain[i - 1]))
        if np.any(robot.tips[e] != 0.0):
            segs.append((chain[-1], -1, chain[-1]))
        for start, end, carrier in segs[max(len(segs) - int(links), 0):] if links else []:
            for j in range(1, P + 1):
                f = float(j) / float(P)
                out.append(ControlPoint(e, start, end, carrier, f, hand=(end == -1 and j == P)))
    return tuple(out)


@dataclass(frozen=True)
class ControlPoints:
    """Control points at one posture: the layout, positions ``p`` (P, 3), Jacobians ``J`` (P, 3, n) and the
    hand mask ``hand`` (P,)."""

    layout: tuple[ControlPoint, ...]
    p: NDArray[np.float64]
    J: NDArray[np.float64]

    @property
    def hand(self) -> NDArray[np.bool_]:
        return np.array([c.hand for c in self.layout], dtype=bool)

    def __len__(self) -> int:
        return len(self.layout)


def control_point_kinematics(robot: Any, layout: tuple[ControlPoint, ...], theta: ArrayLike) -> ControlPoints:
    """Positions and 3×n Jacobians of the points of ``layout`` at posture ``theta`` from
    :meth:`Robot.frames` (origins o_j, world axes a_j): p = A + f·(B − A), column j = a_j × (p − o_j) for the
    carrying joint and every joint above it, 0 elsewhere."""
    th = np.asarray(theta, dtype=float)
    origins, waxes, rots = robot.frames(th)
    n = robot.n_joints
    P = len(layout)
    pos = np.zeros((P, 3))
    jac = np.zeros((P, 3, n))
    for i, c in enumerate(layout):
        A = origins[c.start]
        if c.end >= 0:
            B = origins[c.end]
        else:
            j = int(robot.effector_joints[c.effector])
            B = origins[j] + rots[j] @ robot.tips[c.effector]
        pt = A + c.f * (B - A)
        pos[i] = pt
        anc = robot.ancestors(c.carrier)
        ax, r = waxes[anc], pt - origins[anc]  # (k, 3) each: a_j and p − o_j of the carrying chain
        jac[i, 0, anc] = ax[:, 1] * r[:, 2] - ax[:, 2] * r[:, 1]
        jac[i, 1, anc] = ax[:, 2] * r[:, 0] - ax[:, 0] * r[:, 2]
        jac[i, 2, anc] = ax[:, 0] * r[:, 1] - ax[:, 1] * r[:, 0]
    return ControlPoints(layout, pos, jac)


def control_points(robot: Any, theta: ArrayLike, links: int = DEFAULT_AVOID_LINKS) -> ControlPoints:
    """The control points of ``robot`` at ``theta``: :func:`control_point_layout` then
    :func:`control_point_kinematics`."""
    return control_point_kinematics(robot, control_point_layout(robot, links), theta)


# ---- the modulation of one point ---------------------------------------------------------------------
@dataclass(frozen=True)
class PointModulation:
    """The modulation of one control point's velocity: ``u`` in, ``u_mod`` = ũ out (m per tick);
    ``obstacles`` the indices (into the list) of the obstacles considered, with their ``delta`` δ_k,
    ``gamma`` Γ_k, ``eta`` η_k, ``omega`` ω_k, ``nu`` ν_k and normals ``n`` (|O|, 3); ``v_bar`` v̄;
    ``modulated`` the indices whose update was applied (a < 0 and ν > 0); ``approach_nu`` the approach
    funnel's weight ν (0 where it does not act) and ``approached`` whether it changed the velocity; ``active``
    if the funnel or any obstacle did."""

    u: NDArray[np.float64]
    u_mod: NDArray[np.float64]
    obstacles: tuple[int, ...]
    delta: NDArray[np.float64]
    gamma: NDArray[np.float64]
    eta: NDArray[np.float64]
    omega: NDArray[np.float64]
    nu: NDArray[np.float64]
    n: NDArray[np.float64]
    v_bar: NDArray[np.float64]
    modulated: tuple[int, ...]
    approach_nu: float = 0.0
    approached: bool = False

    @property
    def active(self) -> bool:
        return bool(self.modulated) or self.approached

    @property
    def min_delta(self) -> float:
        """Smallest δ over the obstacles considered (+inf with none)."""
        return float(np.min(self.delta)) if self.delta.size else math.inf


def considered(obstacles: Sequence[Obstacle], hand: bool) -> tuple[int, ...]:
    """The obstacles a control point avoids: all of them, less the grasp targets for a hand point."""
    return tuple(i for i, ob in enumerate(obstacles) if not (hand and ob.grasp_target))


def proximity(delta: float, influence: float = DEFAULT_AVOID_INFLUENCE) -> tuple[float, float]:
    """(Γ, η) for a distance δ to the inflated obstacle: Γ = 1 + max(δ, 0)/δ_inf,
    η = (1 − min(Γ − 1, 1))² (1 on and inside the inflated surface, 0 from δ_inf on)."""
    g = 1.0 + max(delta, 0.0) / influence
    t = 1.0 - min(g - 1.0, 1.0)
    return g, t * t


def goal_influence(ob: Obstacle, p: ArrayLike, goal: ArrayLike, radius: float,
                   margin: float = DEFAULT_AVOID_MARGIN, influence: float = DEFAULT_AVOID_INFLUENCE) -> float:
    """The goal-aware influence distance D of a hand point at ``p`` for obstacle ``ob`` (docs/numerics.md §8):
    with the goal's own clearance δ^g = d(goal) − radius − margin and ρ = min(‖p − goal‖ / δ_inf, 1),
    D = δ^g + (δ_inf − δ^g)·ρ when 0 < δ^g < δ_inf, else δ_inf. At the goal D = δ^g, so η = 0 there."""
    dg = distance(ob, goal) - radius - margin
    if not 0.0 < dg < influence:
        return influence
    pt = _xyz(p)
    gx = _xyz(goal)
    dx, dy, dz = pt[0] - gx[0], pt[1] - gx[1], pt[2] - gx[2]
    rho = min(math.sqrt(dx * dx + dy * dy + dz * dz) / influence, 1.0)
    return dg + (influence - dg) * rho


def khansari_weights(delta: ArrayLike) -> NDArray[np.float64]:
    """Khansari's weights: ω_k = Π_{i ≠ k} δ⁺_i / (δ⁺_k + δ⁺_i), δ⁺ = max(δ, 0), and ω_k = 1 when δ⁺_k = 0
    (list order)."""
    d = [max(float(v), 0.0) for v in np.asarray(delta, dtype=float).reshape(-1)]
    out = np.ones(len(d))
    for k in range(len(d)):
        w = 1.0
        if d[k] > 0.0:  # on or inside the inflated surface of k: ω_k = 1 (no floor: see numerics.md §8)
            for i in range(len(d)):
                if i != k:
                    w *= d[i] / (d[k] + d[i])
        out[k] = w
    return out


def modulation_step(w: ArrayLike, n: ArrayLike, nu: float) -> tuple[NDArray[np.float64], bool]:
    """One obstacle's update of the relative velocity w with normal n and weight ν: with a = ⟨n, w⟩, if
    a < 0 and ν > 0, ``(1 − ν) a n + (1 + ν a² / ⟨w, w⟩)(w − a n)``; else w unchanged. Returns (w, applied)."""
    w0, w1, w2 = (float(v) for v in np.asarray(w, dtype=float).reshape(3))
    n0, n1, n2 = (float(v) for v in np.asarray(n, dtype=float).reshape(3))
    a = n0 * w0 + n1 * w1 + n2 * w2
    if not (a < 0.0 and nu > 0.0):
        return np.array([w0, w1, w2]), False
    ww = w0 * w0 + w1 * w1 + w2 * w2
    cn = (1.0 - nu) * a
    ct = 1.0 + nu * (a * a) / ww
    return np.array([cn * n0 + ct * (w0 - a * n0), cn * n1 + ct * (w1 - a * n1), cn * n2 + ct * (w2 - a * n2)]), True


def approach_goal(obstacles: Sequence[Obstacle], goal: ArrayLike, radius: float,
                  margin: float = DEFAULT_AVOID_MARGIN) -> bool:
    """Whether a hand with this ``goal`` approaches a grasp target: the goal lies within ``radius`` + ``margin``
    of some obstacle flagged :data:`FLAG_GRASP_TARGET` (d(goal) ≤ radius + margin)."""
    return approach_contact(obstacles, goal, radius, margin) is not None


def approach_contact(obstacles: Sequence[Obstacle], goal: ArrayLike, radius: float,
                     margin: float = DEFAULT_AVOID_MARGIN) -> float | None:
    """The contact distance ℓ_c of a hand of ``radius`` whose ``goal`` lies on a grasp target
    (:func:`approach_goal`; None when it does not): max over those targets, in list order, of
    max(0, radius − d(goal)) — the hand sphere touches the target wherever its centre is within ℓ_c of the
    goal (docs/numerics.md §8, "The approach funnel")."""
    gx = _xyz(goal)
    out: float | None = None
    for ob in obstacles:
        if not ob.grasp_target:
            continue
        d = distance(ob, gx)
        if d - radius - margin <= 0.0:
            lc = max(0.0, radius - d)
            out = lc if out is None else max(out, lc)
    return out


def approach_funnel(p: ArrayLike, u: ArrayLike, goal: ArrayLike, radius: float = DEFAULT_APPROACH_RADIUS,
                    angle: float = DEFAULT_APPROACH_ANGLE,
                    contact: float = 0.0) -> tuple[NDArray[np.float64], float, bool]:
    """The approach funnel (docs/numerics.md §8) of a hand point at ``p`` with velocity ``u`` (m per tick) and
    its ``goal``: with e = p − g, ℓ = ‖e‖, ĝ = e/ℓ, c = e_z/ℓ (the cosine of the angle from +z), the weight
    ν = s(c)·q(ℓ) — s = 1 below the cone's fade, ((c − c₁)/(c₀ − c₁) → (1 − t)²) across it, 0 inside the cone
    (c ≥ c₀ = cos angle, c₁ = cos(angle + APPROACH_FADE_ANGLE)); q = 1 within ``radius``, (1 − t)² across the
    fade to (1 + APPROACH_FADE_RADIUS)·radius, 0 beyond, times the contact fade (0 within
    (1 − APPROACH_CONTACT_FADE)·``contact`` of the goal, t² across the fade to ``contact``, 1 beyond: the hand
    touches the target there and the funnel stands aside) — and, when the point moves towards the goal
    (a = ⟨ĝ, u⟩ < 0) with ν > 0, ``u − ν a (ĝ + ê)`` with ê the unit direction towards the cone's axis
    tangent to the sphere about g (ẑ − c ĝ normalised; +x where that is below APPROACH_AXIS_EPS): the
    approach speed is turned, by the share ν, into a climb towards the cone. Returns (u', ν, applied)."""
    p0, p1, p2 = _xyz(p)
    g0, g1, g2 = _xyz(goal)
    u0, u1, u2 = (float(v) for v in np.asarray(u, dtype=float).reshape(3))
    unchanged = (np.array([u0, u1, u2]), 0.0, False)
    if not radius > 0.0:
        return unchanged
    e0, e1, e2 = p0 - g0, p1 - g1, p2 - g2
    l2 = e0 * e0 + e1 * e1 + e2 * e2
    r_out = radius * (1.0 + APPROACH_FADE_RADIUS)
    if not (l2 > 0.0 and l2 < r_out * r_out):
        return unchanged
    ell = math.sqrt(l2)
    h0, h1, h2 = e0 / ell, e1 / ell, e2 / ell
    c = h2
    c0 = math.cos(angle)
    c1 = math.cos(angle + APPROACH_FADE_ANGLE)
    if not c < c0:
        return unchanged  # inside the cone
    if c <= c1:
        s = 1.0
    else:
        ts = 1.0 - (c - c1) / (c0 - c1)
        s = ts * ts
    if ell <= radius:
        q = 1.0
    else:
        tq = 1.0 - (ell - radius) / (r_out - radius)
        q = tq * tq
    if ell < contact:
        r_in = contact * (1.0 - APPROACH_CONTACT_FADE)
        if not ell > r_in:
            return (np.array([u0, u1, u2]), 0.0, False)  # the hand touches the target: the funnel stands aside
        ti = (ell - r_in) / (contact - r_in)
        q = q * (ti * ti)
    nu = s * q
    a = h0 * u0 + h1 * u1 + h2 * u2
    if not (a < 0.0 and nu > 0.0):
        return (np.array([u0, u1, u2]), nu, False)
    t0, t1, t2 = -c * h0, -c * h1, 1.0 - c * h2
    tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if tn < APPROACH_AXIS_EPS:
        t0, t1, t2 = 1.0, 0.0, 0.0
    else:
        t0, t1, t2 = t0 / tn, t1 / tn, t2 / tn
    k = nu * a
    return (np.array([u0 - k * (h0 + t0), u1 - k * (h1 + t1), u2 - k * (h2 + t2)]), nu, True)


def modulate_point(
    p: ArrayLike,
    u: ArrayLike,
    obstacles: Sequence[Obstacle],
    radius: float,
    hand: bool = False,
    margin: float = DEFAULT_AVOID_MARGIN,
    influence: float = DEFAULT_AVOID_INFLUENCE,
    tick: float = 0.01,
    goal: ArrayLike | None = None,
    approach_radius: float = DEFAULT_APPROACH_RADIUS,
    approach_angle: float = DEFAULT_APPROACH_ANGLE,
    contact: float | None | Literal["auto"] = "auto",
) -> PointModulation:
    """Khansari's modulation of the velocity ``u`` (m per tick) of a control point at ``p`` with radius
    ``radius`` (docs/numerics.md §8, "The modulation of one point"): over the obstacles it avoids (all, less
    the grasp targets for a ``hand`` point), in list order, δ_k = d_k(p) − radius − margin, Γ_k, η_k,
    Khansari's ω_k, ν_k = ω_k η_k; v̄ = Σ ν_k v_k·tick; w = u − v̄; the sequential update of
    :func:`modulation_step` per obstacle; ũ = w + v̄. A ``hand`` point with its effector's ``goal`` (the task
    goal g2_x of that effector) uses the goal-aware influence D_k of :func:`goal_influence` in place of δ_inf;
    if that goal lies on a grasp target (:func:`approach_contact`; ``contact`` gives its result when known:
    None, no funnel), its velocity first passes the approach funnel (:func:`approach_funnel`), and the
    obstacles modulate the result."""
    pt = _xyz(p)
    u_in = np.asarray(u, dtype=float).reshape(3).copy()
    uu = u_in.copy()
    fnu, fapplied = 0.0, False
    if hand and goal is not None and approach_radius > 0.0:
        lc = approach_contact(obstacles, goal, radius, margin) if contact == "auto" else contact
        if lc is not None:
            uu, fnu, fapplied = approach_funnel(pt, uu, goal, approach_radius, approach_angle, lc)
    idx = considered(obstacles, hand)
    obs = [obstacles[i] for i in idx]
    m = len(obs)
    delta = np.array([distance(ob, pt) - radius - margin for ob in obs], dtype=float)
    gam = np.empty(m)
    eta = np.empty(m)
    gx = _xyz(goal) if (hand and goal is not None) else None
    for k in range(m):
        infl = influence if gx is None else goal_influence(obs[k], pt, gx, radius, margin, influence)
        gam[k], eta[k] = proximity(float(delta[k]), infl)
    omega = khansari_weights(delta)
    nu = omega * eta
    normals = np.array([normal(ob, pt) for ob in obs], dtype=float).reshape(m, 3)
    v_bar = np.zeros(3)
    for k, ob in enumerate(obs):
        v_bar = v_bar + nu[k] * np.asarray(ob.velocity, dtype=float) * tick
    w = uu - v_bar
    modulated: list[int] = []
    for k in range(m):
        w, applied = modulation_step(w, normals[k], float(nu[k]))
        if applied:
            modulated.append(idx[k])
    return PointModulation(u=u_in, u_mod=w + v_bar, obstacles=idx, delta=delta, gamma=gam, eta=eta, omega=omega,
                           nu=nu, n=normals, v_bar=v_bar, modulated=tuple(modulated), approach_nu=fnu,
                           approached=fapplied)


# ---- the stage: the second, weighted Eq. 21 solve ----------------------------------------------------
@dataclass(frozen=True)
class AvoidResult:
    """The avoidance stage of one tick: ``dtheta`` θ̇* (rad per tick), ``dtheta_eq21`` θ̇⁰, the control
    points, their velocities ``u`` = J_c θ̇⁰ and the per-point :class:`PointModulation` ``points``;
    ``active`` (P,) which points were active; ``min_clearance`` the smallest δ of the tick (+inf with none)."""

    dtheta: NDArray[np.float64]
    dtheta_eq21: NDArray[np.float64]
    cp: ControlPoints
    u: NDArray[np.float64]
    points: tuple[PointModulation, ...]
    active: NDArray[np.bool_]
    min_clearance: float
    solved: bool

    @property
    def n_active(self) -> int:
        return int(np.count_nonzero(self.active))


def avoid(
    A: ArrayLike,
    b: ArrayLike,
    dtheta0: ArrayLike,
    cp: ControlPoints,
    obstacles: Sequence[Obstacle],
    *,
    margin: float = DEFAULT_AVOID_MARGIN,
    influence: float = DEFAULT_AVOID_INFLUENCE,
    gain: float = DEFAULT_AVOID_GAIN,
    hand_radius: float = DEFAULT_HAND_RADIUS,
    link_radius: float = DEFAULT_LINK_RADIUS,
    tick: float = 0.01,
    solve: bool = True,
    goal_x: ArrayLike | None = None,
    approach_radius: float = DEFAULT_APPROACH_RADIUS,
    approach_angle: float = DEFAULT_APPROACH_ANGLE,
    approach_contacts: Sequence[float | None] | None = None,
) -> AvoidResult:
    """Step 6b (docs/numerics.md §8, "The solve"): with A = W_θ + Jᵀ W_x J, b = W_θ θ̇^d + Jᵀ W_x ẋ^d and
    θ̇⁰ = A⁻¹b, every control point gets u_c = J_c θ̇⁰ and ũ_c (:func:`modulate_point`); no active point:
    θ̇* = θ̇⁰ (the same array values, bit for bit); else θ̇* = (A + κ Σ_active J_cᵀJ_c)⁻¹ (b + κ Σ_active J_cᵀũ_c)
    by Cholesky (``numpy.linalg.LinAlgError`` if that fails). ``solve=False`` measures the clearance only
    (θ̇* = θ̇⁰ whatever the points: avoidance off). ``goal_x`` (m = 3E values, the task goal g2_x) gives each
    hand point its effector's goal for the goal-aware influence and the approach funnel (``approach_radius``
    0: no funnel); ``approach_contacts`` the per-effector :func:`approach_contact` of those goals when the
    caller holds them (computed here when None)."""
    th0 = np.asarray(dtheta0, dtype=float)
    gxs = None if goal_x is None else np.asarray(goal_x, dtype=float).reshape(-1, 3)
    P = len(cp)
    u = np.zeros((P, 3))
    mods: list[PointModulation] = []
    active = np.zeros(P, dtype=bool)
    clearance = math.inf
    for i, c in enumerate(cp.layout):
        u[i] = cp.J[i] @ th0
        pm = modulate_point(cp.p[i], u[i], obstacles, hand_radius if c.hand else link_radius, c.hand,
                            margin=margin, influence=influence, tick=tick,
                            goal=None if (gxs is None or not c.hand) else gxs[c.effector],
                            approach_radius=approach_radius, approach_angle=approach_angle,
                            contact="auto" if approach_contacts is None else approach_contacts[c.effector])
        mods.append(pm)
        active[i] = pm.active
        clearance = min(clearance, pm.min_delta)
    if not solve or not np.any(active):
        return AvoidResult(th0.copy(), th0.copy(), cp, u, tuple(mods), active, clearance, False)
    n = th0.size
    S = np.zeros((n, n))
    s = np.zeros(n)
    for ia in np.flatnonzero(active):
        jc = cp.J[ia]
        S = S + jc.T @ jc
        s = s + jc.T @ mods[ia].u_mod
    a2 = np.asarray(A, dtype=float) + gain * S
    b2 = np.asarray(b, dtype=float) + gain * s
    dth = scipy.linalg.cho_solve(scipy.linalg.cho_factor(a2, lower=True, check_finite=True), b2)
    return AvoidResult(dth, th0.copy(), cp, u, tuple(mods), active, clearance, True)
