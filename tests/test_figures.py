"""``dsmod figures``: every figure function runs on small data and writes a PNG, and what a figure plots is
what the code paths compute (checked against independent oracles: the γ formula, the DS recurrence in
closed form, a fresh reproduction, the model's mixture parameters)."""

from __future__ import annotations

import argparse
import math

import dsmod
import numpy as np
import pytest
from dsmod.apps import figures as F
from dsmod.cli import figures as figures_cli
from dsmod.core.controller import gamma
from dsmod.core.reproduce import reproduce
from dsmod.core.shape import generalised_path

PNG = b"\x89PNG\r\n\x1a\n"
MAX_BYTES = 200_000


def _png(res: F.FigureResult) -> None:
    data = res.path.read_bytes()
    assert data[:8] == PNG
    assert 5_000 < len(data) < MAX_BYTES


def test_fig2_ds_is_the_eq8_recurrence(tmp_path) -> None:
    res = F.fig_ds(tmp_path / "ds.png", n_ticks=120)
    _png(res)
    # oracle: the linear recurrence [x; v]_{k+1} = A [x; v]_k + b, independently of ds_update
    for (a, b), xs in zip(res.data["params"], res.data["x"], strict=True):
        A = np.array([[1 - a * b, 1 - a], [-a * b, 1 - a]])  # x' = x + v', v' = (1-a) v + a b (g - x)
        s = np.array([0.0, 0.0])
        ref = [0.0]
        for _ in range(120):
            s = A @ s + np.array([a * b, a * b])  # g = 1
            ref.append(s[0])
        np.testing.assert_allclose(xs, ref, rtol=0, atol=1e-12)
    # the paper's gains are critically damped: no overshoot; the under-damped pair overshoots
    x = res.data["x"]
    assert np.max(x[0]) <= 1.0 + 1e-12
    assert np.max(x[2]) > 1.05


def test_fig3_curve_is_the_controllers_gamma_at_every_tick(tmp_path, model_paper1d: dsmod.Model) -> None:
    res = F.fig_gamma(tmp_path / "gamma.png", model_paper1d)
    _png(res)
    T, k, g = res.data["T"], res.data["k"], res.data["gamma"]
    assert len(k) == int(1.5 * T) and T == model_paper1d.n_steps
    np.testing.assert_array_equal(g, [gamma(int(i), T, 2.0) for i in k])
    np.testing.assert_allclose(g, 2.0 * (np.maximum(T - k, 0) / T) ** 2, rtol=0, atol=1e-15)
    assert g[0] == 2.0 and np.all(g[k >= T] == 0.0)


def test_fig4_reproductions_are_reproduce_and_keep_two_peaks(tmp_path, model_paper1d: dsmod.Model) -> None:
    res = F.fig_paper1d(tmp_path / "fig4.png", model_paper1d)
    _png(res)
    np.testing.assert_array_equal(res.data["reference"], generalised_path(model_paper1d)[:, 0])
    amp = abs(model_paper1d.end[0] - model_paper1d.start[0])
    again = reproduce(model_paper1d, start_theta=model_paper1d.start + 0.25 * amp)
    np.testing.assert_array_equal(res.data["reproductions"][2], again.theta[:, 0])
    assert res.data["peaks"] == [2, 2, 2, 2]
    assert max(res.data["final_errors"]) < 1e-3 * amp


def test_fig5_switch(tmp_path, model_paper1d: dsmod.Model) -> None:
    res = F.fig_switch(tmp_path / "fig5.png", model_paper1d)
    _png(res)
    ks = res.data["switch_tick"]
    # identical until the switch, then the goal is the new one and is reached
    np.testing.assert_array_equal(res.data["adapted"][: ks + 1], res.data["unswitched"][: ks + 1])
    new_goal = res.data["goal"][-1]
    assert res.data["goal"][ks - 1] != new_goal
    assert abs(res.data["adapted"][-1] - new_goal) < 1e-3


