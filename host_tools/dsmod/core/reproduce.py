"""Offline reproduction against the ideal plant (docs/numerics.md §6) and the ``dsmod reproduce`` command.

θ*_0 = start; each tick θ*_{k+1} = θ_cmd,k, except during a hold (an obstruction: for ``hold`` =
(tick, count) the plant ignores the commands of ticks tick .. tick + count − 1, θ*_{k+1} = θ*_k). A
perturbation at tick k adds Δθ to θ*_k before the tick; a goal switch at tick k calls ``set_goal`` before
the tick (switches first, then perturbations). With
``n_ticks=None`` it runs at least T + 1 ticks and stops after the first tick k ≥ T with
max|θ̇*| < 1e-7 rad/tick, or after 20·T ticks, with two additions to numerics.md §6 (which only this loop
uses, whatever the engine): the tick must also satisfy max|θ̇*_k − θ̇*_{k−1}| < 1e-9 rad/tick², so that a
velocity passing through zero on its way back to the goal (seen in acceleration mode, where the integrated
path ends a little off ξ̄_T) is not taken for rest, and it must come after the last scheduled perturbation
or goal switch.

Engines. ``engine="python"`` runs :class:`dsmod.Controller`. Another engine (the C runtime through cffi)
plugs in with :func:`register_engine` (``from dsmod.core.reproduce import register_engine``); an engine named
in ``_ENGINE_MODULES`` is imported on first use, and that module registers itself. ``reproduce`` also
takes any ``controller_factory`` directly. A factory is called as
``factory(model, robot=..., gamma0=..., modulation=...)`` (plus ``clock=...`` when a clock is asked for)
and returns an object with
``set_goal(x=None, theta=None)`` and ``step(theta) -> (theta_cmd, dtheta)``; if it also has ``last``
(a :class:`~dsmod.core.controller.TickRecord`-like record) and ``g2``, the trajectory records γ, e, W, the GMR
mean and ξ̇^d, the phase, and the goal, else NaN.

Obstacles (docs/numerics.md §8). With ``obstacles`` the factory is also called with ``avoid=`` (the stage on
or off) and the controller must have ``set_obstacles(list)``, called before the goal is set (so a goal inside
an obstacle is reported); the trajectory keeps each tick's ``min_clearance`` (the smallest distance of a
control point to an inflated obstacle, m; measured with avoidance off too) and ``avoid_active`` (the control
points the stage modulated).
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .controller import DEFAULT_CLOCK, DEFAULT_GAMMA0, DEFAULT_RHO_FULL, Controller, ControllerConfig
from .limits import MAX_RUN_TICKS
from .model import Model
from .obstacles import DEFAULT_AVOID, Obstacle
from .robot import Robot

__all__ = [
    "Trajectory",
    "reproduce",
    "register_engine",
    "SETTLE_DTHETA",
]

SETTLE_DTHETA = 1e-7  # rad per tick: the stop rule of numerics.md §6
SETTLE_DDTHETA = 1e-9  # rad per tick²: no zero crossing (addition to §6, see the module docstring)
MAX_TICKS_FACTOR = 20
# Trajectory.events entries are "<kind> at tick K"; the words that count them
_EVENT_WORDS = (("perturbation", "perturbation", "perturbations"), ("goal switch", "goal switch", "goal switches"),
                ("held", "tick held", "ticks held"))


class ControllerLike(Protocol):
    def set_goal(self, x: ArrayLike | None = None, theta: ArrayLike | None = None) -> object: ...

    def step(self, theta_measured: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...


ControllerFactory = Callable[..., ControllerLike]


def _python_engine(
    model: Model,
    robot: Robot | None = None,
    gamma0: float = DEFAULT_GAMMA0,
    modulation: str | None = None,
    clock: str = DEFAULT_CLOCK,
    rho_full: float = DEFAULT_RHO_FULL,
    avoid: bool = DEFAULT_AVOID,
) -> Controller:
    return Controller(model, robot=robot, config=ControllerConfig(gamma0=gamma0, modulation=modulation, clock=clock,
                                                                  rho_full=rho_full, avoid=avoid))


_ENGINES: dict[str, ControllerFactory] = {"python": _python_engine}
# Engines provided elsewhere: imported on first use; the module calls register_engine(name, factory).
_ENGINE_MODULES: dict[str, str] = {"c": "dsmod.cruntime", "c-f32": "dsmod.cruntime"}


def register_engine(name: str, factory: ControllerFactory) -> None:
    """Make ``reproduce(..., engine=name)`` (and ``dsmod reproduce --engine name``) use ``factory``."""
    _ENGINES[name] = factory


def _engine(name: str) -> ControllerFactory:
    if name not in _ENGINES and name in _ENGINE_MODULES:
        try:
            importlib.import_module(_ENGINE_MODULES[name])
        except ImportError as exc:
            raise ValueError(f"engine {name!r} is not available ({exc})") from None
    if name not in _ENGINES:
        raise ValueError(
            f"unknown engine {name!r}; available: {', '.join(sorted(set(_ENGINES) | set(_ENGINE_MODULES)))}"
        )
    return _ENGINES[name]


@dataclass
class Trajectory:
    """A reproduction of N ticks: states at ticks 0..N, per-tick quantities for ticks 0..N−1.

    ``theta`` (N+1, n) is the measured θ*_k the controller saw (after any perturbation of that tick; the
    last row is the final state), ``x`` (N+1, m) = FK(theta); per tick (N rows): ``dtheta`` θ̇* (rad/tick),
    ``gamma``, ``goal`` g2 (d), ``e``, ``W`` ([W_x; W_θ]), ``mean`` (GMR ξ̇^o), ``xi_dot_d`` (d each),
    ``phase`` (the phase s of each tick; = the tick with the time clock; NaN if the engine does not say).
    With obstacles: ``obstacles`` (the list at the start, or of the first switch that sets one), ``avoid``
    (the stage on), per tick ``min_clearance`` (m: the smallest δ = d − r_c − margin over the control points
    and their obstacles; +inf with none; negative: inside an inflated obstacle) and ``avoid_active``
    (control points modulated).
    """

    ticks: NDArray[np.int64]
    theta: NDArray[np.float64]
    x: NDArray[np.float64]
    dtheta: NDArray[np.float64]
    gamma: NDArray[np.float64]
    goal: NDArray[np.float64]
    e: NDArray[np.float64]
    W: NDArray[np.float64]
    mean: NDArray[np.float64]
    xi_dot_d: NDArray[np.float64]
    m: int
    n: int
    n_steps: int  # the model's T
    tick: float = 0.01
    modulation: str = "velocity"
    engine: str = "python"
    events: list[str] = field(default_factory=list)
    phase: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    clock: str = DEFAULT_CLOCK
    obstacles: tuple[Obstacle, ...] = ()
    avoid: bool = False
    min_clearance: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    avoid_active: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    names: tuple[str, ...] | None = None  # the model's coordinate names and units [x; θ] (None: x in m, θ in rad)
    units: tuple[str, ...] | None = None

    @property
    def n_ticks(self) -> int:
        return int(self.dtheta.shape[0])

    @property
    def xi(self) -> NDArray[np.float64]:
        """States [x; θ] at ticks 0..N, (N+1, d)."""
        return np.concatenate([self.x, self.theta], axis=1)

    @property
    def final_goal(self) -> NDArray[np.float64]:
        return self.goal[-1]

    @property
    def final_error(self) -> float:
        """Distance of the final state to the final goal: in task space (m > 0, metres) or joint space."""
        g = self.final_goal
        if self.m > 0:
            return float(np.linalg.norm(self.x[-1] - g[: self.m]))
        return float(np.linalg.norm(self.theta[-1] - g[self.m :]))

    @property
    def max_dtheta(self) -> float:
        """max |θ̇*| over ticks and joints (rad per tick)."""
        return float(np.max(np.abs(self.dtheta))) if self.dtheta.size else 0.0

    @property
    def clearance(self) -> float:
        """The smallest clearance of the run (min over ticks of ``min_clearance``, m; +inf without obstacles
        or when the engine does not say)."""
        c = self.min_clearance[np.isfinite(self.min_clearance)] if self.min_clearance.size else self.min_clearance
        return float(np.min(c)) if c.size else math.inf

    def _obstacle_text(self) -> str:
        if not self.obstacles:
            return ""
        k = len(self.obstacles)
        c = self.clearance
        ct = f"{c * 1e3:.3g} mm" if math.isfinite(c) else "n/a"
        return (f", {k} obstacle{'s' if k != 1 else ''} (avoidance {'on' if self.avoid else 'off'}, "
                f"min clearance {ct})")

    @property
    def error_unit(self) -> str:
        """The unit of :attr:`final_error`: m (task space), else the joints' (rad, or the named coordinates')."""
        if self.m > 0:
            return "m"
        units = set((self.units or ())[self.m:]) if self.names is not None else {"rad"}
        return units.pop() if len(units) == 1 else ""

    def summary(self) -> str:
        unit = self.error_unit
        return (
            f"{self.n_ticks} ticks ({self.engine}, {self.modulation}): final error to the goal "
            f"{self.final_error:.3g}{' ' + unit if unit else ''}, max |dtheta| {self.max_dtheta:.3g} rad/tick "
            f"({self.max_dtheta / self.tick:.3g} rad/s){self._obstacle_text()}"
        )

    def __repr__(self) -> str:
        """One line: ticks, engine, modes, dimensions, the final error and the events (no arrays)."""
        err = f"{self.final_error:.3g} {self.error_unit}".rstrip() if self.n_ticks else "n/a"
        ev_text = ""
        for kind, one, many in _EVENT_WORDS:
            c = sum(ev.startswith(f"{kind} at tick ") for ev in self.events)
            if c:
                ev_text += f", {c} {one if c == 1 else many}"
        return (f"Trajectory({self.n_ticks} ticks of {self.tick * 1e3:g} ms (T={self.n_steps}), m={self.m}, "
                f"n={self.n}, engine={self.engine!r}, modulation={self.modulation!r}, clock={self.clock!r}, "
                f"final error {err}{ev_text}{self._obstacle_text()})")

    # ---- output ----------------------------------------------------------------------------------
    def columns(self) -> list[str]:
        m, n, d = self.m, self.n, self.m + self.n
        cols = ["tick"] + [f"theta{i}" for i in range(n)] + [f"x{i}" for i in range(m)]
        cols += [f"dtheta{i}" for i in range(n)] + ["gamma"] + [f"goal{i}" for i in range(d)]
        cols += [f"e{i}" for i in range(d)] + [f"w{i}" for i in range(d)]
        cols += [f"mean{i}" for i in range(d)] + [f"xi_dot_d{i}" for i in range(d)]
        if self.obstacles:
            cols += ["min_clearance", "avoid_active"]
        return cols

    def save(self, path: str | Path) -> None:
        """CSV, one header line then one row per tick k = 0..N:

        ``tick, theta0..theta{n-1}, x0..x{m-1}`` — the state θ*_k (after a perturbation at k) and FK;
        ``dtheta0..`` θ̇* (rad/tick), ``gamma``, ``goal0..goal{d-1}`` g2 = [x; θ], ``e0..`` the modulation
        term, ``w0..`` the weights [W_x; W_θ], ``mean0..`` the GMR mean ξ̇^o, ``xi_dot_d0..`` ξ̇^d — all of tick k,
        and ``nan`` on the last row (the final state has no tick); with obstacles also ``min_clearance`` (m)
        and ``avoid_active``. Numbers in ``%.17g``.
        """
        nrow = self.n_ticks + 1
        blocks = [self.dtheta, self.gamma[:, None], self.goal, self.e, self.W, self.mean, self.xi_dot_d]
        if self.obstacles:
            blocks += [self.min_clearance[:, None], self.avoid_active[:, None].astype(float)]
        per = np.concatenate(blocks, axis=1)
        per = np.vstack([per, np.full((1, per.shape[1]), np.nan)])
        data = np.concatenate([self.ticks[:nrow, None].astype(float), self.theta, self.x, per], axis=1)
        try:
            np.savetxt(path, data, delimiter=",", header=",".join(self.columns()), comments="", fmt="%.17g")
        except OSError as exc:
            raise ValueError(f"{path}: cannot write trajectory ({exc.strerror or exc})") from None

    def plot(self, ax: Any = None, reference: NDArray[np.float64] | None = None) -> Any:
        """Draw the trajectory and return the matplotlib Figure (:func:`dsmod.core.plot.plot_trajectory`):
        ``ax=None`` a new pyplot figure with three panels (joints; end-effector, planar path or joint
        velocities; γ and max |θ̇*|), ``ax`` an Axes: the end-effector (m > 0) or the joints into it.
        ``reference`` (T+1, d), e.g. the generalised demonstration, is drawn dashed; perturbations, goal
        switches and held ticks are marked. Never selects a backend. A path in place of ``ax`` writes that
        file, as :meth:`save_plot`, and returns its Figure."""
        from .plot import plot_trajectory

        if isinstance(ax, (str, os.PathLike)):
            return self.save_plot(ax, reference=reference)
        return plot_trajectory(self, ax=ax, reference=reference)

    def save_plot(self, path: str | os.PathLike[str], reference: NDArray[np.float64] | None = None) -> Any:
        """Write :meth:`plot`'s three panels to ``path`` (PNG, SVG, PDF, ... by the suffix) from a figure that
        pyplot does not manage (whatever the backend); returns the Figure. ValueError in one line if the file
        cannot be written."""
        from .plot import plot_trajectory, save_figure

        fig = plot_trajectory(self, reference=reference, managed=False)
        save_figure(fig, path)
        return fig


def _events(spec: Any, kind: str) -> list[tuple[int, Any]]:
    """(tick, payload) or a list of them → sorted list."""
    if spec is None:
        return []
    if isinstance(spec, tuple) and len(spec) == 2 and np.isscalar(spec[0]):
        spec = [spec]
    out = []
    for item in spec:
        try:
            tick, payload = item
            tick = int(tick)
        except (TypeError, ValueError):
            raise ValueError(f"{kind} must be (tick, value) or a list of them, got {item!r}") from None
        if tick < 0:
            raise ValueError(f"{kind} at negative tick {tick}")
        out.append((tick, payload))
    return sorted(out, key=lambda e: e[0])


def _vector(v: ArrayLike, size: int, what: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size != size:
        raise ValueError(f"{what} needs {size} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} is not finite")
    return a


def reproduce(
    model: Model,
    start_theta: ArrayLike | None = None,
    goal_x: ArrayLike | None = None,
    goal_theta: ArrayLike | None = None,
    robot: Robot | None = None,
    gamma0: float = DEFAULT_GAMMA0,
    modulation: str | None = None,
    n_ticks: int | None = None,
    perturb: Any = None,
    goal_switch: Any = None,
    engine: str = "python",
    controller_factory: ControllerFactory | None = None,
    clock: str | None = None,
    hold: Any = None,
    obstacles: Sequence[Obstacle] | None = None,
    avoid: bool = DEFAULT_AVOID,
) -> Trajectory:
    """Run the controller against the ideal plant (numerics.md §6) and return the :class:`Trajectory`.

    ``start_theta`` defaults to the mean demonstrated start θ̄_0; without a goal it reaches for the mean
    demonstrated end. ``perturb`` = (tick, Δθ) or a list of them; ``goal_switch`` = (tick, {"x": ...,
    "theta": ..., "obstacles": [...]}) or a list of them (``obstacles``: the new obstacle list, set before the
    goal); ``hold`` = (tick, count) or a list of them: the plant stays where it is
    for ``count`` ticks from ``tick`` on. ``modulation`` None takes the model's, ``clock`` (``"time"`` /
    ``"phase"``) None the engine's default (the Python engine: time; the C engine: the blob's).
    ``controller_factory`` overrides ``engine``. ``obstacles`` (a list of :class:`~dsmod.core.obstacles.Obstacle`)
    are given to the controller before the goal, with the avoidance stage on unless ``avoid=False`` (then the
    clearance is only measured).
    """
    if robot is None:
        robot = model.robot
    model.validate(robot=robot)  # the loader's rules, whatever the engine
    if n_ticks is not None and not 1 <= n_ticks <= MAX_RUN_TICKS:
        raise ValueError(f"the number of ticks must be in 1..{MAX_RUN_TICKS}, got {n_ticks}")
    n, m, T = model.n, model.m, model.n_steps
    factory = controller_factory if controller_factory is not None else _engine(engine)
    switches = _events(goal_switch, "goal switch")
    for _, g in switches:
        if not isinstance(g, dict) or not set(g) <= {"x", "theta", "obstacles"}:
            raise ValueError(f"goal switch must be a dict with keys 'x', 'theta' and/or 'obstacles', got {g!r}")
    obs = tuple(obstacles) if obstacles else ()
    uses_obs = bool(obs) or any("obstacles" in g for _, g in switches)
    ctrl, set_obs = _make_controller(model, factory, obs, uses_obs, robot=robot, gamma0=gamma0,
                                     modulation=modulation, clock=clock, avoid=avoid,
                                     engine=engine if controller_factory is None else "custom")
    mod = getattr(ctrl, "modulation", modulation or model.modulation)
    theta = model.start[m:].copy() if start_theta is None else _vector(start_theta, n, "start theta")
    ctrl.set_goal(x=goal_x, theta=goal_theta)
    perts = _events(perturb, "perturbation")
    for _, dv in perts:
        _vector(dv, n, "perturbation")
    held = _held_ticks(hold)
    last_event = max([e[0] for e in perts] + [e[0] for e in switches] + [k + 1 for k in held] + [0]) + 1
    limit = int(n_ticks) if n_ticks is not None else MAX_TICKS_FACTOR * T
    if m > 0 and robot is None:
        raise ValueError(f"the model has m={m} task dimensions but no robot")
    fk = (lambda th: np.zeros(0)) if robot is None or m == 0 else robot.fk

    rows = _Rows(d=m + n, uses_obs=uses_obs)
    # the settle rule applies only to a run without a fixed length, from tick max(T, last_event) on
    settle_from = max(T, last_event) if n_ticks is None else None
    theta = _run_ticks(ctrl, theta, rows, switches, perts, held, set_obs, limit, settle_from)
    rows.th.append(theta)
    return _trajectory(
        model, rows, fk, mod=mod,
        engine=engine if controller_factory is None else getattr(controller_factory, "__name__", "custom"),
        clock=str(getattr(ctrl, "clock", clock or DEFAULT_CLOCK)),
        obstacles=obs or next((tuple(g["obstacles"]) for _, g in switches if "obstacles" in g), ()),
        avoid=bool(avoid) and uses_obs)


def _trajectory(model: Model, rows: _Rows, fk: Callable[[NDArray[np.float64]], Any], *, mod: Any, engine: str,
                clock: str, obstacles: tuple[Obstacle, ...], avoid: bool) -> Trajectory:
    """The :class:`Trajectory` of a run's ``rows`` (FK by ``fk``)."""
    n, m, T = model.n, model.m, model.n_steps
    uses_obs = rows.uses_obs
    thetas = np.array(rows.th).reshape(-1, n)
    ntk = len(rows.dth)

    def stack(rs: Sequence[NDArray[np.float64]], width: int) -> NDArray[np.float64]:
        return np.array(rs, dtype=float).reshape(ntk, width)

    d = m + n
    return Trajectory(
        ticks=np.arange(ntk + 1),
        theta=thetas,
        x=np.asarray(fk(thetas), dtype=float).reshape(ntk + 1, m),
        dtheta=stack(rows.dth, n),
        gamma=np.array(rows.gam, dtype=float),
        goal=stack(rows.goal, d),
        e=stack(rows.e, d),
        W=stack(rows.w, d),
        mean=stack(rows.mean, d),
        xi_dot_d=stack(rows.xi_dot_d, d),
        m=m,
        n=n,
        n_steps=T,
        tick=model.tick,
        modulation=str(mod),
        engine=engine,
        events=rows.events,
        phase=np.array(rows.phase, dtype=float),
        clock=clock,
        obstacles=obstacles,
        avoid=avoid,
        min_clearance=np.array(rows.clear, dtype=float).reshape(-1) if uses_obs else np.full(ntk, math.inf),
        avoid_active=(np.array(rows.active, dtype=np.int64).reshape(-1) if uses_obs
                      else np.zeros(ntk, dtype=np.int64)),
        names=model.names,
        units=model.units,
    )


