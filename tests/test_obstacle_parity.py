"""The C runtime's avoidance stage (docs/numerics.md §8) against the Python reference (dsmod.core.obstacles,
dsmod.Controller), through cffi: the distance and normal of each shape at random points (double ≤ 1e-12,
float to float round-off), the validation statuses of dsm_obstacle_check and dsm_controller_set_obstacles,
the control points of the Hoap2 arms, the goal check, and whole closed-loop reproductions with obstacles —
the bucket scene (body cylinder, handle bar capsule as the grasp target) at the demonstrated and at moved
handles, seeded random spheres and boxes near the path, moving obstacles, the two-arm robot, both
modulation modes, avoidance on and off: max |θ_C − θ_py| ≤ 1e-9 rad in double, ≤ 1e-4 of the movement's
range in float, min_clearance and avoid_active per tick alike."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dsmod import load_robot
from dsmod.core.controller import DEFAULT_GAMMA0, Controller, ControllerConfig, ControllerError
from dsmod.core.export import to_blob
from dsmod.core.obstacles import (
    FLAG_GRASP_TARGET,
    Obstacle,
    ObstacleError,
    ObstacleGoalWarning,
    Shape,
    control_point_layout,
    distance,
    normal,
)
from dsmod.core.reproduce import reproduce
from dsmod.core.status import Status
from dsmod.cruntime import CController, reproduce_c
from firmware_util import F32_REL, random_model, runtime

REALS = ["f64", "f32"]
MODES = ["velocity", "acceleration"]
HANDLE = np.array([0.10, 0.12, -0.03])  # the demonstrated handle (dsmod.loop.teacher.HANDLE)


def bucket(handle: np.ndarray, yaw: float = 0.0) -> list[Obstacle]:
    """The bucket scene of hoap2_sim (scene.hpp's SceneParams): a body cylinder of radius 4 cm and height 6 cm
    whose rim lies 1.5 cm below the handle, and the handle bar (5 cm, radius 4 mm) through it, the grasp
    target."""
    h = np.asarray(handle, dtype=float)
    d = 0.025 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    body = Obstacle.cylinder((h[0], h[1], h[2] - 0.015 - 0.06), 0.04, 0.06)
    bar = Obstacle.capsule(tuple(h - d), tuple(h + d), 0.004, flags=FLAG_GRASP_TARGET)
    return [body, bar]


def _compare(model, real: str, obstacles: list[Obstacle], avoid: bool = True, **kw) -> dict[str, float]:
    """Both engines over a fixed number of ticks with the obstacles; asserts the parity bounds; returns the
    deviation and what the run did."""
    runtime(real)
    kw.setdefault("n_ticks", 2 * model.n_steps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ObstacleGoalWarning)
        ref = reproduce(model, engine="python", obstacles=obstacles, avoid=avoid, **kw)
        got = reproduce_c(model, real=real, obstacles=obstacles, avoid=avoid, **kw)
    assert got.theta.shape == ref.theta.shape
    err = float(np.max(np.abs(got.theta - ref.theta)))
    span = float(np.max(np.ptp(ref.theta, axis=0)))
    assert span > 1e-3, "the scenario must move"
    finite = np.isfinite(ref.min_clearance)
    assert np.array_equal(finite, np.isfinite(got.min_clearance))
    cl_err = float(np.max(np.abs(got.min_clearance[finite] - ref.min_clearance[finite]), initial=0.0))
    if real == "f64":
        assert err <= 1e-9, f"max |θ_C − θ_py| = {err:.3g} rad"
        assert cl_err <= 1e-9, f"min_clearance differs by {cl_err:.3g} m"
        np.testing.assert_array_equal(got.avoid_active, ref.avoid_active)
    else:
        assert err <= F32_REL * span, f"max |θ_C − θ_py| = {err:.3g} rad for a range of {span:.3g} rad"
        assert cl_err <= 1e-4, f"min_clearance differs by {cl_err:.3g} m"
        # a point on the edge of its influence may be active in one precision only
        assert np.mean(got.avoid_active != ref.avoid_active) <= 0.05
    return {"err": err, "active": float(np.mean(ref.avoid_active > 0)), "clearance": float(np.min(ref.min_clearance))}


# ---- shapes --------------------------------------------------------------------------------------------
def _shapes(rng: np.random.Generator) -> list[Obstacle]:
    out = [
        Obstacle.sphere((0.1, -0.2, 0.3), 0.15),
        Obstacle.box((0.05, 0.1, -0.1), (0.2, 0.1, 0.3)),
        Obstacle.box((-0.1, 0.2, 0.0), (0.05, 0.3, 0.1), yaw=0.6),
        Obstacle.box((0.0, 0.0, 0.0), (0.1, 0.1, 0.1), yaw=-2.5),
        Obstacle.cylinder((0.1, 0.12, -0.2), 0.04, 0.3),
        Obstacle.capsule((-0.1, 0.0, 0.05), (0.2, -0.1, 0.25), 0.05),
        Obstacle.capsule((0.3, 0.3, 0.3), (0.3, 0.3, 0.3), 0.1),  # a = b
    ]
    for _ in range(4):
        out.append(Obstacle.box(tuple(rng.normal(0, 0.1, 3)), tuple(rng.uniform(0.01, 0.3, 3)),
                                yaw=float(rng.uniform(-np.pi, np.pi))))
        out.append(Obstacle.cylinder(tuple(rng.normal(0, 0.1, 3)), float(rng.uniform(0.01, 0.2)),
                                     float(rng.uniform(0.01, 0.4))))
        out.append(Obstacle.capsule(tuple(rng.normal(0, 0.1, 3)), tuple(rng.normal(0, 0.1, 3)),
                                    float(rng.uniform(0.01, 0.1))))
    return out


def _points(rng: np.random.Generator, ob: Obstacle) -> np.ndarray:
    """Points all around the obstacle: far, near the surface, inside, on the axis / at the centre."""
    c = np.asarray(ob.p, dtype=float)
    if ob.shape == Shape.CAPSULE:
        c = 0.5 * (c + np.asarray(ob.q))
    if ob.shape == Shape.CYLINDER:
        c = c + np.array([0.0, 0.0, 0.5 * ob.size[1]])
    scale = max(ob.size)
    pts = [c + rng.normal(0, s * scale, (100, 3)) for s in (0.3, 1.0, 3.0)]
    pts.append(c[None, :] + np.array([[0.0, 0.0, 0.0]]))
    return np.vstack(pts)


def _steady_normal(ob: Obstacle, x: np.ndarray, h: float = 1e-4) -> bool:
    """The reference normal changes by less than 1e-3 within ±h of x (not at a centre, an axis or a medial
    surface of the shape, where a float build's rounded point may lie on either side)."""
    n0 = normal(ob, x)
    return all(np.max(np.abs(normal(ob, x + sgn * h * e) - n0)) < 1e-3 for e in np.eye(3) for sgn in (-1.0, 1.0))


@pytest.mark.parametrize("real", REALS)
def test_distance_and_normal_per_shape(real: str) -> None:
    rt = runtime(real)
    rng = np.random.default_rng(8)
    tol = 1e-12 if real == "f64" else 2e-6
    worst = 0.0
    for ob in _shapes(rng):
        for x in _points(rng, ob):
            if real == "f32":  # the reference on the same (rounded) numbers the float build sees
                f = np.float32
                ob_r = Obstacle(ob.shape, tuple(float(f(v)) for v in ob.p), tuple(float(f(v)) for v in ob.size),
                                q=tuple(float(f(v)) for v in ob.q), yaw=float(f(ob.yaw)))
                x = x.astype(np.float32).astype(float)
            else:
                ob_r = ob
            st, d, n = rt.obstacle_distance(ob, x)
            assert st == 0
            d_ref, n_ref = distance(ob_r, x), normal(ob_r, x)
            scale = 1.0 + abs(d_ref)
            assert abs(d - d_ref) <= tol * scale, (ob, x, d, d_ref)
            if real == "f64" or _steady_normal(ob_r, x):  # float: the normal where float round-off cannot turn it
                assert np.max(np.abs(n - n_ref)) <= (tol if real == "f64" else 1e-4), (ob, x, n, n_ref)
            worst = max(worst, abs(d - d_ref) / scale)
    assert worst >= 0.0


def _bad_obstacles() -> list[Obstacle]:
    s = Obstacle.sphere((0.1, 0.2, 0.3), 0.05)
    return [
        Obstacle(Shape.SPHERE, (np.nan, 0.0, 0.0), (0.05, 0.0, 0.0)),
        Obstacle(Shape.SPHERE, (0.0, 0.0, 0.0), (0.05, np.inf, 0.0)),  # an unused size, not finite
        Obstacle(Shape.CAPSULE, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0), q=(0.0, -np.inf, 0.0)),
        Obstacle(Shape.BOX, (0.0, 0.0, 0.0), (0.1, 0.1, 0.1), yaw=np.nan),
        Obstacle(Shape.SPHERE, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0), velocity=(0.0, np.nan, 0.0)),
        Obstacle(7, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0)),  # type: ignore[arg-type]
        Obstacle(0, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0)),  # type: ignore[arg-type]
        Obstacle(Shape.SPHERE, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        Obstacle(Shape.BOX, (0.0, 0.0, 0.0), (0.1, 0.1, -0.1)),
        Obstacle(Shape.CYLINDER, (0.0, 0.0, 0.0), (0.1, 10.5, 0.0)),
        Obstacle(Shape.CAPSULE, (0.0, 0.0, 0.0), (11.0, 0.0, 0.0), q=(1.0, 0.0, 0.0)),
        Obstacle(Shape.SPHERE, (0.0, 100.5, 0.0), (0.05, 0.0, 0.0)),
        Obstacle(Shape.CAPSULE, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0), q=(0.0, 0.0, -101.0)),
        Obstacle(Shape.SPHERE, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0), velocity=(8.0, 6.0, 0.5)),
        # accepted: edges of the bounds, unused fields anything finite
        Obstacle(Shape.SPHERE, (0.0, -100.0, 100.0), (10.0, -3.0, 0.0), q=(500.0, 0.0, 0.0)),
        Obstacle(Shape.SPHERE, (0.0, 0.0, 0.0), (0.05, 0.0, 0.0), velocity=(6.0, 8.0, 0.0)),
        Obstacle(Shape.CYLINDER, (1.0, 2.0, 3.0), (0.1, 0.2, -5.0)),
        s,
    ]


