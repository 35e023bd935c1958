"""``dsmod experiment bucket``: the seed's §5.2 experiment over a grid of bucket positions, as a table.

Every run goes through the LCM loop (:func:`dsmod.loop.sim.run_sim`, lockstep, each in a private network
namespace of its own): the simulated Hoap2 joint server judges contact and grasp, the C controller node
runs the model's parameter blob. For each bucket handle position of the grid (``--grid NXxNY`` positions
``--spacing`` apart in x and y around the teacher's handle, z fixed) and each of ``--starts`` start
postures, the run is made with modulation (γ0 = 2, the seed's) and without (γ0 = 0: the bare reaching DS,
the "straight path"), and beyond the seed with the acceleration-mode modulation (``--conditions``). One
model is trained once from the shipped LCM-recorded demonstrations (K by BIC,
what ``dsmod sim`` trains by default) and exported once; at most ``--jobs`` runs (default 2) at a time.

Outcome of a run (as the joint server reports it): *success* = the grasp flag (hand within the grasp radius
of the handle, arrived from above, hand orientation right, no contact since the reset), still up when the
loop has come to rest. *final error* = hand-to-handle distance at rest (or at the tick limit). *contact* =
any contact of hand or forearm with the bucket body, or of the forearm (or a hand not coming down from
above) with the bar, counted in ticks over the whole run.
Regions: each handle position's distance (Chebyshev, in x–y) from the box of the
demonstrated handle positions (the demonstrations' final hand positions): ``inside`` (in the box), ``near``
(up to ``--near`` outside it, default 2.5 cm) and ``far``. ``reachable``: the controller's own IK for the
handle leaves a residual below 5 mm.

The markdown output carries the command, the date, the wall time and the machine. If the output file exists
and holds the markers ``<!-- BEGIN GENERATED -->`` / ``<!-- END GENERATED -->``, only the text between them
is replaced (so a hand-written discussion around the table survives regeneration).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.robot import Robot, load_robot

__all__ = [
    "BEGIN",
    "END",
    "RunSpec",
    "RunOutcome",
    "START_OFFSETS",
    "bucket_grid",
    "demonstrated_box",
    "render_markdown",
    "run_bucket_experiment",
    "start_postures",
    "write_markdown",
]

BEGIN = "<!-- BEGIN GENERATED -->"
END = "<!-- END GENERATED -->"
GRID_CENTER = (0.10, 0.12, -0.03)  # the teacher's handle (dsmod.loop.teacher.HANDLE)
DEFAULT_SPACING = 0.03
DEFAULT_NEAR = 0.025
REACH_TOL = 0.005
#: (name, γ0, modulation mode): the seed's modulation, none (the straight path), and beyond the seed the
#: acceleration-mode modulation of DESIGN.md (γ0 does not enter it).
CONDITIONS: tuple[tuple[str, float, str], ...] = (
    ("modulated", 2.0, "velocity"),
    ("unmodulated", 0.0, "velocity"),
    ("acceleration", 2.0, "acceleration"),
)
#: Start postures as offsets from the robot's rest posture (waist, shoulder pitch, roll, yaw, elbow; rad):
#: the rest posture itself, then postures away from it (the demonstrations start within ±0.12 rad of rest).
START_OFFSETS: tuple[tuple[float, ...], ...] = (
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.0, -0.25, 0.15, 0.0, 0.15),
    (0.05, 0.2, -0.1, 0.15, -0.25),
    (0.0, 0.35, 0.25, -0.2, -0.1),
    (0.1, -0.4, 0.05, 0.2, 0.3),
)

Progress = Callable[[str], None]


# ---- the design ----------------------------------------------------------------------------------------
def parse_grid(text: str) -> tuple[int, int]:
    """'5x5' → (5, 5)."""
    try:
        nx, ny = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--grid: expected NXxNY (e.g. 5x5), got {text!r}") from None
    if nx < 1 or ny < 1:
        raise ValueError(f"--grid: sizes must be >= 1, got {text!r}")
    return nx, ny


def bucket_grid(nx: int, ny: int, spacing: float = DEFAULT_SPACING,
                center: Sequence[float] = GRID_CENTER) -> NDArray[np.float64]:
    """Handle positions (nx·ny, 3): x and y offsets ``(i − (n−1)/2)·spacing`` around ``center``, z fixed;
    x varies slowest."""
    c = np.asarray(center, dtype=float)
    ox = (np.arange(nx) - (nx - 1) / 2.0) * spacing
    oy = (np.arange(ny) - (ny - 1) / 2.0) * spacing
    gx, gy = np.meshgrid(ox, oy, indexing="ij")
    pts = np.stack([c[0] + gx.ravel(), c[1] + gy.ravel(), np.full(gx.size, c[2])], axis=1)
    return np.round(pts, 12)


def start_postures(n: int, robot: Robot, seed: int = 0) -> NDArray[np.float64]:
    """``n`` start postures: rest + :data:`START_OFFSETS`, then (beyond five) rest plus seeded uniform
    offsets of up to ±0.3 rad (waist ±0.1), clamped to the joint limits with margin."""
    if n < 1:
        raise ValueError(f"--starts must be >= 1, got {n}")
    offs = [np.asarray(o, dtype=float) for o in START_OFFSETS[:n]]
    rng = np.random.default_rng(seed)
    while len(offs) < n:
        offs.append(rng.uniform(-0.3, 0.3, robot.n_joints) * np.array([0.33, 1, 1, 1, 1])[: robot.n_joints])
    return np.array([robot.clamp(robot.rest + o) for o in offs])


def demonstrated_box(demos: Sequence[Any], robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lo, hi) of the demonstrations' final hand positions (the demonstrated handles)."""
    ends = np.array([robot.fk(d.theta[-1])[:3] for d in demos])
    return ends.min(axis=0), ends.max(axis=0)


