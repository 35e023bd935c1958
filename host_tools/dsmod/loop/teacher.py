"""Scripted teachers: synthetic, human-like demonstrations with a fixed seed.

* :func:`teach_bucket` — the Hoap2 bucket task of docs/design.md ("Bucket scene"): a kinesthetic teacher that
  moves the left *hand* through Cartesian via-points (start near the rest posture → lift above the rim →
  over the handle → down onto the handle), as a superposition of overlapping minimum-jerk sub-movements
  (the timing of human reaching), with damped least-squares IK per sample seeded at the previous sample,
  joints clamped to their limits. :func:`bucket_trajectory` is the per-demonstration joint trajectory
  generator (for driving the simulator in passive mode).
* :func:`teach_reach` — a reach from above for any robot with one end-effector (e.g. an imported 7-DOF arm):
  the hand goes from near the rest posture to above the target, then down onto it (two overlapping
  minimum-jerk sub-movements), by the same per-sample damped least-squares IK, every joint weighted alike.
* :func:`teach_tray` — the two-arm task on the 9-DOF Hoap2 (waist + both arms): both hands rise above the two
  handles of a tray and come down onto them together (per-hand minimum-jerk sub-movements, slightly
  different timing per hand), one damped least-squares IK for both hands and the shared waist per sample.
* :func:`teach_paper1d` — the paper's 1-D example (Fig. 4): one free state from 0 to 1 with two velocity peaks.
* :func:`teach_shape2d` — handwriting-like 2-D shapes (``"s"``, ``"loop"``), joint-only n = 2.
* :func:`make_shipped_sets` writes the sets shipped under ``data/demos/``.

Variability comes from a ``numpy.random.Generator`` seeded with ``seed``: same seed, same demonstrations, bit
for bit on one machine. On another kind of CPU the kinematics and IK (numpy's sin and cos, OpenBLAS's matrix
kernels, libm) round differently in the last bits: the joint angles agree to about 1e-15 rad (tests/cpu_kinds.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.demos import Demonstration, save_demos_csv
from ..core.robot import Robot, load_robot

__all__ = [
    "minimum_jerk",
    "BucketPlan",
    "plan_bucket",
    "bucket_trajectory",
    "teach_bucket",
    "dls_ik",
    "bucket_clearance",
    "BucketPlace",
    "default_bucket_handle",
    "bucket_reach_residual",
    "approach_frame",
    "teacher_weights",
    "HOAP2_ROBOTS",
    "teach_reach",
    "REACH_LIFT",
    "teach_tray",
    "TRAY_CENTER",
    "TRAY_HALF_WIDTH",
    "tray_handles",
    "teach_paper1d",
    "teach_shape2d",
    "SHAPES",
    "make_shipped_sets",
    "HANDLE",
    "RIM_DROP",
    "BUCKET_RADIUS",
]

HANDLE = (0.10, 0.12, -0.03)  # chest frame, metres
RIM_DROP = 0.015  # the rim lies this far below the handle
BUCKET_RADIUS = 0.04


def minimum_jerk(s: ArrayLike) -> NDArray[np.float64]:
    """10 s³ − 15 s⁴ + 6 s⁵ on s clipped to [0, 1]."""
    u = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u))


def _superpose(tau: NDArray[np.float64], x0: NDArray[np.float64], points: NDArray[np.float64],
               windows: NDArray[np.float64]) -> NDArray[np.float64]:
    """x(τ) = x0 + Σ_i (P_i − P_{i−1}) · mj((τ − a_i)/(b_i − a_i)) with P_{−1} = x0."""
    prev = np.vstack([x0[None, :], points[:-1]])
    steps = points - prev  # (S, m)
    phase = minimum_jerk((tau[:, None] - windows[None, :, 0]) / (windows[None, :, 1] - windows[None, :, 0]))
    return x0[None, :] + phase @ steps


# ---- IK ----------------------------------------------------------------------------------------------
def dls_ik(robot: Robot, target: ArrayLike, seed_theta: ArrayLike, damping: float = 1e-2,
           weights: ArrayLike | None = None, iters: int = 50, tol: float = 1e-7) -> tuple[NDArray, float]:
    """Damped least-squares IK: θ ← clamp(θ + W Jᵀ(J W² Jᵀ + λ² I)⁻¹ r) from ``seed_theta``.

    ``weights`` (n,) scales how readily each joint moves (the teacher moves the waist little). Returns the
    posture and the final residual norm.
    """
    g = np.asarray(target, dtype=float)
    th = np.asarray(seed_theta, dtype=float).copy()
    w = np.ones(robot.n_joints) if weights is None else np.asarray(weights, dtype=float)
    res = np.inf
    for _ in range(iters):
        r = g - robot.fk(th)
        res = float(np.linalg.norm(r))
        if res < tol:
            break
        jw = robot.jacobian(th) * w[None, :]
        step = w * (jw.T @ np.linalg.solve(jw @ jw.T + damping**2 * np.eye(g.shape[0]), r))
        th = robot.clamp(th + step)
    res = float(np.linalg.norm(g - robot.fk(th)))
    return th, res


# ---- the bucket teacher ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BucketPlan:
    """One demonstration's plan: start posture, Cartesian via-points (last = handle), sub-movement time
    windows (fractions of the duration) and the duration in seconds."""

    start_theta: NDArray[np.float64]
    points: NDArray[np.float64]  # (S, 3) lift, over the handle, handle
    windows: NDArray[np.float64]  # (S, 2)
    duration: float
    handle: NDArray[np.float64]


_JOINT_WEIGHTS = np.array([0.25, 1.0, 1.0, 1.0, 1.0])  # a teacher moves the waist little
#: the shipped Hoap2 descriptions: a humanoid whose chest frame looks along +x, the bucket in front of its body
HOAP2_ROBOTS = ("hoap2", "hoap2_bimanual")


def teacher_weights(robot: Robot) -> NDArray[np.float64]:
    """How readily the bucket teacher moves each joint: the Hoap2's waist little (``_JOINT_WEIGHTS``), every
    joint of any other robot alike."""
    if robot.name == "hoap2" and robot.n_joints == len(_JOINT_WEIGHTS):
        return _JOINT_WEIGHTS
    return np.ones(robot.n_joints)


def approach_frame(robot: Robot, handle: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The horizontal directions the bucket teacher comes from: ``u``, from the robot towards the bucket (the
    Hoap2: its chest's forward axis +x; any other robot: from its base's vertical axis out to the handle),
    and ``v`` = z × u. The lift point lies on the robot's side of the bucket along −u."""
    if robot.name in HOAP2_ROBOTS:
        return np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    h = np.asarray(handle, dtype=float).reshape(3)
    d = float(np.hypot(h[0], h[1]))
    u = np.array([1.0, 0.0, 0.0]) if d < 1e-9 else np.array([h[0] / d, h[1] / d, 0.0])
    return u, np.array([-u[1], u[0], 0.0])


