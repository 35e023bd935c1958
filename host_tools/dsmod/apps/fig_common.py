"""Shared by the figures of :mod:`dsmod.apps.figures`: the data paths, the result type, saving, the peaks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.paths import REPO

DEMOS = REPO / "data" / "demos"
PANDA_DESCRIPTION = REPO / "data" / "robots" / "panda.json"  # dsmod robot import data/robots/panda.urdf ...
PANDA_GOAL_SHIFTS = ((0.0, 0.0, 0.0), (-0.03, 0.04, 0.02), (0.04, -0.05, 0.0))  # m, from the demonstrated end
TRAY_SHIFTS = ((0.0, 0.0, 0.0), (0.015, 0.02, 0.01), (-0.01, -0.025, 0.0))  # m: the tray moved (both handles)
BUCKET_LOG = REPO / "data" / "bucket" / "demos.lcmlog"
DPI = 100
LIGHT = "0.72"  # demonstrations: light grey, as in the paper
#: Fig. 8: a start posture away from the rest posture (waist, shoulder pitch, roll, yaw, elbow; rad).
SCENE_START_OFFSET = (0.0, -0.25, 0.15, 0.0, 0.15)

Progress = Callable[[str], None]


@dataclass
class FigureResult:
    """One written figure and the arrays it plotted (keys per figure, see each ``fig_*``)."""

    path: Path
    data: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    plt = _plt()
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=DPI)
    except OSError as exc:
        raise ValueError(f"{p}: cannot write figure ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return p


def velocity_peaks(v: NDArray[np.float64], rel_prominence: float = 0.1) -> NDArray[np.int64]:
    """Local maxima of a 1-D velocity whose prominence is at least ``rel_prominence`` of its largest
    magnitude (how the figures count "the two velocity peaks")."""
    from scipy.signal import find_peaks

    x = np.asarray(v, dtype=float).reshape(-1)
    if x.size < 3 or not np.any(x):
        return np.zeros(0, dtype=np.int64)
    peaks, _ = find_peaks(x, prominence=rel_prominence * float(np.max(np.abs(x))))
    return peaks.astype(np.int64)