def test_fig7_ellipses_are_the_model_components(tmp_path, model_hoap2: dsmod.Model, hoap2_demos) -> None:
    res = F.fig_bucket_velocity(tmp_path / "fig7.png", model_hoap2, hoap2_demos)
    _png(res)
    K = model_hoap2.n_components
    assert len(res.data["ellipses"]) == 3 and res.data["ellipses"][0].shape[0] == K
    # each plotted ellipse is the 2σ contour of component k's (t, v_x) marginal, in m/s:
    # (p − μ)ᵀ Σ⁻¹ (p − μ) = 4 at every point
    s = np.array([1.0, 1.0 / model_hoap2.tick])
    for k in range(K):
        mu = model_hoap2.means[k, [0, 1]] * s
        cov = model_hoap2.covs[k][np.ix_([0, 1], [0, 1])] * np.outer(s, s)
        d = res.data["ellipses"][0][k] - mu
        np.testing.assert_allclose(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d), 4.0, rtol=1e-9)
    T = model_hoap2.n_steps
    np.testing.assert_allclose(res.data["gmr"], model_hoap2.gmr(np.arange(T + 1.0)).mean[:, :3] / model_hoap2.tick)
    assert res.data["demo_velocity"].shape == (len(hoap2_demos), T + 1, 3)


def test_weights_are_the_controllers(tmp_path, model_hoap2: dsmod.Model) -> None:
    res = F.fig_weights(tmp_path / "w.png", model_hoap2)
    _png(res)
    W = res.data["W"]
    # oracle: W of numerics.md §3 recomputed from the GMR variance
    var = model_hoap2.gmr(res.data["k"].astype(float)).var
    w = 1.0 / np.maximum(var, model_hoap2.var_floor)
    np.testing.assert_allclose(W, w / w.max(axis=1, keepdims=True), rtol=1e-12)
    assert np.allclose(W.max(axis=1), 1.0)


def test_perturbation_recovers(tmp_path, model_hoap2: dsmod.Model) -> None:
    res = F.fig_perturbation(tmp_path / "p.png", model_hoap2)
    _png(res)
    k = res.data["tick"]
    base, pert = res.data["base"], res.data["perturbed"]
    np.testing.assert_array_equal(base[:k], pert[:k])
    assert np.linalg.norm(pert[k] - base[k]) > 0.01  # the push moved the hand by centimetres
    assert res.data["final_error"] < 1e-3


def test_obstruction_is_the_held_reproductions(tmp_path, model_hoap2: dsmod.Model) -> None:
    res = F.fig_obstruction(tmp_path / "obstruction.png", model_hoap2)
    _png(res)
    T = model_hoap2.n_steps
    h0, count = res.data["hold"]
    assert h0 == int(round(0.3 * T)) and count == int(round(0.6 / model_hoap2.tick))
    # oracle: fresh reproductions with the same hold, each clock
    gx = model_hoap2.end[:3] + np.array([0.02, -0.02, 0.01])
    for clock in ("time", "phase"):
        again = reproduce(model_hoap2, goal_x=gx, clock=clock, hold=(h0, count))
        np.testing.assert_array_equal(res.data[clock], again.x)
        np.testing.assert_array_equal(res.data["phase_of"][clock], again.phase)
    np.testing.assert_array_equal(res.data["free"], reproduce(model_hoap2, goal_x=gx, clock="phase").x)
    # the time clock ran through the hold, the phase clock stood still for its ticks
    s_time, s_phase = res.data["phase_of"]["time"], res.data["phase_of"]["phase"]
    np.testing.assert_array_equal(s_time, np.arange(len(s_time), dtype=float))
    np.testing.assert_array_equal(s_phase[h0 + 1 : h0 + count + 1], h0 + 1.0)
    # the plotted deviation: the unheld path with the held states cut out, recomputed here
    for clock in ("time", "phase"):
        cut = np.delete(res.data[clock], range(h0 + 1, h0 + count + 1), axis=0)
        nn = min(len(cut), len(res.data["free"]))
        d = float(np.max(np.linalg.norm(cut[:nn] - res.data["free"][:nn], axis=1)))
        assert res.data["deviation"][clock] == d
    assert res.data["deviation"]["phase"] < 0.6 * res.data["deviation"]["time"]
    assert max(res.data["final_error"].values()) < 1e-4


def test_shapes_acceleration_keeps_shape(tmp_path, model_shape_s: dsmod.Model) -> None:
    res = F.fig_shapes(tmp_path / "shapes.png", {"s": model_shape_s}, offsets=((0.2, 0.0), (0.0, 0.2)))
    _png(res)
    e = res.data["errors"]["s"]
    assert len(e["velocity"]) == 2
    assert np.all(np.array(e["velocity"]) > 3 * np.array(e["acceleration"]))