def plan_bucket(rng: np.random.Generator, handle: ArrayLike = HANDLE, robot: Robot | str = "hoap2",
                handle_jitter: float = 0.01, start_jitter: float = 0.05) -> BucketPlan:
    """Draw one demonstration plan with natural variability (timing, path, start posture, handle position).
    The via-points are written in the :func:`approach_frame` (u towards the bucket, v across, z up): for the
    Hoap2 u = +x, v = +y exactly, the plans it always drew."""
    rob = load_robot(robot)
    h = np.asarray(handle, dtype=float) + np.clip(rng.normal(0.0, handle_jitter, 3) * [1.0, 1.0, 0.3],
                                                   -2.5 * handle_jitter, 2.5 * handle_jitter)
    start = rob.clamp(rob.rest + np.clip(rng.normal(0.0, start_jitter, rob.n_joints) * teacher_weights(rob),
                                         -2.5 * start_jitter, 2.5 * start_jitter))
    x0 = rob.fk(start)[:3]
    u, v = approach_frame(rob, handle)
    ez = np.array([0.0, 0.0, 1.0])
    hu, hv, x0v = float(h @ u), float(h @ v), float(x0 @ v)
    # lift: on the robot's side of the bucket, outside it, above the rim
    lift_u = hu - BUCKET_RADIUS - 0.008 + rng.normal(0.0, 0.004)
    lift_v = 0.5 * (x0v + hv) + rng.normal(0.0, 0.004)
    lift = lift_u * u + lift_v * v + (h[2] + 0.022 + rng.normal(0.0, 0.003)) * ez
    over_u = hu - 0.005 + rng.normal(0.0, 0.004)
    over_v = hv + rng.normal(0.0, 0.004)
    over = over_u * u + over_v * v + (h[2] + 0.04 + rng.normal(0.0, 0.004)) * ez
    points = np.vstack([lift, over, h])
    base = np.array([[0.0, 0.42], [0.28, 0.72], [0.58, 1.0]])
    jit = rng.normal(0.0, 0.025, (3, 2))
    jit[0, 0] = 0.0
    jit[-1, 1] = 0.0
    windows = np.clip(base + jit, 0.0, 1.0)
    duration = float(np.clip(rng.normal(2.2, 0.15), 1.8, 2.6))
    return BucketPlan(start_theta=start, points=points, windows=windows, duration=duration, handle=h)


