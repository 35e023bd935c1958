"""The learnt time-invariant field (dsmod.core.autonomous, docs/numerics.md §9): stable by construction.

Oracles: scipy.linalg.expm for the exponential; direct evaluation of V = ξ̃ᵀPξ̃ (P rebuilt from the stored
factor) along the field's step and by finite differences of V along f; the demonstrations' own velocities;
the closed form of the guard's bound.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg
from dsmod.core.autonomous import (
    AutonomousField,
    _expm,
    field_eval,
    fit_field,
    gating,
    lyapunov,
    lyapunov_guard,
    rollout,
)
from dsmod.core.dataset import training_data
from dsmod.core.demos import read_demos
from repo import REPO


@pytest.fixture(scope="module")
def s_shape() -> tuple[AutonomousField, np.ndarray, np.ndarray]:
    data = training_data(read_demos(REPO / "data/demos/shapes2d/s"))
    field = fit_field(data.positions, data.velocities, 0, 5)
    return field, data.positions, data.velocities


@pytest.fixture(scope="module")
def noise_field() -> AutonomousField:
    """A field fitted to data that no stable field can follow (random walks that wander off): the property
    must hold all the same."""
    rng = np.random.default_rng(11)
    pos = np.cumsum(rng.normal(0, 0.02, (3, 41, 3)), axis=1)
    vel = np.zeros_like(pos)
    vel[:, :-1] = np.diff(pos, axis=1)
    return fit_field(pos, vel, 0, 3, max_nfev=20)


def _box(pos: np.ndarray, grow: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = pos.reshape(-1, pos.shape[-1]).min(0), pos.reshape(-1, pos.shape[-1]).max(0)
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo) * grow
    return c - r, c + r


def test_expm_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    # the field's exponents have norms ≲ 0.1; large norms square many times (both computations lose digits)
    for scale, tol in ((1e-3, 1e-15), (0.1, 1e-14), (1.0, 1e-13), (7.0, 1e-11)):
        b = rng.normal(0, scale, (6, 4, 4))
        want = np.stack([scipy.linalg.expm(x) for x in b])
        assert np.max(np.abs(_expm(b) - want)) <= tol * max(1.0, float(np.max(np.abs(want))))


@pytest.mark.parametrize("which", ["s_shape", "noise_field"])
def test_lyapunov_decreases_at_random_states(which: str, request: pytest.FixtureRequest) -> None:
    got = request.getfixturevalue(which)
    field: AutonomousField = got if isinstance(got, AutonomousField) else got[0]
    rng = np.random.default_rng(5)
    n = field.n
    scale = float(np.max(np.abs(field.gate_mean))) + 1e-3
    # states near the goal, across the demonstrations and far beyond them (1e-6 .. 100 times their size)
    rel = rng.normal(0, 1, (4000, n)) * scale * 10.0 ** rng.uniform(-6, 2, (4000, 1))
    p = field.L_theta @ field.L_theta.T
    v0 = np.einsum("ni,ij,nj->n", rel, p, rel)
    f = field_eval(field, rel).f
    nxt = rel + f
    v1 = np.einsum("ni,ij,nj->n", nxt, p, nxt)
    assert np.all(v1 < v0)  # strictly, at every state off the goal
    assert np.all(v1 <= np.exp(-2 * field.eps) * v0 * (1 + 1e-9))  # at the guaranteed rate
    # the continuous-time derivative along f, by central differences of V (an independent evaluation)
    hstep = 1e-3
    vp = lyapunov(field.L_theta, rel + hstep * f)
    vm = lyapunov(field.L_theta, rel - hstep * f)
    assert np.all((vp - vm) / (2 * hstep) < 0)
    assert np.allclose(lyapunov(field.L_theta, rel), v0, rtol=1e-12)
    # the goal is an equilibrium
    assert np.all(field_eval(field, np.zeros((1, n))).f == 0.0)
    assert field.contraction() <= np.exp(-field.eps) * (1 + 1e-12) and field.rho < 1


def test_every_start_of_a_grid_converges(s_shape: tuple[AutonomousField, np.ndarray, np.ndarray]) -> None:
    field, pos, _ = s_shape
    goal = pos[:, -1].mean(0)
    lo, hi = _box(pos, 1.2)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 16), np.linspace(lo[1], hi[1], 16))
    starts = np.column_stack([gx.ravel(), gy.ravel()]) - goal
    t_steps = pos.shape[1] - 1
    path = rollout(field, starts, 20 * t_steps)
    extent = float(np.max(hi - lo))
    assert np.all(np.linalg.norm(path[:, -1], axis=1) < 1e-6 * extent)
    # V never rises along any path (monotone descent, not merely convergence)
    v = np.stack([lyapunov(field.L_theta, p) for p in path])
    assert np.all(np.diff(v, axis=1) <= 0)


def test_field_follows_the_demonstrations(s_shape: tuple[AutonomousField, np.ndarray, np.ndarray]) -> None:
    field, pos, vel = s_shape
    rel = (pos - pos[:, -1:, :]).reshape(-1, 2)
    v = vel.reshape(-1, 2)
    f = field_eval(field, rel).f
    moving = np.linalg.norm(v, axis=1) > 1e-3 * np.max(np.linalg.norm(v, axis=1))
    fm, vm = f[moving], v[moving]
    cos = np.sum(fm * vm, axis=1) / (np.linalg.norm(fm, axis=1) * np.linalg.norm(vm, axis=1))
    assert np.mean(1 - cos) < 0.05
    rmse = np.sqrt(np.mean(np.sum((f - v) ** 2, axis=1)))
    assert rmse < 0.5 * np.sqrt(np.mean(np.sum(v * v, axis=1)))
    # the reproduction from each demonstration's start stays near that demonstration
    for i in range(pos.shape[0]):
        path = rollout(field, rel.reshape(pos.shape)[i, :1], pos.shape[1] - 1)[0] + pos[i, -1]
        dist = np.min(np.linalg.norm(path[:, None, :] - pos[i][None, :, :], axis=2), axis=1)
        assert np.max(dist) < 0.1  # the S is 1 unit tall, 0.6 wide


def test_gating_is_a_convex_combination(s_shape: tuple[AutonomousField, np.ndarray, np.ndarray]) -> None:
    field = s_shape[0]
    rng = np.random.default_rng(2)
    z = rng.normal(0, 5, (500, 2))
    h = gating(field, z)
    assert np.all(h >= 0) and np.allclose(h.sum(1), 1.0, atol=1e-14)
    # against a direct evaluation of the Gaussian densities
    cov = np.stack([np.linalg.inv(li.T @ li) for li in field.gate_linv])
    logp = np.stack([field.gate_lw0[k] - 0.5 * np.einsum("ni,ij,nj->n", z - field.gate_mean[k],
                                                         np.linalg.inv(cov[k]), z - field.gate_mean[k])
                     for k in range(field.n_components)], axis=1)
    w = np.exp(logp - logp.max(1, keepdims=True))
    assert np.allclose(h, w / w.sum(1, keepdims=True), atol=1e-12)


def test_arrays_round_trip(s_shape: tuple[AutonomousField, np.ndarray, np.ndarray]) -> None:
    field = s_shape[0]
    back = AutonomousField.from_arrays(field.arrays())
    for k, v in field.arrays().items():
        assert np.array_equal(back.arrays()[k], v)
    bad = field.arrays()
    bad["A_theta"] = bad["A_theta"][:, :1]
    with pytest.raises(ValueError, match="A_theta"):
        AutonomousField.from_arrays(bad)


def test_guard_keeps_the_decrease() -> None:
    rng = np.random.default_rng(9)
    n_kept = n_cut = 0
    for _ in range(2000):
        n = 5
        low = np.tril(rng.normal(0, 1, (n, n)))
        low[np.diag_indices(n)] = np.abs(low[np.diag_indices(n)]) + 0.1
        rel = rng.normal(0, 1, n)
        y = rel @ low
        f = -0.05 * rng.uniform(0, 1) * np.linalg.solve(low.T, y)  # a step that lowers V
        step = f + rng.normal(0, 0.1, n) * 10.0 ** rng.uniform(-3, 0)
        out, lam = lyapunov_guard(low, rel, f, step)
        v0, vf = lyapunov(low, rel)[0], lyapunov(low, rel + f)[0]
        c = 0.5 * (v0 + vf)
        vo = lyapunov(low, rel + out)[0]
        assert vo <= c * (1 + 1e-12)
        if lyapunov(low, rel + step)[0] <= c:
            assert lam == 1.0 and np.array_equal(out, step)
            n_kept += 1
        else:
            assert 0 <= lam < 1
            assert vo == pytest.approx(c, rel=1e-9)  # the largest λ: on the bound
            assert np.allclose(out, f + lam * (step - f), rtol=0, atol=1e-15)
            n_cut += 1
    assert n_kept > 100 and n_cut > 100


@pytest.fixture(scope="module")
def reach() -> tuple[AutonomousField, object, np.ndarray, np.ndarray]:
    from dsmod.core.robot import load_robot

    robot = load_robot("hoap2")
    data = training_data(read_demos(REPO / "data/demos/hoap2_reach"), n_steps=120, robot=robot)
    field = fit_field(data.positions, data.velocities, data.m, 4, max_nfev=25)
    floor = 1e-4 * np.maximum(np.var(data.velocities.reshape(-1, data.m + data.n), axis=0), 1e-12)
    return field, robot, data.positions, floor


def test_closed_loop_with_eq21_and_the_guard(reach: tuple[AutonomousField, object, np.ndarray, np.ndarray]) -> None:
    """Task and joint blocks through Eq. 21 (m = 3, n = 5, the Hoap2 arm), the ideal plant: with the guard V_θ
    falls every tick by at least the guard's factor ½(1 + e^{-2ε}), from the demonstrations' starts, from starts
    pushed 0.3 rad away and towards goals moved 3 cm (the goal posture by the controller's IK), and the hand ends
    at the goal; without the guard (Eq. 21's step as it is) V_θ is not monotone somewhere on the way."""
    from dsmod.core.autonomous import autonomous_step
    from dsmod.core.controller import ik

    field, robot, pos, floor = reach
    rob: Any = robot
    m = field.m
    rng = np.random.default_rng(8)
    end = pos[:, -1].mean(0)
    factor = 0.5 * (1 + np.exp(-2 * field.eps))
    rises_unguarded = 0
    n_cut = 0
    for trial in range(8):
        th0 = pos[trial % pos.shape[0], 0, m:] + (rng.normal(0, 0.3, 5) if trial >= 3 else 0.0)
        gx = end[:m] + (rng.normal(0, 0.03, 3) if trial % 2 else 0.0)
        gth = ik(rob, gx, end[m:]) if trial % 2 else end[m:]
        goal = np.concatenate([rob.fk(gth), gth])
        for guarded in (True, False):
            th = rob.clamp(th0.copy())
            v_prev = lyapunov(field.L_theta, th - gth)[0]
            for _ in range(1500):
                st = autonomous_step(field, th, rob.fk(th), goal, floor, rob.jacobian(th))
                th = th + (st.dtheta if guarded else st.dtheta_eq21)
                v = lyapunov(field.L_theta, th - gth)[0]
                if guarded:
                    assert v <= factor * v_prev * (1 + 1e-9) + 1e-28  # down to round-off of θ (1e-14 rad)
                    n_cut += st.lam < 1
                elif v > v_prev * (1 + 1e-12):
                    rises_unguarded += 1
                v_prev = v
            if guarded:
                assert np.max(np.abs(th - gth)) < 1e-6
                assert np.linalg.norm(rob.fk(th) - goal[:m]) < 1e-6
    assert n_cut > 0 and rises_unguarded > 0  # the guard had work to do, and it was needed
