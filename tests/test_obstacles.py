"""The obstacle-avoidance stage of docs/numerics.md §8 in the Python reference, each piece against an
independent oracle: the distance functions against densely sampled surfaces and a point-in-shape test, the
normals against central differences of d, the control points against finite differences of their
positions, one modulation step against the matrix form E D E⁻¹ built from an explicit orthonormal basis,
the stage's solve against a KKT solve of its weighted least-squares problem, impenetrability and
convergence of a point mass under the modulated attractor DS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dsmod.core.obstacles import (
    FLAG_GRASP_TARGET,
    Obstacle,
    ObstacleError,
    Shape,
    approach_contact,
    approach_funnel,
    approach_goal,
    avoid,
    control_point_layout,
    control_points,
    distance,
    goal_influence,
    khansari_weights,
    modulate_point,
    modulation_step,
    normal,
    parse_obstacle,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

PROFILE = dict(derandomize=True, database=None, deadline=None, max_examples=25,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ---- the oracle: sampled surfaces and point-in-shape tests, built without the module's formulas -------
def _basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An orthonormal basis (e1, e2, axis/|axis|) from Gram-Schmidt on the coordinate axes."""
    z = axis / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    e1 = helper - np.dot(helper, z) * z
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(z, e1), z


def _grid(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n


def surface(ob: Obstacle, res: float) -> tuple[np.ndarray, float]:
    """Points on the obstacle's surface no farther than ``res`` apart, and an upper bound of the distance of
    any surface point to the nearest sample."""
    p = np.array(ob.p)
    if ob.shape == Shape.SPHERE or ob.shape == Shape.CAPSULE:
        r = ob.size[0]
        a = p
        b = p if ob.shape == Shape.SPHERE else np.array(ob.q)
        L = float(np.linalg.norm(b - a))
        e1, e2, z = _basis(b - a) if L > 0 else (np.eye(3)[0], np.eye(3)[1], np.eye(3)[2])
        nphi = max(8, int(math.ceil(2 * math.pi * r / res)))
        nt = max(4, int(math.ceil(math.pi * r / res)))
        phi = 2 * math.pi * _grid(nphi)
        th = math.pi / 2 * _grid(nt)  # polar angle of a half sphere
        pts = []
        for cap, sign in ((b, 1.0), (a, -1.0)):  # two hemispheres
            T, PH = np.meshgrid(th, phi)
            dirs = (np.sin(T)[..., None] * (np.cos(PH)[..., None] * e1 + np.sin(PH)[..., None] * e2)
                    + sign * np.cos(T)[..., None] * z)
            pts.append(cap + r * dirs.reshape(-1, 3))
        if L > 0:
            nl = max(2, int(math.ceil(L / res)))
            s = L * _grid(nl)
            S, PH = np.meshgrid(s, phi)
            ring = np.cos(PH)[..., None] * e1 + np.sin(PH)[..., None] * e2
            pts.append(a + S[..., None] * z + r * ring)
            gap = math.hypot(L / nl, 2 * math.pi * r / nphi)
        else:
            gap = 0.0
        gap = max(gap, math.hypot(math.pi / 2 * r / nt, 2 * math.pi * r / nphi))
        return np.concatenate([q.reshape(-1, 3) for q in pts]), gap
    if ob.shape == Shape.BOX:
        h = np.array(ob.size)
        rot = Rotation.from_euler("z", ob.yaw).as_matrix()
        pts = []
        gap = 0.0
        for ax in range(3):
            u, v = [i for i in range(3) if i != ax]
            nu, nv = max(2, int(math.ceil(2 * h[u] / res))), max(2, int(math.ceil(2 * h[v] / res)))
            U, V = np.meshgrid(-h[u] + 2 * h[u] * _grid(nu), -h[v] + 2 * h[v] * _grid(nv))
            gap = max(gap, math.hypot(2 * h[u] / nu, 2 * h[v] / nv))
            for sign in (-1.0, 1.0):
                q = np.zeros(U.shape + (3,))
                q[..., ax] = sign * h[ax]
                q[..., u], q[..., v] = U, V
                pts.append(q.reshape(-1, 3))
        local = np.concatenate(pts)
        return p + local @ rot.T, gap
    if ob.shape == Shape.CYLINDER:
        r, H = ob.size[0], ob.size[1]
        nphi = max(8, int(math.ceil(2 * math.pi * r / res)))
        nz = max(2, int(math.ceil(H / res)))
        nr = max(2, int(math.ceil(r / res)))
        phi = 2 * math.pi * _grid(nphi)
        Z, PH = np.meshgrid(H * _grid(nz), phi)
        side = np.stack([r * np.cos(PH), r * np.sin(PH), Z], axis=-1).reshape(-1, 3)
        R, PH2 = np.meshgrid(r * _grid(nr), phi)
        disc = np.stack([R * np.cos(PH2), R * np.sin(PH2), np.zeros_like(R)], axis=-1).reshape(-1, 3)
        top = disc + np.array([0.0, 0.0, H])
        gap = max(math.hypot(2 * math.pi * r / nphi, H / nz), math.hypot(2 * math.pi * r / nphi, r / nr))
        return p + np.concatenate([side, disc, top]), gap
    raise AssertionError(ob.shape)


def inside(ob: Obstacle, x: np.ndarray) -> np.ndarray:
    """Point-in-shape (strictly inside) for points x (N, 3), from the shape's definition."""
    p = np.array(ob.p)
    if ob.shape == Shape.SPHERE:
        return np.linalg.norm(x - p, axis=1) < ob.size[0]
    if ob.shape == Shape.BOX:
        local = (x - p) @ Rotation.from_euler("z", ob.yaw).as_matrix()  # rows: Rᵀ(x − p)
        return np.all(np.abs(local) < np.array(ob.size), axis=1)
    if ob.shape == Shape.CYLINDER:
        w = x - p
        return (np.hypot(w[:, 0], w[:, 1]) < ob.size[0]) & (w[:, 2] > 0) & (w[:, 2] < ob.size[1])
    if ob.shape == Shape.CAPSULE:
        seg = p + np.linspace(0.0, 1.0, 20001)[:, None] * (np.array(ob.q) - p)
        dist, _ = cKDTree(seg).query(x)
        return dist < ob.size[0]
    raise AssertionError(ob.shape)


# ---- random shapes -----------------------------------------------------------------------------------
coord = st.floats(-0.2, 0.2, allow_nan=False)
size = st.floats(0.01, 0.08, allow_nan=False)
vec = st.tuples(coord, coord, coord)


@st.composite
def obstacles(draw: st.DrawFn, shape: Shape | None = None) -> Obstacle:
    kind = draw(st.sampled_from(list(Shape))) if shape is None else shape
    p = draw(vec)
    if kind == Shape.SPHERE:
        return Obstacle.sphere(p, draw(size))
    if kind == Shape.BOX:
        return Obstacle.box(p, (draw(size), draw(size), draw(size)), yaw=draw(st.floats(-3.2, 3.2)))
    if kind == Shape.CYLINDER:
        return Obstacle.cylinder(p, draw(size), draw(st.floats(0.01, 0.12)))
    d = draw(st.tuples(*[st.floats(-0.08, 0.08)] * 3))
    return Obstacle.capsule(p, tuple(np.add(p, d)), draw(st.floats(0.004, 0.05)))


def _near_points(ob: Obstacle, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random points: half uniform in a box 3 cm beyond the obstacle's extent, half within a few mm of its
    surface (inside and out)."""
    pts, _ = surface(ob, 0.004)
    lo, hi = pts.min(axis=0) - 0.03, pts.max(axis=0) + 0.03
    k = n // 2
    near = pts[rng.integers(0, len(pts), n - k)] + rng.normal(0.0, 0.004, (n - k, 3))
    return np.vstack([lo + (hi - lo) * rng.random((k, 3)), near])


# ---- distance and normal -------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", list(Shape), ids=[s.name.lower() for s in Shape])
@settings(**PROFILE)
@given(data=st.data())
def test_distance_equals_sampled_surface_distance(shape: Shape, data: st.DataObject) -> None:
    ob = data.draw(obstacles(shape))
    seed = data.draw(st.integers(0, 2**31 - 1))
    pts, gap = surface(ob, 0.0008)
    x = _near_points(ob, np.random.default_rng(seed), 200)
    brute, _ = cKDTree(pts).query(x)  # ≥ |d|, and ≤ |d| + half the largest gap between samples
    d = np.array([distance(ob, xi) for xi in x])
    assert np.all(brute >= np.abs(d) - 1e-12)
    assert np.all(brute - np.abs(d) <= gap / 2 + 1e-12), np.max(brute - np.abs(d))
    ins = inside(ob, x)
    clear = np.abs(d) > 1e-9
    assert np.array_equal(d[clear] < 0, ins[clear])  # the sign is the point-in-shape test
    assert np.sum(ins) > 0  # the draws do reach inside


def _fd_gradient(ob: Obstacle, x: np.ndarray, h: float = 1e-7) -> np.ndarray:
    g = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[i] = (distance(ob, x + e) - distance(ob, x - e)) / (2 * h)
    return g


@pytest.mark.parametrize("shape", list(Shape), ids=[s.name.lower() for s in Shape])
@settings(**PROFILE)
@given(data=st.data())
def test_normal_is_the_gradient_of_distance(shape: Shape, data: st.DataObject) -> None:
    ob = data.draw(obstacles(shape))
    x = _near_points(ob, np.random.default_rng(data.draw(st.integers(0, 2**31 - 1))), 100)
    smooth = 0
    for xi in x:
        n = normal(ob, xi)
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12
        g = _fd_gradient(ob, xi)
        if abs(np.linalg.norm(g) - 1.0) < 1e-6:  # d is differentiable at xi (off edges and medial sets)
            smooth += 1
            assert np.allclose(n, g, atol=1e-6), (xi, n, g)
    assert smooth >= 80


def test_normal_conventions_where_the_gradient_is_undefined() -> None:
    s = Obstacle.sphere((0.1, 0.2, 0.3), 0.05)
    assert distance(s, (0.1, 0.2, 0.3)) == -0.05
    assert normal(s, (0.1, 0.2, 0.3)).tolist() == [0.0, 0.0, 1.0]
    c = Obstacle.capsule((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), 0.02)
    assert normal(c, (0.05, 0.0, 0.0)).tolist() == [0.0, 0.0, 1.0]
    assert distance(Obstacle.capsule((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.02), (0.03, 0.0, 0.0)) == pytest.approx(0.01)
    cy = Obstacle.cylinder((0.0, 0.0, 0.0), 0.04, 0.06)
    assert normal(cy, (0.0, 0.0, 0.01)).tolist() == [0.0, 0.0, -1.0]  # on the axis, nearer the base: −z
    assert normal(cy, (0.0, 0.0, 0.05)).tolist() == [0.0, 0.0, 1.0]
    assert normal(cy, (0.0, 0.0, 0.2)).tolist() == [0.0, 0.0, 1.0]
    assert normal(cy, (0.035, 0.0, 0.03)).tolist() == [1.0, 0.0, 0.0]  # inside, nearest the wall
    b = Obstacle.box((0.0, 0.0, 0.0), (0.02, 0.02, 0.01), yaw=math.pi / 2)
    assert np.allclose(normal(b, (0.0, 0.0, 0.0)), [0.0, 0.0, 1.0])  # inside: the thinnest axis, + side
    assert np.allclose(normal(b, (0.001, 0.0, 0.0)), [0.0, 0.0, 1.0])
    b2 = Obstacle.box((0.0, 0.0, 0.0), (0.02, 0.02, 0.02))
    assert normal(b2, (0.0, 0.0, 0.0)).tolist() == [1.0, 0.0, 0.0]  # ties: the first axis


# ---- the grammar's grasp flag ----------------------------------------------------------------------------
def test_grasp_flag_round_trips_through_the_grammar() -> None:
    ob = parse_obstacle("capsule:0.1,0.095,-0.03,0.1,0.145,-0.03,0.004:grasp")
    assert ob.flags == FLAG_GRASP_TARGET and ob.grasp_target
    assert parse_obstacle(ob.spec()) == ob
    assert not parse_obstacle("sphere:0,0,0,0.1").grasp_target
    with pytest.raises(ObstacleError, match="unknown flag"):
        parse_obstacle("sphere:0,0,0,0.1:soft")


# ---- the modulation of one point ---------------------------------------------------------------------
def matrix_form(w: np.ndarray, n: np.ndarray, nu: float) -> np.ndarray:
    """M = E D E⁻¹ w, E = [n, t1, t2] orthonormal, D = diag(1 − ν, 1 + νc², 1 + νc²), c = −⟨n, w⟩/‖w‖."""
    t1, t2, nn = _basis(n)
    E = np.column_stack([nn, t1, t2])
    c = -float(np.dot(n, w)) / float(np.linalg.norm(w))
    D = np.diag([1.0 - nu, 1.0 + nu * c * c, 1.0 + nu * c * c])
    return E @ D @ np.linalg.inv(E) @ w


unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(**PROFILE)
@given(w=st.tuples(*[st.floats(-0.01, 0.01)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-5),
       n=unit, nu=st.floats(0.0, 1.0))
def test_modulation_step_equals_the_matrix_form(w: tuple, n: tuple, nu: float) -> None:
    nn = np.array(n) / np.linalg.norm(n)
    wv = np.array(w)
    out, applied = modulation_step(wv, nn, nu)
    a = float(np.dot(nn, wv))
    if a < 0 and nu > 0:
        assert applied
        assert np.allclose(out, matrix_form(wv, nn, nu), rtol=0, atol=1e-15)
        assert np.dot(nn, out) == pytest.approx((1 - nu) * a, abs=1e-16)  # λ_r = 1 − ν on the normal
    else:
        assert not applied and np.array_equal(out, wv)  # no tail effect: moving away is left alone


def test_khansari_weights() -> None:
    w = khansari_weights([0.01, 0.02, 0.04])
    assert w[0] == pytest.approx(0.02 / 0.03 * 0.04 / 0.05)
    assert w[2] == pytest.approx(0.01 / 0.05 * 0.02 / 0.06)
    # on (or inside) the inflated surface of one: exactly 1 for it, 0 for the others
    assert khansari_weights([0.0, 0.02]).tolist() == [1.0, 0.0]
    assert khansari_weights([-0.003, 0.02, 0.5]).tolist() == [1.0, 0.0, 0.0]
    assert khansari_weights([0.0, -0.001]).tolist() == [1.0, 1.0]  # touching two: both
    assert khansari_weights([0.03]).tolist() == [1.0]


@settings(**PROFILE)
@given(data=st.data())
def test_modulate_point_equals_the_product_of_matrices(data: st.DataObject) -> None:
    """Over up to three obstacles (one moving), ũ = v̄ + M_K ⋯ M_1 (u − v̄) with ν_k = ω_k η_k from the
    contract's formulas written out here."""
    obs = [data.draw(obstacles()) for _ in range(data.draw(st.integers(1, 3)))]
    vel = data.draw(st.tuples(*[st.floats(-0.3, 0.3)] * 3))
    obs[0] = Obstacle(obs[0].shape, obs[0].p, obs[0].size, q=obs[0].q, yaw=obs[0].yaw, velocity=vel)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31 - 1)))
    radius, margin, infl, tick = 0.01, 0.005, 0.05, 0.01
    for _ in range(20):
        p = _near_points(obs[0], rng, 1)[0]
        u = rng.normal(0.0, 0.003, 3)
        pm = modulate_point(p, u, obs, radius, margin=margin, influence=infl, tick=tick)
        delta = np.array([distance(ob, p) - radius - margin for ob in obs])
        dp = np.maximum(delta, 0.0)
        omega = np.array([1.0 if dp[k] == 0 else np.prod([dp[i] / (dp[k] + dp[i]) for i in range(len(obs)) if i != k])
                          for k in range(len(obs))])
        eta = np.array([(1 - min(max(dk, 0) / infl, 1)) ** 2 for dk in delta])
        nu = omega * eta
        vbar = sum(nu[k] * np.array(obs[k].velocity) * tick for k in range(len(obs)))
        w = u - vbar
        changed = False
        for k, ob in enumerate(obs):
            n = normal(ob, p)
            if np.dot(n, w) < 0 and nu[k] > 0:
                w = matrix_form(w, n, float(nu[k]))
                changed = True
        assert np.allclose(pm.u_mod, w + vbar, rtol=1e-12, atol=1e-15)
        assert pm.active == changed
        assert np.allclose(pm.delta, delta, rtol=0, atol=1e-15)
        assert pm.min_delta == pytest.approx(delta.min())


