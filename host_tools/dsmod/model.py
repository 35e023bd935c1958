"""The trained model: a GMM on [t, ẋ, θ̇] plus what the controller needs from the demonstrations.

``Model.save``/``Model.load`` round-trip losslessly through one ``.npz`` (arrays stored as float64,
metadata as a JSON string; no pickles).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .gmr import GmrResult, GmrTables, Variance, gmr, gmr_tables
from .robot import Robot

__all__ = ["Model", "MODEL_FORMAT", "MODULATIONS", "random_model"]

MODEL_FORMAT = "dsmod-model-1"
MODULATIONS = ("velocity", "acceleration")
Modulation = Literal["velocity", "acceleration"]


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
        if self.modulation not in MODULATIONS:
            raise ValueError(f"modulation must be one of {MODULATIONS}")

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
        with open(path, "wb") as fh:
            np.savez(
                fh,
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
        try:
            with open(path, "rb") as fh:
                magic = fh.read(4)
        except FileNotFoundError:
            raise ValueError(f"{path}: no such model file") from None
        if magic == b"DSMB":
            raise ValueError(f"{path}: is a parameter blob (dsmod export), not a model file (dsmod train)")
        if magic != b"PK\x03\x04":
            raise ValueError(f"{path}: not a dsmod model file (not an .npz archive)")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ("priors", "means", "covs", "start", "end", "var_data")}
        except FileNotFoundError:
            raise ValueError(f"{path}: no such model file") from None
        except (KeyError, ValueError, OSError) as exc:
            raise ValueError(f"{path}: not a dsmod model file ({exc})") from None
        if meta.get("format") != MODEL_FORMAT:
            raise ValueError(f"{path}: not a dsmod model file (format {meta.get('format')!r})")
        robot = None if meta["robot"] is None else Robot.from_json(meta["robot"])
        return cls(
            n_steps=int(meta["n_steps"]),
            m=int(meta["m"]),
            n=int(meta["n"]),
            tick=float(meta["tick"]),
            robot=robot,
            variance=meta["variance"],
            modulation=meta["modulation"],
            eps_rel=float(meta["eps_rel"]),
            reg=float(meta["reg"]),
            log_likelihood=float(meta["log_likelihood"]),
            bic=float(meta["bic"]),
            info=meta.get("info", {}),
            **arrays,
        )

    def describe(self) -> str:
        """A few human-readable lines."""
        kind = "joint-only" if self.m == 0 else f"{self.m // 3} end-effector(s)"
        rob = self.robot.name if self.robot is not None else "none"
        return "\n".join(
            [
                f"dsmod model: K={self.n_components} components, T={self.n_steps} ticks of {self.tick * 1e3:g} ms",
                f"  state: m={self.m} task dims ({kind}), n={self.n} joints; robot: {rob}",
                f"  variance: {self.variance}; modulation: {self.modulation}; eps_rel={self.eps_rel:g}",
                f"  mean log-likelihood per sample: {self.log_likelihood:.4f}; BIC: {self.bic:.1f}",
            ]
        )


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
