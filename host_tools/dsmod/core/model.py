"""The trained model: a GMM on [t, ẋ, θ̇] plus what the controller needs from the demonstrations.

``Model.save``/``Model.load`` round-trip losslessly through one ``.npz`` (arrays stored as float64,
metadata as a JSON string; no pickles).

``Model.validate`` is the one check of a model: it applies to the model the rules the firmware's blob loader
(``firmware/src/dsm_model.c``, docs/blob-format.md) applies to the blob the model exports to, in the loader's
order and with its status names (:class:`ModelError` ``code``), so that a model the Python reference accepts
is one the C runtime accepts. ``Model.load`` validates every model file (and turns any malformed content into
one line naming the file); training, export and reproduction validate the model they use.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from . import modulation as modes
from .autonomous import AutonomousField
from .coords import check_coords, column
from .gmr import VARIANCE_MODES, GmrResult, GmrTables, Variance, gmr, gmr_tables
from .limits import MAX_COMPONENTS, MAX_EFFECTORS, MAX_JOINTS, MAX_T, MAX_TICK, MIN_TICK
from .robot import Robot
from .status import LoaderError

if TYPE_CHECKING:
    from .demos import Demonstration

__all__ = ["Model", "ModelError", "MODEL_FORMAT", "MODULATIONS", "random_model"]

MODEL_FORMAT = "dsmod-model-1"
#: The shipped modulation modes; every mode the registry knows is dsmod.core.modulation.names().
MODULATIONS = tuple(m.name for m in modes.BUILTIN)
Modulation = str  # a registered mode's name (dsmod.core.modulation)
PRIOR_SUM_TOL = 1e-9  # the f64 loader's tolerance on the sum of the priors
AXIS_TOL = 1e-3  # the loader's tolerance on the length of a joint axis
_ARRAYS = ("priors", "means", "covs", "start", "end", "var_data")


class ModelError(LoaderError):
    """A model breaks a rule of the firmware's loader; ``code`` names the status the loader gives the blob
    of this model (``"DSM_E_WEIGHTS"`` ..., a member name of :class:`~dsmod.core.status.Status`); the message
    reads ``MESSAGE (CODE)`` as every loader's."""