def test_bucket_scene_python_preview(tmp_path, model_hoap2: dsmod.Model, hoap2_demos) -> None:
    """The drawing code of Fig. 8 on the Python-reference runs (the LCM runs are in test_experiment's
    module and the shipped figure); the plotted paths are the reproductions' hand positions."""
    runs = F.scene_runs(model_hoap2, engine="python")
    res = F.fig_bucket_scene(tmp_path / "fig8.png", model_hoap2, hoap2_demos, runs)
    _png(res)
    again = reproduce(model_hoap2, start_theta=runs.start_posture, goal_x=runs.handle, gamma0=0.0)
    np.testing.assert_array_equal(res.data["hand_unmod"], again.x)
    ov = F.fig_overview(tmp_path / "ov.png", model_hoap2, hoap2_demos, runs)
    _png(ov)


def test_cli_rejects_unknown_figure(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    figures_cli.add_parser(parser.add_subparsers())
    args = parser.parse_args(["figures", "-o", str(tmp_path), "--only", "ds,nope"])
    with pytest.raises(ValueError, match="unknown figure"):
        args.func(args)
    args = parser.parse_args(["figures", "-o", str(tmp_path), "--only", "ds"])
    assert args.func(args) == 0
    assert (tmp_path / "fig2_ds.png").read_bytes()[:8] == PNG


# ---- the obstacle figures: checked against the geometry and the equations, written out here ---------------
BUCKET_R, BUCKET_H, RIM = 0.04, 0.06, 0.015  # hoap2_sim's bucket scene (bucket_scene.hpp)


@pytest.fixture(scope="module")
def bucket_model() -> dsmod.Model:
    """The bucket experiment's model: the shipped LCM-recorded demonstrations, K = 6 (what dsmod train's
    default criterion picks for them)."""
    from dsmod.loop.lcmlog import load_demos

    return dsmod.train(load_demos(F.BUCKET_LOG, robot="hoap2"), n_components=6, robot="hoap2")


def _cylinder(handle: np.ndarray, x: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed distance to the bucket body (a solid cylinder whose top lies RIM below the handle on its axis)
    and its outward normal, by the closest point (brute force over the three faces), not by the library."""
    c = np.array([handle[0], handle[1]])
    top, bot = handle[2] - RIM, handle[2] - RIM - BUCKET_H
    rho = x[:2] - c
    r = float(np.hypot(*rho))
    radial = rho / r if r > 0 else np.array([1.0, 0.0])
    # closest point on the solid cylinder
    cz = min(max(x[2], bot), top)
    cr = min(r, BUCKET_R)
    closest = np.array([*(c + cr * radial), cz])
    inside = r <= BUCKET_R and bot <= x[2] <= top
    if not inside:
        d = x - closest
        dist = float(np.linalg.norm(d))
        return dist, d / dist
    # inside: the nearest face
    faces = [(BUCKET_R - r, np.array([*radial, 0.0])), (top - x[2], np.array([0.0, 0.0, 1.0])),
             (x[2] - bot, np.array([0.0, 0.0, -1.0]))]
    depth, n = min(faces, key=lambda f: f[0])
    return -depth, n


def _khansari(u: np.ndarray, n: np.ndarray, delta: float, influence: float) -> np.ndarray:
    """One obstacle's modulation in its matrix form M = E D E⁻¹ (docs/numerics.md §8): E = [n, t1, t2]
    orthonormal, D = diag(1 − ν, 1 + νc², 1 + νc²), c the approach cosine, ν = η for a single obstacle
    (η = (1 − min(δ⁺/D, 1))² with the influence distance D); no change when moving away or tangentially."""
    eta = (1.0 - min(max(delta, 0.0) / influence, 1.0)) ** 2
    a = float(n @ u)
    if not (a < 0.0 and eta > 0.0):
        return u
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    E = np.stack([n, t1, t2], axis=1)
    c = -a / np.linalg.norm(u)
    D = np.diag([1.0 - eta, 1.0 + eta * c * c, 1.0 + eta * c * c])
    return E @ D @ np.linalg.inv(E) @ u


def _funnel(u: np.ndarray, p: np.ndarray, g: np.ndarray, radius: float, angle: float,
            contact: float = 0.0) -> np.ndarray:
    """The approach funnel (docs/numerics.md §8) in spherical coordinates about the goal: the angle θ from +z
    by arccos, ν = s·q with s = 1 beyond θ_a + 15°, ((θ-side fade of cos θ) … 0 at θ_a), q = 1 within R and
    (1 − (ℓ − R)/(0.4 R))² up to 1.4 R, times ((ℓ − ℓ_c/2)/(ℓ_c/2))² within the contact distance ℓ_c (none
    within ℓ_c/2); the radial component towards g scaled by 1 − ν, ν·|radial| added along the polar direction
    towards +z."""
    e = p - g
    ell = float(np.linalg.norm(e))
    if ell == 0.0 or ell >= 1.4 * radius or ell <= 0.5 * contact:
        return u
    theta = math.acos(max(-1.0, min(1.0, e[2] / ell)))
    if theta <= angle:
        return u
    c, c0, c1 = math.cos(theta), math.cos(angle), math.cos(angle + math.radians(15.0))
    s = 1.0 if theta >= angle + math.radians(15.0) else (1.0 - (c - c1) / (c0 - c1)) ** 2
    q = 1.0 if ell <= radius else (1.0 - (ell - radius) / (0.4 * radius)) ** 2
    if ell < contact:
        q *= ((ell - 0.5 * contact) / (0.5 * contact)) ** 2
    phi = math.atan2(e[1], e[0])
    radial = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
    polar_up = -np.array([math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), -math.sin(theta)])
    a = float(radial @ u)
    if a >= 0.0:
        return u
    nu = s * q
    return u - nu * a * radial + nu * abs(a) * polar_up


def test_obstacle_field_is_khansaris_matrix_around_the_bucket(tmp_path) -> None:
    """The hand point's field of the figure: the approach funnel about the handle (the goal lies on the bar, a
    grasp target), then Khansari's matrix of the bucket body, each against its own oracle."""
    from dsmod.core.obstacles import (
        DEFAULT_APPROACH_ANGLE,
        DEFAULT_APPROACH_RADIUS,
        DEFAULT_AVOID_INFLUENCE,
        DEFAULT_AVOID_MARGIN,
        DEFAULT_HAND_RADIUS,
    )

    res = F.fig_obstacle_field(tmp_path / "field.png", n=(25, 21))
    _png(res)
    h = res.data["handle"]
    r, margin, d_inf = DEFAULT_HAND_RADIUS, DEFAULT_AVOID_MARGIN, DEFAULT_AVOID_INFLUENCE
    delta_goal = _cylinder(h, h)[0] - r - margin  # the handle's own clearance (the goal-aware influence)
    contact = r + 0.004  # the goal on the axis of hoap2_sim's 4 mm bar: the hand sphere touches it within r + 4 mm
    assert 0.0 < delta_goal < d_inf
    xs, zs, u, um = res.data["x"], res.data["z"], res.data["u"], res.data["u_mod"]
    checked = approached = 0
    for i, z in enumerate(zs):
        for j, x in enumerate(xs):
            p = np.array([x, h[1], z])
            np.testing.assert_allclose(u[i, j], F.FIELD_GAIN * (h - p), rtol=0, atol=1e-15)
            d, n = _cylinder(h, p)
            assert res.data["inside"][i, j] == (d < 0.0)
            if d < 1e-9:
                continue
            delta = d - r - margin
            assert res.data["delta"][i, j] == pytest.approx(delta, abs=1e-12)
            rho = min(float(np.linalg.norm(p - h)) / d_inf, 1.0)
            influence = delta_goal + (d_inf - delta_goal) * rho  # shrinks to the goal's clearance at the goal
            uf = _funnel(u[i, j], p, h, DEFAULT_APPROACH_RADIUS, DEFAULT_APPROACH_ANGLE, contact)
            np.testing.assert_allclose(um[i, j], _khansari(uf, n, delta, influence), rtol=1e-9, atol=1e-15)
            checked += 1
            if n @ uf < 0.0 and delta <= 0.0:  # on or in the inflated body: no velocity into it
                approached += 1
                assert n @ um[i, j] == pytest.approx(0.0, abs=1e-15)
    assert checked > 300 and approached > 5
    # far from the bucket and outside the funnel the field is the reaching field itself
    dist = np.hypot(xs[None, :] - h[0], zs[:, None] - h[2])
    far = (res.data["delta"] > d_inf) & (dist >= 1.4 * DEFAULT_APPROACH_RADIUS)
    assert np.count_nonzero(far) > 20
    np.testing.assert_array_equal(um[far], u[far])


def test_obstacle_paths_keep_the_hand_out_of_the_bucket(tmp_path, bucket_model: dsmod.Model) -> None:
    from dsmod.apps import experiment as E
    from dsmod.apps.peer_obstacle import bucket_obstacles
    from dsmod.loop.lcmlog import load_demos
    from dsmod.loop.teacher import HANDLE

    model = bucket_model
    res = F.fig_obstacle_paths(tmp_path / "paths.png", model, starts=(5,))
    _png(res)
    h = np.asarray(HANDLE)
    # the starts are the experiment's (seed 11, drawn around the mean demonstrated start)
    demos = load_demos(F.BUCKET_LOG, robot="hoap2")
    mean_start = np.mean([d.theta[0] for d in demos], axis=0)
    np.testing.assert_array_equal(res.data["starts"][0], E.start_postures(8, model.robot, mean_start)[5])
    q = res.data["starts"][0]
    # without the term: the controller as without obstacles (a reproduction that never saw them)
    plain = reproduce(model, start_theta=q, goal_x=h)
    np.testing.assert_array_equal(res.data["hand_off"][0], plain.x[:, :3])
    again = reproduce(model, start_theta=q, goal_x=h, obstacles=bucket_obstacles(h), avoid=True)
    np.testing.assert_array_equal(res.data["hand_on"][0], again.x[:, :3])
    # from this start the hand sphere (1 cm) enters the bucket body without the term (distances computed
    # here), and stays out of it with the term, ending at the handle
    gap_on = min(_cylinder(h, p)[0] for p in res.data["hand_on"][0]) - 0.01
    gap_off = min(_cylinder(h, p)[0] for p in res.data["hand_off"][0]) - 0.01
    assert gap_off < 0.0 < gap_on
    assert np.linalg.norm(res.data["hand_on"][0][-1] - h) < 2e-3


def _bar(h: np.ndarray, x: np.ndarray) -> float:
    a, b = h - [0.0, 0.025, 0.0], h + [0.0, 0.025, 0.0]  # 5 cm along y through the handle (yaw π/2)
    t = min(max(float((x - a) @ (b - a) / ((b - a) @ (b - a))), 0.0), 1.0)
    return float(np.linalg.norm(x - (a + t * (b - a)))) - 0.004


def test_link_clearance_is_each_control_points_distance(tmp_path, bucket_model: dsmod.Model) -> None:
    from dsmod.loop.teacher import HANDLE

    res = F.fig_link_clearance(tmp_path / "clearance.png", bucket_model)
    _png(res)
    h = np.asarray(HANDLE)
    robot = bucket_model.robot
    assert res.data["names"][-1] == "hand"
    for key in ("off", "on"):
        th, cl = res.data[f"theta_{key}"], res.data[f"clearance_{key}"]
        assert cl.shape == (th.shape[0], 6)
        for k in range(0, th.shape[0], 7):
            origins, _axes, _rots = robot.frames(th[k])
            shoulder, elbow, tip = origins[3], origins[4], robot.fk(th[k])[:3]
            pts = [shoulder + f * (elbow - shoulder) for f in (1 / 3, 2 / 3, 1.0)]
            pts += [elbow + f * (tip - elbow) for f in (1 / 3, 2 / 3, 1.0)]
            want = [min(_cylinder(h, p)[0], _bar(h, p)) - 0.01 for p in pts[:-1]]
            want.append(_cylinder(h, pts[-1])[0] - 0.01)  # the hand does not avoid the bar it grasps
            np.testing.assert_allclose(cl[k], want, rtol=0, atol=1e-12)
    # without the term some sphere enters an object on the way; with it less deep
    assert float(np.min(res.data["clearance_off"])) < 0.0
    assert float(np.min(res.data["clearance_on"])) > float(np.min(res.data["clearance_off"]))
