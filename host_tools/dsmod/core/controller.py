"""The reference controller: GMR-modulated dynamical systems, one tick at a time (docs/numerics.md §5).

This module is the oracle the C runtime is held to. Every formula, the order of operations, the initial
values and the clamp of τ follow docs/numerics.md §5 literally; the individual stages are exposed as
plain functions (:func:`ds_update`, :func:`gamma`, :func:`solve_eq21`, :func:`ik`) so that tests and the
C parity tests can check each of them, and :attr:`Controller.last` records every intermediate of the
last tick.

Status codes are :class:`dsmod.core.status.Status` (the ``dsm_status`` of ``firmware/include/dsm/dsm_types.h``).

Joint-only models (m = 0) need no robot. Without one there are no joint limits: the clamps of step 7 use
lower = −inf, upper = +inf, margin = 0 and vmax = +inf, so they are the identity (the arithmetic stays
NaN-free: no inf − inf or 0·inf is ever formed). A blob cannot hold infinities; an exporter that writes
any finite limits much larger than the state (e.g. ±1e30) gives the C runtime the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from . import modulation as modes
from .autonomous import autonomous_step, field_eval
from .gmr import weights
from .limits import MAX_GAMMA0, MAX_JOINTS, OBSTACLE_MAX_SIZE
from .model import Model
from .modulation import ModeStates, TickInput, ds_update
from .obstacles import (
    APPROACH_ANGLE_MAX,
    DEFAULT_APPROACH_ANGLE,
    DEFAULT_APPROACH_RADIUS,
    DEFAULT_AVOID,
    DEFAULT_AVOID_GAIN,
    DEFAULT_AVOID_INFLUENCE,
    DEFAULT_AVOID_LINKS,
    DEFAULT_AVOID_MARGIN,
    DEFAULT_HAND_RADIUS,
    DEFAULT_LINK_RADIUS,
    AvoidResult,
    Obstacle,
    ObstacleError,
    ObstacleGoalWarning,
    approach_contact,
    avoid,
    control_point_kinematics,
    control_point_layout,
    distance,
    validate_obstacles,
)
from .robot import Robot
from .status import Status

__all__ = [
    "CLOCKS",
    "Controller",
    "ControllerConfig",
    "ControllerError",
    "TickRecord",
    "ds_update",
    "eq21_system",
    "gamma",
    "ik",
    "phase_lag_update",
    "phase_rate",
    "solve_eq21",
]


#: Controller defaults shared by the reference, the exporter (blob scalars) and the CLI (numerics.md §5).
DEFAULT_ALPHA = 0.08
DEFAULT_BETA = 0.02
DEFAULT_GAMMA0 = 2.0
DEFAULT_T_REF = 100.0
DEFAULT_IK_ITERS = 40
DEFAULT_IK_MU = 1e-6
DEFAULT_IK_DAMPING = 1e-3

#: The clocks that index the modulation (numerics.md §5, "The phase clock"): ``"time"`` (τ = min(k, T)) or
#: ``"phase"`` (τ = min(s, T), s advancing as fast as the robot follows its commands).
CLOCKS = ("time", "phase")
DEFAULT_CLOCK = "time"
#: Projection ρ of the step made on the step commanded at which the phase runs at full rate.
DEFAULT_RHO_FULL = 0.8
#: ‖θ̇*_out‖ (rad per tick) below which the previous tick asked for nothing: the phase runs on time.
PHASE_MIN_STEP = 1e-6
#: Largest avoid_gain κ a controller accepts (DSM_AVOID_GAIN_MAX of dsm_obstacle.h).
AVOID_GAIN_MAX = 1e9


class ControllerError(ValueError):
    """A tick or a goal the controller cannot process; ``status`` is the firmware's dsm_status code."""

    def __init__(self, message: str, status: int = Status.DSM_E_ARG) -> None:
        super().__init__(message)
        self.status = status