def region_of(handle: NDArray[np.float64], box: tuple[NDArray[np.float64], NDArray[np.float64]],
              near: float = DEFAULT_NEAR) -> tuple[str, float]:
    """('inside' | 'near' | 'far', Chebyshev x–y distance outside the box in metres)."""
    lo, hi = box
    out = np.maximum(np.maximum(lo[:2] - handle[:2], handle[:2] - hi[:2]), 0.0)
    dist = float(np.max(out))
    return ("inside" if dist == 0.0 else "near" if dist <= near + 1e-12 else "far"), dist


@dataclass(frozen=True)
class RunSpec:
    index: int
    handle: tuple[float, float, float]
    start: int
    condition: str
    gamma0: float
    modulation: str = "velocity"


@dataclass
class RunOutcome:
    """One run of the loop, flattened for the table and the JSON."""

    index: int
    handle: tuple[float, ...]
    start: int
    condition: str
    gamma0: float
    modulation: str
    region: str
    outside_by: float  # m, Chebyshev distance from the demonstrated handle box
    reachable: bool
    ik_residual: float
    success: bool
    outcome: str
    ticks: int
    grasp_tick: int | None
    final_error: float
    contact_ticks: int  # up to the outcome (0 for a grasp, by the grasp flag's definition)
    reported_contact_ticks: int  # as the loop reported them (may include the tick after a grasp)
    max_penetration: float
    at_handle: bool
    from_above: bool
    orientation_ok: bool
    deadline_misses: int
    wall_time_s: float

    @property
    def failure(self) -> str:
        """Why a run failed ('' for a success): contact first, then what the grasp test missed."""
        if self.success:
            return ""
        if self.contact_ticks > 0:
            return "contact"
        if not self.reachable:
            return "out of reach"
        if not self.at_handle:
            return "not at the handle"
        if not self.from_above:
            return "not from above"
        if not self.orientation_ok:
            return "hand orientation"
        return self.outcome


