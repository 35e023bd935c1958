"""``dsmod view --experiment RUNS.json --pick X,Y,START``: one situation of a ``dsmod experiment bucket --json``
file, replayed.

The file holds each run's outcome (success, ticks, contact, ...) and the experiment's design (start postures,
the demonstrations, K, T) but no joint trajectory, so the situation's run is made again: the model is trained
as the experiment trained it (its demonstrations, its K), and the run goes through the LCM loop
(:func:`dsmod.loop.sim.run_sim`, lockstep, the experiment's γ0, modulation, clock, push, obstacles and
avoidance; the joint server is deterministic in lockstep) with ``lcm-logger`` recording it; the view replays
that log and its panel says so, with the recorded outcome beside the re-run's. Of the runs at the situation,
the paper's (velocity modulation, γ0 = 2, time clock, undisturbed) is chosen, else the first dsmod run
there; the DMP peers' runs are not re-run (their trajectories come from another package).
"""

from __future__ import annotations

import inspect
import json
import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ...core.controller import DEFAULT_GAMMA0

__all__ = ["pick_run", "rerun", "serve_experiment"]

PICK_TOL = 1e-6  # m: a --pick matches a handle within this in x and y


def _parse_pick(text: str) -> tuple[float, float, int]:
    parts = [p.strip() for p in text.split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, s = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ValueError(f"--pick {text!r}: expected X,Y,START (handle x and y in metres, start index)") from None
    if not (math.isfinite(x) and math.isfinite(y)) or s < 0:
        raise ValueError(f"--pick {text!r}: expected finite X,Y and a start index >= 0")
    return x, y, s


def load_runs(path: str) -> dict[str, Any]:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), dict) or not isinstance(data.get("meta"), dict):
        raise ValueError(f"{p}: not a dsmod experiment bucket --json file (no 'runs' and 'meta')")
    return data