def _make_controller(model: Model, factory: ControllerFactory, obs: tuple[Obstacle, ...], uses_obs: bool, *,
                     robot: Robot | None, gamma0: float, modulation: str | None, clock: str | None, avoid: bool,
                     engine: str) -> tuple[ControllerLike, Callable[[list[Obstacle]], None] | None]:
    """The controller of a run from ``factory`` (``engine``: its name in the error messages) and its
    ``set_obstacles`` (None if it has none); the obstacles ``obs`` already set."""
    kw: dict[str, Any] = {"robot": robot, "gamma0": gamma0, "modulation": modulation}
    if clock is not None:
        kw["clock"] = clock
    if uses_obs:
        if not _takes(factory, "avoid"):
            raise ValueError(f"engine {engine!r} takes no obstacles")
        kw["avoid"] = bool(avoid)
    ctrl = factory(model, **kw)
    set_obs = getattr(ctrl, "set_obstacles", None)
    if uses_obs and set_obs is None:
        raise ValueError("the controller takes no obstacles (it has no set_obstacles)")
    if obs:
        set_obs(list(obs))  # type: ignore[misc]  # uses_obs: checked above
    return ctrl, set_obs


def _held_ticks(hold: Any) -> set[int]:
    """The ticks during which the plant ignores the commands, from ``hold`` = (tick, count) or a list of them."""
    held: set[int] = set()
    for t0, count in _events(hold, "hold"):
        if not (isinstance(count, (int, np.integer)) and count >= 0):
            raise ValueError(f"hold at tick {t0} needs a tick count >= 0, got {count!r}")
        held.update(range(t0, t0 + int(count)))
    return held


