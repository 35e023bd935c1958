"""The handwriting evaluation: 2-D shapes, each mode trained on some demonstrations and tested on the others.

Protocol (docs/shapes.md; the SEDS / LPV-DS literature's):

* **Shapes**: the product's own ``data/demos/shapes2d`` (``s``, ``loop``) and two more of the same teacher
  (:func:`teach_extra_shape`: ``c``, an arc, and ``hook``, a J with a tight turn), 6 demonstrations each,
  joint-only models (m = 0, n = 2).
* **Folds**: leave one demonstration out: every mode is trained on the other five and tested from the
  held-out demonstration's start towards its end (its own goal).
* **Velocity at held-out states** (RMSE, in shape units per tick, and the mean cosine dissimilarity
  1 − cos∠ over the moving samples): the held-out demonstration on its own tick grid (numerics.md §1) is
  fed to each policy as the measured state, tick by tick, and the step the policy commands is compared with
  the demonstration's. Time-indexed modes and the DMP see the demonstration's tick as their time; the
  autonomous field sees the state only.
* **DTW** of the reproduction (the ideal plant from the held-out start to its end) against the held-out
  demonstration: dynamic time warping with the Euclidean distance, the optimal alignment's cost divided by
  the held-out demonstration's sample count (shape units).
* **Convergence grid**: 16 × 16 starts over the shape's box (every demonstration's samples, 10 % margin), the
  model trained on all 6 demonstrations, run for up to 20 T ticks (the DMP: 3 T, its phase runs out at T and
  its critically damped spring has settled long before 3 T) towards the mean demonstrated end;
  converged = within 1 % of the box's size at the end; a **spurious attractor** is a run that settles
  (step below 1e-7 per tick) farther away.
* **Peer**: :class:`movement_primitives.dmp.DMP` as the bucket experiment's peer (:mod:`dsmod.apps.peer`:
  the package's defaults, one DMP per demonstration, the mean weights), executed in the model's T ticks.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.autonomous import AutonomousField, field_eval, fit_field, rollout
from ..core.controller import Controller, ControllerConfig
from ..core.dataset import training_data
from ..core.demos import Demonstration, read_demos
from ..core.model import Model
from ..core.paths import REPO
from ..core.reproduce import reproduce
from ..core.train import train

__all__ = ["SHAPES", "MODES", "run_shapes_experiment", "render_shapes_markdown", "teach_extra_shape", "dtw"]

SHIPPED = ("s", "loop")
EXTRA = ("c", "hook")
SHAPES = SHIPPED + EXTRA
MODES = ("velocity", "acceleration", "autonomous", "dmp")
GRID = 16
K = 6  # components of every dsmod model here (time GMM and gating alike): no K search inside the folds
EXTRA_SEED = 17
CONVERGED = 0.01  # of the box's size
SETTLED = 1e-7  # step per tick
DMP_TICKS = 3  # the DMP's grid runs last 3 T ticks (its phase has run out at T; its spring has settled by 3 T)
Progress = Callable[[str], None]


def teach_extra_shape(shape: str, n_demos: int = 6, seed: int = EXTRA_SEED,
                      tick: float = 0.01) -> list[Demonstration]:
    """More handwriting shapes with the shipped set's teacher (dsmod.loop.teacher.teach_shape2d: minimum-jerk
    phase, warped in time, durations ≈1.6–2.4 s, small variability of size and start): ``c`` (an arc from
    (0, 1) round the left to (0, 0)) and ``hook`` (down from (0, 1), then a tight turn up to the right)."""
    from ..loop.teacher import minimum_jerk

    rng = np.random.default_rng(seed + SHAPES.index(shape))
    out = []
    for i in range(n_demos):
        duration = float(np.clip(rng.normal(2.0, 0.15), 1.6, 2.4))
        t = np.arange(int(round(duration / tick)) + 1, dtype=np.float64) * tick
        tau = t / t[-1]
        u = minimum_jerk(tau + rng.normal(0.0, 0.04) * np.sin(np.pi * tau))
        a = 0.5 + rng.normal(0.0, 0.03)
        if shape == "c":
            path = np.column_stack([-a * np.sin(np.pi * u), 0.5 + 0.5 * np.cos(np.pi * u)])
        elif shape == "hook":
            r = 0.2 + rng.normal(0.0, 0.015)
            ang = np.pi * np.clip((u - 0.6) / 0.4, 0.0, 1.0)  # straight down for 60 %, then a half turn
            down = 1.0 - np.minimum(u, 0.6) / 0.6 * (1.0 - r)
            path = np.column_stack([r * (1.0 - np.cos(ang)), np.where(u <= 0.6, down, r - r * np.sin(ang))])
        else:
            raise ValueError(f"unknown extra shape {shape!r}; known: {', '.join(EXTRA)}")
        path = path + rng.normal(0.0, 0.01, 2)[None, :] * (1.0 - u)[:, None]
        out.append(Demonstration(t, path, source=f"teach_extra_shape({shape!r}, seed={seed})[{i}]"))
    return out


def shape_demos(shape: str) -> list[Demonstration]:
    if shape in SHIPPED:
        return read_demos(REPO / "data" / "demos" / "shapes2d" / shape)
    return teach_extra_shape(shape)


def dtw(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Dynamic time warping of a reproduction ``a`` (N, d) against a reference ``b`` (M, d) with the Euclidean
    distance (steps (1, 0), (0, 1), (1, 1)): the optimal alignment's cost divided by M, the reference's sample
    count (so a reproduction's samples resting at the goal, matched to the reference's end at no cost, do not
    dilute the figure, whatever their number)."""
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        row, prev = acc[i], acc[i - 1]
        best_prev = np.minimum(prev[1:], prev[:-1])  # from (i-1, j) and (i-1, j-1)
        for j in range(1, m + 1):
            row[j] = cost[i - 1, j - 1] + min(best_prev[j - 1], row[j - 1])
    return float(acc[n, m] / m)