@pytest.mark.parametrize("real", REALS)
def test_validation_statuses_match_the_reference(real: str, model_hoap2) -> None:
    """dsm_obstacle_check and dsm_controller_set_obstacles give the status of the reference's ObstacleError
    / ControllerError, obstacle by obstacle; a refused list leaves the previous one in place."""
    rt = runtime(real)
    cc = CController(to_blob(model_hoap2, real=real), real=real)
    pc = Controller(model_hoap2)
    good = [Obstacle.sphere((0.5, 0.5, 0.5), 0.01)]
    cc.set_obstacles(good)
    pc.set_obstacles(good)
    for ob in _bad_obstacles():
        try:
            ob.validate()
            want = 0
        except ObstacleError as exc:
            want = int(exc.status)
        assert rt.obstacle_check(ob) == want, ob
        st = cc.set_obstacles_status([good[0], ob])
        assert st == want, ob
        try:
            pc.set_obstacles([good[0], ob])
            py = 0
        except ControllerError as exc:
            py = int(exc.status)
        assert py == want, ob
        if want:
            assert cc.n_obstacles == 1 and pc.obstacles == tuple(good)
        cc.set_obstacles(good)
        pc.set_obstacles(good)
    # counts: more than DSM_MAX_OBSTACLES, negative; NULL list with a count
    many = good * 9
    assert cc.set_obstacles_status(many) == Status.DSM_E_ARG
    with pytest.raises(ControllerError) as exc:
        pc.set_obstacles(many)
    assert exc.value.status == Status.DSM_E_ARG
    assert cc.set_obstacles_status(good * 8) == 0
    assert cc.set_obstacles_status(good, count=-1) == Status.DSM_E_ARG
    assert cc.set_obstacles_status([], count=1) == Status.DSM_E_ARG
    assert cc.n_obstacles == 8
    assert cc.set_obstacles_status([]) == 0 and cc.n_obstacles == 0