def test_a_hand_point_ignores_grasp_targets() -> None:
    bar = Obstacle.capsule((0.0, -0.025, 0.0), (0.0, 0.025, 0.0), 0.004, flags=FLAG_GRASP_TARGET)
    down = np.array([0.0, 0.0, -0.001])
    at = (0.0, 0.0, 0.015)
    assert not modulate_point(at, down, [bar], 0.01, hand=True).active
    link = modulate_point(at, down, [bar], 0.01, hand=False)
    assert link.active and link.u_mod[2] > down[2]  # slowed: δ < influence


# ---- control points ---------------------------------------------------------------------------------------
def test_control_points_of_the_hoap2_arm(hoap2) -> None:
    layout = control_point_layout(hoap2)
    # upper arm (shoulder → elbow, carried by the upper-arm yaw, joint 3) and forearm (elbow → hand, elbow)
    assert [(c.start, c.end, c.carrier) for c in layout] == [(3, 4, 3)] * 3 + [(4, -1, 4)] * 3
    assert [c.f for c in layout] == [1 / 3, 2 / 3, 1.0] * 2
    assert [c.hand for c in layout] == [False] * 5 + [True]
    assert len(control_point_layout(hoap2, links=1)) == 3 and len(control_point_layout(hoap2, links=0)) == 0
    assert len(control_point_layout(hoap2, links=9)) == 9  # waist → shoulder too, then no more segments
    rng = np.random.default_rng(3)
    for _ in range(5):
        th = hoap2.rest + rng.uniform(-0.4, 0.4, 5)
        cp = control_points(hoap2, th)
        o, _, _ = hoap2.frames(th)
        x = hoap2.fk(th)
        assert np.allclose(cp.p[5], x, atol=1e-15) and np.allclose(cp.p[2], o[4], atol=1e-15)
        assert np.allclose(cp.p[3], o[4] + (x - o[4]) / 3, atol=1e-15)
        assert np.allclose(cp.J[5], hoap2.jacobian(th), atol=1e-15)
        for j in range(5):  # Jacobians against central differences of the positions
            e = np.zeros(5)
            e[j] = 1e-6
            fd = (control_points(hoap2, th + e).p - control_points(hoap2, th - e).p) / 2e-6
            assert np.allclose(cp.J[:, :, j], fd, atol=1e-9)
        assert np.all(cp.J[:3, :, 4] == 0.0)  # the elbow does not move the upper arm