# ---- the policies ----------------------------------------------------------------------------------------
@dataclass
class Policies:
    """Every mode trained on one set of demonstrations."""

    model: Model  # the time GMM (velocity and acceleration modes)
    field: AutonomousField
    dmp: Any  # dsmod.apps.peer.DmpPeer
    goal: NDArray[np.float64]  # mean demonstrated end

    def steps_along(self, mode: str, states: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.float64]:
        """The step each policy commands at the held-out states (L, 2), state k at tick k."""
        if mode == "autonomous":
            return field_eval(self.field, states - goal).f
        if mode == "dmp":
            return _dmp_steps(self.dmp, states, goal)
        ctl = Controller(self.model, config=ControllerConfig(modulation=mode))
        ctl.set_goal(theta=goal)
        return np.stack([ctl.step(s)[1] for s in states])

    def reproduce(self, mode: str, start: NDArray[np.float64], goal: NDArray[np.float64],
                  n_ticks: int | None = None) -> NDArray[np.float64]:
        """The reproduction (ideal plant) from ``start`` towards ``goal``: (L, 2) samples."""
        if mode == "autonomous":
            t_steps = self.model.n_steps
            path = rollout(self.field, (start - goal)[None], n_ticks or 20 * t_steps)[0] + goal
            if n_ticks is None:  # stop as the controller's reproduce does: settled after T
                step = np.linalg.norm(np.diff(path, axis=0), axis=1)
                late = np.flatnonzero((np.arange(step.size) >= t_steps) & (step < SETTLED))
                if late.size:
                    path = path[: late[0] + 2]
            return path
        if mode == "dmp":
            return _dmp_run(self.dmp, start, goal, n_ticks)
        traj = reproduce(self.model, start_theta=start, goal_theta=goal, modulation=mode, n_ticks=n_ticks,
                         engine="c")
        return np.asarray(traj.theta, dtype=float)


