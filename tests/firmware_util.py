"""Helpers shared by the firmware parity tests (tests/test_firmware_*.py): load the C runtime or skip
with the reason, random models, blob surgery."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from dsmod import cruntime
from dsmod.model import Model
from dsmod.robot import Robot

# float build tolerance: relative to the movement's range (the bound)
F32_REL = 1e-4


def runtime(real: str) -> cruntime.CRuntime:
    """The C runtime of that precision, or a skip that says what to build (never a silent pass)."""
    try:
        return cruntime.load(real)
    except cruntime.CRuntimeError as exc:
        pytest.skip(f"C runtime ({real}) not available: {exc}")


def random_model(rng: np.random.Generator, robot: Robot | None, n: int | None = None, K: int = 4,
                 T: int = 120, modulation: str = "velocity", variance: str = "paper") -> Model:
    """A random but well-formed model: SPD covariances on [t, ẋ, θ̇], start/end from postures."""
    if robot is not None:
        n = robot.n_joints
        m = robot.m
        th0 = robot.clamp(robot.rest + rng.normal(0, 0.2, n))
        th1 = robot.clamp(th0 + rng.normal(0, 0.4, n))
        start = np.concatenate([robot.fk(th0), th0])
        end = np.concatenate([robot.fk(th1), th1])
    else:
        assert n is not None
        m = 0
        start = rng.normal(0, 1, n)
        end = start + rng.normal(0, 1, n)
    d = m + n
    D = 1 + d
    means = np.zeros((K, D))
    covs = np.zeros((K, D, D))
    for k in range(K):
        means[k, 0] = (k + 0.5) * T / K
        means[k, 1:] = (end - start) / T * (1 + rng.normal(0, 0.3, d))
        a = rng.normal(0, 1, (D, D)) * np.r_[T / K / 2, np.full(d, 1e-3)][:, None]
        covs[k] = a @ a.T + np.diag(np.r_[(T / K / 4) ** 2, np.full(d, 1e-8)])
    priors = rng.dirichlet(np.full(K, 5.0))
    var_data = np.full(d, 1e-5) * (1 + rng.random(d))
    return Model(priors=priors, means=means, covs=covs, n_steps=T, m=m, n=n, start=start, end=end,
                 var_data=var_data, robot=robot, modulation=modulation, variance=variance)


def fix_crc(blob: bytearray) -> bytearray:
    length = struct.unpack_from("<I", blob, 36)[0]
    struct.pack_into("<I", blob, length - 4, zlib.crc32(bytes(blob[: length - 4])))
    return blob