def _ik_along(rob: Robot, path: NDArray[np.float64], start: NDArray[np.float64], weights: NDArray[np.float64],
              max_residual: float, what: str) -> NDArray[np.float64]:
    """Joint trajectory (N, n) following the task path (N, m) by damped IK, each sample started from the last;
    raises naming ``what`` when the worst residual exceeds ``max_residual`` (m)."""
    theta = np.empty((path.shape[0], rob.n_joints))
    th = np.array(start, dtype=float)
    worst = 0.0
    for k in range(path.shape[0]):
        th, res = dls_ik(rob, path[k], th, weights=weights, iters=30, tol=1e-8)
        worst = max(worst, res)
        theta[k] = th
    if worst > max_residual:
        raise ValueError(f"{what} unreachable (IK residual {worst:.3g} m)")
    return theta


def bucket_trajectory(plan: BucketPlan, tick: float = 0.01, robot: Robot | str = "hoap2",
                      max_residual: float = 1e-3) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Joint trajectory of one plan: times t (L,) from 0 by ``tick`` and postures θ (L, n), by damped
    least-squares IK per sample seeded at the previous sample (the hand path is a superposition of
    minimum-jerk sub-movements through the via-points). Raises ValueError if the hand path leaves the
    reachable workspace by more than ``max_residual`` metres."""
    rob = load_robot(robot)
    n_samples = int(round(plan.duration / tick)) + 1
    t = np.arange(n_samples, dtype=np.float64) * tick
    tau = t / t[-1]
    x0 = rob.fk(plan.start_theta)[:3]
    path = _superpose(tau, x0, plan.points, plan.windows)
    return t, _ik_along(rob, path, plan.start_theta, teacher_weights(rob), max_residual,
                        "bucket teacher: hand path")


# ---- where the bucket stands, for any robot -------------------------------------------------------------
@dataclass(frozen=True)
class BucketPlace:
    """The bucket handle's place relative to the robot's base and reach: ``reach`` the horizontal distance from
    the base's vertical axis as a fraction of the arm's reach (:meth:`Robot.reach`, the bound of the loop's
    reach check), ``azimuth`` the direction about the base's z axis from +x [rad], ``height`` the handle's
    height above the base origin [m]."""

    reach: float
    azimuth: float
    height: float

    def handle(self, robot: Robot) -> NDArray[np.float64]:
        """The handle point (3,) in the robot's base frame."""
        d = self.reach * float(robot.reach()[0])
        return np.array([d * np.cos(self.azimuth), d * np.sin(self.azimuth), self.height])

    @classmethod
    def of(cls, robot: Robot, handle: ArrayLike) -> BucketPlace:
        """The place of a handle point."""
        h = np.asarray(handle, dtype=float).reshape(3)
        return cls(float(np.hypot(h[0], h[1]) / robot.reach()[0]), float(np.arctan2(h[1], h[0])), float(h[2]))