@dataclass(eq=False)
class Model:
    """A GMM over v = [t, ẋ, θ̇] (dimension D = 1 + m + n, t in ticks 0..T, velocities per tick)."""

    priors: NDArray[np.float64]  # (K,)
    means: NDArray[np.float64]  # (K, D)
    covs: NDArray[np.float64]  # (K, D, D)
    n_steps: int  # T
    m: int  # task-space dims (3 per end-effector), 0 for joint-only models
    n: int  # joints
    start: NDArray[np.float64]  # (d,) mean demonstrated start [x; θ]
    end: NDArray[np.float64]  # (d,) mean demonstrated end
    var_data: NDArray[np.float64]  # (d,) variance of each velocity over the training rows
    tick: float = 0.01
    robot: Robot | None = None
    variance: Literal["paper", "moment"] = "paper"
    modulation: Modulation = "velocity"
    eps_rel: float = 1e-4
    reg: float = 1e-3
    log_likelihood: float = float("nan")  # mean per-row log-likelihood of the training data
    bic: float = float("nan")
    info: dict = field(default_factory=dict)  # training provenance: demos, K search, iterations
    # the state's coordinates [x; θ] (m + n) as the demonstrations named them, with their units (None: x in m,
    # joints in rad; dsmod.core.coords); kept in the file's metadata when set
    names: tuple[str, ...] | None = None
    units: tuple[str, ...] | None = None
    # the learnt field of the state (docs/numerics.md §9): what a mode with training_input "state" (autonomous)
    # runs on; None for the time-indexed modes. Its K, m, n are the model's (the blob's field section).
    autonomous: AutonomousField | None = None

    def __post_init__(self) -> None:
        self.priors = np.asarray(self.priors, dtype=float)
        self.means = np.asarray(self.means, dtype=float)
        self.covs = np.asarray(self.covs, dtype=float)
        self.start = np.asarray(self.start, dtype=float)
        self.end = np.asarray(self.end, dtype=float)
        self.var_data = np.asarray(self.var_data, dtype=float)
        k, dim = self.means.shape
        d = self.m + self.n
        if dim != 1 + d or self.covs.shape != (k, dim, dim) or self.priors.shape != (k,):
            raise ValueError(f"inconsistent model shapes: K={k}, D={dim}, m={self.m}, n={self.n}")
        if self.start.shape != (d,) or self.end.shape != (d,) or self.var_data.shape != (d,):
            raise ValueError("start, end and var_data must have m + n entries")
        if self.robot is not None and (self.robot.m != self.m or self.robot.n_joints != self.n):
            raise ValueError(f"robot {self.robot.name!r} has m={self.robot.m}, n={self.robot.n_joints}; "
                             f"model has m={self.m}, n={self.n}")
        if not modes.is_known(self.modulation):
            raise ValueError(f"modulation must be one of {modes.names()}")
        if self.autonomous is not None and (self.autonomous.m != self.m or self.autonomous.n != self.n
                                            or self.autonomous.n_components != k):
            raise ValueError(f"the autonomous field has K={self.autonomous.n_components}, m={self.autonomous.m}, "
                             f"n={self.autonomous.n}; the model K={k}, m={self.m}, n={self.n}")
        self.names, self.units = check_coords(self.names, self.units, d, "model")

    # ---- derived ---------------------------------------------------------------------------------
    @property
    def n_components(self) -> int:
        return int(self.priors.shape[0])

    @property
    def d(self) -> int:
        """Number of outputs m + n."""
        return self.m + self.n

    @cached_property
    def tables(self) -> GmrTables:
        return gmr_tables(self.priors, self.means, self.covs)

    @property
    def var_floor(self) -> NDArray[np.float64]:
        return self.eps_rel * self.var_data

    def gmr(self, tau: NDArray[np.float64] | float, variance: Variance | None = None) -> GmrResult:
        """GMR at ticks ``tau`` with this model's variance form unless ``variance`` is given."""
        return gmr(self.tables, tau, variance or self.variance)

    # ---- validation ------------------------------------------------------------------------------
    def validate(self, robot: Robot | None = None) -> None:
        """Raise :class:`ModelError` unless the firmware's loader accepts this model's blob (f64): every
        rule of docs/blob-format.md that the model's numbers decide, in the loader's order. ``robot``
        replaces the model's robot description (as ``dsmod reproduce --robot`` does)."""
        rob = robot if robot is not None else self.robot
        self._check_structure(rob)
        try:
            tick = float(self.tick)
        except (TypeError, ValueError):
            raise ModelError("DSM_E_FORMAT", f"tick {self.tick!r} is not a number") from None
        with np.errstate(all="ignore"):
            tab = gmr_tables(self.priors, self.means, self.covs, check=False)
            var_floor = self.var_floor
            self._check_finite(tick, rob, tab, var_floor)
            if not MIN_TICK <= tick <= MAX_TICK:
                raise ModelError("DSM_E_FORMAT", f"tick {tick:g} s outside {MIN_TICK:g}..{MAX_TICK:g} s")
            if rob is not None:
                _check_robot_numbers(rob, self.n)
            _check_gmr_tables(tab, var_floor)

    def _check_structure(self, rob: Robot | None) -> None:
        """The rules of :meth:`validate` on sizes and kinds: dimensions, the robot's presence, T, the modulation
        and variance, the autonomous field, the robot's tree."""
        k, n, m = self.n_components, self.n, self.m
        if m % 3 or not (1 <= k <= MAX_COMPONENTS and 1 <= n <= MAX_JOINTS and 0 <= m // 3 <= MAX_EFFECTORS):
            raise ModelError("DSM_E_DIMENSION", f"K={k} components, n={n} joints, m={m} task dimensions: the "
                             f"firmware takes K 1..{MAX_COMPONENTS} (DSM_MAX_COMPONENTS), n 1..{MAX_JOINTS} "
                             f"(DSM_MAX_JOINTS), m = 3 per end-effector, 0..{MAX_EFFECTORS} (DSM_MAX_EFFECTORS)")
        if m > 0 and rob is None:
            raise ModelError("DSM_E_FORMAT", f"a model with m={m} task dimensions needs its robot description")
        t_steps = self.n_steps
        if isinstance(t_steps, bool) or not isinstance(t_steps, (int, np.integer)) or not 1 <= t_steps <= MAX_T:
            raise ModelError("DSM_E_FORMAT", f"T={t_steps!r} ticks, must be an integer in 1..{MAX_T}")
        if not modes.is_known(self.modulation) or self.variance not in VARIANCE_MODES:
            raise ModelError("DSM_E_FORMAT", f"modulation {self.modulation!r} / variance {self.variance!r}: "
                             f"must be one of {modes.names()} / {VARIANCE_MODES}")
        if modes.get(self.modulation).training_input == "state" and self.autonomous is None:
            raise ModelError("DSM_E_FORMAT", f"modulation {self.modulation!r} runs on the learnt field of the state: "
                             f"the model has none (train with modulation={self.modulation!r})")
        if self.autonomous is not None:
            try:
                self.autonomous.check()
            except ValueError as exc:
                raise ModelError("DSM_E_FORMAT", f"autonomous field: {exc}") from None
        if rob is not None:
            for i, p in enumerate(rob.parents):
                if not -1 <= p < i:
                    raise ModelError("DSM_E_FORMAT", f"robot: joint {i} has parent {p} (must be -1..{i - 1})")
            for e, j in enumerate(rob.effector_joints):
                if not 0 <= j < n:
                    raise ModelError("DSM_E_FORMAT", f"robot: end-effector {e} hangs from joint {j} (n={n})")

    def _check_finite(self, tick: float, rob: Robot | None, tab: GmrTables, var_floor: NDArray[np.float64]) -> None:
        """Every real the blob would hold is finite (the first that is not is named)."""
        reals: list[tuple[str, NDArray[np.float64]]] = [("tick", np.array([tick]))]
        if rob is not None:
            reals += [("robot limit margin", np.array([rob.limit_margin])),
                      ("robot translations", rob.translations), ("robot axes", rob.axes),
                      ("robot lower limits", rob.lower), ("robot upper limits", rob.upper),
                      ("robot velocity limits", rob.vmax), ("robot tips", rob.tips)]
        reals += [("start", self.start), ("end", self.end), ("variance floor (eps_rel * var_data)", var_floor),
                  ("priors", tab.prior), ("means", self.means), ("covariances", tab.var_t),
                  ("covariances", tab.slope), ("covariances", tab.sighat)]
        for name, arr in reals:
            if not np.all(np.isfinite(np.asarray(arr, dtype=float))):
                raise ModelError("DSM_E_NONFINITE", f"{name}: a NaN or infinite number")

    # ---- persistence -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        meta = {
            "format": MODEL_FORMAT,
            "n_steps": int(self.n_steps),
            "m": int(self.m),
            "n": int(self.n),
            "tick": float(self.tick),
            "variance": self.variance,
            "modulation": self.modulation,
            "eps_rel": float(self.eps_rel),
            "reg": float(self.reg),
            "log_likelihood": float(self.log_likelihood),
            "bic": float(self.bic),
            "robot": None if self.robot is None else self.robot.to_json(),
            "info": self.info,
        }
        if self.names is not None:  # absent otherwise: files without names are as before
            meta["names"], meta["units"] = list(self.names), list(self.units or ())
        extra: dict[str, Any] = ({} if self.autonomous is None else
                 {f"field_{key}": v for key, v in self.autonomous.arrays().items()})  # absent: as before
        with open(path, "wb") as fh:
            np.savez(
                fh,
                **extra,
                meta=np.array(json.dumps(meta, sort_keys=True)),
                priors=self.priors,
                means=self.means,
                covs=self.covs,
                start=self.start,
                end=self.end,
                var_data=self.var_data,
            )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Model:
        """Read and validate a model file; ValueError (ModelError for a rule of the loader) with one line
        naming the file and the problem otherwise."""
        try:
            with open(path, "rb") as fh:
                magic = fh.read(4)
        except FileNotFoundError:
            raise ValueError(f"{path}: no such model file") from None
        except OSError as exc:
            raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if magic == b"DSMB":
            raise ValueError(f"{path}: is a parameter blob (dsmod export), not a model file (dsmod train)")
        if magic != b"PK\x03\x04":
            raise ValueError(f"{path}: not a dsmod model file (not an .npz archive)")
        missing: list[str] = []
        try:
            with np.load(path, allow_pickle=False) as z:
                names = set(z.files)
                missing = [key for key in ("meta", *_ARRAYS) if key not in names]
                if not missing:
                    raw_meta = str(z["meta"])
                    arrays: dict[str, Any] = {key: np.asarray(z[key], dtype=float) for key in _ARRAYS}
                    field_arrays = {key[6:]: np.asarray(z[key], dtype=float) for key in names
                                    if key.startswith("field_")}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError, TypeError) as exc:
            why = " ".join(str(exc).split()) or type(exc).__name__
            raise ValueError(f"{path}: not a readable dsmod model file (truncated or corrupt: {why})") from None
        if missing:
            raise ValueError(f"{path}: not a dsmod model file (no {missing[0]!r} in the archive)")
        try:
            meta = json.loads(raw_meta)
        except ValueError as exc:
            raise ValueError(f"{path}: model metadata is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ValueError(f"{path}: model metadata is a JSON {type(meta).__name__}, not an object")
        if meta.get("format") != MODEL_FORMAT:
            raise ValueError(f"{path}: not a dsmod model file (format {meta.get('format')!r})")

        def entry(key: str, kind: str, default: object = None) -> Any:
            if key not in meta:
                if default is not None:
                    return default
                raise ValueError(f"{path}: model metadata has no {key!r}")
            v = meta[key]
            ok = {"integer": isinstance(v, int) and not isinstance(v, bool),
                  "number": isinstance(v, (int, float)) and not isinstance(v, bool),
                  "string": isinstance(v, str), "object": isinstance(v, dict)}[kind]
            if not ok:
                raise ValueError(f"{path}: model metadata {key!r} is {json.dumps(v)[:40]}, not a JSON {kind}")
            return v

        fields_: dict[str, Any] = dict(
            n_steps=entry("n_steps", "integer"), m=entry("m", "integer"), n=entry("n", "integer"),
            tick=entry("tick", "number"), variance=entry("variance", "string"),
            modulation=entry("modulation", "string"), eps_rel=entry("eps_rel", "number"),
            reg=entry("reg", "number"), log_likelihood=entry("log_likelihood", "number"),
            bic=entry("bic", "number"), info=entry("info", "object", default={}),
        )
        for key in ("names", "units"):  # optional (files written before them have neither)
            v = meta.get(key)
            if v is not None and not (isinstance(v, list) and all(isinstance(e, str) for e in v)):
                raise ValueError(f"{path}: model metadata {key!r} is {json.dumps(v)[:40]}, not a list of strings")
            fields_[key] = None if v is None else tuple(v)
        if "robot" not in meta:
            raise ValueError(f"{path}: model metadata has no 'robot' (null for a model without one)")
        robot = None if meta["robot"] is None else _robot_from_meta(path, meta["robot"])
        try:
            if field_arrays:
                fields_["autonomous"] = AutonomousField.from_arrays(field_arrays)
        except (ValueError, KeyError, IndexError) as exc:
            raise ValueError(f"{path}: the autonomous field is not readable ({exc})") from None
        try:
            model = cls(robot=robot, **fields_, **arrays)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        try:
            model.validate()
        except ModelError as exc:
            raise ModelError(exc.code, f"{path}: {exc.message}") from None
        return model

    def __repr__(self) -> str:
        """One line: sizes, dimensions, robot and modes (no arrays)."""
        rob = "None" if self.robot is None else repr(self.robot.name)
        return (f"Model(K={self.n_components}, T={self.n_steps} ticks of {self.tick * 1e3:g} ms, m={self.m}, "
                f"n={self.n}, robot={rob}, modulation={self.modulation!r}, variance={self.variance!r}, "
                f"log-likelihood {self.log_likelihood:.4g} per row)")

    def plot(self, ax: Any = None, outputs: list[int] | None = None, demos: Sequence[Demonstration] | None = None,
             n_sigma: float = 2.0) -> Any:
        """The GMR (mean, 2σ band) with each component as a 2σ ellipse over t, per velocity output, as in
        Fig. 7 of the paper; returns the matplotlib Figure (:func:`dsmod.core.plot.plot_model`: ``outputs``
        default the end-effector's for m > 0, else every joint; ``ax`` an Axes or one per output;
        ``demos`` drawn light). Never selects a backend."""
        from .plot import plot_model

        return plot_model(self, ax=ax, outputs=outputs, demos=demos, n_sigma=n_sigma)

    def save_plot(self, path: str | Path, outputs: list[int] | None = None,
                  demos: Sequence[Demonstration] | None = None) -> Any:
        """Write :meth:`plot` to ``path`` from a figure pyplot does not manage; returns the Figure."""
        from .plot import plot_model, save_figure

        fig = plot_model(self, outputs=outputs, demos=demos, managed=False)
        save_figure(fig, path)
        return fig

    def describe(self) -> str:
        """A few human-readable lines."""
        kind = "joint-only" if self.m == 0 else f"{self.m // 3} end-effector(s)"
        rob = self.robot.name if self.robot is not None else "none"
        return "\n".join(
            [
                f"dsmod model: K={self.n_components} components, T={self.n_steps} ticks of {self.tick * 1e3:g} ms",
                f"  state: m={self.m} task dims ({kind}), n={self.n} joints; robot: {rob}",
                *([f"  coordinates: {', '.join(map(column, self.names, self.units or ()))}"]
                  if self.names is not None else []),
                f"  variance: {self.variance}; modulation: {self.modulation}; eps_rel={self.eps_rel:g}",
                f"  mean log-likelihood per sample: {self.log_likelihood:.4f}; BIC: {self.bic:.1f}",
            ]
        )


def _robot_from_meta(path: str | os.PathLike[str], text: object) -> Robot:
    """The robot description stored in a model file's metadata (ValueError in one line if malformed)."""
    if not isinstance(text, str):
        raise ValueError(f"{path}: model metadata 'robot' is a JSON {type(text).__name__}, not a description")
    try:
        d = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"{path}: robot description is not valid JSON ({exc})") from None
    if not isinstance(d, dict) or not isinstance(d.get("name"), str) or not isinstance(d.get("robot"), dict):
        raise ValueError(f"{path}: robot description is not an object with 'name' and 'robot'")
    try:
        return Robot.from_dict(d["name"], d["robot"])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except (KeyError, TypeError, IndexError, AttributeError) as exc:
        raise ValueError(f"{path}: robot description {d['name']!r} is malformed ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())})") from None