def test_control_points_of_both_arms() -> None:
    import dsmod
    rob = dsmod.load_robot("hoap2_bimanual")
    cp = control_points(rob, rob.rest)
    assert len(cp) == 12 and cp.hand.tolist() == ([False] * 5 + [True]) * 2
    assert np.allclose(cp.p[cp.hand], rob.fk(rob.rest).reshape(2, 3), atol=1e-15)


# ---- the stage's solve ------------------------------------------------------------------------------------
def test_stage_solve_equals_weighted_least_squares(hoap2) -> None:
    """θ̇* minimises ½(θ̇ − θ̇⁰)ᵀA(θ̇ − θ̇⁰) + ½κ Σ_active ‖J_c θ̇ − ũ_c‖² (the Eq. 21 cost plus the wishes of
    the active points): equal to scipy's lstsq of the stacked, square-root-weighted system."""
    rng = np.random.default_rng(5)
    th = np.array([0.0, 0.9, 0.2, -0.1, -0.8])
    cp = control_points(hoap2, th)
    solved = 0
    for _ in range(20):
        W = rng.uniform(0.01, 1.0, 8)
        J = hoap2.jacobian(th)
        A = np.diag(W[3:]) + J.T @ np.diag(W[:3]) @ J
        b = rng.normal(0, 0.01, 5)
        th0 = np.linalg.solve(A, b)
        centre = cp.p[rng.integers(0, len(cp))] + rng.normal(0, 0.01, 3)
        obs = [Obstacle.sphere(tuple(centre), 0.01)]
        kappa = float(10 ** rng.uniform(0, 4))
        res = avoid(A, b, th0, cp, obs, gain=kappa)
        act = np.flatnonzero(res.active)
        if act.size == 0:
            assert np.array_equal(res.dtheta, th0)
            continue
        solved += 1
        L = np.linalg.cholesky(A)  # A = L Lᵀ: ½‖Lᵀ(θ̇ − θ̇⁰)‖² is the Eq. 21 part
        rows = [L.T] + [math.sqrt(kappa) * cp.J[i] for i in act]
        rhs = [L.T @ th0] + [math.sqrt(kappa) * res.points[i].u_mod for i in act]
        ref, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
        assert np.allclose(res.dtheta, ref, rtol=1e-9, atol=1e-13)
    assert solved >= 5