@dataclass
class _Rows:
    """The rows a run collects, one per tick (``th``: the measured joints, one more row at the end)."""

    d: int
    uses_obs: bool
    th: list[NDArray[np.float64]] = field(default_factory=list)
    dth: list[NDArray[np.float64]] = field(default_factory=list)
    gam: list[float] = field(default_factory=list)
    goal: list[NDArray[np.float64]] = field(default_factory=list)
    e: list[NDArray[np.float64]] = field(default_factory=list)
    w: list[NDArray[np.float64]] = field(default_factory=list)
    mean: list[NDArray[np.float64]] = field(default_factory=list)
    xi_dot_d: list[NDArray[np.float64]] = field(default_factory=list)
    phase: list[float] = field(default_factory=list)
    clear: list[float] = field(default_factory=list)
    active: list[int] = field(default_factory=list)
    events: list[str] = field(default_factory=list)

    def add_tick(self, dth: ArrayLike, rec: Any) -> None:
        """The rows of one tick's step ``dth`` and its record ``rec`` (the controller's ``last``; None: NaN)."""
        nan_d = np.full(self.d, np.nan)
        self.dth.append(np.asarray(dth, dtype=float))
        self.phase.append(float(getattr(rec, "phase", np.nan)) if rec is not None else np.nan)
        if self.uses_obs:
            self.clear.append(float(getattr(rec, "min_clearance", np.nan)) if rec is not None else np.nan)
            self.active.append(int(getattr(rec, "avoid_active", 0)) if rec is not None else 0)
        if rec is not None:
            self.gam.append(float(rec.gamma))
            self.e.append(np.asarray(rec.e, dtype=float))
            self.w.append(np.concatenate([rec.W_x, rec.W_theta]))
            self.mean.append(np.asarray(rec.mean, dtype=float))
            self.xi_dot_d.append(np.asarray(rec.xi_dot_d, dtype=float))
        else:
            self.gam.append(np.nan)
            self.e += [nan_d]
            self.w += [nan_d]
            self.mean += [nan_d]
            self.xi_dot_d += [nan_d]