def random_model(rng: np.random.Generator, robot: Robot | None, n: int | None = None, K: int = 4,
                 T: int = 120, modulation: Modulation = "velocity", variance: Literal["paper", "moment"] = "paper",
                 spread: tuple[float, float] = (0.2, 0.4)) -> Model:
    """A random but well-formed model (for tests and benchmarks): K components spread over t with SPD
    covariances on [t, ẋ, θ̇]; start and end from postures near the robot's rest posture (``spread`` =
    standard deviations of start around rest and of end around start, rad), or, with no robot, a
    joint-only model of ``n`` free coordinates."""
    if robot is not None:
        n = robot.n_joints
        m = robot.m
        th0 = robot.clamp(robot.rest + rng.normal(0, spread[0], n))
        th1 = robot.clamp(th0 + rng.normal(0, spread[1], n))
        start = np.concatenate([robot.fk(th0), th0])
        end = np.concatenate([robot.fk(th1), th1])
    else:
        if n is None:
            raise ValueError("random_model: give a robot or the number of joints n")
        m = 0
        start = rng.normal(0, 1, n)
        end = start + rng.normal(0, 1, n)
    d = m + n
    dim = 1 + d
    means = np.zeros((K, dim))
    covs = np.zeros((K, dim, dim))
    for k in range(K):
        means[k, 0] = (k + 0.5) * T / K
        means[k, 1:] = (end - start) / T * (1 + rng.normal(0, 0.3, d))
        a = rng.normal(0, 1, (dim, dim)) * np.r_[T / K / 2, np.full(d, 1e-3)][:, None]
        covs[k] = a @ a.T + np.diag(np.r_[(T / K / 4) ** 2, np.full(d, 1e-8)])
    priors = rng.dirichlet(np.full(K, 5.0))
    var_data = np.full(d, 1e-5) * (1 + rng.random(d))
    return Model(priors=priors, means=means, covs=covs, n_steps=T, m=m, n=n, start=start, end=end,
                 var_data=var_data, robot=robot, modulation=modulation, variance=variance)