def test_far_obstacles_leave_the_solution_bit_for_bit(hoap2) -> None:
    th = hoap2.rest
    cp = control_points(hoap2, th)
    A = np.eye(5) * 2.0
    b = np.arange(5.0) * 1e-3
    th0 = b / 2.0
    far = [Obstacle.sphere((0.5, 0.5, 0.5), 0.1), Obstacle.box((-0.4, 0.0, 0.0), (0.05, 0.05, 0.05))]
    res = avoid(A, b, th0, cp, far)
    assert res.n_active == 0 and np.array_equal(res.dtheta, th0)
    assert res.min_clearance > 0.05
    assert avoid(A, b, th0, cp, []).min_clearance == math.inf


# ---- a point mass under the modulated attractor DS ---------------------------------------------------------
def _random_obstacle(rng: np.random.Generator) -> Obstacle:
    kind = int(rng.integers(1, 5))
    c = rng.uniform(-0.1, 0.1, 3)
    if kind == 1:
        return Obstacle.sphere(tuple(c), rng.uniform(0.02, 0.06))
    if kind == 2:
        return Obstacle.box(tuple(c), tuple(rng.uniform(0.01, 0.05, 3)), yaw=rng.uniform(-math.pi, math.pi))
    if kind == 3:
        return Obstacle.cylinder(tuple(c - [0.0, 0.0, 0.03]), rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.08))
    d = rng.normal(0.0, 1.0, 3)
    d *= rng.uniform(0.02, 0.1) / np.linalg.norm(d)
    return Obstacle.capsule(tuple(c - d / 2), tuple(c + d / 2), rng.uniform(0.01, 0.04))