def _dmp(peer: Any, start: NDArray[np.float64], goal: NDArray[np.float64]) -> Any:
    from movement_primitives.dmp import DMP

    from .peer import N_WEIGHTS

    d = DMP(n_dims=peer.n_joints, execution_time=(peer.n_steps - 1) * peer.tick, dt=peer.tick,
            n_weights_per_dim=N_WEIGHTS)
    d.set_weights(peer.weights)
    d.configure(start_y=np.asarray(start, dtype=float), goal_y=np.asarray(goal, dtype=float))
    return d


def _dmp_run(peer: Any, start: NDArray[np.float64], goal: NDArray[np.float64],
             n_ticks: int | None) -> NDArray[np.float64]:
    d = _dmp(peer, start, goal)
    ticks = n_ticks or 20 * peer.n_steps
    _t, y = d.open_loop(run_t=ticks * peer.tick)
    return np.asarray(y, dtype=float)


def _dmp_steps(peer: Any, states: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.float64]:
    """The DMP's step from each state at its tick (the velocity state: the demonstration's last step)."""
    d = _dmp(peer, states[0], goal)
    out = np.empty_like(states)
    prev = np.zeros(states.shape[1])
    for k, s in enumerate(states):
        d.t = k * peer.tick
        d.current_y = s.copy()
        d.current_yd = prev / peer.tick
        d.initialized = True
        y, _yd = d.step(s, d.current_yd, step_function="rk4")
        out[k] = y - s
        if k + 1 < states.shape[0]:
            prev = states[k + 1] - s
    return out


def fit_policies(demos: Sequence[Demonstration], seed: int = 0) -> Policies:
    from .peer import fit_dmp

    model = train(demos, n_components=K, seed=seed, progress=lambda _m: None)
    data = training_data(demos)
    fld = fit_field(data.positions, data.velocities, 0, K, seed=seed)
    dmp = fit_dmp(demos, model.n_steps, model.tick)
    return Policies(model=model, field=fld, dmp=dmp, goal=model.end.copy())


# ---- the experiment --------------------------------------------------------------------------------------
@dataclass
class ShapeResult:
    shape: str
    rmse: dict[str, list[float]] = field(default_factory=dict)
    cos: dict[str, list[float]] = field(default_factory=dict)
    dtw: dict[str, list[float]] = field(default_factory=dict)
    converged: dict[str, int] = field(default_factory=dict)
    spurious: dict[str, int] = field(default_factory=dict)
    worst: dict[str, float] = field(default_factory=dict)  # largest final distance on the grid (box units)
    extent: float = 0.0
    n_grid: int = 0


def _own_grid(demo: Demonstration) -> NDArray[np.float64]:
    return training_data([demo]).positions[0]


