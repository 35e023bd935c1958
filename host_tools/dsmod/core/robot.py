"""Robot descriptions: trees of revolute joints, forward kinematics and the position Jacobian.

The description file (``hoap2.json`` in the package data folder ``dsmod/core/robots``, found by
``importlib.resources``: a checkout and an installed package have it alike) is the single source of truth:
the Python tools read it, the exporter writes it into the parameter blob, the simulator reads it with its
own (Eigen) kinematics.
The composition rule is that of docs/numerics.md §4.

Joint frames are general, as in URDF: a joint's ``translation`` (its origin in the parent joint's frame) may
be followed by a fixed rotation ``rpy`` (roll, pitch, yaw about the fixed x, y, z axes: R = Rz·Ry·Rx), and
its ``axis`` is then a unit vector in that rotated frame; an end-effector's ``tip`` is the origin of its tool
frame in its joint's frame, ``rpy`` that frame's orientation. At load every fixed rotation is folded into
the arrays the kinematics, the exporter and the firmware use (``translations``, ``axes``, ``tips``: joint
frames aligned with the base at the zero posture, docs/numerics.md §4), so positions and the Jacobian need
no rotation beyond the joints' own; :meth:`Robot.joint_rotations` gives the full frame orientations.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Robot", "load_robot", "ROBOT_FILE", "rotation", "rpy_matrix", "QUARTER_TURN_TOL", "FORMAT",
           "DEFAULT_VMAX"]

# A path on disk (the simulator reads it too): dsmod is installed as files, never run from a zip archive.
ROBOT_FILE = Path(str(resources.files("dsmod.core") / "robots" / "hoap2.json"))
FORMAT = "dsmod-robot-1"
DEFAULT_VMAX = 5.0  # rad/s: the velocity limit of a joint whose description gives none
# An rpy angle this close (rad) to a multiple of π/2 is taken as that multiple: exact sines and cosines 0, ±1,
# so that the folded axes of e.g. a URDF with rpy="1.5707963267948966 0 0" are exact coordinate axes (the
# firmware's fast path) and the folded offsets keep their exact zeros.
QUARTER_TURN_TOL = 1e-12


def rotation(axis: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues rotation about a unit ``axis`` (3,) by ``angle`` (...,) → (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    kx, ky, kz = axis
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _sin_cos(angle: float) -> tuple[float, float]:
    quarter = round(angle / (0.5 * np.pi))
    if abs(angle - quarter * 0.5 * np.pi) < QUARTER_TURN_TOL:
        return ((0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0))[quarter % 4]
    return float(np.sin(angle)), float(np.cos(angle))


def rpy_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """URDF's fixed-axis roll-pitch-yaw rotation Rz(yaw)·Ry(pitch)·Rx(roll) (3, 3); angles within
    ``QUARTER_TURN_TOL`` of a multiple of π/2 give exact entries."""
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=float).reshape(3))
    sr, cr = _sin_cos(r)
    sp, cp = _sin_cos(p)
    sy, cy = _sin_cos(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _vec3(v: object, what: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} is not a finite 3-vector")
    return a


@dataclass(frozen=True)
class Robot:
    """A tree of revolute joints with point end-effectors (see docs/numerics.md §4). ``translations``,
    ``axes`` and ``tips`` are in the zero-posture-aligned frames (the description's fixed rotations folded
    in); ``frame_rotations`` (n, 3, 3) are those fixed rotations accumulated (the orientation of each joint
    frame at the zero posture), ``tool_rotations`` (E, 3, 3) the tool frames' orientations at zero."""

    name: str
    joint_names: tuple[str, ...]
    parents: NDArray[np.int64]  # (n,), -1 = base
    translations: NDArray[np.float64]  # (n, 3), folded
    axes: NDArray[np.float64]  # (n, 3), unit, folded
    lower: NDArray[np.float64]  # (n,)
    upper: NDArray[np.float64]  # (n,)
    vmax: NDArray[np.float64]  # (n,) rad/s
    effector_names: tuple[str, ...]
    effector_joints: NDArray[np.int64]  # (E,)
    tips: NDArray[np.float64]  # (E, 3), folded
    rest: NDArray[np.float64]  # (n,)
    limit_margin: float = 0.01
    frame_rotations: NDArray[np.float64] | None = field(default=None, compare=False, repr=False)
    tool_rotations: NDArray[np.float64] | None = field(default=None, compare=False, repr=False)
    description: dict = field(default_factory=dict, compare=False, repr=False)

    def __repr__(self) -> str:
        """One line: name, joints, end-effectors (no arrays)."""
        return (f"Robot({self.name!r}, {self.n_joints} joints ({', '.join(self.joint_names)}), "
                f"{self.n_effectors} end-effector(s) ({', '.join(self.effector_names)}), m={self.m})")

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_effectors(self) -> int:
        return len(self.effector_names)

    @property
    def m(self) -> int:
        """Task-space dimension: 3 per end-effector."""
        return 3 * self.n_effectors

    @classmethod
    def from_dict(cls, name: str, d: dict) -> Robot:
        joints = d["joints"]
        n = len(joints)
        if n == 0:
            raise ValueError(f"robot {name!r}: no joints")
        parents = np.array([int(j["parent"]) for j in joints], dtype=np.int64)
        for i, p in enumerate(parents):
            if not -1 <= p < i:
                raise ValueError(f"robot {name!r}: joint {i} has parent {p}; parents must precede children")
        local_axes = np.array([_vec3(j["axis"], f"robot {name!r}: joint {i} axis") for i, j in enumerate(joints)])
        norms = np.linalg.norm(local_axes, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"robot {name!r}: zero joint axis")
        # fold the fixed rotations: Q_i = Q_p · F_i; trans'_i = Q_p · trans_i, axis'_i = Q_i · axis_i
        fixed = np.empty((n, 3, 3))
        trans = np.empty((n, 3))
        axes = np.empty((n, 3))
        for i, j in enumerate(joints):
            qp = np.eye(3) if parents[i] < 0 else fixed[parents[i]]
            t = _vec3(j["translation"], f"robot {name!r}: joint {i} translation")
            fixed[i] = qp @ rpy_matrix(_vec3(j["rpy"], f"robot {name!r}: joint {i} rpy")) if "rpy" in j else qp
            trans[i] = qp @ t
            axes[i] = fixed[i] @ (local_axes[i] / norms[i])
        effs = d.get("effectors", [])
        ej = np.array([int(e["joint"]) for e in effs], dtype=np.int64).reshape(-1)
        if np.any((ej < 0) | (ej >= n)):
            raise ValueError(f"robot {name!r}: end-effector on a joint that does not exist")
        tips = np.array([fixed[j] @ _vec3(e["tip"], f"robot {name!r}: end-effector {e.get('name')!r} tip")
                         for e, j in zip(effs, ej, strict=True)]).reshape(-1, 3)
        tools = np.array([fixed[j] @ rpy_matrix(_vec3(e["rpy"], f"robot {name!r}: end-effector rpy"))
                          if "rpy" in e else fixed[j] for e, j in zip(effs, ej, strict=True)]).reshape(-1, 3, 3)
        lower = np.array([j["lower"] for j in joints], dtype=float)
        upper = np.array([j["upper"] for j in joints], dtype=float)
        margin = float(d.get("limit_margin", 0.01))
        if np.any(upper - lower <= 2 * margin):
            raise ValueError(f"robot {name!r}: joint range narrower than twice the limit margin")
        return cls(
            name=name,
            joint_names=tuple(j["name"] for j in joints),
            parents=parents,
            translations=trans,
            axes=axes,
            lower=lower,
            upper=upper,
            vmax=np.array([j.get("vmax", DEFAULT_VMAX) for j in joints], dtype=float),
            effector_names=tuple(e["name"] for e in effs),
            effector_joints=ej,
            tips=tips,
            rest=np.array(d.get("rest", [0.0] * n), dtype=float),
            limit_margin=margin,
            frame_rotations=fixed,
            tool_rotations=tools,
            description=d,
        )

    def to_json(self) -> str:
        """The description this robot was made from, as JSON (stored inside model files)."""
        return json.dumps({"name": self.name, "robot": self.description}, sort_keys=True)

    @classmethod
    def from_json(cls, s: str) -> Robot:
        d = json.loads(s)
        return cls.from_dict(d["name"], d["robot"])

    # ---- kinematics -----------------------------------------------------------------------------
    def frames(self, theta: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """Joint frames for postures ``theta`` (..., n): origins (..., n, 3), world axes (..., n, 3),
        rotations (..., n, 3, 3)."""
        th = np.asarray(theta, dtype=float)
        if th.shape[-1] != self.n_joints:
            raise ValueError(f"robot {self.name!r} has {self.n_joints} joints, got {th.shape[-1]} angles")
        batch = th.shape[:-1]
        n = self.n_joints
        origins = np.empty(batch + (n, 3))
        waxes = np.empty(batch + (n, 3))
        rots = np.empty(batch + (n, 3, 3))
        eye = np.broadcast_to(np.eye(3), batch + (3, 3))
        zero = np.zeros(batch + (3,))
        for i in range(n):
            p = self.parents[i]
            rp = eye if p < 0 else rots[..., p, :, :]
            op = zero if p < 0 else origins[..., p, :]
            origins[..., i, :] = op + rp @ self.translations[i]
            waxes[..., i, :] = rp @ self.axes[i]
            rots[..., i, :, :] = rp @ rotation(self.axes[i], th[..., i])
        return origins, waxes, rots

    def joint_rotations(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Orientation of every joint frame as the description defines it (fixed rotations included)
        (..., n, 3, 3): R_i · Q_i with R_i of :meth:`frames`."""
        _, _, rots = self.frames(theta)
        q = np.broadcast_to(np.eye(3), (self.n_joints, 3, 3)) if self.frame_rotations is None else self.frame_rotations
        return rots @ q

    def tool_poses(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Tool frames: positions (..., E, 3) and orientations (..., E, 3, 3)."""
        origins, _, rots = self.frames(theta)
        q = np.broadcast_to(np.eye(3), (self.n_effectors, 3, 3)) if self.tool_rotations is None else self.tool_rotations
        pos = np.stack([origins[..., j, :] + rots[..., j, :, :] @ self.tips[e]
                        for e, j in enumerate(self.effector_joints)], axis=-2)
        rot = np.stack([rots[..., j, :, :] @ q[e] for e, j in enumerate(self.effector_joints)], axis=-3)
        return pos, rot

    def fk(self, theta: ArrayLike) -> NDArray[np.float64]:
        """End-effector positions x (..., 3E) for postures theta (..., n)."""
        origins, _, rots = self.frames(theta)
        out = [origins[..., j, :] + rots[..., j, :, :] @ self.tips[e] for e, j in enumerate(self.effector_joints)]
        if not out:
            return np.zeros(np.shape(theta)[:-1] + (0,))
        return np.concatenate(out, axis=-1)

    def ancestors(self, joint: int) -> list[int]:
        """``joint`` and every joint above it."""
        out = []
        j = int(joint)
        while j >= 0:
            out.append(j)
            j = int(self.parents[j])
        return out

    def jacobian(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Position Jacobian (..., 3E, n): column i for effector e is a_i × (p_e − o_i) if i is an ancestor."""
        origins, waxes, rots = self.frames(theta)
        th = np.asarray(theta, dtype=float)
        jac = np.zeros(th.shape[:-1] + (self.m, self.n_joints))
        for e, j in enumerate(self.effector_joints):
            pe = origins[..., j, :] + rots[..., j, :, :] @ self.tips[e]
            for i in self.ancestors(int(j)):
                jac[..., 3 * e : 3 * e + 3, i] = np.cross(waxes[..., i, :], pe - origins[..., i, :])
        return jac

    def reach(self) -> NDArray[np.float64]:
        """Per end-effector, an upper bound of its distance from the base origin over every posture: the
        lengths of the translations along its chain plus its tip offset (rotations preserve lengths). A
        point farther away is out of reach whatever the joints do."""
        out = np.zeros(self.n_effectors)
        for e, j in enumerate(self.effector_joints):
            out[e] = float(np.linalg.norm(self.tips[e])) + sum(
                float(np.linalg.norm(self.translations[i])) for i in self.ancestors(int(j)))
        return out

    def clamp(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Clamp to the joint limits shrunk by the limit margin."""
        return np.clip(np.asarray(theta, dtype=float), self.lower + self.limit_margin, self.upper - self.limit_margin)


def load_robot(name: str | Path | Robot = "hoap2", path: str | Path | None = None) -> Robot:
    """Load a robot by name from the shipped description file (``hoap2``, ``hoap2_bimanual``), or from a
    file ``path``; ``name`` may also be ``FILE.json:NAME``, or ``FILE.json`` for a file with one robot
    (as ``dsmod robot import`` writes)."""
    if isinstance(name, Robot):
        return name
    name = str(name)
    if path is None and ":" in name and name.split(":", 1)[0].endswith(".json"):
        path, name = name.split(":", 1)
    sole = path is None and name.endswith(".json")
    if sole:
        path = name
    p = Path(path) if path is not None else ROBOT_FILE
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: robot description file not found") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if doc.get("format") != FORMAT:
        raise ValueError(f"{p}: not a dsmod robot description (format {doc.get('format')!r})")
    robots = doc.get("robots", {})
    if sole:
        if len(robots) != 1:
            raise ValueError(f"{p}: has {len(robots)} robots ({', '.join(sorted(robots))}); name one as {p}:NAME")
        name = str(next(iter(robots)))
    if name not in robots:
        raise ValueError(f"unknown robot {name!r}; {p.name} has: {', '.join(sorted(robots))}")
    return Robot.from_dict(name, robots[name])