@pytest.mark.parametrize("real", REALS)
def test_joint_only_model_refuses_obstacles(real: str, model_paper1d) -> None:
    runtime(real)
    cc = CController(to_blob(model_paper1d, real=real), real=real)
    ob = [Obstacle.sphere((0.0, 0.0, 0.0), 0.1)]
    assert cc.set_obstacles_status(ob) == Status.DSM_E_ARG
    with pytest.raises(ControllerError) as exc:
        Controller(model_paper1d).set_obstacles(ob)
    assert exc.value.status == Status.DSM_E_ARG
    assert cc.set_obstacles_status([]) == 0


@pytest.mark.parametrize("name", ["hoap2", "hoap2_bimanual"])
@pytest.mark.parametrize("links", [0, 1, 2, 3, 5])
def test_control_points_match_the_reference(name: str, links: int) -> None:
    runtime("f64")
    robot = load_robot(name)
    model = random_model(np.random.default_rng(3), robot, K=3, T=80)
    cc = CController(to_blob(model, real="f64"), avoid_links=links)
    ref = control_point_layout(robot, links)
    got = cc.control_points()
    assert len(got) == len(ref)
    for (joint, a, b, hand, f), r in zip(got, ref, strict=True):
        assert (joint, a, hand) == (r.carrier, r.start, r.hand)
        assert b == (r.end if r.end >= 0 else -1 - r.effector)
        assert f == pytest.approx(r.f, abs=1e-15)
    if links == 2:
        assert len(got) == 6 * robot.n_effectors  # upper arm and forearm, 3 points each


