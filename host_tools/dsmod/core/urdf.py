"""URDF import: the revolute chains from a root link to one or two tip links, as a dsmod robot description.

The URDF is read with ``urdf_parser_py`` (the ROS project's own URDF parser on PyPI: the URDF elements as
the specification defines them, with no mesh or scene-graph machinery; its dependencies are lxml and
PyYAML). The joints on the paths root → tips are kept, each once (two tips may share a trunk, e.g. a
waist), ordered so that every parent precedes its children (depth-first from the root, tips in the order
given). Fixed joints are folded into the next movable joint's origin or into the tip's tool frame;
``continuous`` joints get the limits ±``CONTINUOUS_LIMIT`` (the runtime clamps every joint); ``prismatic``,
``planar`` and ``floating`` joints and ``mimic`` joints on a path are rejected, and so are descriptions the
firmware cannot run (more than ``MAX_JOINTS`` joints or ``MAX_EFFECTORS`` tips). Velocity limits come from
``<limit velocity>`` (``DEFAULT_VMAX`` where it is absent or 0).

The description keeps URDF's frames: per joint ``translation`` (origin xyz) + ``rpy`` (origin rpy, the
folded fixed joints composed in) + ``axis`` (in the joint frame); per tip ``tip`` + ``rpy`` (the tool frame
in the last joint's frame). dsmod.core.robot folds the rotations at load (docs/numerics.md §4).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .limits import MAX_EFFECTORS, MAX_JOINTS
from .robot import DEFAULT_VMAX, FORMAT, Robot, rpy_matrix

__all__ = ["import_urdf", "urdf_description", "write_description", "matrix_rpy", "CONTINUOUS_LIMIT"]

CONTINUOUS_LIMIT = 2.0 * np.pi  # rad: the limits a continuous joint gets (one turn either way)
_MOVABLE = ("revolute", "continuous")


def matrix_rpy(r: NDArray[np.float64]) -> list[float]:
    """Roll, pitch, yaw of a rotation matrix (the inverse of :func:`dsmod.core.robot.rpy_matrix`); at
    pitch ±π/2 the yaw is taken 0."""
    cp = float(np.hypot(r[0, 0], r[1, 0]))
    pitch = float(np.arctan2(-r[2, 0], cp))
    if cp > 1e-12:
        return [float(np.arctan2(r[2, 1], r[2, 2])), pitch, float(np.arctan2(r[1, 0], r[0, 0]))]
    # gimbal lock: R = Rz(y)·Ry(±π/2)·Rx(r) depends on r ∓ y only; y = 0
    return [float(np.arctan2(-r[1, 2], r[1, 1])), pitch, 0.0]


def _pose(joint: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotation and translation of a URDF joint's origin (identity where it has none)."""
    o = joint.origin
    xyz = np.zeros(3) if o is None or o.xyz is None else np.asarray(o.xyz, dtype=float)
    rpy = np.zeros(3) if o is None or o.rpy is None else np.asarray(o.rpy, dtype=float)
    if xyz.shape != (3,) or rpy.shape != (3,) or not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise ValueError(f"joint {joint.name!r}: origin is not two finite 3-vectors")
    return rpy_matrix(rpy), xyz


def _parse(text: str, source: str) -> Any:
    try:
        from urdf_parser_py.urdf import URDF
    except ImportError:  # pragma: no cover - a declared dependency
        raise ValueError("URDF import needs the package urdf-parser-py (pip install urdf-parser-py)") from None
    try:
        return URDF.from_xml_string(text.encode())
    except Exception as exc:  # the parser raises lxml, KeyError, AssertionError, ... on malformed input
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{source}: not a readable URDF ({msg})") from None