def _check_robot_numbers(rob: Robot, n: int) -> None:
    """The loader's rules on the robot's numbers: the margin, unit axes, the limits with the margin, vmax."""
    margin = float(rob.limit_margin)
    if not margin >= 0:
        raise ModelError("DSM_E_FORMAT", f"robot: limit margin {margin:g} is negative")
    norms = np.sqrt(np.sum(rob.axes * rob.axes, axis=1))
    for i, nv in enumerate(norms):
        if not abs(nv - 1.0) <= AXIS_TOL:
            raise ModelError("DSM_E_FORMAT", f"robot: axis of joint {i} has length {nv:.6g}, not 1")
    for i in range(n):
        if not (rob.upper[i] - rob.lower[i] > 2 * margin) or not rob.vmax[i] > 0:
            raise ModelError("DSM_E_FORMAT", f"robot: joint {i} has limits [{rob.lower[i]:g}, "
                             f"{rob.upper[i]:g}] with margin {margin:g} and vmax {rob.vmax[i]:g} "
                             "(needs upper - lower > 2 margin, vmax > 0)")


def _check_gmr_tables(tab: GmrTables, var_floor: NDArray[np.float64]) -> None:
    """The loader's rules on the GMR tables: positive floors, priors and variances in t, priors summing to 1,
    conditional variances >= 0, the log-weight constant finite."""
    bad = np.flatnonzero(~(var_floor > 0))
    if bad.size:
        raise ModelError("DSM_E_VARIANCE", f"variance floor eps_rel * var_data of output {int(bad[0])} is "
                         f"{float(var_floor[bad[0]]):g}, not positive")
    bad = np.flatnonzero(~(tab.prior > 0))
    if bad.size:
        raise ModelError("DSM_E_WEIGHTS", f"prior of component {int(bad[0])} is "
                         f"{float(tab.prior[bad[0]]):g}, not positive")
    psum = math.fsum(float(p) for p in tab.prior)
    if not abs(psum - 1.0) <= PRIOR_SUM_TOL:
        raise ModelError("DSM_E_WEIGHTS", f"priors sum to {psum:.12g}, not 1 (tolerance {PRIOR_SUM_TOL:g})")
    bad = np.flatnonzero(~(tab.var_t > 0))
    if bad.size:
        raise ModelError("DSM_E_VARIANCE", f"variance in t of component {int(bad[0])} is "
                         f"{float(tab.var_t[bad[0]]):g}, not positive")
    if not np.all(tab.sighat >= 0):
        raise ModelError("DSM_E_VARIANCE", "a conditional variance is negative")
    lw0 = np.log(tab.prior) - 0.5 * np.log(2.0 * np.pi * tab.var_t)
    if not np.all(np.isfinite(lw0)):
        raise ModelError("DSM_E_VARIANCE", "log(prior) - log(2 pi var_t)/2 overflows")