@pytest.mark.parametrize("real", REALS)
def test_goal_inside_an_obstacle(real: str, model_hoap2) -> None:
    """A hand goal inside an inflated obstacle is applied and reported by both (DSM_E_OBSTACLE / the
    warning); the grasp target may hold it; no obstacles, no report."""
    runtime(real)
    cc = CController(to_blob(model_hoap2, real=real), real=real)
    pc = Controller(model_hoap2)
    g = model_hoap2.end[:3] + np.array([0.005, 0.0, 0.0])
    inside = [Obstacle.sphere(tuple(g + np.array([0.0, 0.0, -0.02])), 0.01)]  # δ = 0.02 − 0.025 < 0
    outside = [Obstacle.sphere(tuple(g + np.array([0.0, 0.0, -0.03])), 0.01)]  # δ = 0.005
    for obs, want in ((inside, Status.DSM_E_OBSTACLE), (outside, Status.DSM_OK),
                      ([Obstacle(Shape.SPHERE, inside[0].p, inside[0].size, flags=FLAG_GRASP_TARGET)], 0), ([], 0)):
        cc.set_obstacles(obs)
        pc.set_obstacles(obs)
        with warnings.catch_warnings(record=True) as cw:
            warnings.simplefilter("always")
            st = cc.set_goal(x=g)
        with warnings.catch_warnings(record=True) as pw:
            warnings.simplefilter("always")
            pc.set_goal(x=g)
        assert st == want
        assert any(issubclass(w.category, ObstacleGoalWarning) for w in cw) == bool(want)
        assert any(issubclass(w.category, ObstacleGoalWarning) for w in pw) == bool(want)
        np.testing.assert_allclose(cc.g2, pc.g2, atol=1e-9 if real == "f64" else 1e-4)


