"""Plotting: ``Trajectory.plot`` / ``Model.plot`` take and return matplotlib objects and never select a backend;
matplotlib is optional for the core. The notebook-like runs are subprocesses with no MPLBACKEND in their
environment: one selects its own backend first (as a notebook kernel does) and checks that it is still in
force after every kind of plot and that ``plt.show()`` gets the figures; one runs with matplotlib blocked."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dsmod
import numpy as np
import pytest
from dsmod.core.plot import INSTALL_HINT, ellipse, gamma_shown, plot_model, plot_trajectory
from dsmod.core.shape import generalised_path
from repo import REPO

# A stand-in for a notebook's inline backend: Agg canvases, plt.show() records the figures it was given.
NB_BACKEND = '''
from matplotlib.backend_bases import FigureManagerBase
from matplotlib.backends.backend_agg import FigureCanvasAgg

FigureCanvas = FigureCanvasAgg
FigureManager = FigureManagerBase
SHOWN = []


def show(*args, **kwargs):
    import matplotlib.pyplot as plt

    SHOWN.extend(plt.get_fignums())
'''

NOTEBOOK = '''
import matplotlib

matplotlib.use("module://nb_backend")  # what the kernel does before the first cell
used = []
real_use = matplotlib.use
matplotlib.use = lambda *a, **k: used.append(a)  # any library call of matplotlib.use is recorded

import dsmod
import matplotlib.pyplot as plt
import nb_backend
from dsmod.core.shape import generalised_path

demos = dsmod.load_demos("{demos}", robot="hoap2")
model = dsmod.train(demos, n_components=4, robot="hoap2")
traj = dsmod.reproduce(model, n_ticks=150, perturb=(40, [0.05] * 5), goal_switch=(80, {{"x": model.end[:3]}}))
print(repr(model)); print(repr(traj))
fig = traj.plot(reference=generalised_path(model))
mfig = model.plot(demos=demos)
fig_ax, ax = plt.subplots()
assert traj.plot(ax=ax) is fig_ax
saved = traj.save_plot("{out}/a.png")
old_form = traj.plot("{out}/b.png")  # a path in place of ax writes the file
model.save_plot("{out}/m.svg")
assert getattr(saved, "number", None) is None and getattr(old_form, "number", None) is None  # not pyplot's
assert sorted(plt.get_fignums()) == sorted([fig.number, mfig.number, fig_ax.number])
plt.show()
assert matplotlib.get_backend() == "module://nb_backend", matplotlib.get_backend()
assert not used, used
assert sorted(nb_backend.SHOWN) == sorted([fig.number, mfig.number, fig_ax.number]), nb_backend.SHOWN
print("ok", len(fig.axes), len(mfig.axes))
'''

NO_MATPLOTLIB = '''
import sys

sys.modules["matplotlib"] = None  # import matplotlib raises ImportError
import dsmod
import dsmod.core
import dsmod.core.plot

demos = dsmod.load_demos("{demos}")
model = dsmod.train(demos, n_components=3)
traj = dsmod.reproduce(model, n_ticks=20)
print(repr(traj))
for call in (traj.plot, model.plot):
    try:
        call()
    except ImportError as exc:
        print("ImportError:", exc)
'''


def _python(script: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([str(cwd)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    (cwd / "cell.py").write_text(textwrap.dedent(script))
    return subprocess.run([sys.executable, "cell.py"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def test_notebook_like_session_keeps_its_backend(tmp_path):
    (tmp_path / "nb_backend.py").write_text(NB_BACKEND)
    r = _python(NOTEBOOK.format(demos=REPO / "data/demos/hoap2_reach", out=tmp_path), tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "ok 4 3"  # 3 panels + γ's twin axis; x, y, z of the hand
    for name in ("a.png", "b.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "m.svg").read_bytes()[:1000]


def test_core_works_without_matplotlib(tmp_path):
    r = _python(NO_MATPLOTLIB.format(demos=REPO / "data/demos/paper1d"), tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout.splitlines()
    assert out[0].startswith("Trajectory(20 ticks")
    assert out[1:] == [f"ImportError: {INSTALL_HINT}"] * 2


# ---- what is drawn (figures pyplot does not manage: no backend involved) --------------------------------
def _legend(ax) -> list[str]:
    leg = ax.get_legend()
    return [] if leg is None else [t.get_text() for t in leg.get_texts()]


def _vlines(ax) -> list[float]:
    """x of the vertical lines (axvline) of an Axes."""
    return [float(ln.get_xdata()[0]) for ln in ax.get_lines()
            if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1]
            and tuple(ln.get_ydata()) == (0, 1)]


def test_trajectory_plot_legend_events_and_gamma(model_hoap2):
    T = model_hoap2.n_steps
    traj = dsmod.reproduce(model_hoap2, n_ticks=T + 60, perturb=(40, [0.05] * 5),
                           goal_switch=(90, {"x": model_hoap2.end[:3]}), hold=(120, 6))
    fig = plot_trajectory(traj, reference=generalised_path(model_hoap2), managed=False)
    joints, hand, gam = fig.axes[:3]
    for ax, curves in ((joints, [f"θ{j}" for j in range(5)]), (hand, ["x0", "x1", "x2"])):
        labels = _legend(ax)
        for want in curves + ["goal g2 (dotted)", "reference (dashed)", "perturbation", "goal switch", "held"]:
            assert want in labels, (want, labels)
        assert sorted(_vlines(ax)) == [40.0, 90.0]
        # every solid curve is in the legend; dotted/dashed ones share its colour and have a style entry
        solid = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-" and len(ln.get_xdata()) > 2]
        assert {ln.get_label() for ln in solid} == set(curves)
    labels = _legend(gam)
    assert labels[:2] == ["γ (velocity modulation, k < T)", "max |θ̇*| [rad/s]"]
    assert {"perturbation", "goal switch", "held"} <= set(labels)
    (gline,) = [ln for ln in gam.get_lines() if ln.get_label().startswith("γ")]
    k = np.asarray(gline.get_xdata())
    assert k.max() == T - 1 and k.min() == 0  # γ only before T ...
    np.testing.assert_allclose(gline.get_ydata(), 2.0 * ((T - k) / T) ** 2, rtol=1e-12)  # ... γ0 (1 − k/T)²
    assert gamma_shown(traj).sum() == T


def test_no_gamma_in_acceleration_mode(model_hoap2):
    traj = dsmod.reproduce(model_hoap2, n_ticks=50, modulation="acceleration")
    fig = plot_trajectory(traj, managed=False)
    gam = fig.axes[2]
    assert not [ln for ln in gam.get_lines() if ln.get_label().startswith("γ")]
    assert "no γ: acceleration modulation" in gam.get_title()
    assert _legend(gam) == ["max |θ̇*| [rad/s]"]


def test_planar_path_marks_events(model_shape_s):
    traj = dsmod.reproduce(model_shape_s, n_ticks=80, perturb=(30, [0.1, 0.0]))
    fig = plot_trajectory(traj, managed=False)
    path = fig.axes[1]
    assert path.get_title() == "path" and "perturbation" in _legend(path)
    (mark,) = [ln for ln in path.get_lines() if ln.get_label() == "perturbation"]
    np.testing.assert_array_equal(np.c_[mark.get_xdata(), mark.get_ydata()], traj.theta[[30]])


def test_model_plot_ellipses_and_gmr(model_hoap2, hoap2_demos):
    fig = plot_model(model_hoap2, demos=hoap2_demos, managed=False)
    assert len(fig.axes) == 3
    scale = 1.0 / model_hoap2.tick
    ax = fig.axes[1]  # ẋ1
    assert {"demonstrations", "components (2σ)", "GMR ± 2σ", "GMR mean"} <= set(_legend(ax))
    (mean,) = [ln for ln in ax.get_lines() if ln.get_label() == "GMR mean"]
    t = np.arange(model_hoap2.n_steps + 1.0)
    np.testing.assert_allclose(mean.get_ydata(), model_hoap2.gmr(t).mean[:, 1] * scale)
    contours = [ln for ln in ax.get_lines() if ln.get_color() == "C0"]
    assert len(contours) == model_hoap2.n_components
    for k, ln in enumerate(contours):  # each contour is at Mahalanobis distance 2 of component k's (t, ẋ1)
        idx = [0, 2]
        mu = model_hoap2.means[k, idx] * [1.0, scale]
        cov = model_hoap2.covs[k][np.ix_(idx, idx)] * np.outer([1.0, scale], [1.0, scale])
        z = np.c_[ln.get_xdata(), ln.get_ydata()] - mu
        np.testing.assert_allclose(np.einsum("ni,ij,nj->n", z, np.linalg.inv(cov), z), 4.0, rtol=1e-9)


def test_ellipse_and_axes_arguments(model_paper1d):
    pts = ellipse(np.zeros(2), np.diag([4.0, 1.0]), n_sigma=1.0, n_points=5)
    np.testing.assert_allclose(np.sort(np.abs(pts[:, 0]).round(12))[-1], 2.0)
    with pytest.raises(ValueError, match="outputs must be indices"):
        plot_model(model_paper1d, outputs=[3], managed=False)
    fig = plot_model(model_paper1d, managed=False)
    with pytest.raises(ValueError, match="2 Axes for 1 outputs"):
        plot_model(model_paper1d, ax=[fig.axes[0], fig.axes[0]])


def test_save_plot_error_is_one_line(model_paper1d, tmp_path):
    traj = dsmod.reproduce(model_paper1d, n_ticks=10)
    with pytest.raises(ValueError, match=r"^.*/nope/t\.png: cannot write plot \(.*\)$"):
        traj.save_plot(tmp_path / "nope" / "t.png")


def test_cli_reproduce_plot(model_paper1d, tmp_path, capsys):
    from dsmod.cli import main

    mfile, csv, png = tmp_path / "m.npz", tmp_path / "t.csv", tmp_path / "t.png"
    model_paper1d.save(mfile)
    assert main(["reproduce", str(mfile), "-o", str(csv), "--plot", str(png), "--perturb", "20:0.1",
                 "--switch", "40:theta=1.2"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_plot_without_matplotlib_fails_before_the_run(model_paper1d, tmp_path):
    mfile, csv = tmp_path / "m.npz", tmp_path / "t.csv"
    model_paper1d.save(mfile)
    script = (f'import sys\nsys.modules["matplotlib"] = None\nfrom dsmod.cli import main\n'
              f'sys.exit(main(["reproduce", "{mfile}", "-o", "{csv}", "--plot", "{tmp_path}/t.png"]))\n')
    r = _python(script, tmp_path)
    assert r.returncode != 0
    assert r.stderr.strip().splitlines() == [f"dsmod: error: --plot: {INSTALL_HINT}"]
    assert not csv.exists()