class _TickFailure(Exception):
    """A tick that fails (nothing committed): raised inside :meth:`Controller.step`, which reports it."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


# ---- stages (ds_update: dsmod.core.modulation, re-exported) -----------------------------------------
def gamma(k: float, T: int, gamma0: float = DEFAULT_GAMMA0) -> float:
    """Modulation factor γ_k = γ0 · (max(T − k, 0) / T)² (the paper's misprinted formula, corrected); k is
    the tick or, with the phase clock, the phase s."""
    return modes.gamma(k, T, gamma0)


def phase_rate(step_made: ArrayLike, step_commanded: ArrayLike, rho_full: float) -> float:
    """Δs = clamp(ρ / ρ_full, 0, 1) with ρ = ⟨a, c⟩ / ⟨c, c⟩, a the step made (θ*_k − θ*_{k−1}), c the step
    commanded (θ̇*_out of tick k − 1); 1 when ‖c‖ ≤ PHASE_MIN_STEP (numerics.md §5, the phase clock)."""
    a = np.asarray(step_made, dtype=float)
    c = np.asarray(step_commanded, dtype=float)
    cc = float(np.dot(c, c))
    if not cc > PHASE_MIN_STEP * PHASE_MIN_STEP:
        return 1.0
    rho = float(np.dot(a, c)) / cc
    return min(max(rho / rho_full, 0.0), 1.0)


def phase_lag_update(lag: ArrayLike, following_error: ArrayLike, dphase: float,
                     step_commanded: ArrayLike) -> NDArray[np.float64]:
    """The standing following error b the phase clock tolerates, after tick k: ``b + Δb`` with
    ``Δb = Δs·(f − b)``, f = θ_cmd,k−1 − θ*_k (what the last command left undone), shortened to the length
    of the step commanded c when longer (numerics.md §5, the phase clock): learned while the arm follows,
    kept while it is held (Δs = 0), never more than one commanded step per tick (a push is not a lag)."""
    b = np.asarray(lag, dtype=float)
    db = dphase * (np.asarray(following_error, dtype=float) - b)
    c = np.asarray(step_commanded, dtype=float)
    nb, nc = float(np.dot(db, db)), float(np.dot(c, c))
    if nb > nc:
        db = db * math.sqrt(nc / nb)
    return np.asarray(b + db, dtype=float)


def eq21_system(
    W_theta: ArrayLike, W_x: ArrayLike, J: ArrayLike, theta_dot_d: ArrayLike, x_dot_d: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The normal equations of Eq. 21: A = W_θ + Jᵀ W_x J, b = W_θ θ̇^d + Jᵀ W_x ẋ^d (the avoidance stage
    adds its wishes to them, docs/numerics.md §8)."""
    wt = np.asarray(W_theta, dtype=float)
    td = np.asarray(theta_dot_d, dtype=float)
    wx = np.asarray(W_x, dtype=float)
    j = np.asarray(J, dtype=float)
    jtw = j.T * wx[None, :]  # Jᵀ W_x, (n, m)
    a = np.diag(wt) + jtw @ j
    b = wt * td + jtw @ np.asarray(x_dot_d, dtype=float)
    return a, b


def solve_eq21(
    W_theta: ArrayLike, W_x: ArrayLike, J: ArrayLike, theta_dot_d: ArrayLike, x_dot_d: ArrayLike
) -> NDArray[np.float64]:
    """Eq. 21: θ̇* = (W_θ + Jᵀ W_x J)⁻¹ (W_θ θ̇^d + Jᵀ W_x ẋ^d) by Cholesky. ``W_theta`` (n,) and ``W_x`` (m,)
    are the diagonals. m = 0 (empty ``W_x``) gives θ̇^d. Raises ``numpy.linalg.LinAlgError`` if the matrix
    is not positive definite."""
    if np.asarray(W_x).size == 0:
        return np.asarray(theta_dot_d, dtype=float).copy()
    a, b = eq21_system(W_theta, W_x, J, theta_dot_d, x_dot_d)
    return scipy.linalg.cho_solve(scipy.linalg.cho_factor(a, lower=True, check_finite=True), b)


def ik(
    robot: Robot,
    g_x: ArrayLike,
    theta_seed: ArrayLike,
    iters: int = DEFAULT_IK_ITERS,
    mu: float = DEFAULT_IK_MU,
    damping: float = DEFAULT_IK_DAMPING,
) -> NDArray[np.float64]:
    """Joint goal for the task goal ``g_x`` by a fixed number of damped Gauss-Newton steps on
    ‖FK(θ) − g_x‖² + μ‖θ − θ_seed‖², seeded (and regularised) at ``theta_seed`` (the controller passes the
    mean demonstrated final posture θ̄_T), clamped to the joint limits with margin after every step:

        θ ← θ_seed; repeat iters: r = g_x − FK(θ); J = J(θ); A = JᵀJ + (μ + damping)·I;
        b = Jᵀr − μ(θ − θ_seed); θ ← clamp(θ + chol_solve(A, b)).
    """
    gx = np.asarray(g_x, dtype=float)
    seed = np.asarray(theta_seed, dtype=float)
    if gx.shape != (robot.m,) or seed.shape != (robot.n_joints,):
        raise ControllerError(
            f"ik: robot {robot.name!r} needs a goal of {robot.m} and a seed of {robot.n_joints} values",
            Status.DSM_E_ARG,
        )
    if not (np.all(np.isfinite(gx)) and np.all(np.isfinite(seed))):
        raise ControllerError("ik: non-finite goal or seed", Status.DSM_E_NONFINITE)
    reg = (mu + damping) * np.eye(robot.n_joints)
    th = seed.copy()
    for _ in range(int(iters)):
        r = gx - robot.fk(th)
        j = robot.jacobian(th)
        a = j.T @ j + reg
        b = j.T @ r - mu * (th - seed)
        th = robot.clamp(th + scipy.linalg.cho_solve(scipy.linalg.cho_factor(a, lower=True), b))
    return th


# ---- the configuration -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerConfig:
    """The controller's configuration, field for field the C ``dsm_controller_config``: the DS gains and
    γ0, the modulation (None: the model's) and the clock with ρ_full (docs/numerics.md §5), and the
    avoidance stage (§8): ``avoid`` (the stage runs whenever obstacles are set), ``avoid_links`` (distal
    link segments per effector with control points), ``avoid_margin`` and ``avoid_influence`` (m),
    ``avoid_gain`` κ, ``hand_radius`` and ``link_radius`` (m), and the approach funnel of a hand whose goal
    is on a grasp target: ``approach_radius`` (m; 0: off) and ``approach_angle`` (rad, the cone about +z)."""

    alpha: float = DEFAULT_ALPHA
    beta: float = DEFAULT_BETA
    gamma0: float = DEFAULT_GAMMA0
    modulation: str | None = None
    clock: str = DEFAULT_CLOCK
    rho_full: float = DEFAULT_RHO_FULL
    avoid: bool = DEFAULT_AVOID
    avoid_links: int = DEFAULT_AVOID_LINKS
    avoid_margin: float = DEFAULT_AVOID_MARGIN
    avoid_influence: float = DEFAULT_AVOID_INFLUENCE
    avoid_gain: float = DEFAULT_AVOID_GAIN
    hand_radius: float = DEFAULT_HAND_RADIUS
    link_radius: float = DEFAULT_LINK_RADIUS
    approach_radius: float = DEFAULT_APPROACH_RADIUS
    approach_angle: float = DEFAULT_APPROACH_ANGLE

    def validate(self) -> None:
        """ControllerError (DSM_E_ARG) unless dsm_controller_init would accept it: alpha, beta > 0,
        gamma0 >= 0, a known modulation (or None) and clock, 0 < rho_full <= 1; avoid_links in
        0..MAX_JOINTS; avoid_margin, hand_radius, link_radius in [0, 10 m]; avoid_influence in (0, 10 m];
        0 < avoid_gain <= AVOID_GAIN_MAX; approach_radius in [0, 10 m], approach_angle in
        (0, APPROACH_ANGLE_MAX]; every number finite."""
        if self.modulation is not None and not modes.is_known(self.modulation):
            raise ControllerError(f"modulation must be one of {modes.names()}, got {self.modulation!r}")
        if self.clock not in CLOCKS:
            raise ControllerError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        if not (self.alpha > 0 and self.beta > 0 and self.gamma0 >= 0
                and all(math.isfinite(v) for v in (self.alpha, self.beta, self.gamma0))):
            raise ControllerError("alpha, beta must be > 0 and gamma0 >= 0, all finite")
        if not (0 < self.rho_full <= 1):
            raise ControllerError(f"rho_full must be in (0, 1], got {self.rho_full!r}")
        if not isinstance(self.avoid, (bool, np.bool_)):
            raise ControllerError(f"avoid must be True or False, got {self.avoid!r}")
        if not (isinstance(self.avoid_links, (int, np.integer)) and 0 <= self.avoid_links <= MAX_JOINTS):
            raise ControllerError(f"avoid_links must be an integer in 0..{MAX_JOINTS}, got {self.avoid_links!r}")
        for name in ("avoid_margin", "hand_radius", "link_radius"):
            v = getattr(self, name)
            if not 0.0 <= v <= OBSTACLE_MAX_SIZE:
                raise ControllerError(f"{name} must be in [0, {OBSTACLE_MAX_SIZE:g}] m, got {v!r}")
        if not 0.0 < self.avoid_influence <= OBSTACLE_MAX_SIZE:
            raise ControllerError(f"avoid_influence must be in (0, {OBSTACLE_MAX_SIZE:g}] m, "
                                  f"got {self.avoid_influence!r}")
        if not 0.0 < self.avoid_gain <= AVOID_GAIN_MAX:
            raise ControllerError(f"avoid_gain must be in (0, {AVOID_GAIN_MAX:g}], got {self.avoid_gain!r}")
        if not 0.0 <= self.approach_radius <= OBSTACLE_MAX_SIZE:
            raise ControllerError(f"approach_radius must be in [0, {OBSTACLE_MAX_SIZE:g}] m, "
                                  f"got {self.approach_radius!r}")
        if not 0.0 < self.approach_angle <= APPROACH_ANGLE_MAX:
            raise ControllerError(f"approach_angle must be in (0, {APPROACH_ANGLE_MAX:.6g}] rad, "
                                  f"got {self.approach_angle!r}")


# ---- the controller --------------------------------------------------------------------------------
def _nan(*shape: int) -> NDArray[np.float64]:
    return np.full(shape, np.nan)


@dataclass
class TickRecord:
    """Every intermediate of one tick (docs/numerics.md §5 step numbers in brackets).

    Vectors over the outputs have d = m + n entries ([x; θ] order). States (``v_s1``, ``xi_s1``,
    ``v_s2``, ``xi_o``) are the values *after* the tick's update. On a failed tick every intermediate is
    NaN, ``theta_cmd`` is the held command, ``dtheta`` is zero and ``status`` is the error code.
    """

    k: int  # tick index of this tick (before the k ← k + 1)
    tau: float  # min(k, T), or min(s, T) with the phase clock
    theta: NDArray[np.float64]  # (n,) measured θ*_k
    x: NDArray[np.float64]  # (m,) FK(θ*_k)
    mean: NDArray[np.float64]  # (d,) [1] GMR mean ξ̇^o(τ)
    var: NDArray[np.float64]  # (d,) [1] GMR variance
    W_x: NDArray[np.float64]  # (m,) [1] normalised weights
    W_theta: NDArray[np.float64]  # (n,)
    e: NDArray[np.float64]  # (d,) [2] or the acceleration-mode residual
    v_s1: NDArray[np.float64]  # (d,) [2]
    xi_s1: NDArray[np.float64]  # (d,) [2]
    v_s2: NDArray[np.float64]  # (d,) [3]
    xi_o: NDArray[np.float64]  # (d,) integrated generalised path (acceleration mode; ξ̄_0 otherwise)
    gamma: float  # [4] (0 in acceleration mode)
    xi_dot_d: NDArray[np.float64]  # (d,) [5]
    J: NDArray[np.float64]  # (m, n) [6] J(θ*_k)
    dtheta_raw: NDArray[np.float64]  # (n,) [6] θ̇* before the velocity clamp
    dtheta: NDArray[np.float64]  # (n,) [7] clamped θ̇* (rad per tick)
    theta_cmd: NDArray[np.float64]  # (n,) [7]
    phase: float = float("nan")  # s of this tick (before s ← s + Δs); = k with the time clock
    dphase: float = float("nan")  # Δs of this tick
    status: int = Status.DSM_OK
    message: str = field(default="", compare=False)
    # the avoidance stage (numerics.md §8, step 6b); with no obstacles: θ̇⁰ = dtheta_raw, 0, +inf
    dtheta_eq21: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # (n,) [6] θ̇⁰ of Eq. 21
    avoid_active: int = 0  # [6b] control points the stage modulated
    min_clearance: float = math.inf  # [6b] smallest δ over the control points and their obstacles (m)
    avoid: AvoidResult | None = field(default=None, compare=False, repr=False)  # [6b] every intermediate

    @classmethod
    def failed(
        cls, k: int, T: int, m: int, n: int, held: NDArray[np.float64], status: int, message: str,
        phase: float | None = None,
    ) -> TickRecord:
        d = m + n
        s = float(k) if phase is None else phase
        return cls(
            k=k,
            tau=float(min(s, T)),
            phase=s,
            theta=_nan(n),
            x=_nan(m),
            mean=_nan(d),
            var=_nan(d),
            W_x=_nan(m),
            W_theta=_nan(n),
            e=_nan(d),
            v_s1=_nan(d),
            xi_s1=_nan(d),
            v_s2=_nan(d),
            xi_o=_nan(d),
            gamma=np.nan,
            xi_dot_d=_nan(d),
            J=_nan(m, n),
            dtheta_raw=_nan(n),
            dtheta=np.zeros(n),
            theta_cmd=held.copy(),
            status=status,
            message=message,
            dtheta_eq21=_nan(n),
            min_clearance=np.nan,
        )


def _resolve_config(config: ControllerConfig | None, given: dict[str, object]) -> ControllerConfig:
    """The configuration of :class:`Controller`: ``config``, or one made of the keyword settings ``given``; a
    keyword that differs from its default and from ``config`` is refused."""
    if config is None:
        return ControllerConfig(**given)  # type: ignore[arg-type]
    base = ControllerConfig()
    for name, v in given.items():
        if v != getattr(base, name) and v != getattr(config, name):
            raise ControllerError(f"{name}={v!r} given beside config with {name}={getattr(config, name)!r}")
    return config


def _matching_robot(model: Model, robot: Robot | None) -> Robot | None:
    """``robot``, else the model's; refused if a task-space model has none or its sizes differ from the model's."""
    rob = robot if robot is not None else model.robot
    if model.m > 0 and rob is None:
        raise ControllerError(
            f"model has m={model.m} task dimensions but no robot: give robot=", Status.DSM_E_ARG
        )
    if rob is not None and (rob.m != model.m or rob.n_joints != model.n):
        raise ControllerError(
            f"robot {rob.name!r} has m={rob.m}, n={rob.n_joints}; "
            f"model has m={model.m}, n={model.n}",
            Status.DSM_E_ARG,
        )
    return rob


class Controller:
    """The reference controller of docs/numerics.md §5 for a trained :class:`~dsmod.Model`.

    Gains are scaled to the model's T: α = alpha·t_ref/T, β = beta·t_ref/T. ``modulation`` is
    ``"velocity"`` (the paper's) or ``"acceleration"``; None takes the model's. The robot comes from
    ``model.robot`` unless given; joint-only models (m = 0) need none, and then there are no joint or
    velocity limits (see the module docstring). ``ik_tol``, when given, makes :meth:`set_goal` raise for a
    task goal whose IK residual ‖FK(g2_θ) − g2_x‖ exceeds it (status ``Status.DSM_E_WORKSPACE``) *after* applying
    the goal, as the C runtime does with DSM_IK_RESIDUAL_MAX; by default the residual is only reported in
    :attr:`ik_residual`.

    ``config`` (a :class:`ControllerConfig`) gives every setting of ``dsm_controller_config`` at once, the
    avoidance stage's included; the keyword arguments alpha .. rho_full are the same settings (a keyword
    that differs from its default and from ``config`` is refused). :meth:`set_obstacles` gives the
    obstacles of the avoidance stage (docs/numerics.md §8), kept like the goal across :meth:`reset`.

    Use: ``c = Controller(model); c.set_goal(x=...); cmd, dtheta = c.step(theta_measured)`` once per tick.
    """

    def __init__(
        self,
        model: Model,
        robot: Robot | None = None,
        alpha: float = DEFAULT_ALPHA,
        beta: float = DEFAULT_BETA,
        gamma0: float = DEFAULT_GAMMA0,
        modulation: str | None = None,
        t_ref: float = DEFAULT_T_REF,
        ik_iters: int = DEFAULT_IK_ITERS,
        ik_mu: float = DEFAULT_IK_MU,
        ik_damping: float = DEFAULT_IK_DAMPING,
        ik_tol: float | None = None,
        clock: str = DEFAULT_CLOCK,
        rho_full: float = DEFAULT_RHO_FULL,
        config: ControllerConfig | None = None,
    ) -> None:
        config = _resolve_config(config, {"alpha": alpha, "beta": beta, "gamma0": gamma0, "modulation": modulation,
                                          "clock": clock, "rho_full": rho_full})
        self.model = model
        self.robot = _matching_robot(model, robot)
        mod = model.modulation if config.modulation is None else config.modulation
        if not modes.is_known(mod):
            raise ControllerError(f"modulation must be one of {modes.names()}, got {mod!r}", Status.DSM_E_ARG)
        if not (config.alpha > 0 and config.beta > 0 and t_ref > 0 and config.gamma0 >= 0 and model.n_steps >= 1):
            raise ControllerError(
                "alpha, beta, t_ref must be > 0, gamma0 >= 0 and the model's T >= 1", Status.DSM_E_ARG
            )
        config.validate()
        self._config = config
        self._set_mode(mod)
        self.clock: str = config.clock
        self.rho_full = float(config.rho_full)
        self.alpha, self.beta, self.gamma0, self.t_ref = (
            float(config.alpha),
            float(config.beta),
            float(config.gamma0),
            float(t_ref),
        )
        self.ik_iters, self.ik_mu, self.ik_damping = int(ik_iters), float(ik_mu), float(ik_damping)
        self.ik_tol = ik_tol
        self.T = int(model.n_steps)
        self.m, self.n, self.d = model.m, model.n, model.d
        self._set_limits()
        self.floor = model.var_floor
        self._g1 = model.end.copy()
        self._g2 = model.end.copy()
        self.ik_residual = 0.0
        # the avoidance stage (numerics.md §8): control points once per model, obstacles at run time
        self.avoid = bool(config.avoid)
        self.control_points = (control_point_layout(self.robot, int(config.avoid_links))
                               if self.robot is not None and self.m > 0 else ())
        self._obstacles: tuple[Obstacle, ...] = ()
        self._approach: tuple[float | None, ...] = ()  # per effector: the funnel's contact distance, None: off
        #: indices of the obstacles the last goal's hand position lies in (inflated; grasp targets excepted)
        self.goal_obstacles: tuple[int, ...] = ()
        self.last: TickRecord | None = None
        self.reset()

    def _set_mode(self, mod: str) -> None:
        """The modulation mode ``mod`` (known) and, for a mode on the state, the model's learnt field."""
        self.modulation: str = mod
        self._mode = modes.get(mod)
        # a mode on the state (autonomous) runs the model's learnt field instead of steps 1–6a (numerics.md §9)
        self._field = self.model.autonomous if self._mode.training_input == "state" else None
        if self._mode.training_input == "state" and self._field is None:
            raise ControllerError(f"modulation {mod!r} runs on the learnt field of the state: the model has none "
                                  f"(train with modulation={mod!r})", Status.DSM_E_ARG)

    def _set_limits(self) -> None:
        """The limit box (shrunk by the margin) and the step bound vmax·tick of step 7; infinite without a robot."""
        if self.robot is not None:
            self.lower = self.robot.lower + self.robot.limit_margin
            self.upper = self.robot.upper - self.robot.limit_margin
            self.vstep = self.robot.vmax * self.model.tick
        else:
            self.lower = np.full(self.n, -np.inf)
            self.upper = np.full(self.n, np.inf)
            self.vstep = np.full(self.n, np.inf)

    def __repr__(self) -> str:
        """One line: the model's sizes, robot, modes, the next tick (no arrays)."""
        rob = "None" if self.robot is None else repr(self.robot.name)
        return (f"Controller(K={self.model.n_components}, T={self.T}, m={self.m}, n={self.n}, robot={rob}, "
                f"modulation={self.modulation!r}, clock={self.clock!r}, gamma0={self.gamma0:g}, k={self.k}, "
                f"{len(self._obstacles)} obstacles)")

    # ---- parameters and state ----------------------------------------------------------------------
    @property
    def alpha_eff(self) -> float:
        """α = alpha · t_ref / T (per tick)."""
        return self.alpha * self.t_ref / self.T

    @property
    def beta_eff(self) -> float:
        """β = beta · t_ref / T (per tick)."""
        return self.beta * self.t_ref / self.T

    @property
    def k(self) -> int:
        """Index of the next tick."""
        return self._k

    @property
    def phase(self) -> float:
        """Phase s of the next tick (= k with the time clock)."""
        return self._s

    @property
    def g1(self) -> NDArray[np.float64]:
        """Goal of the unmodulated replay: the mean demonstrated end ξ̄_T."""
        return self._g1.copy()

    @property
    def g2(self) -> NDArray[np.float64]:
        """Current goal [g2_x; g2_θ] of the reaching DS."""
        return self._g2.copy()

    @property
    def last_command(self) -> NDArray[np.float64]:
        return self._last_cmd.copy()

    @property
    def config(self) -> ControllerConfig:
        """The configuration in use (the modulation resolved; γ0 as :meth:`set_gamma0` left it)."""
        return dataclasses.replace(self._config, modulation=self.modulation, gamma0=self.gamma0)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles of the avoidance stage (empty: none set)."""
        return self._obstacles

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """The obstacle list of the avoidance stage (docs/numerics.md §8), used from the next tick and goal on
        until the next call (an empty list clears it). The whole list is refused (nothing changes) with
        ControllerError: the obstacle's status (DSM_E_NONFINITE / DSM_E_ARG) for a bad obstacle, DSM_E_ARG for
        more than MAX_OBSTACLES or for a joint-only model (m = 0: no control points). With ``avoid`` off the
        tick only measures the clearance (``TickRecord.min_clearance``); its command is that of no obstacles."""
        obs = tuple(obstacles)
        for ob in obs:
            if not isinstance(ob, Obstacle):
                raise ControllerError(f"set_obstacles takes Obstacle objects, got {type(ob).__name__}")
        try:
            validate_obstacles(obs)
        except ObstacleError as exc:
            raise ControllerError(str(exc), exc.status) from None
        if obs and self.m == 0:
            raise ControllerError("obstacles need control points: the model is joint-only (m = 0)", Status.DSM_E_ARG)
        self._obstacles = obs
        self._approach = self._approach_contacts()

    def _approach_contacts(self) -> tuple[float | None, ...]:
        """Per effector, the :func:`approach_contact` of its hand goal (g2_x) on the obstacles set (None: no
        funnel), held from set_goal / set_obstacles as the C runtime holds it."""
        cfg = self._config
        gx = self._g2[: self.m].reshape(-1, 3) if self.m else np.zeros((0, 3))
        return tuple(approach_contact(self._obstacles, x, cfg.hand_radius, cfg.avoid_margin) if self._obstacles
                     else None for x in gx)

    def goal_blocked(self, g_x: ArrayLike) -> tuple[int, ...]:
        """The obstacles (indices, grasp targets excepted) that hold the hand position of some effector with a
        hand point in ``g_x`` (m,) inside their inflation: δ = d − hand_radius − margin < 0."""
        gx = np.asarray(g_x, dtype=float).reshape(-1)
        cfg = self._config
        out: list[int] = []
        for c in self.control_points:
            if not c.hand:
                continue
            x = gx[3 * c.effector: 3 * c.effector + 3]
            for k, ob in enumerate(self._obstacles):
                if not ob.grasp_target and k not in out and \
                        distance(ob, x) - cfg.hand_radius - cfg.avoid_margin < 0.0:
                    out.append(k)
        return tuple(sorted(out))

    def clamp(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Joint limits shrunk by the margin (identity without a robot)."""
        return np.clip(np.asarray(theta, dtype=float), self.lower, self.upper)

    def fk(self, theta: ArrayLike) -> NDArray[np.float64]:
        if self.m == 0:
            return np.zeros(0)
        return self.robot.fk(theta)  # type: ignore[union-attr]  # m > 0: __init__ made sure of a robot

    def state(self) -> dict[str, NDArray[np.float64] | int]:
        """A copy of the controller state (for parity checks)."""
        return {
            "k": self._k,
            "phase": self._s,
            "prev_theta": self._prev_theta.copy(),
            "prev_step": self._prev_step.copy(),
            "phase_lag": self._lag.copy(),
            "xi_s1": self._xi_s1.copy(),
            "v_s1": self._v_s1.copy(),
            "v_s2": self._v_s2.copy(),
            "xi_o": self._xi_o.copy(),
            "xdot_o_prev": self._xdo_prev.copy(),
            "last_cmd": self._last_cmd.copy(),
            "g1": self._g1.copy(),
            "g2": self._g2.copy(),
        }

    def reset(self) -> None:
        """k = 0, s = 0, ξ^s1 = ξ̄_0, v^s1 = v^s2 = 0, ξ^o = ξ̄_0, ξ̇^o_prev = 0, last command = clamp(θ̄_0).
        The goal is kept."""
        start = self.model.start
        self._k = 0
        self._s = 0.0
        self._prev_theta = np.zeros(self.n)  # θ*_{k−1} and θ̇*_out of tick k − 1 (phase clock)
        self._prev_step = np.zeros(self.n)
        self._lag = np.zeros(self.n)  # b, the standing following error the phase clock tolerates
        self._xi_s1 = start.copy()
        self._v_s1 = np.zeros(self.d)
        self._v_s2 = np.zeros(self.d)
        self._xi_o = start.copy()
        self._xdo_prev = np.zeros(self.d)
        self._last_cmd = self.clamp(start[self.m :])
        self.last = None

    def set_goal(self, x: ArrayLike | None = None, theta: ArrayLike | None = None) -> None:
        """Set g2 (g1 is always ξ̄_T): both given → as given; θ only → g2_x = FK(θ); x only → g2_θ = IK(x)
        seeded at θ̄_T; none → g2 = g1. During a movement this is a target switch: tick and states go on."""
        m, n = self.m, self.n
        gx = None if x is None else np.asarray(x, dtype=float).reshape(-1)
        gt = None if theta is None else np.asarray(theta, dtype=float).reshape(-1)
        if gx is not None:
            if m == 0:
                raise ControllerError("goal x given but the model is joint-only (m = 0)", Status.DSM_E_ARG)
            if gx.shape != (m,):
                raise ControllerError(f"goal x needs {m} values, got {gx.size}", Status.DSM_E_ARG)
            if not np.all(np.isfinite(gx)):
                raise ControllerError("goal x is not finite", Status.DSM_E_NONFINITE)
        if gt is not None:
            if gt.shape != (n,):
                raise ControllerError(f"goal theta needs {n} values, got {gt.size}", Status.DSM_E_ARG)
            if not np.all(np.isfinite(gt)):
                raise ControllerError("goal theta is not finite", Status.DSM_E_NONFINITE)
        residual = 0.0
        if gx is None and gt is None:
            g2 = self._g1.copy()
        elif gx is not None and gt is not None:
            g2 = np.concatenate([gx, gt])
        elif gt is not None:
            g2 = np.concatenate([self.fk(gt), gt])
        else:
            assert gx is not None and self.robot is not None
            th = ik(self.robot, gx, self.model.end[m:], self.ik_iters, self.ik_mu, self.ik_damping)
            residual = float(np.linalg.norm(self.robot.fk(th) - gx))
            g2 = np.concatenate([gx, th])
        self.ik_residual = residual
        self._g2 = g2
        self._approach = self._approach_contacts()
        self.goal_obstacles = self.goal_blocked(g2[:m]) if self._obstacles else ()
        if self.goal_obstacles:
            names = ", ".join(self._obstacles[k].spec() for k in self.goal_obstacles)
            warnings.warn(ObstacleGoalWarning(
                f"goal x {np.array2string(g2[:m], precision=4)} puts a hand inside an inflated obstacle ({names}): "
                "applied, the arm ends at its surface"), stacklevel=2)
        if self.ik_tol is not None and residual > self.ik_tol:
            # as the C runtime: the goal IS applied (closest posture found), and the caller is told
            raise ControllerError(
                f"goal x out of reach: IK residual {residual:.3g} m > {self.ik_tol:.3g} m (goal applied)",
                Status.DSM_E_WORKSPACE,
            )

    def set_gamma0(self, gamma0: float) -> None:
        """The modulation factor γ0 of the following ticks (velocity mode), as dsm_controller_set_gamma0:
        finite and 0 <= γ0 <= ``limits.MAX_GAMMA0``, else ControllerError (DSM_E_ARG) and γ0 is unchanged.
        Tick counter and states go on."""
        g = float(gamma0)
        if not (np.isfinite(g) and 0.0 <= g <= MAX_GAMMA0):
            raise ControllerError(f"gamma0 must be finite and in [0, {MAX_GAMMA0:g}], got {g!r}")  # DSM_E_ARG
        self.gamma0 = g

    # ---- the tick ----------------------------------------------------------------------------------
    def _fail(self, status: int, message: str, hold: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        self.last = TickRecord.failed(self._k, self.T, self.m, self.n, self._last_cmd, status, message,
                                      self._s)
        if not hold:
            raise ControllerError(message, status)
        return self._last_cmd.copy(), np.zeros(self.n)

    def _step_field(self, th: NDArray[np.float64], x: NDArray[np.float64], xi: NDArray[np.float64], tau: float,
                    s: float, ds: float, lag: NDArray[np.float64],
                    hold_on_error: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Steps 1–6a of the autonomous tick (numerics.md §9: the field at ξ − g2, W, Eq. 21, the guard), then
        step 7 as every mode; the mode keeps no state (e = 0, γ = 0, v^s1, v^s2, ξ^s1, ξ^o unchanged)."""
        m, n, k = self.m, self.n, self._k
        fld = self._field
        assert fld is not None
        ev = field_eval(fld, xi - self._g2)
        f, var = ev.f[0], ev.var[0]
        w = weights(var, self.floor)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(w))):
            return self._fail(Status.DSM_E_NONFINITE, f"tick {k}: non-finite field step or weights", hold_on_error)
        jac = self.robot.jacobian(th) if m > 0 else np.zeros((0, n))  # type: ignore[union-attr]
        try:
            st = autonomous_step(fld, th, x, self._g2, self.floor, jac if m > 0 else None)
        except (np.linalg.LinAlgError, ValueError):
            return self._fail(Status.DSM_E_NOT_SPD, f"tick {k}: Eq. 21 matrix not positive definite", hold_on_error)
        dth_raw = st.dtheta
        if not np.all(np.isfinite(dth_raw)):
            return self._fail(Status.DSM_E_NONFINITE, f"tick {k}: non-finite joint velocity", hold_on_error)
        xd, stage = f, None
        if self._obstacles:
            # 6b (numerics.md §9, step 5): the stage on the field's θ̇⁰; a guarded step is the Eq. 21 solution
            # of ξ̇^d = [J θ̇⁰; θ̇⁰], so with no active point the stage returns it
            if st.lam < 1.0:
                xd = np.concatenate([jac @ dth_raw, dth_raw])
            a_eq, b_eq = eq21_system(w[m:], w[:m], jac, xd[m:], xd[:m])
            try:
                stage = self._avoid_stage(th, a_eq, b_eq, dth_raw)
            except (np.linalg.LinAlgError, ValueError):
                return self._fail(Status.DSM_E_NOT_SPD, f"tick {k}: avoidance matrix not positive definite",
                                  hold_on_error)
            dth_raw = stage.dtheta
            if not np.all(np.isfinite(dth_raw)):
                return self._fail(Status.DSM_E_NONFINITE, f"tick {k}: non-finite joint velocity", hold_on_error)
        cmd = np.clip(th + np.clip(dth_raw, -self.vstep, self.vstep), self.lower, self.upper)
        cmd = np.clip(cmd, th - self.vstep, th + self.vstep)
        dth = cmd - th
        self._last_cmd = cmd
        self._prev_theta, self._prev_step = th.copy(), dth.copy()
        self._lag = lag
        self.last = TickRecord(
            k=k, tau=tau, theta=th.copy(), x=x, mean=f.copy(), var=var.copy(), W_x=w[:m].copy(),
            W_theta=w[m:].copy(), e=np.zeros(self.d), v_s1=self._v_s1.copy(), xi_s1=self._xi_s1.copy(),
            v_s2=self._v_s2.copy(), xi_o=self._xi_o.copy(), gamma=0.0, xi_dot_d=xd.copy(), J=jac,
            dtheta_raw=dth_raw, dtheta=dth, theta_cmd=cmd.copy(), phase=s, dphase=ds,
            dtheta_eq21=st.dtheta_eq21.copy(), avoid_active=0 if stage is None else stage.n_active,
            min_clearance=math.inf if stage is None else stage.min_clearance, avoid=stage,
        )
        self._k = k + 1
        self._s = s + ds
        return cmd.copy(), dth.copy()

    def step(
        self, theta_measured: ArrayLike, hold_on_error: bool = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One tick with the measured joints θ*_k → (θ_cmd, θ̇*) (rad, rad per tick).

        On invalid input (wrong size, non-finite) or a failed solve the state is not advanced; raises
        :class:`ControllerError`, or with ``hold_on_error=True`` returns the last valid command and zero
        velocity (``last.status`` tells which)."""
        n, T, k = self.n, self.T, self._k
        th = np.asarray(theta_measured, dtype=float)
        if th.shape != (n,):
            return self._fail(
                Status.DSM_E_ARG, f"measurement needs {n} joint angles, got shape {th.shape}", hold_on_error
            )
        if not np.all(np.isfinite(th)):
            return self._fail(Status.DSM_E_NONFINITE, f"tick {k}: non-finite joint measurement", hold_on_error)
        s = self._s
        ds, lag = self._phase_advance(th, k)
        tau = float(min(s, T))
        x = self.fk(th)
        xi = np.concatenate([x, th])
        if self._field is not None:
            return self._step_field(th, x, xi, tau, s, ds, lag, hold_on_error)
        try:
            return self._step_modulated(th, x, xi, tau, s, ds, lag)
        except _TickFailure as failure:
            status, message = failure.status, failure.message
        return self._fail(status, message, hold_on_error)

    def _phase_advance(self, th: NDArray[np.float64], k: int) -> tuple[float, NDArray[np.float64]]:
        """Δs of this tick and the phase lag after it: the phase clock's (from the step made since the last
        tick), else Δs = 1 and the lag unchanged."""
        if self.clock == "phase" and k > 0:
            made = th - self._prev_theta
            ds = phase_rate(made, self._prev_step - self._lag, self.rho_full)
            lag = phase_lag_update(self._lag, self._prev_step - made, ds, self._prev_step)
        else:
            ds, lag = 1.0, self._lag
        return ds, lag

    def _step_modulated(self, th: NDArray[np.float64], x: NDArray[np.float64], xi: NDArray[np.float64], tau: float,
                        s: float, ds: float,
                        lag: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Steps 1–7 of a mode on time (GMR, the mode's steps 2–5, Eq. 21 and the avoidance stage, the safety
        step), then the commit; a failure raises :class:`_TickFailure` with nothing committed."""
        T, k = self.T, self._k
        a, b = self.alpha_eff, self.beta_eff
        # 1. GMR
        g = self.model.gmr(tau)
        mean, var = g.mean[0], g.var[0]
        w = weights(var, self.floor)
        if not np.all(np.isfinite(w)):
            raise _TickFailure(Status.DSM_E_NONFINITE, f"tick {k}: non-finite GMR weights")
        # 2-5. the modulation mode (dsmod.core.modulation)
        ms = self._mode.tick(
            TickInput(mean=mean, xi=xi, g1=self._g1, g2=self._g2, v_s2=self._v_s2, alpha=a, beta=b, s=s, ds=ds,
                      T=T, gamma0=self.gamma0),
            ModeStates(xi_s1=self._xi_s1, v_s1=self._v_s1, xi_o=self._xi_o, xdo_prev=self._xdo_prev))
        xi_dot_d = ms.xi_dot_d
        # 6. Eq. 21 (a non-finite desired velocity is reported as such, as the C runtime does, not as a
        # failed factorisation)
        if not np.all(np.isfinite(xi_dot_d)):
            raise _TickFailure(Status.DSM_E_NONFINITE, f"tick {k}: non-finite desired velocity")
        jac, dth_raw, stage = self._joint_velocity(th, w, xi_dot_d)
        if not np.all(np.isfinite(dth_raw)):
            raise _TickFailure(Status.DSM_E_NONFINITE, f"tick {k}: non-finite joint velocity")
        # 7. safety: the step within ±vmax·tick, the target into the limit box, then the command within
        # ±vmax·tick of θ* again (a posture measured outside the box moves back by at most vmax·tick)
        cmd = np.clip(th + np.clip(dth_raw, -self.vstep, self.vstep), self.lower, self.upper)
        cmd = np.clip(cmd, th - self.vstep, th + self.vstep)
        dth = cmd - th  # the step actually commanded: no velocity feed-forward into a joint limit
        # commit
        st = ms.states
        self._v_s1, self._xi_s1, self._v_s2 = st.v_s1, st.xi_s1, ms.v_s2
        self._xi_o, self._xdo_prev = st.xi_o, st.xdo_prev
        self._last_cmd = cmd
        self._prev_theta, self._prev_step = th.copy(), dth.copy()
        self._lag = lag
        self.last = self._tick_record(th, x, tau, s, ds, mean, var, w, ms, jac, dth_raw, dth, cmd, stage)
        self._k = k + 1
        self._s = s + ds
        return cmd.copy(), dth.copy()

    def _joint_velocity(self, th: NDArray[np.float64], w: NDArray[np.float64], xi_dot_d: NDArray[np.float64],
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], AvoidResult | None]:
        """Steps 6 and 6b: (J, θ̇* before the safety step, the avoidance stage's result or None); m = 0: J is
        (0, n) and θ̇* = θ̇^d. A failed factorisation raises :class:`_TickFailure`."""
        m, n, k = self.m, self.n, self._k
        stage: AvoidResult | None = None
        if m > 0:
            jac = self.robot.jacobian(th)  # type: ignore[union-attr]  # m > 0: __init__ made sure of a robot
            try:
                if self._obstacles:
                    a_eq, b_eq = eq21_system(w[m:], w[:m], jac, xi_dot_d[m:], xi_dot_d[:m])
                    dth_raw = scipy.linalg.cho_solve(scipy.linalg.cho_factor(a_eq, lower=True, check_finite=True),
                                                     b_eq)
                else:
                    dth_raw = solve_eq21(w[m:], w[:m], jac, xi_dot_d[m:], xi_dot_d[:m])
            except (np.linalg.LinAlgError, ValueError):
                raise _TickFailure(Status.DSM_E_NOT_SPD, f"tick {k}: Eq. 21 matrix not positive definite") from None
            # 6b. the avoidance stage (numerics.md §8): with avoid off it only measures the clearance
            if self._obstacles and np.all(np.isfinite(dth_raw)):
                try:
                    stage = self._avoid_stage(th, a_eq, b_eq, dth_raw)
                except (np.linalg.LinAlgError, ValueError):
                    raise _TickFailure(Status.DSM_E_NOT_SPD,
                                       f"tick {k}: avoidance matrix not positive definite") from None
                dth_raw = stage.dtheta
        else:
            jac = np.zeros((0, n))
            dth_raw = xi_dot_d.copy()
        return jac, dth_raw, stage

    def _avoid_stage(self, th: NDArray[np.float64], a_eq: NDArray[np.float64], b_eq: NDArray[np.float64],
                     dth0: NDArray[np.float64]) -> AvoidResult:
        """Step 6b (numerics.md §8) on θ̇⁰ = ``dth0`` with Eq. 21's A and b at the measured joints ``th``."""
        cfg = self._config
        cp = control_point_kinematics(self.robot, self.control_points, th)
        return avoid(a_eq, b_eq, dth0, cp, self._obstacles, margin=cfg.avoid_margin, influence=cfg.avoid_influence,
                     gain=cfg.avoid_gain, hand_radius=cfg.hand_radius, link_radius=cfg.link_radius,
                     tick=self.model.tick, solve=self.avoid, goal_x=self._g2[: self.m],
                     approach_radius=cfg.approach_radius, approach_angle=cfg.approach_angle,
                     approach_contacts=self._approach)

    def _tick_record(self, th: NDArray[np.float64], x: NDArray[np.float64], tau: float, s: float, ds: float,
                     mean: NDArray[np.float64], var: NDArray[np.float64], w: NDArray[np.float64],
                     ms: modes.ModeStep, jac: NDArray[np.float64], dth_raw: NDArray[np.float64],
                     dth: NDArray[np.float64], cmd: NDArray[np.float64],
                     stage: AvoidResult | None) -> TickRecord:
        """The :class:`TickRecord` of a committed tick of a mode on time (copies of every array it keeps)."""
        m = self.m
        st = ms.states
        return TickRecord(
            k=self._k,
            tau=tau,
            theta=th.copy(),
            x=x,
            mean=mean.copy(),
            var=var.copy(),
            W_x=w[:m].copy(),
            W_theta=w[m:].copy(),
            e=np.asarray(ms.e, dtype=float),
            v_s1=st.v_s1.copy(),
            xi_s1=st.xi_s1.copy(),
            v_s2=ms.v_s2.copy(),
            xi_o=st.xi_o.copy(),
            gamma=ms.gamma,
            xi_dot_d=ms.xi_dot_d.copy(),
            J=jac,
            dtheta_raw=dth_raw,
            dtheta=dth,
            theta_cmd=cmd.copy(),
            phase=s,
            dphase=ds,
            dtheta_eq21=dth_raw.copy() if stage is None else stage.dtheta_eq21,
            avoid_active=stage.n_active if stage is not None and self.avoid else 0,
            min_clearance=math.inf if stage is None else stage.min_clearance,
            avoid=stage,
        )