def run_shapes_experiment(shapes: Sequence[str] = SHAPES, modes: Sequence[str] = MODES, grid: int = GRID,
                          folds: int | None = None, progress: Progress | None = None) -> dict[str, Any]:
    """Every shape: leave-one-out folds (``folds`` limits their number), then the ``grid`` × ``grid`` starts on
    the model of all demonstrations. Returns {"meta": ..., "shapes": [ShapeResult]}."""
    say = progress or (lambda _m: None)
    t0 = time.monotonic()
    results = []
    for shape in shapes:
        demos = shape_demos(shape)
        res = ShapeResult(shape=shape)
        for mode in modes:
            res.rmse[mode], res.cos[mode], res.dtw[mode] = [], [], []
        n_folds = len(demos) if folds is None else min(folds, len(demos))
        for i in range(n_folds):
            pol = fit_policies([d for j, d in enumerate(demos) if j != i])
            held = _own_grid(demos[i])
            goal = held[-1]
            vel = np.zeros_like(held)
            vel[:-1] = np.diff(held, axis=0)
            moving = np.linalg.norm(vel, axis=1) > 1e-9
            for mode in modes:
                stp = pol.steps_along(mode, held, goal)
                res.rmse[mode].append(float(np.sqrt(np.mean(np.sum((stp - vel) ** 2, axis=1)))))
                a, b = stp[moving], vel[moving]
                cos = np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1),
                                                         1e-300)
                res.cos[mode].append(float(np.mean(1.0 - cos)))
                res.dtw[mode].append(dtw(pol.reproduce(mode, held[0], goal), held))
            say(f"{shape}: fold {i + 1} of {n_folds} ({time.monotonic() - t0:.0f} s)")
        pol = fit_policies(demos)
        allpts = np.vstack([np.asarray(d.theta) for d in demos])
        lo, hi = allpts.min(0), allpts.max(0)
        pad = 0.1 * (hi - lo)
        lo, hi = lo - pad, hi + pad
        res.extent = float(np.max(hi - lo))
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid))
        starts = np.column_stack([gx.ravel(), gy.ravel()])
        res.n_grid = starts.shape[0]
        t_steps = pol.model.n_steps
        t_cap = 20 * t_steps
        for mode in modes:
            n_conv = n_spur = 0
            worst = 0.0
            if mode == "autonomous":
                ends = rollout(pol.field, starts - pol.goal, t_cap)[:, -2:] + pol.goal
                finals, lasts = ends[:, 1], np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
            else:
                finals_l, lasts_l = [], []
                for s in starts:
                    p = pol.reproduce(mode, s, pol.goal, n_ticks=None if mode != "dmp" else DMP_TICKS * t_steps)
                    finals_l.append(p[-1])
                    lasts_l.append(float(np.linalg.norm(p[-1] - p[-2])))
                finals, lasts = np.array(finals_l), np.array(lasts_l)
            dist = np.linalg.norm(finals - pol.goal, axis=1) / res.extent
            n_conv = int(np.sum(dist <= CONVERGED))
            n_spur = int(np.sum((dist > CONVERGED) & (lasts < SETTLED)))
            worst = float(np.max(dist))
            res.converged[mode], res.spurious[mode], res.worst[mode] = n_conv, n_spur, worst
            say(f"{shape}: grid, {mode}: {n_conv}/{res.n_grid} converged ({time.monotonic() - t0:.0f} s)")
        results.append(res)
    return {"meta": {"shapes": list(shapes), "modes": list(modes), "grid": grid, "folds": folds, "K": K,
                     "seconds": round(time.monotonic() - t0, 1)}, "shapes": results}


def render_shapes_markdown(result: dict[str, Any], command: str) -> str:
    modes = result["meta"]["modes"]
    shapes: list[ShapeResult] = result["shapes"]
    grid = result["meta"]["grid"]
    lines = [
        "| shape | mode | velocity RMSE (held-out) | cosine dissimilarity (held-out) | DTW (held-out) | "
        f"converged of {grid} × {grid} | spurious attractors | worst final distance |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in shapes:
        for mode in modes:
            name = "DMP (movement_primitives)" if mode == "dmp" else mode
            lines.append(
                f"| {r.shape} | {name} | {np.mean(r.rmse[mode]):.4f} | {np.mean(r.cos[mode]):.3f} | "
                f"{np.mean(r.dtw[mode]):.4f} | {r.converged[mode]}/{r.n_grid} | {r.spurious[mode]} | "
                f"{r.worst[mode]:.1e} |")
    summary = ["", "Mean over the shapes:", "", "| mode | velocity RMSE | cosine dissimilarity | DTW | converged | "
               "spurious |", "|---|---|---|---|---|---|"]
    for mode in modes:
        name = "DMP (movement_primitives)" if mode == "dmp" else mode
        summary.append(
            f"| {name} | {np.mean([np.mean(r.rmse[mode]) for r in shapes]):.4f} | "
            f"{np.mean([np.mean(r.cos[mode]) for r in shapes]):.3f} | "
            f"{np.mean([np.mean(r.dtw[mode]) for r in shapes]):.4f} | "
            f"{sum(r.converged[mode] for r in shapes)}/{sum(r.n_grid for r in shapes)} | "
            f"{sum(r.spurious[mode] for r in shapes)} |")
    return "\n".join([f"<!-- made by `{command}` in {result['meta']['seconds']:.0f} s -->", "", *lines, *summary,
                      ""])