#: the default place of any robot but the Hoap2, from its hand at rest: this much of the reach farther out
#: and lower, and this much further round (counter-clockwise seen from above). Lower by 5 % of the reach, the
#: rim stays above a straight way from the hand at rest (as the Hoap2's bucket): an unmodulated reach runs into
#: the bar from the side there (measured on the Panda with --avoid off: 404 contact ticks, no grasp; the
#: modulated run grasps with -K 3 and touches the bar from the side as well with the BIC's K = 9; with the
#: avoidance on both grasp); 15 % lower, a straight reach came down onto the handle with the avoidance off too
PLACE_OUT = 0.15
PLACE_DOWN = 0.05
PLACE_TURN = float(np.radians(10.0))


def default_bucket_handle(robot: Robot | str) -> tuple[float, float, float]:
    """Where the bucket teacher demonstrates the grasp for ``robot``: the Hoap2's :data:`HANDLE`; for any
    other robot with one end-effector, in front of and below its hand at rest (:data:`PLACE_OUT`,
    :data:`PLACE_DOWN` of the reach, :data:`PLACE_TURN` round). For the shipped Panda that is (0.513, 0.090,
    0.416) m, which the teacher's IK reaches from above (:func:`bucket_reach_residual`)."""
    rob = load_robot(robot)
    if rob.name in HOAP2_ROBOTS:
        return HANDLE
    if rob.n_effectors != 1:
        raise ValueError(f"the bucket scene needs a robot with one end-effector, {rob.name!r} has "
                         f"{rob.n_effectors}")
    rest = BucketPlace.of(rob, rob.fk(rob.rest)[:3])
    reach = float(rob.reach()[0])
    place = BucketPlace(rest.reach + PLACE_OUT, rest.azimuth + PLACE_TURN, rest.height - PLACE_DOWN * reach)
    return tuple(float(v) for v in place.handle(rob))  # type: ignore[return-value]


def bucket_reach_residual(robot: Robot | str, handle: ArrayLike, lift: float = 0.04,
                          start: ArrayLike | None = None, samples: int = 40) -> float:
    """How far the teacher's IK (:func:`dls_ik`, per sample seeded at the last) stays from the way a hand
    takes onto the handle from above: from the hand at ``start`` (default rest) straight to ``lift`` above
    the handle, then down onto it; the worst residual [m] along it (below 1e-3: reachable from above)."""
    rob = load_robot(robot)
    h = np.asarray(handle, dtype=float).reshape(3)
    th = rob.rest.copy() if start is None else np.asarray(start, dtype=float)
    x0 = rob.fk(th)[:3]
    above = h + np.array([0.0, 0.0, lift])
    s = np.linspace(0.0, 1.0, samples)[:, None]
    path = np.vstack([x0 + s * (above - x0), above + s[1:] * (h - above)])
    worst = 0.0
    for x in path:
        th, res = dls_ik(rob, x, th, weights=teacher_weights(rob), iters=60, tol=1e-9)
        worst = max(worst, res)
    return worst


def bucket_clearance(x: ArrayLike, handle: ArrayLike = HANDLE, radius: float = BUCKET_RADIUS,
                     rim_drop: float = RIM_DROP) -> float:
    """Smallest height of the hand above the rim while it is over the bucket body (inf if never over it)."""
    x = np.asarray(x, dtype=float)
    h = np.asarray(handle, dtype=float)
    over = np.hypot(x[:, 0] - h[0], x[:, 1] - h[1]) < radius
    if not np.any(over):
        return float("inf")
    return float(np.min(x[over, 2] - (h[2] - rim_drop)))