# ---- running ----------------------------------------------------------------------------------------------
def run_bucket_experiment(
    grid: tuple[int, int] = (5, 5),
    n_starts: int = 3,
    spacing: float = DEFAULT_SPACING,
    center: Sequence[float] = GRID_CENTER,
    near: float = DEFAULT_NEAR,
    demos: str | os.PathLike[str] | None = None,
    model: Any = None,
    jobs: int = 2,
    conditions: Sequence[tuple[str, float, str]] = CONDITIONS,
    progress: Progress | None = None,
    run: Callable[..., Any] | None = None,
) -> dict[str, Any]:
    """Run the experiment; returns ``{"runs": [RunOutcome...], "meta": {...}}``. ``model``: a Model or a
    model file (default: trained from ``demos``, default the shipped ``data/bucket/demos.lcmlog``).
    ``run`` replaces :func:`dsmod.loop.sim.run_sim` (same keywords) — for tests of the bookkeeping only."""
    from ..core.controller import ik
    from ..core.export import to_blob
    from ..core.model import Model
    from ..core.train import train
    from ..loop.lcmlog import load_demos
    from ..loop.sim import DEFAULT_DEMOS, SimError, run_sim

    say = progress or (lambda msg: None)
    t0 = time.monotonic()
    robot = load_robot("hoap2")
    demos_path = Path(demos) if demos else DEFAULT_DEMOS
    demo_list = load_demos(demos_path, robot="hoap2")
    if model is None:
        model = train(demo_list, robot="hoap2")
        say(f"trained on {demos_path}: K={model.n_components}, T={model.n_steps} "
            f"({time.monotonic() - t0:.1f} s)")
    elif isinstance(model, (str, os.PathLike)):
        model = Model.load(model)
    if model.robot is None or model.m != 3:
        raise ValueError("the bucket experiment needs a Hoap2 model with one end-effector (m = 3)")
    box = demonstrated_box(demo_list, robot)
    handles = bucket_grid(grid[0], grid[1], spacing, center)
    starts = start_postures(n_starts, robot)
    reach: dict[tuple[float, ...], float] = {}
    for h in handles:
        th = ik(robot, h, model.end[model.m:])
        reach[(float(h[0]), float(h[1]), float(h[2]))] = float(np.linalg.norm(robot.fk(th) - h))
    specs: list[RunSpec] = []
    for h in handles:
        for s in range(n_starts):
            for name, g, mode in conditions:
                specs.append(RunSpec(len(specs), (float(h[0]), float(h[1]), float(h[2])), s, name, float(g), mode))
    jobs = max(1, min(int(jobs), os.cpu_count() or 1))
    runner = run or run_sim
    workdir_blob = Path(os.environ.get("TMPDIR", "/tmp")) / f"dsmod-experiment-{os.getpid()}.bin"
    workdir_blob.write_bytes(to_blob(model, real="f64"))
    say(f"{len(handles)} handle positions x {n_starts} start postures x {len(conditions)} conditions = "
        f"{len(specs)} runs through the LCM loop, {jobs} at a time")

    def one(spec: RunSpec) -> RunOutcome:
        h = np.asarray(spec.handle)
        try:
            r = runner(blob=workdir_blob, handle=spec.handle, start_posture=starts[spec.start],
                       gamma0=spec.gamma0, modulation=spec.modulation)
        except SimError as exc:
            raise ValueError(f"run {spec.index} (handle {spec.handle}, start {spec.start}, "
                             f"{spec.condition}): {exc}") from None
        region, dist = region_of(h, box, near)
        res = reach[spec.handle]
        return RunOutcome(
            index=spec.index, handle=spec.handle, start=spec.start, condition=spec.condition,
            gamma0=spec.gamma0, modulation=spec.modulation, region=region, outside_by=dist,
            reachable=res < REACH_TOL, ik_residual=res,
            success=bool(r.success), outcome=str(r.outcome), ticks=int(r.ticks), grasp_tick=r.grasp_tick,
            final_error=float(r.final_error),
            contact_ticks=int(r.contact_ticks), reported_contact_ticks=int(r.contact_ticks),
            max_penetration=float(r.max_penetration), at_handle=bool(r.at_handle),
            from_above=bool(r.from_above), orientation_ok=bool(r.orientation_ok),
            deadline_misses=int(r.deadline_misses), wall_time_s=float(r.wall_time_s))

    out: list[RunOutcome] = []
    try:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(one, s): s for s in specs}
            for fut in as_completed(futs):
                o = fut.result()
                out.append(o)
                say(f"{len(out):3d}/{len(specs)} handle ({o.handle[0]:.3f}, {o.handle[1]:.3f}, "
                    f"{o.handle[2]:.3f}) start {o.start} {o.condition:12s}: "
                    f"{'GRASP' if o.success else 'fail (' + o.failure + ')'}, {1000 * o.final_error:.1f} mm, "
                    f"contact {o.contact_ticks} ticks ({o.wall_time_s:.1f} s)")
    finally:
        workdir_blob.unlink(missing_ok=True)
    out.sort(key=lambda o: o.index)
    wall = time.monotonic() - t0
    meta = {
        "grid": list(grid), "spacing": spacing, "center": list(center), "n_starts": n_starts,
        "starts": starts.tolist(), "near": near, "jobs": jobs,
        "demonstrated_box": [box[0].tolist(), box[1].tolist()], "demos": str(demos_path),
        "K": model.n_components, "T": model.n_steps, "wall_time_s": wall,
        "conditions": [list(c) for c in conditions],
    }
    return {"runs": out, "meta": meta}


