"""Scripted teachers of the skills that follow the bucket grasp in a chain (docs/repertoire.md): the same
kind of kinesthetic teacher as :func:`~dsmod.loop.teacher.teach_bucket` (the left hand through Cartesian
via-points as overlapping minimum-jerk sub-movements, damped least-squares IK per sample seeded at the
previous sample, the waist moved little), with natural variability from a seeded generator.

* :func:`teach_lift_place` — "lift the bucket 10 cm and carry it to a place on the table": from the grasp at
  the handle, straight up by :data:`LIFT`, over the place, down until the handle is at the place (the bucket
  stands on the table again).
* :func:`teach_retreat` — "release and retreat": from the handle at the place, up by :data:`RETREAT_LIFT`
  (clear of the bar), then back to the hand's rest position.

Every demonstration starts at a posture the previous skill ends at: the IK posture of the handle (seeded at
the bucket teacher's final posture), jittered as a teacher's hand would be.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.demos import Demonstration
from ..core.robot import Robot, load_robot
from .teacher import HANDLE, _ik_along, _superpose, bucket_trajectory, dls_ik, plan_bucket

__all__ = ["LIFT", "PLACE", "RETREAT_LIFT", "grasp_posture", "teach_lift_place", "teach_retreat"]

PLACE = (0.10, 0.06, -0.03)  # chest frame, m: where the handle ends when the bucket stands at its place
LIFT = 0.10  # m: how high the bucket is lifted on its way
RETREAT_LIFT = 0.05  # m: how far the hand rises off the bar before it goes back
_WEIGHTS = np.array([0.25, 1.0, 1.0, 1.0, 1.0])  # a teacher moves the waist little


def grasp_posture(robot: Robot | str = "hoap2", handle: ArrayLike = HANDLE) -> NDArray[np.float64]:
    """The posture of the hand at ``handle``: IK seeded at the final posture of a bucket demonstration
    (seed 0 of the bucket teacher), as the grasp skill ends there."""
    rob = load_robot(robot)
    _, theta = bucket_trajectory(plan_bucket(np.random.default_rng(0), HANDLE, rob, handle_jitter=0.0), 0.01, rob)
    h = np.asarray(handle, dtype=float)
    th, res = dls_ik(rob, h, theta[-1], weights=_WEIGHTS, iters=200, tol=1e-10)
    if res > 1e-4:
        raise ValueError(f"grasp posture: handle ({', '.join(f'{v:g}' for v in h)}) unreachable ({res:.3g} m)")
    return th


def _demo(rob: Robot, start: NDArray[np.float64], points: NDArray[np.float64], windows: NDArray[np.float64],
          duration: float, tick: float, what: str, source: str) -> Demonstration:
    n_samples = int(round(duration / tick)) + 1
    t = np.arange(n_samples, dtype=np.float64) * tick
    path = _superpose(t / t[-1], rob.fk(start)[:3], points, windows)
    theta = _ik_along(rob, path, start, _WEIGHTS, 1e-3, what)
    return Demonstration(t, theta, rob.fk(theta), source=source)


def _windows(rng: np.random.Generator, base: list[list[float]]) -> NDArray[np.float64]:
    w = np.array(base) + rng.normal(0.0, 0.025, (len(base), 2))
    w[0, 0], w[-1, 1] = 0.0, 1.0
    return np.clip(w, 0.0, 1.0)


def teach_lift_place(n_demos: int = 6, seed: int = 0, handle: ArrayLike = HANDLE, place: ArrayLike = PLACE,
                     tick: float = 0.01, robot: Robot | str = "hoap2", jitter: float = 0.005) -> list[Demonstration]:
    """``n_demos`` demonstrations of lifting the grasped bucket by :data:`LIFT` and setting it down with its
    handle at ``place``: start at the grasp posture of a handle jittered by ``jitter`` m, via-points above the
    handle, above the place, and the place (jittered likewise), durations ≈2.2–2.8 s."""
    rob = load_robot(robot)
    rng = np.random.default_rng(seed)
    h0, p0 = np.asarray(handle, dtype=float), np.asarray(place, dtype=float)
    seed_posture = grasp_posture(rob, h0)
    out = []
    for i in range(n_demos):
        h = h0 + np.clip(rng.normal(0.0, jitter, 3) * [1.0, 1.0, 0.3], -2.5 * jitter, 2.5 * jitter)
        start, _ = dls_ik(rob, h, seed_posture, weights=_WEIGHTS, iters=100, tol=1e-10)
        p = p0 + np.clip(rng.normal(0.0, jitter, 3) * [1.0, 1.0, 0.3], -2.5 * jitter, 2.5 * jitter)
        up = rob.fk(start)[:3] + [rng.normal(0.0, 0.003), rng.normal(0.0, 0.003), LIFT + rng.normal(0.0, 0.004)]
        over = p + [rng.normal(0.0, 0.003), rng.normal(0.0, 0.003), LIFT + rng.normal(0.0, 0.004)]
        points = np.vstack([up, over, p])
        windows = _windows(rng, [[0.0, 0.40], [0.28, 0.72], [0.60, 1.0]])
        duration = float(np.clip(rng.normal(2.5, 0.15), 2.2, 2.8))
        out.append(_demo(rob, start, points, windows, duration, tick, "lift-and-place teacher: hand path",
                         f"teach_lift_place(seed={seed})[{i}]"))
    return out


def teach_retreat(n_demos: int = 6, seed: int = 0, place: ArrayLike = PLACE, tick: float = 0.01,
                  robot: Robot | str = "hoap2", jitter: float = 0.005) -> list[Demonstration]:
    """``n_demos`` demonstrations of letting go of the handle at ``place`` and going back: start at the
    grasp posture of the place (jittered by ``jitter`` m), up by :data:`RETREAT_LIFT`, then to the hand's
    rest position (jittered), durations ≈1.8–2.4 s."""
    rob = load_robot(robot)
    rng = np.random.default_rng(seed)
    p0 = np.asarray(place, dtype=float)
    seed_posture = grasp_posture(rob, p0)
    rest_x = rob.fk(rob.rest)[:3]
    out = []
    for i in range(n_demos):
        p = p0 + np.clip(rng.normal(0.0, jitter, 3) * [1.0, 1.0, 0.3], -2.5 * jitter, 2.5 * jitter)
        start, _ = dls_ik(rob, p, seed_posture, weights=_WEIGHTS, iters=100, tol=1e-10)
        up = rob.fk(start)[:3] + [rng.normal(0.0, 0.002), rng.normal(0.0, 0.002),
                                   RETREAT_LIFT + rng.normal(0.0, 0.003)]
        back = rest_x + np.clip(rng.normal(0.0, 0.01, 3), -0.025, 0.025)
        points = np.vstack([up, back])
        windows = _windows(rng, [[0.0, 0.45], [0.30, 1.0]])
        duration = float(np.clip(rng.normal(2.1, 0.15), 1.8, 2.4))
        out.append(_demo(rob, start, points, windows, duration, tick, "retreat teacher: hand path",
                         f"teach_retreat(seed={seed})[{i}]"))
    return out
