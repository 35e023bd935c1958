"""An estimator-style face of the functional API: :class:`Skill` holds the training options and the controller's
γ0 and clock, ``fit`` trains, ``reproduce`` / ``to_blob`` / ``controller`` use what it learnt, ``save`` /
``load`` keep it in one model file::

    skill = dsmod.Skill(robot="hoap2").fit("data/bucket/demos.lcmlog")
    traj = skill.reproduce(goal_x=[0.10, 0.13, -0.03])
    skill.save("out/bucket.npz"); skill = dsmod.Skill.load("out/bucket.npz")

Every number is the functional API's: ``Skill(**options).fit(demos).model`` is ``dsmod.train(demos,
**options)``, ``skill.reproduce(**kw)`` is ``dsmod.reproduce(skill.model, gamma0=skill.gamma0, **kw)``,
``skill.to_blob(real)`` is ``dsmod.to_blob(skill.model, real, gamma0=skill.gamma0, clock=skill.clock)``.
The file is an ordinary model file (``dsmod reproduce``, ``dsmod export`` and :meth:`Model.load` read it);
the skill's options travel in its metadata (``info["skill"]``), and a model file without them loads as a
skill of the model's own settings.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import modulation as modes
from .controller import CLOCKS, DEFAULT_CLOCK, DEFAULT_GAMMA0, Controller
from .dataset import check_limits
from .demos import Demonstration, read_demos
from .export import to_blob
from .gmm import CRITERIA, Criterion, Init
from .gmr import VARIANCE_MODES, Variance
from .model import Model, Modulation
from .obstacles import DEFAULT_AVOID, Obstacle
from .reproduce import Trajectory, _engine, reproduce
from .robot import Robot, load_robot
from .train import DEFAULT_CRITERION, DEFAULT_K_RANGE, train

__all__ = ["Skill", "NotFittedError"]

_PARAMS = ("n_components", "robot", "modulation", "variance", "k_range", "criterion", "n_steps", "tick", "init",
           "seed", "eps_rel", "reg", "gamma0", "clock")
DemoSource = Sequence[Demonstration] | str | os.PathLike[str] | Sequence[str | os.PathLike[str]]


class NotFittedError(ValueError):
    """The skill has no model yet: call ``fit`` (or ``Skill.load``) first."""


class Skill:
    """A skill learnt from demonstrations: the options of :func:`dsmod.train` (``n_components`` None: K chosen
    over ``k_range`` by ``criterion``), and the controller's ``gamma0`` and ``clock`` that :meth:`reproduce`,
    :meth:`to_blob` and :meth:`controller` use unless told otherwise. ``robot`` is a name (``"hoap2"``), a
    description file (``FILE.json[:NAME]``) or a :class:`~dsmod.Robot`; None: a joint-only (or free-state)
    model. ``progress`` receives training's one-line messages (None: the ``dsmod.train`` logger).

    After :meth:`fit`: :attr:`model` (the :class:`~dsmod.Model`), :attr:`demos` (what it was fitted on)."""

    def __init__(self, n_components: int | None = None, *, robot: Robot | str | None = None,
                 modulation: Modulation = "velocity", variance: Variance = "paper",
                 k_range: tuple[int, int] = DEFAULT_K_RANGE, criterion: Criterion = DEFAULT_CRITERION,
                 n_steps: int | None = None, tick: float = 0.01, init: Init = "slices", seed: int = 0,
                 eps_rel: float = 1e-4, reg: float = 1e-3, gamma0: float = DEFAULT_GAMMA0,
                 clock: str = DEFAULT_CLOCK, progress: Callable[[str], None] | None = None) -> None:
        self.n_components = n_components
        self.robot = robot
        self.modulation: Modulation = modulation
        self.variance: Variance = variance
        self.k_range = (int(k_range[0]), int(k_range[1]))
        self.criterion: Criterion = criterion
        self.n_steps = n_steps
        self.tick = float(tick)
        self.init: Init = init
        self.seed = int(seed)
        self.eps_rel = float(eps_rel)
        self.reg = float(reg)
        self.gamma0 = float(gamma0)
        self.clock = clock
        self.progress = progress
        self._model: Model | None = None
        self._demos: list[Demonstration] = []
        self._check()

    def _check(self) -> None:
        """One-line ValueError for an option train or the controller would refuse."""
        for name, value, allowed in (("modulation", self.modulation, modes.names()),
                                     ("variance", self.variance, VARIANCE_MODES),
                                     ("criterion", self.criterion, CRITERIA), ("clock", self.clock, CLOCKS)):
            if value not in allowed:
                raise ValueError(f"Skill: {name} must be one of {', '.join(allowed)}, got {value!r}")
        check_limits(n_components=self.n_components, k_range=self.k_range, n_steps=self.n_steps, tick=self.tick)
        if not (self.gamma0 >= 0 and np.isfinite(self.gamma0)):
            raise ValueError(f"Skill: gamma0 must be finite and >= 0, got {self.gamma0!r}")

    # ---- sklearn-style parameters --------------------------------------------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor's options (``progress`` included), as ``Skill(**params)`` takes them."""
        return {**{name: getattr(self, name) for name in _PARAMS}, "progress": self.progress}

    def set_params(self, **params: Any) -> Skill:
        """Change options (an unknown name is a ValueError); the fitted model stays until the next fit."""
        unknown = sorted(set(params) - set(_PARAMS) - {"progress"})
        if unknown:
            raise ValueError(f"Skill: unknown option {unknown[0]!r}; options: {', '.join(_PARAMS)}, progress")
        old = self.get_params()
        for name, value in params.items():
            setattr(self, name, value)
        try:
            self._check()
        except ValueError:
            for name, value in old.items():
                setattr(self, name, value)
            raise
        return self

    # ---- fitting --------------------------------------------------------------------------------------
    def fit(self, demos: DemoSource) -> Skill:
        """Train on ``demos`` (a list of :class:`~dsmod.Demonstration`, or files / folders: CSV, NPZ and, with
        ``dsmod`` imported, LCM logs, read with the skill's robot) and return the skill."""
        robot = None if self.robot is None else load_robot(self.robot)
        if isinstance(demos, (str, os.PathLike)) or (
                isinstance(demos, Sequence) and demos and all(isinstance(d, (str, os.PathLike)) for d in demos)):
            paths: Any = demos
            found = read_demos(paths, robot=robot)
        else:
            found = list(demos)  # type: ignore[arg-type]
            if not all(isinstance(d, Demonstration) for d in found):
                raise ValueError("Skill.fit takes Demonstrations or paths of demonstration files")
        self._model = train(found, n_components=self.n_components, k_range=self.k_range, n_steps=self.n_steps,
                            robot=robot, seed=self.seed, tick=self.tick, init=self.init, variance=self.variance,
                            modulation=self.modulation, eps_rel=self.eps_rel, reg=self.reg, progress=self.progress,
                            criterion=self.criterion)
        self._demos = found
        return self

    @property
    def is_fitted(self) -> bool:
        return self._model is not None

    @property
    def model(self) -> Model:
        """The trained model (NotFittedError before :meth:`fit` or :meth:`load`)."""
        if self._model is None:
            raise NotFittedError("this Skill is not fitted yet: call fit(demos) or Skill.load(path) first")
        return self._model

    @property
    def demos(self) -> list[Demonstration]:
        """The demonstrations of the last :meth:`fit` (empty after :meth:`load`)."""
        return list(self._demos)

    # ---- using it -------------------------------------------------------------------------------------
    def reproduce(self, start_theta: ArrayLike | None = None, goal_x: ArrayLike | None = None,
                  goal_theta: ArrayLike | None = None, robot: Robot | None = None, gamma0: float | None = None,
                  modulation: str | None = None, n_ticks: int | None = None, perturb: Any = None,
                  goal_switch: Any = None, engine: str = "python", controller_factory: Any = None,
                  clock: str | None = None, hold: Any = None, obstacles: Sequence[Obstacle] | None = None,
                  avoid: bool = DEFAULT_AVOID) -> Trajectory:
        """:func:`dsmod.reproduce` of :attr:`model`, the same keywords; ``gamma0`` and ``clock`` None: the
        skill's."""
        return reproduce(self.model, start_theta=start_theta, goal_x=goal_x, goal_theta=goal_theta, robot=robot,
                         gamma0=self.gamma0 if gamma0 is None else gamma0, modulation=modulation, n_ticks=n_ticks,
                         perturb=perturb, goal_switch=goal_switch, engine=engine,
                         controller_factory=controller_factory, clock=self.clock if clock is None else clock,
                         hold=hold, obstacles=obstacles, avoid=avoid)

    def to_blob(self, real: str = "f64", **kwargs: Any) -> bytes:
        """:func:`dsmod.to_blob` of :attr:`model` with the skill's ``gamma0`` and ``clock`` (``kwargs``: the
        other keywords of to_blob, or these two to override them)."""
        kwargs.setdefault("gamma0", self.gamma0)
        kwargs.setdefault("clock", self.clock)
        return to_blob(self.model, real=real, **kwargs)  # type: ignore[arg-type]

    def controller(self, engine: str = "python", **kwargs: Any) -> Any:
        """A controller of :attr:`model` with the skill's ``gamma0`` and ``clock``: ``engine="python"`` a
        :class:`dsmod.Controller` (``kwargs``: its keywords), ``"c"`` / ``"c-f32"`` the C runtime's
        (:class:`dsmod.cruntime.CController` of the blob of that precision, as ``reproduce(engine=...)`` runs
        it; ``kwargs``: ``robot``, ``modulation``, ``avoid``)."""
        kwargs.setdefault("gamma0", self.gamma0)
        kwargs.setdefault("clock", self.clock)
        if engine == "python":
            return Controller(self.model, **kwargs)
        return _engine(engine)(self.model, **kwargs)

    def plot(self, ax: Any = None, demos: Sequence[Demonstration] | None = None, **kwargs: Any) -> Any:
        """:meth:`Model.plot` (Fig. 7) with the fitted demonstrations drawn light unless ``demos`` is given."""
        return self.model.plot(ax=ax, demos=demos if demos is not None else (self._demos or None), **kwargs)

    # ---- persistence ----------------------------------------------------------------------------------
    def _saved_params(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: getattr(self, name) for name in _PARAMS}
        out["k_range"] = list(self.k_range)
        rob = self.robot
        out["robot"] = rob.name if isinstance(rob, Robot) else rob  # the description itself is the model's
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :attr:`model` (its options in the metadata's ``info["skill"]``) to ``path``; returns it. The
        folder is made if missing."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        model = self.model
        dataclasses.replace(model, info={**model.info, "skill": self._saved_params()}).save(p)
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str], progress: Callable[[str], None] | None = None) -> Skill:
        """The skill of a model file (:meth:`save`, or any ``dsmod train`` output: then the model's own
        modulation, variance, tick and robot, K as trained, γ0 and clock the defaults); validated as
        :meth:`Model.load` validates."""
        model = Model.load(path)
        saved = model.info.get("skill")
        params: dict[str, Any] = {}
        if isinstance(saved, dict):
            params = {k: v for k, v in saved.items() if k in _PARAMS}
            if isinstance(params.get("k_range"), list):
                params["k_range"] = tuple(params["k_range"])
        else:
            params = {"n_components": None if "k_selection" in model.info else model.n_components,
                      "modulation": model.modulation, "variance": model.variance, "tick": model.tick,
                      "eps_rel": model.eps_rel, "reg": model.reg}
        params["robot"] = model.robot  # the description the model carries, whatever name it was given by
        try:
            skill = cls(**params, progress=progress)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: the skill's options in the metadata are not valid ({exc})") from None
        skill._model = model
        return skill

    def __repr__(self) -> str:
        """One line: the robot, the modes, K (or how it is chosen) and, once fitted, the model's sizes."""
        rob = self.robot.name if isinstance(self.robot, Robot) else self.robot
        head = f"Skill(robot={rob!r}, modulation={self.modulation!r}, gamma0={self.gamma0:g}, clock={self.clock!r}"
        if self._model is None:
            k = (f"K={self.n_components}" if self.n_components is not None
                 else f"K by {self.criterion} over {self.k_range[0]}..{self.k_range[1]}")
            return f"{head}, {k}, not fitted)"
        m = self._model
        names = f" ({', '.join(m.names)})" if m.names is not None else ""
        fitted = f", {len(self._demos)} demonstrations" if self._demos else ""
        return (f"{head}, K={m.n_components}, T={m.n_steps} ticks of {m.tick * 1e3:g} ms, m={m.m}, "
                f"n={m.n}{names}{fitted})")