# ---- whole reproductions -------------------------------------------------------------------------------
@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("mod", MODES)
def test_bucket_scene(model_hoap2, real: str, mod: str) -> None:
    """The bucket at the demonstrated handle and at moved ones (the goal on the handle): the stage is active
    for a good part of the run, both engines agree."""
    active = []
    for dh, yaw in (((0.0, 0.0, 0.0), 0.0), ((0.02, -0.015, 0.01), 0.4), ((-0.01, 0.02, -0.005), -0.3)):
        h = HANDLE + np.array(dh)
        r = _compare(model_hoap2, real, bucket(h, yaw), goal_x=h, modulation=mod)
        active.append(r["active"])
    assert max(active) > 0.2


#: A start posture of the bucket experiment (seed 11, start 4: the hand behind and below the handle, where the
#: demonstrated lift is too small and the hand reaches the bar from the side unless the approach funnel acts).
START_BEHIND = np.array([0.057607918900798374, 1.6900487356666352, 0.17866761943821233, 0.05171550517876061,
                         -0.40564731179098157])


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("mod", MODES)
def test_bucket_scene_approach_funnel(model_hoap2, real: str, mod: str) -> None:
    """From a start behind and below the handle the approach funnel acts (the Python run without it, the
    same otherwise, differs by more than a centimetre of hand path); both engines agree with it."""
    h = HANDLE.copy()
    _compare(model_hoap2, real, bucket(h, np.pi / 2), goal_x=h, modulation=mod, start_theta=START_BEHIND)
    kw = dict(goal_x=h, modulation=mod, start_theta=START_BEHIND, n_ticks=2 * model_hoap2.n_steps,
              obstacles=bucket(h, np.pi / 2))

    def no_funnel(model, **k):  # the reference with approach_radius 0
        return Controller(model, robot=k.get("robot"), config=ControllerConfig(
            gamma0=k.get("gamma0", DEFAULT_GAMMA0), modulation=k.get("modulation"), clock=k.get("clock", "time"),
            avoid=k.get("avoid", True), approach_radius=0.0))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ObstacleGoalWarning)
        on = reproduce(model_hoap2, engine="python", **kw)
        off = reproduce(model_hoap2, controller_factory=no_funnel, **kw)
    assert float(np.max(np.linalg.norm(on.x[:, :3] - off.x[:, :3], axis=1))) > 0.01


@pytest.mark.parametrize("real", REALS)
def test_the_funnel_stands_aside_within_the_contact_distance_in_both_engines(model_hoap2, real: str) -> None:
    """The hand from behind and below the handle ends its descent outside the cone within the bar's contact
    distance (ℓ_c = 14 mm): across the contact fade (7–14 mm) and in the release (within 7 mm); both engines
    agree there, and the release changes the path (the Python run with ℓ_c forced to 0 differs)."""
    h = HANDLE.copy()
    obs = bucket(h, np.pi / 2)
    _compare(model_hoap2, real, obs, goal_x=h, modulation="acceleration", start_theta=START_BEHIND)
    kw = dict(goal_x=h, modulation="acceleration", start_theta=START_BEHIND, n_ticks=2 * model_hoap2.n_steps,
              obstacles=obs)

    class NoRelease(Controller):  # the reference with every contact distance 0
        def _approach_contacts(self):  # type: ignore[no-untyped-def]
            return tuple(None if c is None else 0.0 for c in super()._approach_contacts())

    def no_release(model, **k):
        return NoRelease(model, robot=k.get("robot"), config=ControllerConfig(
            gamma0=k.get("gamma0", DEFAULT_GAMMA0), modulation=k.get("modulation"), clock=k.get("clock", "time"),
            avoid=k.get("avoid", True)))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ObstacleGoalWarning)
        on = reproduce(model_hoap2, engine="python", **kw)
        off = reproduce(model_hoap2, controller_factory=no_release, **kw)
    e = on.x[:, :3] - h
    ell = np.linalg.norm(e, axis=1)
    side = e[:, 2] < np.cos(np.radians(35.0)) * ell  # outside the cone
    assert np.any(side & (ell > 0.007) & (ell < 0.014)) and np.any(side & (ell < 0.007))
    assert float(np.max(np.linalg.norm(on.x[:, :3] - off.x[:, :3], axis=1))) > 1e-5


