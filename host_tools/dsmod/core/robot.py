"""Robot descriptions: trees of revolute joints, forward kinematics and the position Jacobian.

The description file (``hoap2.json`` in the package data folder ``dsmod/core/robots``, found by
``importlib.resources``: a checkout and an installed package have it alike) is the single source of truth:
the Python tools read it, the exporter writes it into the parameter blob, the simulator reads it with its
own (Eigen) kinematics.
The composition rule is that of docs/numerics.md §4.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Robot", "load_robot", "ROBOT_FILE", "rotation"]

# A path on disk (the simulator reads it too): dsmod is installed as files, never run from a zip archive.
ROBOT_FILE = Path(str(resources.files("dsmod.core") / "robots" / "hoap2.json"))
_FORMAT = "dsmod-robot-1"


def rotation(axis: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues rotation about a unit ``axis`` (3,) by ``angle`` (...,) → (..., 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    kx, ky, kz = axis
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


@dataclass(frozen=True)
class Robot:
    """A tree of revolute joints with point end-effectors (see docs/numerics.md §4)."""

    name: str
    joint_names: tuple[str, ...]
    parents: NDArray[np.int64]  # (n,), -1 = base
    translations: NDArray[np.float64]  # (n, 3)
    axes: NDArray[np.float64]  # (n, 3), unit
    lower: NDArray[np.float64]  # (n,)
    upper: NDArray[np.float64]  # (n,)
    vmax: NDArray[np.float64]  # (n,) rad/s
    effector_names: tuple[str, ...]
    effector_joints: NDArray[np.int64]  # (E,)
    tips: NDArray[np.float64]  # (E, 3)
    rest: NDArray[np.float64]  # (n,)
    limit_margin: float = 0.01
    description: dict = field(default_factory=dict, compare=False, repr=False)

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
        axes = np.array([j["axis"] for j in joints], dtype=float)
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"robot {name!r}: zero joint axis")
        effs = d.get("effectors", [])
        ej = np.array([int(e["joint"]) for e in effs], dtype=np.int64).reshape(-1)
        if np.any((ej < 0) | (ej >= n)):
            raise ValueError(f"robot {name!r}: end-effector on a joint that does not exist")
        lower = np.array([j["lower"] for j in joints], dtype=float)
        upper = np.array([j["upper"] for j in joints], dtype=float)
        margin = float(d.get("limit_margin", 0.01))
        if np.any(upper - lower <= 2 * margin):
            raise ValueError(f"robot {name!r}: joint range narrower than twice the limit margin")
        return cls(
            name=name,
            joint_names=tuple(j["name"] for j in joints),
            parents=parents,
            translations=np.array([j["translation"] for j in joints], dtype=float).reshape(n, 3),
            axes=axes / norms[:, None],
            lower=lower,
            upper=upper,
            vmax=np.array([j.get("vmax", 5.0) for j in joints], dtype=float),
            effector_names=tuple(e["name"] for e in effs),
            effector_joints=ej,
            tips=np.array([e["tip"] for e in effs], dtype=float).reshape(-1, 3),
            rest=np.array(d.get("rest", [0.0] * n), dtype=float),
            limit_margin=margin,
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
    file ``path``; ``name`` may also be ``FILE.json:NAME``."""
    if isinstance(name, Robot):
        return name
    name = str(name)
    if path is None and ":" in name and name.split(":", 1)[0].endswith(".json"):
        path, name = name.split(":", 1)
    p = Path(path) if path is not None else ROBOT_FILE
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: robot description file not found") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if doc.get("format") != _FORMAT:
        raise ValueError(f"{p}: not a dsmod robot description (format {doc.get('format')!r})")
    robots = doc.get("robots", {})
    if name not in robots:
        raise ValueError(f"unknown robot {name!r}; {p.name} has: {', '.join(sorted(robots))}")
    return Robot.from_dict(name, robots[name])