def _bounding_sphere(ob: Obstacle) -> tuple[np.ndarray, float]:
    p = np.array(ob.p)
    if ob.shape == Shape.SPHERE:
        return p, ob.size[0]
    if ob.shape == Shape.BOX:
        return p, float(np.linalg.norm(ob.size))
    if ob.shape == Shape.CYLINDER:
        return p + [0.0, 0.0, ob.size[1] / 2], math.hypot(ob.size[0], ob.size[1] / 2)
    q = np.array(ob.q)
    return (p + q) / 2, float(np.linalg.norm(q - p)) / 2 + ob.size[0]


def _scene(rng: np.random.Generator, count: int, gap: float = 0.02) -> list[Obstacle]:
    """``count`` obstacles whose bounding spheres are ``gap`` apart (no two touch)."""
    obs = [_random_obstacle(rng)]
    while len(obs) < count:
        ob = _random_obstacle(rng)
        c, r = _bounding_sphere(ob)
        c0, r0 = _bounding_sphere(obs[int(rng.integers(len(obs)))])
        d = rng.normal(0.0, 1.0, 3)
        s = c0 + d / np.linalg.norm(d) * (r0 + r + gap) - c
        ob = Obstacle(ob.shape, tuple(np.add(ob.p, s)), ob.size, q=tuple(np.add(ob.q, s)) if ob.shape == Shape.CAPSULE
                      else ob.q, yaw=ob.yaw)
        cn, _ = _bounding_sphere(ob)
        if all(np.linalg.norm(_bounding_sphere(o)[0] - cn) >= _bounding_sphere(o)[1] + r + gap - 1e-12 for o in obs):
            obs.append(ob)
    return obs


