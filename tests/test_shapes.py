"""The handwriting evaluation (dsmod.apps.shapes, docs/shapes.md): DTW against brute force, the extra shapes'
teacher, and the command on the smallest design (one shape, one fold, a 3 x 3 grid)."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from dsmod.apps.shapes import EXTRA, dtw, teach_extra_shape
from repo import REPO


def _brute_dtw(a: np.ndarray, b: np.ndarray) -> float:
    """The cheapest monotone alignment by enumerating every path of (1,0)/(0,1)/(1,1) steps (tiny inputs)."""
    n, m = len(a), len(b)
    best = np.inf
    for steps in itertools.product(((1, 0), (0, 1), (1, 1)), repeat=n + m - 2):
        i = j = 0
        cost = float(np.linalg.norm(a[0] - b[0]))
        for di, dj in steps:
            i, j = i + di, j + dj
            if i >= n or j >= m:
                break
            cost += float(np.linalg.norm(a[i] - b[j]))
            if (i, j) == (n - 1, m - 1):
                best = min(best, cost)
                break
    return best / m


def test_dtw_against_brute_force() -> None:
    rng = np.random.default_rng(1)
    for n, m in ((2, 3), (3, 3), (4, 3), (3, 5)):
        a, b = rng.normal(0, 1, (n, 2)), rng.normal(0, 1, (m, 2))
        assert dtw(a, b) == pytest.approx(_brute_dtw(a, b), rel=1e-12)
    p = rng.normal(0, 1, (30, 2))
    assert dtw(p, p) == 0.0
    # a reproduction resting at the reference's end for many samples costs nothing more
    q = np.vstack([p, np.repeat(p[-1:], 200, axis=0)])
    assert dtw(q, p) == pytest.approx(0.0, abs=1e-15)
    assert dtw(p + [0.3, 0.4], p) == pytest.approx(0.5, rel=1e-12)  # a translation: its length per sample


@pytest.mark.parametrize("shape", EXTRA)
def test_extra_shapes(shape: str) -> None:
    demos = teach_extra_shape(shape)
    assert len(demos) == 6
    for d in demos:
        th = np.asarray(d.theta)
        assert 1.6 <= d.duration <= 2.4 + 1e-9
        assert np.linalg.norm(th[0] - [0.0, 1.0]) < 0.05  # every shape starts near (0, 1)
        assert np.max(np.linalg.norm(np.diff(th, axis=0), axis=1)) < 0.05  # smooth: no jump between samples
    again = teach_extra_shape(shape)
    assert all(np.array_equal(a.theta, b.theta) for a, b in zip(demos, again, strict=True))


def test_command_smallest_design(tmp_path: object) -> None:
    out = tmp_path / "shapes.md"  # type: ignore[operator]
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "experiment", "shapes", "--shapes", "hook", "--grid", "3",
                        "--folds", "1", "-o", str(out)], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    for mode in ("velocity", "acceleration", "autonomous", "DMP (movement_primitives)"):
        assert f"| hook | {mode} |" in text
    row = next(line for line in text.splitlines() if line.startswith("| hook | autonomous |"))
    assert "| 9/9 | 0 |" in row  # every start of the grid converges, no spurious attractor
    bad = subprocess.run([sys.executable, "-m", "dsmod.cli", "experiment", "shapes", "--shapes", "zigzag"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and bad.stderr.strip().startswith("dsmod: error:") and "zigzag" in bad.stderr