def pick_run(data: dict[str, Any], pick: str, source: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The run to replay at the ``--pick`` situation and every run recorded there (ValueError naming what the
    file has when nothing matches)."""
    x, y, s = _parse_pick(pick)
    runs = [r for rs in data["runs"].values() for r in rs if isinstance(r, dict) and "handle" in r]
    here = [r for r in runs if abs(r["handle"][0] - x) <= PICK_TOL and abs(r["handle"][1] - y) <= PICK_TOL
            and int(r.get("start", -1)) == s]
    if not here:
        hs = sorted({(round(r["handle"][0], 6), round(r["handle"][1], 6)) for r in runs})
        starts = sorted({int(r.get("start", -1)) for r in runs})
        raise ValueError(f"{source}: no run at handle x,y = {x:g},{y:g} with start {s}; it has handles "
                         f"{'; '.join(f'{a:g},{b:g}' for a, b in hs[:12])}{' ...' if len(hs) > 12 else ''} and "
                         f"starts {', '.join(map(str, starts))}")
    dsm = [r for r in here if r.get("kind") == "dsmod"]
    if not dsm:
        kinds = ", ".join(sorted({str(r.get("kind")) for r in here}))
        raise ValueError(f"{source}: the runs at {x:g},{y:g} start {s} are {kinds} runs only: no dsmod run to "
                         "re-run through the loop")
    paper = [r for r in dsm if r.get("modulation") == "velocity" and float(r.get("gamma0", 0)) == DEFAULT_GAMMA0
             and r.get("clock", "time") == "time" and not r.get("perturb") and not r.get("clutter")]
    return (paper or dsm)[0], here


def describe(r: dict[str, Any]) -> str:
    bits = [f"{r.get('modulation', 'velocity')} γ0 {float(r.get('gamma0', 0.0)):g}", f"{r.get('clock', 'time')} clock"]
    if r.get("perturb"):
        bits.append(f"push {r['perturb']}")
    if r.get("clutter"):
        bits.append(f"obstacle {r['clutter']}")
    if "avoid" in r:
        bits.append("avoidance on" if r["avoid"] else "avoidance off")
    return ", ".join(bits)


def outcome(r: dict[str, Any]) -> str:
    ok = "GRASP" if r.get("success") else f"no grasp ({r.get('failure') or r.get('outcome', '?')})"
    return f"{ok}, {r.get('ticks', '?')} ticks, {r.get('contact_ticks', 0)} contact ticks"


def rerun(data: dict[str, Any], run: dict[str, Any], log: Path, model: Any, say: Callable[[str], None]) -> Any:
    """Run ``run`` of the experiment again through the LCM loop, recording ``log``; returns the SimResult."""
    from ...core.export import to_blob
    from ...loop.sim import parse_perturb, run_sim

    meta = data["meta"]
    starts = meta.get("starts") or []
    s = int(run["start"])
    if not 0 <= s < len(starts):
        raise ValueError(f"the experiment has {len(starts)} start postures, the run names start {s}")
    clock = run.get("clock", "time")
    blob = log.with_suffix(".bin")
    blob.write_bytes(to_blob(model, real="f64", **({"clock": clock} if clock != "time" else {})))
    from ...core.robot import load_robot

    robot = load_robot("hoap2")
    pert = [parse_perturb(run["perturb"], robot)] if run.get("perturb") else []
    kw: dict[str, Any] = {}
    params = inspect.signature(run_sim).parameters
    obstacles = list(meta.get("obstacles") or []) + ([run["clutter"]] if run.get("clutter") else [])
    if obstacles and "obstacles" in params:
        kw["obstacles"] = obstacles
    if "avoid" in run and "avoid" in params:
        kw["avoid"] = bool(run["avoid"])
    if meta.get("physics", "kinematic") != "kinematic":
        kw["physics"] = meta["physics"]
    min_ticks = (pert[0].tick + int(run.get("hold_ticks", 0)) + 1) if pert else None
    say(f"re-running handle ({', '.join(f'{v:.3f}' for v in run['handle'])}) start {s}, {describe(run)} through the "
        "LCM loop (lockstep) ...")
    return run_sim(blob=blob, handle=tuple(run["handle"]), start_posture=np.asarray(starts[s], dtype=float),
                   gamma0=float(run.get("gamma0", 0.0)), modulation=run.get("modulation", "velocity"), perturb=pert,
                   min_ticks=min_ticks, log=log, **kw)


def serve_experiment(path: str, pick: str, *, port: int, open_browser: bool, model: str | None,
                     say: Callable[[str], None]) -> int:
    """``dsmod view --experiment RUNS.json --pick X,Y,START`` (see the module docstring)."""
    from ...core.model import Model
    from ...core.paths import REPO
    from ...core.robot import load_robot
    from ...core.train import train
    from ...loop.lcmlog import load_demos
    from .record import read_log
    from .server import check_port
    from .service import Service, scene_for, serve
    from .skill import skill_from_model

    data = load_runs(path)
    run, here = pick_run(data, pick, path)
    check_port(port)
    meta = data["meta"]
    robot = load_robot("hoap2")
    demos = Path(meta.get("demos") or REPO / "data" / "bucket" / "demos.lcmlog")
    if model is not None:
        m = Model.load(model)
        where = str(model)
    else:
        if not demos.exists():
            raise ValueError(f"{path}: the experiment's demonstrations {demos} are not here (give --model)")
        K = meta.get("K")
        say(f"training the experiment's model on {demos} (K = {K}) ...")
        m = train(load_demos(demos, robot=robot), n_components=int(K) if K else None, robot=robot)
        where = f"trained on {demos} as the experiment was (K = {m.n_components})"
    with tempfile.TemporaryDirectory(prefix="dsmod-view-experiment-") as tmp:
        log = Path(tmp) / "run.lcmlog"
        res = rerun(data, run, log, m, say)
        rec = read_log(log)
    notes = [f"{Path(path).name} holds no joint trajectory: this is the situation run again through the LCM loop "
             f"(lockstep): handle ({', '.join(f'{v:.3f}' for v in run['handle'])}), start {int(run['start'])}, "
             f"{describe(run)}",
             f"recorded in the experiment: {outcome(run)}; re-run: "
             f"{'GRASP' if res.success else 'no grasp (' + res.outcome + ')'}, {res.ticks} ticks, "
             f"{res.contact_ticks} contact ticks",
             "other runs at this situation: " + "; ".join(f"{r.get('kind')} {describe(r)}: {outcome(r)}"
                                                            for r in here if r is not run)]
    skill = skill_from_model(m, f"K = {m.n_components}, T = {m.n_steps}, {m.modulation} mode, {where}", robot,
                             demos if demos.exists() else None)
    svc = Service(rec, robot, title=f"{Path(path).name}, handle {pick}", port=port, open_browser=open_browser,
                  skill=lambda: skill, scene=scene_for(robot), notes=notes)
    return serve(svc)