def teach_bucket(n_demos: int = 6, seed: int = 0, handle: ArrayLike = HANDLE, tick: float = 0.01,
                 robot: Robot | str = "hoap2", handle_jitter: float = 0.01) -> list[Demonstration]:
    """``n_demos`` kinesthetic demonstrations of reaching the bucket handle from above (θ and x = FK(θ))."""
    rob = load_robot(robot)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        plan = plan_bucket(rng, handle, rob, handle_jitter=handle_jitter)
        t, theta = bucket_trajectory(plan, tick, rob)
        out.append(Demonstration(t, theta, rob.fk(theta), source=f"teach_bucket(seed={seed})[{i}]"))
    return out


# ---- a reach from above, any robot with one end-effector -----------------------------------------------
REACH_LIFT = 0.08  # m: how far above the target the hand passes before it comes down


def teach_reach(robot: Robot | str, target: ArrayLike, n_demos: int = 6, seed: int = 0, tick: float = 0.01,
                target_jitter: float = 0.01, start_jitter: float = 0.05,
                max_residual: float = 1e-3, progress: Callable[[str], None] | None = None) -> list[Demonstration]:
    """``n_demos`` demonstrations of reaching ``target`` (3,) from above with the robot's one end-effector:
    start posture = rest + jitter (``start_jitter`` rad, every joint), via-points above the target
    (``REACH_LIFT`` up) and the target (jittered by ``target_jitter`` m), durations ≈1.8–2.6 s; θ by
    damped least-squares IK per sample seeded at the previous one (the redundancy of a 7-DOF arm is
    resolved by the damped minimum-norm step from the posture it has). Raises ValueError if the path
    leaves the workspace by more than ``max_residual`` metres. ``progress`` gets a line per demonstration
    made (``demonstration I of N: S samples, ...``)."""
    rob = load_robot(robot)
    if rob.n_effectors != 1:
        raise ValueError(f"teach_reach: robot {rob.name!r} has {rob.n_effectors} end-effectors, needs one")
    goal = np.asarray(target, dtype=float).reshape(3)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        h = goal + np.clip(rng.normal(0.0, target_jitter, 3), -2.5 * target_jitter, 2.5 * target_jitter)
        start = rob.clamp(rob.rest + np.clip(rng.normal(0.0, start_jitter, rob.n_joints),
                                             -2.5 * start_jitter, 2.5 * start_jitter))
        x0 = rob.fk(start)
        above = h + np.array([rng.normal(0.0, 0.005), rng.normal(0.0, 0.005), REACH_LIFT + rng.normal(0.0, 0.005)])
        windows = np.clip(np.array([[0.0, 0.62], [0.42, 1.0]]) + rng.normal(0.0, 0.025, (2, 2)) * [[0, 1], [1, 0]],
                          0.0, 1.0)
        duration = float(np.clip(rng.normal(2.2, 0.15), 1.8, 2.6))
        n_samples = int(round(duration / tick)) + 1
        t = np.arange(n_samples, dtype=np.float64) * tick
        path = _superpose(t / t[-1], x0, np.vstack([above, h]), windows)
        theta = np.empty((n_samples, rob.n_joints))
        th = start.copy()
        worst = 0.0
        for k in range(n_samples):
            th, res = dls_ik(rob, path[k], th, iters=30, tol=1e-8)
            worst = max(worst, res)
            theta[k] = th
        if worst > max_residual:
            raise ValueError(f"reach teacher: hand path unreachable for robot {rob.name!r} (IK residual {worst:.3g} m)")
        out.append(Demonstration(t, theta, rob.fk(theta), source=f"teach_reach({rob.name!r}, seed={seed})[{i}]"))
        if progress is not None:
            progress(f"demonstration {i + 1} of {n_demos}: {n_samples} samples, {t[-1]:.2f} s, IK residual "
                     f"{worst:.2g} m")
    return out