def _rel(path: str) -> str:
    """A path relative to the repository when it lies inside it."""
    repo = Path(__file__).resolve().parents[3]
    try:
        return str(Path(path).resolve().relative_to(repo))
    except ValueError:
        return str(path)


# ---- the table ------------------------------------------------------------------------------------------
def _stats(runs: Sequence[RunOutcome]) -> str:
    if not runs:
        return "| – | – | – | – | – | – |"
    n = len(runs)
    succ = sum(r.success for r in runs)
    err = np.array([r.final_error for r in runs]) * 1000
    cont = [r for r in runs if r.contact_ticks > 0]
    ct = np.mean([r.contact_ticks for r in runs])
    pen = max(r.max_penetration for r in runs) * 1000
    return (f"| {n} | {succ}/{n} = {100 * succ / n:.0f} % | {np.mean(err):.1f} (median {np.median(err):.1f}) | "
            f"{len(cont)}/{n} = {100 * len(cont) / n:.0f} % | {ct:.0f} | {pen:.1f} |")


def render_markdown(result: dict[str, Any], command: str = "dsmod experiment bucket") -> str:
    """The generated part of docs/experiment.md."""
    runs: list[RunOutcome] = result["runs"]
    meta = result["meta"]
    conds = [c[0] for c in meta["conditions"]]
    gam = {c[0]: (f"γ0 = {c[1]:g}" if c[2] == "velocity" else f"{c[2]} mode") for c in meta["conditions"]}
    lo, hi = meta["demonstrated_box"]
    date = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    cpu = platform.processor() or platform.machine()
    L = [
        f"Generated by `{command}` on {date} — {len(runs)} runs through the LCM loop in "
        f"{meta['wall_time_s']:.0f} s wall time ({meta['jobs']} at a time; {os.cpu_count()} cores, {cpu}, "
        f"Python {platform.python_version()}).",
        "",
        f"Model: trained on `{_rel(meta['demos'])}` "
        f"(K = {meta['K']} by BIC, T = {meta['T']} ticks of 10 ms). Grid: {meta['grid'][0]} × {meta['grid'][1]} "
        f"handle positions {100 * meta['spacing']:g} cm apart in x and y around "
        f"({', '.join(f'{v:g}' for v in meta['center'])}) m, z fixed; demonstrated handles "
        f"x {lo[0]:.3f}–{hi[0]:.3f}, y {lo[1]:.3f}–{hi[1]:.3f} m. {meta['n_starts']} start postures "
        f"(0 = rest). Conditions: " + ", ".join(f"{c} ({gam[c]})" for c in conds) + ".",
        "",
        "### Per condition",
        "",
        "| condition | runs | success (grasp) | mean final error [mm] | runs with contact | mean contact ticks | "
        "max penetration [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in conds:
        L.append(f"| {c} ({gam[c]}) " + _stats([r for r in runs if r.condition == c]))
    L += ["", f"### Per region (distance of the handle outside the demonstrated box: inside, near ≤ "
          f"{100 * meta['near']:g} cm, far)", "",
          "| condition | region | positions | runs | success (grasp) | mean final error [mm] | runs with contact | "
          "mean contact ticks | max penetration [mm] |", "|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        for reg in ("inside", "near", "far"):
            sel = [r for r in runs if r.condition == c and r.region == reg]
            npos = len({r.handle for r in sel})
            L.append(f"| {c} | {reg} | {npos} " + _stats(sel))
    L += ["", "### Per start posture", "",
          "| condition | start | posture (rad) | runs | success (grasp) | mean final error [mm] | "
          "runs with contact | mean contact ticks | max penetration [mm] |",
          "|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        for s in range(meta["n_starts"]):
            sel = [r for r in runs if r.condition == c and r.start == s]
            post = ", ".join(f"{v:.2f}" for v in meta["starts"][s])
            L.append(f"| {c} | {s} | {post} " + _stats(sel))
    # map of successes
    xs = sorted({r.handle[0] for r in runs})
    ys = sorted({r.handle[1] for r in runs})
    for c in conds:
        L += ["", f"### Grasps per handle position, {c} (successes / start postures; * = not reachable, "
              "[ ] = demonstrated box)", "",
              "| x \\ y [m] | " + " | ".join(f"{y:.3f}" for y in ys) + " |",
              "|---|" + "---|" * len(ys)]
        for x in xs:
            cells = []
            for y in ys:
                sel = [r for r in runs if r.condition == c and r.handle[0] == x and r.handle[1] == y]
                if not sel:
                    cells.append("–")
                    continue
                cell = f"{sum(r.success for r in sel)}/{len(sel)}"
                if not sel[0].reachable:
                    cell += "*"
                if sel[0].region == "inside":
                    cell = f"[{cell}]"
                cells.append(cell)
            L.append(f"| {x:.3f} | " + " | ".join(cells) + " |")
    L += ["", "### Why runs failed", "", "| condition | " + " | ".join(
        ["contact", "out of reach", "not at the handle", "not from above", "hand orientation", "other"]) + " |",
        "|---|---|---|---|---|---|---|"]
    for c in conds:
        fails = [r.failure for r in runs if r.condition == c and not r.success]
        known = ["contact", "out of reach", "not at the handle", "not from above", "hand orientation"]
        counts = [sum(f == k for f in fails) for k in known] + [sum(f not in known for f in fails)]
        L.append(f"| {c} | " + " | ".join(str(v) for v in counts) + " |")
    misses = sum(r.deadline_misses for r in runs)
    L += ["", f"Deadline misses over all runs: {misses} (lockstep). Success = the joint server's grasp flag "
          "(hand within 15 mm of the handle, arrived from above, orientation right, no contact since the "
          "reset), still up when the loop has come to rest; final error = hand to handle at rest. "
          "Contact = hand or forearm inside the bucket body below the rim, or touching the bar from the side."]
    return "\n".join(L) + "\n"


def write_markdown(path: str | Path, generated: str, title: str = "# The bucket experiment (seed §5.2)") -> None:
    """Write ``generated`` between the markers of an existing file, or a new file with a title."""
    p = Path(path)
    block = f"{BEGIN}\n{generated}{END}\n"
    if p.is_file():
        text = p.read_text()
        if BEGIN in text and END in text:
            head, _, rest = text.partition(BEGIN)
            _, _, tail = rest.partition(END)
            p.write_text(head + block + tail.lstrip("\n"))
            return
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(f"{title}\n\n{block}")