def _run_ticks(ctrl: ControllerLike, theta: NDArray[np.float64], rows: _Rows, switches: list[tuple[int, Any]],
               perts: list[tuple[int, Any]], held: set[int], set_obs: Callable[[list[Obstacle]], None] | None,
               limit: int, settle_from: int | None) -> NDArray[np.float64]:
    """The loop of the ideal plant: up to ``limit`` ticks (switches, then perturbations, then the tick), until
    the settle rule holds from tick ``settle_from`` on (None: never); returns the last plant state."""
    n = theta.size
    ip = isw = 0
    nan_d = np.full(rows.d, np.nan)
    for k in range(limit):
        while isw < len(switches) and switches[isw][0] == k:
            g = switches[isw][1]
            if "obstacles" in g:  # the objects moved with the goal (e.g. the bucket with its handle)
                set_obs(list(g["obstacles"]))  # type: ignore[misc]  # uses_obs: checked by _make_controller
            ctrl.set_goal(x=g.get("x"), theta=g.get("theta"))
            rows.events.append(f"goal switch at tick {k}")
            isw += 1
        while ip < len(perts) and perts[ip][0] == k:
            theta = theta + _vector(perts[ip][1], n, "perturbation")
            rows.events.append(f"perturbation at tick {k}")
            ip += 1
        rows.th.append(theta)
        rows.goal.append(np.asarray(getattr(ctrl, "g2", nan_d), dtype=float).copy())
        cmd, dth = ctrl.step(theta)
        rows.add_tick(dth, getattr(ctrl, "last", None))
        if k in held:
            rows.events.append(f"held at tick {k}")
        else:
            theta = np.asarray(cmd, dtype=float).copy()
        if (
            settle_from is not None
            and k >= settle_from
            and np.max(np.abs(rows.dth[-1])) < SETTLE_DTHETA
            and np.max(np.abs(rows.dth[-1] - rows.dth[-2])) < SETTLE_DDTHETA
        ):
            break
    return theta


def _takes(factory: ControllerFactory, name: str) -> bool:
    """Whether ``factory`` takes the keyword ``name`` (or any keyword)."""
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return True
    return any(p.name == name or p.kind == inspect.Parameter.VAR_KEYWORD for p in params)