# ---- the two-arm tray task -------------------------------------------------------------------------
TRAY_CENTER = (0.11, 0.0, -0.03)  # chest frame, metres: the tray's centre, its handles at y = ±TRAY_HALF_WIDTH
TRAY_HALF_WIDTH = 0.10
_TRAY_WEIGHTS = np.array([0.25] + [1.0] * 8)  # a teacher moves the waist little


def tray_handles(center: ArrayLike = TRAY_CENTER, half_width: float = TRAY_HALF_WIDTH) -> NDArray[np.float64]:
    """The two handle positions (2, 3): left (+y) then right, the order of hoap2_bimanual's hands."""
    c = np.asarray(center, dtype=float).reshape(3)
    return np.array([c + [0.0, half_width, 0.0], c - [0.0, half_width, 0.0]])


def teach_tray(n_demos: int = 6, seed: int = 0, center: ArrayLike = TRAY_CENTER, tick: float = 0.01,
               robot: Robot | str = "hoap2_bimanual", center_jitter: float = 0.01, start_jitter: float = 0.05,
               max_residual: float = 1e-3) -> list[Demonstration]:
    """``n_demos`` demonstrations of taking a tray by its two handles from above with both hands: each
    hand lifts beside and above its handle, moves over it and comes down onto it (three minimum-jerk
    sub-movements per hand, the two hands' timing jittered apart by a few per cent); θ (waist + both
    arms) by one damped least-squares IK on the stacked 6-D target per sample. Raises ValueError if a
    path leaves the workspace by more than ``max_residual`` metres."""
    rob = load_robot(robot)
    if rob.n_effectors != 2 or rob.n_joints != len(_TRAY_WEIGHTS):
        raise ValueError(f"teach_tray: robot {rob.name!r} is not the two-arm Hoap2 (waist + 2 × 4 joints)")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        c = np.asarray(center, dtype=float) + np.clip(rng.normal(0.0, center_jitter, 3) * [1.0, 0.5, 0.3],
                                                      -2.5 * center_jitter, 2.5 * center_jitter)
        handles = tray_handles(c)
        start = rob.clamp(rob.rest + np.clip(rng.normal(0.0, start_jitter, rob.n_joints) * _TRAY_WEIGHTS,
                                             -2.5 * start_jitter, 2.5 * start_jitter))
        x0 = rob.fk(start).reshape(2, 3)
        duration = float(np.clip(rng.normal(2.2, 0.15), 1.8, 2.6))
        n_samples = int(round(duration / tick)) + 1
        t = np.arange(n_samples, dtype=np.float64) * tick
        tau = t / t[-1]
        paths = []
        for h, s0 in zip(handles, x0, strict=True):
            lift = np.array([h[0] - 0.03 + rng.normal(0.0, 0.004), 0.5 * (s0[1] + h[1]) + rng.normal(0.0, 0.004),
                             h[2] + 0.03 + rng.normal(0.0, 0.003)])
            over = h + [rng.normal(0.0, 0.003), rng.normal(0.0, 0.003), 0.04 + rng.normal(0.0, 0.004)]
            windows = np.array([[0.0, 0.42], [0.28, 0.72], [0.58, 1.0]]) + rng.normal(0.0, 0.02, (3, 2))
            windows[0, 0], windows[-1, 1] = 0.0, 1.0
            paths.append(_superpose(tau, s0, np.vstack([lift, over, h]), np.clip(windows, 0.0, 1.0)))
        path = np.hstack(paths)
        theta = _ik_along(rob, path, start, _TRAY_WEIGHTS, max_residual, "tray teacher: hand paths")
        out.append(Demonstration(t, theta, rob.fk(theta), source=f"teach_tray(seed={seed})[{i}]"))
    return out