def urdf_description(text: str, root: str, tips: Sequence[str], source: str = "URDF",
                     rest: Sequence[float] | None = None, limit_margin: float = 0.01) -> dict:
    """The dsmod robot description (a dict, as in a description file's ``robots`` entry) of the chains
    ``root`` → each of ``tips`` of the URDF ``text``; ValueError in one line for anything it cannot keep."""
    tips = list(tips)
    if not tips:
        raise ValueError(f"{source}: no tip link given")
    if len(tips) > MAX_EFFECTORS:
        raise ValueError(f"{source}: {len(tips)} tip links; the firmware takes at most {MAX_EFFECTORS} end-effectors "
                         "(DSM_MAX_EFFECTORS)")
    if len(set(tips)) != len(tips):
        raise ValueError(f"{source}: a tip link is named twice")
    urdf = _parse(text, source)
    links = {link.name for link in urdf.links}
    by_child = {j.child: j for j in urdf.joints}
    for name in [root, *tips]:
        if name not in links:
            raise ValueError(f"{source}: no link {name!r} (links: {', '.join(sorted(links))})")
    # path root → tip, as a list of URDF joints
    paths: list[list[Any]] = []
    for tip in tips:
        path: list[Any] = []
        link = tip
        while link != root:
            if link not in by_child:
                raise ValueError(f"{source}: link {tip!r} does not hang from {root!r}")
            j = by_child[link]
            path.append(j)
            link = j.parent
        paths.append(path[::-1])
    for path in paths:
        for j in path:
            if j.type not in _MOVABLE and j.type != "fixed":
                raise ValueError(f"{source}: joint {j.name!r} is {j.type}; dsmod takes revolute and continuous "
                                 "joints (fixed ones are folded in)")
            if j.mimic is not None and j.type != "fixed":
                raise ValueError(f"{source}: joint {j.name!r} mimics {j.mimic.joint!r}; mimic joints are not "
                                 "supported")
    # the tree of movable joints: index order = first appearance along the paths (parents first)
    index: dict[str, int] = {}
    joints: list[dict] = []
    effectors: list[dict] = []
    for tip, path in zip(tips, paths, strict=True):
        parent = -1
        acc_r, acc_t = np.eye(3), np.zeros(3)  # fixed joints since the last movable one
        for j in path:
            r, t = _pose(j)
            if j.type == "fixed":
                acc_r, acc_t = acc_r @ r, acc_t + acc_r @ t
                continue
            if j.name in index:  # shared trunk, already taken from an earlier tip's path
                parent = index[j.name]
                acc_r, acc_t = np.eye(3), np.zeros(3)
                continue
            joints.append(_joint_entry(j, parent, acc_r @ r, acc_t + acc_r @ t, source))
            index[j.name] = parent = len(joints) - 1
            acc_r, acc_t = np.eye(3), np.zeros(3)
        if parent < 0:
            raise ValueError(f"{source}: no revolute joint between {root!r} and {tip!r}")
        effectors.append({"name": tip, "joint": parent, "tip": [float(v) for v in acc_t],
                          "rpy": matrix_rpy(acc_r)})
    if len(joints) > MAX_JOINTS:
        raise ValueError(f"{source}: {len(joints)} joints from {root!r} to the tips; the firmware takes at most "
                         f"{MAX_JOINTS} (DSM_MAX_JOINTS)")
    lower = np.array([j["lower"] for j in joints])
    upper = np.array([j["upper"] for j in joints])
    if rest is None:
        rest_v = np.clip(0.0, lower + limit_margin, upper - limit_margin)
    else:
        rest_v = np.asarray(rest, dtype=float)
        if rest_v.shape != (len(joints),):
            raise ValueError(f"{source}: rest posture has {rest_v.size} angles, the chains have {len(joints)} joints")
    desc = {"description": f"imported from {source}: {root} -> {', '.join(tips)} ({len(joints)} joints)",
            "joints": joints, "effectors": effectors, "rest": [float(v) for v in rest_v],
            "limit_margin": float(limit_margin)}
    Robot.from_dict(urdf.name or "robot", desc)  # the checks of the loader
    return desc


def _joint_entry(j: Any, parent: int, r: NDArray[np.float64], t: NDArray[np.float64], source: str) -> dict:
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=float)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
        raise ValueError(f"{source}: joint {j.name!r} has no usable axis")
    lim = j.limit
    if j.type == "continuous":
        lower, upper = -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT
    else:
        if lim is None or lim.lower is None or lim.upper is None:
            raise ValueError(f"{source}: revolute joint {j.name!r} has no <limit lower upper>")
        lower, upper = float(lim.lower), float(lim.upper)
        if not (np.isfinite(lower) and np.isfinite(upper) and upper > lower):
            raise ValueError(f"{source}: joint {j.name!r} has limits [{lower:g}, {upper:g}]")
    vel = None if lim is None or lim.velocity is None else float(lim.velocity)
    vmax = vel if vel is not None and np.isfinite(vel) and vel > 0 else DEFAULT_VMAX
    return {"name": j.name, "parent": parent, "translation": [float(v) for v in t], "rpy": matrix_rpy(r),
            "axis": [float(v) for v in axis / np.linalg.norm(axis)], "lower": lower, "upper": upper, "vmax": vmax}


def write_description(desc: dict, name: str, output: str | Path, source: str = "") -> Path:
    """Write one robot ``name`` as a description file (format dsmod-robot-1) at ``output``."""
    doc = {"format": FORMAT, "source": source, "robots": {name: desc}}
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    return out


def import_urdf(path: str | Path, root: str, tips: Sequence[str], name: str | None = None,
                output: str | Path | None = None, rest: Sequence[float] | None = None,
                limit_margin: float = 0.01) -> Robot:
    """Import the chains ``root`` → ``tips`` of the URDF file ``path`` as a :class:`Robot` (named ``name``,
    default the URDF's robot name); with ``output`` also write its description file."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ValueError(f"{p}: URDF file not found") from None
    desc = urdf_description(text, root, tips, source=p.name, rest=rest, limit_margin=limit_margin)
    if name is None:
        name = _parse(text, p.name).name or p.stem
    if output is not None:
        rest_arg = "" if rest is None else " --rest " + ",".join(f"{float(v):g}" for v in rest)
        write_description(desc, name, output, source=f"dsmod robot import {p.name} --root {root} --tips "
                          f"{','.join(tips)}{rest_arg}")
    return Robot.from_dict(name, desc)