def _through(rng: np.random.Generator, obs: list[Obstacle]) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal outside the obstacles (the goal 5 mm clear) on opposite sides of the scene, the
    straight segment between them cutting an obstacle."""
    centre = np.mean([_bounding_sphere(o)[0] for o in obs], axis=0)
    while True:
        d = rng.normal(0.0, 1.0, 3)
        d /= np.linalg.norm(d)
        x = centre + 0.2 * d + rng.normal(0.0, 0.02, 3)
        g = centre - rng.uniform(0.12, 0.2) * d + rng.normal(0.0, 0.02, 3)
        if min(distance(o, x) for o in obs) <= 0 or min(distance(o, g) for o in obs) <= 0.005:
            continue
        seg = x + np.linspace(0.0, 1.0, 200)[:, None] * (g - x)
        if any(min(distance(o, s) for o in obs) < 0 for s in seg):
            return x, g


@pytest.mark.parametrize("count", [1, 2, 3])
def test_point_mass_is_impenetrable_and_converges(count: int) -> None:
    """x ← x + ũ with u = β(g − x) (β = 0.05 per tick, steps up to ~2 cm), radius and margin 0: no run ever
    enters an obstacle (δ ≥ −1e-6 m on every tick), and a run converges to the goal unless it comes to
    rest against a flat face (a box face or a cylinder's cap) facing away from the goal, with the goal
    straight behind it: on a flat face the tangential flow runs to the foot of the goal, a stable
    equilibrium (on a curved surface that point is Khansari's saddle). At least 95 % converge."""
    rng = np.random.default_rng(100 + count)
    beta, runs, converged = 0.05, 30, 0
    for _ in range(runs):
        obs = _scene(rng, count)
        x, g = _through(rng, obs)
        worst = math.inf
        for _k in range(1500):
            x = x + modulate_point(x, beta * (g - x), obs, 0.0, margin=0.0).u_mod
            worst = min(worst, min(distance(o, x) for o in obs))
            if np.linalg.norm(g - x) < 1e-5:
                break
        assert worst >= -1e-6, (worst, [o.spec() for o in obs])
        if np.linalg.norm(g - x) < 1e-4:
            converged += 1
            continue
        # at rest on a flat face, the goal straight behind it
        k = int(np.argmin([distance(o, x) for o in obs]))
        ob, n = obs[k], normal(obs[k], x)
        r = (g - x) / np.linalg.norm(g - x)
        assert distance(ob, x) < 1e-6 and np.dot(n, r) < -0.999, (ob.spec(), x, g)
        if ob.shape == Shape.CYLINDER:
            assert abs(abs(n[2]) - 1.0) < 1e-9  # the cap, not the side
        else:
            assert ob.shape == Shape.BOX
    assert converged >= 0.95 * runs, converged


@pytest.mark.parametrize("shape", [Shape.SPHERE, Shape.CAPSULE])
def test_point_mass_converges_around_curved_obstacles(shape: Shape) -> None:
    """Spheres and capsules have no flat face: every run from the draws converges (the saddle is measure
    zero and the draws miss it)."""
    rng = np.random.default_rng(7 + int(shape))
    for _ in range(20):
        ob = _random_obstacle(rng)
        while ob.shape != shape:
            ob = _random_obstacle(rng)
        x, g = _through(rng, [ob])
        for _k in range(1500):
            x = x + modulate_point(x, 0.05 * (g - x), [ob], 0.0, margin=0.0).u_mod
            assert distance(ob, x) >= -1e-12
        assert np.linalg.norm(g - x) < 1e-6


# ---- the goal-aware influence of hand points --------------------------------------------------------------
def test_goal_influence_interpolates_between_the_goal_clearance_and_delta_inf() -> None:
    top = Obstacle.box((0.0, 0.0, -0.05), (0.05, 0.05, 0.05))  # top face at z = 0
    r, margin, infl = 0.01, 0.003, 0.05
    g = np.array([0.0, 0.0, 0.015])  # δ^g = 15 − 10 − 3 = 2 mm
    dg = 0.015 - r - margin
    assert goal_influence(top, g, g, r, margin, infl) == pytest.approx(dg, abs=1e-15)
    for dist in (0.05, 0.07, 0.3):  # from δ_inf away from the goal on: δ_inf
        assert goal_influence(top, g + [dist, 0.0, 0.0], g, r, margin, infl) == infl
    p = g + [0.0, 0.02, 0.01]
    rho = float(np.linalg.norm(p - g)) / infl
    assert goal_influence(top, p, g, r, margin, infl) == pytest.approx(dg + (infl - dg) * rho, abs=1e-15)
    for far_goal in ([0.0, 0.0, 0.0], [0.0, 0.0, 0.2]):  # δ^g <= 0 or >= δ_inf: δ_inf
        assert goal_influence(top, p, np.array(far_goal), r, margin, infl) == infl
    rng = np.random.default_rng(4)  # continuous in p
    for _ in range(50):
        q = g + rng.normal(0.0, 0.03, 3)
        e = rng.normal(0.0, 1e-9, 3)
        assert abs(goal_influence(top, q + e, g, r, margin, infl) - goal_influence(top, q, g, r, margin, infl)) < 1e-8


def test_a_goal_just_outside_an_obstacle_is_reached_at_the_ds_rate() -> None:
    """A hand point coming down onto a goal 2 mm above an inflated top (the bucket's handle): with the
    goal-aware influence it reaches 0.1 mm in as many ticks as with no obstacle (±10 %), never inside;
    with δ_inf alone the last approach is scaled by 1 − η(δ^g) and takes several times longer."""
    top = Obstacle.box((0.0, 0.0, -0.05), (0.05, 0.05, 0.05))
    g = np.array([0.0, 0.0, 0.015])
    start = np.array([0.03, -0.02, 0.12])

    def ticks(obs: list[Obstacle], goal_aware: bool) -> tuple[int, float]:
        x, worst = start.copy(), math.inf
        for k in range(5000):
            if np.linalg.norm(g - x) < 1e-4:
                return k, worst
            x = x + modulate_point(x, 0.02 * (g - x), obs, 0.01, hand=True, margin=0.003,
                                   goal=g if goal_aware else None).u_mod
            worst = min(worst, distance(top, x) - 0.013)
        return 5000, worst

    free, _ = ticks([], True)
    aware, worst = ticks([top], True)
    plain, _ = ticks([top], False)
    assert worst >= 0.0
    assert abs(aware - free) <= 0.1 * free, (aware, free)
    assert plain > 2 * free, (plain, free)


# ---- the approach funnel of a hand whose goal is on a grasp target -----------------------------------------
def _bucket(h: np.ndarray) -> list[Obstacle]:
    """hoap2_sim's bucket: a body cylinder (radius 4 cm, 6 cm high, its rim 1.5 cm below the handle) and the
    handle bar along y (5 cm, radius 4 mm) through the handle point, the grasp target."""
    body = Obstacle.cylinder((h[0], h[1], h[2] - 0.075), 0.04, 0.06)
    bar = Obstacle.capsule((h[0], h[1] - 0.025, h[2]), (h[0], h[1] + 0.025, h[2]), 0.004, flags=FLAG_GRASP_TARGET)
    return [body, bar]


def _spherical(p: np.ndarray, g: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
    """ℓ, the angle from +z (by arccos), and the radial, polar (towards +z) and azimuthal unit vectors of p
    about g, built from spherical coordinates rather than the module's projection."""
    e = p - g
    ell = float(np.linalg.norm(e))
    theta = math.acos(max(-1.0, min(1.0, e[2] / ell)))
    phi = math.atan2(e[1], e[0])
    radial = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
    polar_up = -np.array([math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), -math.sin(theta)])
    azim = np.array([-math.sin(phi), math.cos(phi), 0.0])
    return ell, theta, radial, polar_up, azim


def test_approach_funnel_in_spherical_coordinates() -> None:
    """Against the velocity written in spherical coordinates about the goal: the azimuthal component is kept,
    the radial one scaled by 1 − ν where it points at the goal, and ν·|radial| added to the polar one
    (towards +z); ν = 1 beyond the cone's fade within the radius, 0 inside the cone, beyond 1.4 radii or
    when the point moves away; ν in [0, 1] and continuous everywhere."""
    rng = np.random.default_rng(31)
    g = np.array([0.1, 0.12, -0.03])
    radius, angle, fade = 0.05, math.radians(35.0), math.radians(15.0)
    seen = {"full": 0, "partial": 0, "cone": 0, "away": 0}
    for _ in range(3000):
        d = rng.normal(0.0, 1.0, 3)
        p = g + d / np.linalg.norm(d) * rng.uniform(0.001, 0.08)
        u = rng.normal(0.0, 0.003, 3)
        out, nu, applied = approach_funnel(p, u, g, radius, angle)
        ell, theta, rad, pol, az = _spherical(p, g)
        a = float(rad @ u)
        assert 0.0 <= nu <= 1.0
        if theta <= angle - 1e-9 or ell >= 1.4 * radius:
            assert nu == 0.0 and not applied and np.array_equal(out, u)
            seen["cone"] += 1
            continue
        if theta >= angle + fade + 1e-9 and ell <= radius:
            assert nu == pytest.approx(1.0, abs=1e-12)
        if a >= 0.0:
            assert not applied and np.array_equal(out, u)
            seen["away"] += 1
            continue
        assert applied
        seen["full" if nu > 1 - 1e-12 else "partial"] += 1
        assert float(az @ out) == pytest.approx(float(az @ u), abs=1e-15)
        assert float(rad @ out) == pytest.approx((1.0 - nu) * a, abs=1e-15)
        assert float(pol @ out) == pytest.approx(float(pol @ u) + nu * abs(a), abs=1e-15)
    assert min(seen.values()) > 100, seen
    # continuity of ν across the cone's fade and the radius' fade (C¹ ramps: no jump, a bounded slope)
    for path in (lambda s: g + 0.03 * np.array([math.sin(s), 0.0, math.cos(s)]),
                 lambda s: g + s * np.array([math.sin(1.2), 0.0, math.cos(1.2)])):
        grid = np.linspace(0.3, 1.4, 4001) if path(0.0)[2] > g[2] else np.linspace(0.01, 0.08, 4001)
        nus = np.array([approach_funnel(path(s), g - path(s), g, radius, angle)[1] for s in grid])
        assert np.max(np.abs(np.diff(nus))) < 5e-3
    assert approach_funnel(g + [0.03, 0.0, 0.0], [-0.001, 0.0, 0.0], g, 0.0, angle)[2] is False  # radius 0: off


def test_the_funnel_acts_only_for_a_goal_on_a_grasp_target() -> None:
    h = np.array([0.1, 0.12, -0.03])
    obs = _bucket(h)
    assert approach_goal(obs, h, 0.01, 0.003)
    assert not approach_goal(obs, h + [0.0, 0.0, 0.05], 0.01, 0.003)
    assert not approach_goal(obs[:1], h, 0.01, 0.003)  # no grasp target
    p, u = h + [-0.04, 0.0, 0.0], np.array([0.002, 0.0, 0.0])  # beside the bar, moving at it
    assert modulate_point(p, u, obs, 0.01, hand=True, goal=h).approached
    assert not modulate_point(p, u, obs, 0.01, hand=True, goal=h, approach_radius=0.0).approached
    assert not modulate_point(p, u, obs, 0.01, hand=False, goal=h).approached  # link points: no funnel
    far = h + [0.0, 0.0, 0.06]  # a goal above the bar
    assert not modulate_point(p, u, obs, 0.01, hand=True, goal=far).approached


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (N, 3) to the segment a–b, by projection clamped to it."""
    ab = b - a
    t = np.clip((p - a) @ ab / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_the_contact_distance_is_where_the_hand_touches_the_target() -> None:
    """ℓ_c against brute force: the largest radius about the goal within which a hand sphere of 1 cm centred
    anywhere touches the 4 mm bar (distance to the segment ≤ 1.4 cm on 20,000 directions, by bisection); None for a
    goal off every grasp target."""
    h = np.array([0.1, 0.12, -0.03])
    obs = _bucket(h)
    a, b = h - [0.0, 0.025, 0.0], h + [0.0, 0.025, 0.0]  # the bar's axis (_bucket)
    dirs = np.random.default_rng(5).normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for off in ([0.0, 0.0, 0.0], [0.0, 0.0, 0.002], [0.0, 0.003, -0.004], [0.0, 0.0, 0.004], [0.0, 0.0, 0.01]):
        g = h + np.array(off)
        lc = approach_contact(obs, g, 0.01, 0.003)
        assert lc is not None
        lo, hi = 0.0, 0.03  # bisection on "every point of the sphere of radius r about g touches"
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.all(_segment_distance(g + mid * dirs, a, b) <= 0.014) else (lo, mid)
        assert lc == pytest.approx(lo, abs=1e-6), (off, lc, lo)
    assert approach_contact(obs, h + [0.0, 0.0, 0.05], 0.01, 0.003) is None
    assert approach_contact(obs[:1], h, 0.01, 0.003) is None


def test_the_funnel_stands_aside_within_the_contact_distance() -> None:
    """Within ℓ_c of the goal the hand touches the target: the funnel is off within ℓ_c/2, scaled by t² across
    (ℓ_c/2, ℓ_c) (t = 2ℓ/ℓ_c − 1) and untouched beyond; a hand sphere that has come down onto the bar and
    overshot 8 mm below its axis goes straight back up to the goal (path ≤ 1.01 × 8 mm), where without the
    release it would climb the 8 mm sphere round to the cone (a path over 1.5 times longer)."""
    rng = np.random.default_rng(12)
    g = np.array([0.1, 0.12, -0.03])
    lc = 0.014
    for _ in range(2000):
        d = rng.normal(0.0, 1.0, 3)
        p = g + d / np.linalg.norm(d) * rng.uniform(0.0005, 0.03)
        u = rng.normal(0.0, 0.003, 3)
        ell = float(np.linalg.norm(p - g))
        out, nu, applied = approach_funnel(p, u, g, 0.05, math.radians(35.0), lc)
        free, nu0, applied0 = approach_funnel(p, u, g, 0.05, math.radians(35.0), 0.0)
        if ell <= lc / 2:
            assert nu == 0.0 and not applied and np.array_equal(out, u)
        elif ell < lc:
            t = 2.0 * ell / lc - 1.0
            assert nu == pytest.approx(nu0 * t * t, rel=1e-12, abs=1e-15)
        else:
            assert nu == nu0 and applied == applied0 and np.array_equal(out, free)
    obs = _bucket(g)
    lengths = {}
    for release in (True, False):
        x = g - [0.0, 0.0, 0.008]
        path = [x.copy()]
        for _ in range(600):
            x = x + modulate_point(x, 0.02 * (g - x), obs, 0.01, hand=True, margin=0.003, goal=g,
                                   contact="auto" if release else 0.0).u_mod
            path.append(x.copy())
        assert np.linalg.norm(x - g) < 1e-4, release
        lengths[release] = float(np.sum(np.linalg.norm(np.diff(np.array(path), axis=0), axis=1)))
    assert lengths[True] <= 1.01 * 0.008 and lengths[False] > 1.5 * 0.008, lengths


def _from_above(path: np.ndarray, h: np.ndarray) -> bool | None:
    """hoap2_sim's judgement of the approach (scene.hpp): when the path first enters 15 mm of h, its last
    3 cm (arc length) all at least h_z − 5 mm high with a net descent of at least 1 cm; None if it never
    enters."""
    inside = np.flatnonzero(np.linalg.norm(path - h, axis=1) <= 0.015)
    if inside.size == 0:
        return None
    k = int(inside[0])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[: k + 1], axis=0), axis=1))])
    back = np.flatnonzero(s[k] - s >= 0.03)
    if back.size == 0:
        return False
    j = int(back[-1])
    seg = path[j : k + 1]
    return bool(np.all(seg[:, 2] >= h[2] - 0.005) and seg[0, 2] - seg[-1, 2] >= 0.01)


def test_a_hand_point_comes_down_onto_the_bar_from_above() -> None:
    """A hand sphere (1 cm, margin 3 mm) under the attractor DS u = β(g − x) from starts beside and below the
    bucket's top, all round it: with the funnel every run reaches the handle (0.1 mm), enters its 15 mm
    sphere from above as hoap2_sim judges it and never enters the inflated bucket body; without the funnel
    (the same runs, approach_radius 0) most arrive from the side."""
    h = np.array([0.1, 0.12, -0.03])
    obs = _bucket(h)
    rng = np.random.default_rng(8)
    starts = []
    while len(starts) < 16:
        az = rng.uniform(-math.pi, math.pi)
        x = h + np.array([math.cos(az) * rng.uniform(0.06, 0.12), math.sin(az) * rng.uniform(0.06, 0.12),
                          rng.uniform(-0.03, 0.02)])
        if distance(obs[0], x) > 0.02:
            starts.append(x)
    above = {True: 0, False: 0}
    for funnel in (True, False):
        for x0 in starts:
            x, path, worst = x0.copy(), [x0.copy()], math.inf
            for _ in range(1500):
                x = x + modulate_point(x, 0.02 * (h - x), obs, 0.01, hand=True, margin=0.003, goal=h,
                                       approach_radius=0.05 if funnel else 0.0).u_mod
                path.append(x.copy())
                worst = min(worst, distance(obs[0], x) - 0.013)
            arr = np.array(path)
            assert worst >= -1e-9
            ok = _from_above(arr, h)
            if funnel:
                assert np.linalg.norm(x - h) < 1e-4, x0
                assert ok, x0
            above[funnel] += bool(ok)
    assert above[True] == len(starts) and above[False] <= len(starts) // 2, above