# ---- the paper's 1-D example (Fig. 4) ----------------------------------------------------------------
def teach_paper1d(n_demos: int = 6, seed: int = 0, tick: float = 0.01) -> list[Demonstration]:
    """1-D movements from ≈0 to ≈1 made of two minimum-jerk strokes: two clear velocity peaks (the
    second larger), durations ≈1.2–1.8 s, with natural variability of timing, split point and end points."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        duration = float(np.clip(rng.normal(1.5, 0.12), 1.2, 1.8))
        n_samples = int(round(duration / tick)) + 1
        t = np.arange(n_samples, dtype=np.float64) * tick
        tau = t / t[-1]
        x0 = rng.normal(0.0, 0.01)
        x1 = 1.0 + rng.normal(0.0, 0.01)
        split = 0.35 + rng.normal(0.0, 0.02)
        mid = float(np.clip(0.45 + rng.normal(0.0, 0.02), 0.38, 0.52))
        overlap = 0.03 + abs(rng.normal(0.0, 0.01))
        windows = np.array([[0.0, mid + overlap / 2], [mid - overlap / 2, 1.0]])
        q = _superpose(tau, np.array([x0]), np.array([[split], [x1]]), windows)
        out.append(Demonstration(t, q, source=f"teach_paper1d(seed={seed})[{i}]"))
    return out


# ---- 2-D handwriting shapes --------------------------------------------------------------------------
SHAPES = ("s", "loop")


def _shape_path(name: str, u: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    if name == "s":  # an S written top to bottom: a vertical sine, 1 unit tall
        a = 0.30 + rng.normal(0.0, 0.02)
        tilt = rng.normal(0.0, 0.03)
        return np.column_stack([a * np.sin(2.0 * np.pi * u) * -1.0 + tilt * u, 1.0 - u])
    if name == "loop":  # a cursive loop: a prolate trochoid from (0, 0) to (1, 0)
        r = 0.30 + rng.normal(0.0, 0.02)
        return np.column_stack([u - r * np.sin(2.0 * np.pi * u), r * (1.0 - np.cos(2.0 * np.pi * u))])
    raise ValueError(f"unknown shape {name!r}; known: {', '.join(SHAPES)}")


def teach_shape2d(shape: str = "s", n_demos: int = 6, seed: int = 0,
                  tick: float = 0.01) -> list[Demonstration]:
    """Handwriting-like 2-D demonstrations (joint-only, n = 2): the path is traced with a minimum-jerk
    phase, slightly warped in time, durations ≈1.6–2.4 s, small variability of size and end points."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        duration = float(np.clip(rng.normal(2.0, 0.15), 1.6, 2.4))
        n_samples = int(round(duration / tick)) + 1
        t = np.arange(n_samples, dtype=np.float64) * tick
        tau = t / t[-1]
        warp = rng.normal(0.0, 0.04)
        u = minimum_jerk(tau + warp * np.sin(np.pi * tau))
        path = _shape_path(shape, u, rng)
        path = path + rng.normal(0.0, 0.01, 2)[None, :] * (1.0 - u)[:, None]  # start varies, end less
        out.append(Demonstration(t, path, source=f"teach_shape2d({shape!r}, seed={seed})[{i}]"))
    return out


# ---- shipped sets ------------------------------------------------------------------------------------
def make_shipped_sets(out_dir: str | Path, seeds: Sequence[int] = (1, 2, 3, 4)) -> list[Path]:
    """Write data/demos/{paper1d, shapes2d/s, shapes2d/loop, hoap2_reach} with fixed seeds; returns the
    files written."""
    root = Path(out_dir)
    written: list[Path] = []
    written += save_demos_csv(teach_paper1d(6, seed=seeds[0]), root / "paper1d")
    written += save_demos_csv(teach_shape2d("s", 6, seed=seeds[1]), root / "shapes2d" / "s")
    written += save_demos_csv(teach_shape2d("loop", 6, seed=seeds[2]), root / "shapes2d" / "loop")
    written += save_demos_csv(teach_bucket(6, seed=seeds[3]), root / "hoap2_reach")
    return written