@pytest.mark.parametrize("real", REALS)
def test_bucket_scene_avoidance_off_measures_only(model_hoap2, real: str) -> None:
    """Avoidance off: the commands of no obstacles (the stage only measures the clearance), both engines."""
    runtime(real)
    h = HANDLE + np.array([0.02, -0.015, 0.01])
    _compare(model_hoap2, real, bucket(h), avoid=False, goal_x=h)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ObstacleGoalWarning)
        off = reproduce_c(model_hoap2, real=real, obstacles=bucket(h), avoid=False, goal_x=h, n_ticks=300)
    plain = reproduce_c(model_hoap2, real=real, goal_x=h, n_ticks=300)
    np.testing.assert_array_equal(off.theta, plain.theta)  # the same C commands, bit for bit
    assert np.all(off.avoid_active == 0) and np.all(np.isfinite(off.min_clearance))


def _near_path(rng: np.random.Generator, path: np.ndarray, count: int, moving: bool = False) -> list[Obstacle]:
    """Spheres and boxes 1.5–4 cm beside points of a hand path."""
    out = []
    for _ in range(count):
        k = int(rng.integers(len(path) // 5, len(path)))
        c = path[k] + rng.normal(0.0, 1.0, 3) * 0.02
        v = tuple(rng.normal(0.0, 0.02, 3)) if moving else (0.0, 0.0, 0.0)
        if rng.random() < 0.5:
            out.append(Obstacle.sphere(tuple(c), float(rng.uniform(0.008, 0.02)), velocity=v))
        else:
            out.append(Obstacle.box(tuple(c), tuple(rng.uniform(0.005, 0.015, 3)), yaw=float(rng.uniform(-1, 1)),
                                    velocity=v))
    return out


@pytest.mark.parametrize("real", REALS)
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_random_spheres_and_boxes(model_hoap2, real: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    goal = model_hoap2.end[:3] + rng.normal(0.0, 0.01, 3)
    path = reproduce(model_hoap2, engine="python", goal_x=goal, n_ticks=model_hoap2.n_steps).x
    obs = _near_path(rng, path, int(rng.integers(2, 7)), moving=seed == 13)
    mod = MODES[seed % 2]
    r = _compare(model_hoap2, real, obs, goal_x=goal, modulation=mod)
    assert r["active"] > 0.0


@pytest.mark.parametrize("real", REALS)
def test_two_arms_and_the_phase_clock(real: str) -> None:
    """The two-arm robot (the general tick and FK: 12 control points, two hands) with obstacles near both
    hands' paths, a grasp target, a moving sphere; and the phase clock on the shipped shape."""
    rng = np.random.default_rng(21)
    robot = load_robot("hoap2_bimanual")
    model = random_model(rng, robot, K=4, T=120)
    goal = model.end[:6] + rng.normal(0.0, 0.01, 6)
    path = reproduce(model, engine="python", goal_x=goal, n_ticks=model.n_steps).x
    obs = _near_path(rng, path[:, :3], 2) + _near_path(rng, path[:, 3:], 2, moving=True)
    obs.append(Obstacle.capsule(tuple(path[-1, :3] - [0.02, 0, 0]), tuple(path[-1, :3] + [0.02, 0, 0]), 0.004,
                                flags=FLAG_GRASP_TARGET))
    r = _compare(model, real, obs, goal_x=goal)
    assert r["active"] > 0.0
    hm = random_model(rng, load_robot("hoap2"), K=4, T=150)
    g = hm.end[:3] + rng.normal(0.0, 0.01, 3)
    p = reproduce(hm, engine="python", goal_x=g, n_ticks=hm.n_steps).x
    _compare(hm, real, _near_path(rng, p, 3), goal_x=g, clock="phase")
