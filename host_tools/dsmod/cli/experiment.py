"""``dsmod experiment``: the experiments of :mod:`dsmod.apps.experiment` through the LCM loop."""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..apps import experiment
from ..apps.experiment import (
    AVOID_CHOICES,
    CLOCKS,
    CLUTTER_DRAWS,
    CLUTTER_SEED,
    DEFAULT_NEAR,
    DEFAULT_SPACING,
    PARTS,
    START_SEED,
    parse_grid,
    render_markdown,
    run_bucket_experiment,
    write_markdown,
)
from ..loop.sim import PHYSICS

DEFAULT_GRID = "3x3"
DEFAULT_SUB_GRID = "1x1"
DEFAULT_STARTS = 8
QUICK = {"grid": "1x1", "sub_grid": "1x1", "starts": 1, "clutter_draws": 1}


def _to_json(result: dict[str, Any]) -> dict[str, Any]:
    return {"meta": result["meta"],
            "runs": {p: [{**asdict(r), "failure": r.failure} for r in rs] for p, rs in result["runs"].items()}}


_ROLE = re.compile(r":(\w+):`~?([\w.]+)`")


def _plain(text: str, namespace: Any) -> str:
    """A docstring paragraph as plain text for ``--help``: ``:data:`NAME``` becomes NAME's value in
    ``namespace``, other roles (``:mod:``, ``:func:`` ...) their target, literals and emphasis their text."""

    def role(m: re.Match[str]) -> str:
        kind, target = m.group(1), m.group(2)
        if kind == "data" and hasattr(namespace, target):
            v = getattr(namespace, target)
            return f"{v:g}" if isinstance(v, float) else ", ".join(f"{x:g}" for x in v) if isinstance(
                v, tuple) else str(v)
        return target
    text = _ROLE.sub(role, text)
    text = re.sub(r"``(.+?)``", r"\1", text)
    return re.sub(r"(?<![\w*])\*(\S.*?\S|\S)\*(?![\w*])", r"\1", text)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod experiment``."""
    # one function: a declarative list of the command's options, read top to bottom as its --help
    p = subparsers.add_parser(
        "experiment", help="run the paper's experiments through the LCM loop and tabulate them",
        description="Run an experiment through the LCM loop (dsmod sim, lockstep, private network namespaces) "
        "and write a markdown table.")
    sub = p.add_subparsers(dest="experiment", required=True)
    b = sub.add_parser("bucket", help="the bucket grasp (the paper's §5.2) over bucket positions and start postures",
                       description=_plain(experiment.__doc__.split("\n\n")[2], experiment)
                       if experiment.__doc__ else None)
    b.add_argument("-o", "--output", help="markdown file to write (default: print to stdout)")
    b.add_argument("--grid", default=DEFAULT_GRID, help=f"NXxNY handle positions of the rows and the peer "
                   f"(default {DEFAULT_GRID})")
    b.add_argument("--sub-grid", default=DEFAULT_SUB_GRID, help="NXxNY positions of the sweep, obstruction and "
                   f"push parts (default {DEFAULT_SUB_GRID}: the grid's centre; the complete design: "
                   "--grid 5x5 --sub-grid 3x3)")
    b.add_argument("--starts", type=int, default=DEFAULT_STARTS,
                   help=f"new start postures besides the rest posture (default {DEFAULT_STARTS})")
    b.add_argument("--seed", type=int, default=START_SEED,
                   help=f"seed of the new start postures (default {START_SEED}; another seed draws another set "
                   "from the same distribution, e.g. for a tuning set off the reported one)")
    b.add_argument("--quick", action="store_true", help="the smallest design (1x1 grid, 1 new start; for CI)")
    b.add_argument("--parts", default=",".join(PARTS), help="comma-separated subset of " + ", ".join(PARTS)
                   + " (default all)")
    b.add_argument("--spacing", type=float, default=DEFAULT_SPACING,
                   help=f"grid spacing in x and y [m] (default {DEFAULT_SPACING:g})")
    b.add_argument("--near", type=float, default=DEFAULT_NEAR,
                   help=f"'near' region: up to this far outside the demonstrated box [m] (default {DEFAULT_NEAR:g})")
    b.add_argument("--demos", help="demonstrations to train on (default data/bucket/demos.lcmlog)")
    b.add_argument("--model", help="model file (.npz) instead of training")
    b.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (default 2, at most the cores)")
    b.add_argument("--json", dest="json_path", help="also write every run as JSON here")
    b.add_argument("--physics", choices=PHYSICS, default="kinematic",
                   help="the joint server's plant (default kinematic; mujoco: physics, every part and the peers)")
    b.add_argument("--clocks", default="time,phase", metavar="CLOCKS",
                   help="comma-separated clocks of the dsmod rows: time, phase (default both)")
    b.add_argument("--no-tuned", dest="tuned", action="store_false",
                   help="leave out the row with γ0 tuned by trial (its searches are most of the runs)")
    b.add_argument("--avoid", choices=("on", "off", "both"), default="both",
                   help="the rows and the clutter part with the node's obstacle avoidance on, off, or both "
                   "(default both: the tables show both; off also leaves out the obstacle-aware DMP peer)")
    b.add_argument("--obstacle", action="append", default=[], metavar="SPEC",
                   help="an extra object in every run, as dsmod sim --obstacle (sphere:X,Y,Z,R, "
                   "box:X,Y,Z,HX,HY,HZ[,YAW], cylinder:X,Y,Z,R,H, capsule:X1,Y1,Z1,X2,Y2,Z2,R; repeatable)")
    b.add_argument("--clutter-draws", type=int, default=CLUTTER_DRAWS,
                   help=f"clutter part: objects drawn per (position, start) pair (default {CLUTTER_DRAWS}; "
                   "--quick: 1)")
    b.add_argument("--clutter-seed", type=int, default=CLUTTER_SEED,
                   help=f"clutter part: seed of the objects (default {CLUTTER_SEED})")
    b.add_argument("--clutter-conditions", choices=("all", "peers"), default="all",
                   help="clutter part: every condition (default) or the two DMP peers only (the peer's tuning)")
    b.add_argument("--peer-coupling", action="append", default=[], metavar="GAMMA,BETA,POINTS[,bar]",
                   help="the obstacle-aware DMP peer's coupling term (gains and the obstacle points it sees, "
                   "dsmod.apps.peer_obstacle; default the tuned one); repeatable: one peer row each")
    b.add_argument("--reuse", action="append", default=[], metavar="JSON",
                   help="take the runs an earlier run's --json file holds instead of making them again (the same "
                   "design: model, starts, extra objects; e.g. the 3x3 run's runs in a 5x5 run); repeatable")
    b.add_argument("--from-json", help="render the tables of an earlier run's --json file again (no runs)")
    b.add_argument("--centre", metavar="NXxNY", help="with --from-json: the tables of the central NX x NY handle "
                   "positions of that run's grid only (e.g. the 3x3 design from a 5x5 run)")
    b.set_defaults(func=run)
    t = sub.add_parser("tray", help="the two-arm tray task over tray positions and start postures",
                       description="Modulated (velocity, acceleration) vs unmodulated runs of dsmod sim --scene tray "
                       "over a grid of tray centres and start postures, judged by the joint server's tray scene "
                       "(dsmod.apps.tray_experiment).")
    t.add_argument("-o", "--output", help="markdown file to write (default: print to stdout)")
    t.add_argument("--grid", default="2x2", help="NXxNY tray centres (default 2x2)")
    t.add_argument("--spacing", type=float, default=0.03, help="grid spacing [m] (default 0.03)")
    t.add_argument("--starts", type=int, default=2, help="new start postures besides the rest posture (default 2)")
    t.add_argument("--seed", type=int, default=START_SEED, help=f"seed of the new starts (default {START_SEED})")
    t.add_argument("--model", help="model file (.npz) instead of training on data/tray/demos.lcmlog")
    t.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (default 2)")
    t.add_argument("--json", dest="json_path", help="also write every run as JSON here")
    t.add_argument("--figure", help="also draw one modulated vs unmodulated LCM run here (PNG)")
    t.set_defaults(func=run_tray)
    sh = sub.add_parser("shapes", help="2-D handwriting shapes: every modulation mode and the DMP peer, held-out "
                        "demonstrations and a grid of starts (offline, no loop)",
                        description="Leave-one-out over each shape's demonstrations (velocity RMSE and cosine "
                        "dissimilarity at the held-out states, DTW of the reproductions) and a grid of starts "
                        "(convergence, spurious attractors), for the velocity, acceleration and autonomous modes "
                        "and the DMP peer (dsmod.apps.shapes).")
    sh.add_argument("-o", "--output", help="markdown file to write (default: print to stdout)")
    sh.add_argument("--shapes", default="s,loop,c,hook", help="comma-separated shapes (default s,loop,c,hook)")
    sh.add_argument("--grid", type=int, default=16, help="N: an N x N grid of starts (default 16)")
    sh.add_argument("--folds", type=int, help="at most this many held-out demonstrations per shape (default all)")
    sh.set_defaults(func=run_shapes)
    return p


def run_shapes(args: argparse.Namespace) -> int:
    from ..apps.shapes import SHAPES, render_shapes_markdown, run_shapes_experiment

    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    bad = [s for s in shapes if s not in SHAPES]
    if bad or not shapes:
        raise ValueError(f"--shapes: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(SHAPES)}")
    if args.grid < 2:
        raise ValueError(f"--grid must be >= 2, got {args.grid}")
    if args.folds is not None and args.folds < 1:
        raise ValueError(f"--folds must be >= 1, got {args.folds}")
    result = run_shapes_experiment(shapes=shapes, grid=args.grid, folds=args.folds,
                                   progress=lambda msg: print(f"[experiment] {msg}", flush=True))
    cmd = "dsmod experiment shapes" + (f" --shapes {args.shapes}" if args.shapes != "s,loop,c,hook" else "") + (
        f" --grid {args.grid}" if args.grid != 16 else "") + (f" --folds {args.folds}" if args.folds else "")
    md = render_shapes_markdown(result, cmd)
    if args.output:
        write_markdown(args.output, md, title="# Handwriting shapes: the modulation modes and the DMP peer")
        print(f"[experiment] table -> {args.output}")
    else:
        sys.stdout.write(md)
    return 0


def run_tray(args: argparse.Namespace) -> int:
    import tempfile

    from ..apps.tray_experiment import fig_tray_lcm, render_tray_markdown, run_tray_experiment

    with tempfile.TemporaryDirectory(prefix="dsmod-tray-") as tmp:
        result = run_tray_experiment(grid=parse_grid(args.grid), n_starts=args.starts, start_seed=args.seed,
                                     spacing=args.spacing, model=args.model, jobs=args.jobs, workdir=tmp,
                                     progress=lambda msg: print(f"[experiment] {msg}", flush=True))
        cmd = f"dsmod experiment tray --grid {args.grid} --starts {args.starts}" + (
            f" --seed {args.seed}" if args.seed != START_SEED else "")
        md = render_tray_markdown(result, cmd)
        if args.figure:
            fig_tray_lcm(args.figure, result["meta"]["model"])
            print(f"[experiment] figure -> {args.figure}")
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(result, indent=1) + "\n")
    _emit(args.output, md)
    return 0


def _emit(output: str | None, md: str) -> None:
    """The table to ``output`` (announced) or to stdout."""
    if output:
        write_markdown(output, md)
        print(f"[experiment] table -> {output}")
    else:
        sys.stdout.write(md)


def _render(args: argparse.Namespace) -> int:
    data = json.loads(Path(args.from_json).read_text())
    result = experiment.result_from_json(data)
    command = data["meta"].get("command", "dsmod experiment bucket")
    if args.centre:
        result = experiment.subset_grid(result, parse_grid(args.centre))
        command = f"dsmod experiment bucket --from-json {args.from_json} --centre {args.centre}` (of `{command}"
    md = render_markdown(result, command)
    _emit(args.output, md)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.from_json:
        return _render(args)
    if args.centre:
        raise ValueError("--centre goes with --from-json (it renders part of an earlier run)")
    if args.quick:
        args.grid, args.sub_grid, args.starts = QUICK["grid"], QUICK["sub_grid"], QUICK["starts"]
        args.clutter_draws = QUICK["clutter_draws"]
    grid = parse_grid(args.grid)
    sub_grid = parse_grid(args.sub_grid)
    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    parts = [c.strip() for c in args.parts.split(",") if c.strip()]
    bad = [c for c in parts if c not in PARTS]
    if bad or not parts:
        raise ValueError(f"--parts: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(PARTS)}")
    from ..apps.peer_obstacle import parse_coupling
    from ..core.obstacles import parse_obstacle

    if args.avoid not in AVOID_CHOICES:
        raise ValueError(f"--avoid must be one of on, off, both, got {args.avoid!r}")
    obstacles = [parse_obstacle(o) for o in args.obstacle]
    couplings = [parse_coupling(c).spec() for c in args.peer_coupling] or [""]
    clocks = [c for c in args.clocks.split(",") if c]
    bad = [c for c in clocks if c not in CLOCKS]
    if bad or not clocks:
        raise ValueError(f"--clocks: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(CLOCKS)}")
    result = run_bucket_experiment(
        grid=grid, n_starts=args.starts, start_seed=args.seed, sub_grid=sub_grid, spacing=args.spacing, near=args.near,
        demos=args.demos, model=args.model, jobs=args.jobs, parts=parts, physics=args.physics, avoid=args.avoid,
        obstacles=obstacles, clutter_draws=args.clutter_draws, clutter_seed=args.clutter_seed, couplings=couplings,
        clutter_dsmod=args.clutter_conditions == "all",
        reuse=[experiment.result_from_json(json.loads(Path(f).read_text())) for f in args.reuse],
        clocks=clocks, tuned=args.tuned, progress=lambda msg: print(f"[experiment] {msg}", flush=True))
    cmd = "dsmod experiment bucket " + " ".join(
        a for a in [f"--grid {args.grid}", f"--sub-grid {args.sub_grid}", f"--starts {args.starts}",
                    f"--seed {args.seed}" if args.seed != START_SEED else "",
                    f"--spacing {args.spacing:g}" if args.spacing != DEFAULT_SPACING else "",
                    f"--model {args.model}" if args.model else "", f"--demos {args.demos}" if args.demos else "",
                    f"--parts {','.join(parts)}" if len(parts) != len(PARTS) else "",
                    f"--physics {args.physics}" if args.physics != "kinematic" else "",
                    f"--avoid {args.avoid}" if args.avoid != "both" else "",
                    f"--clocks {','.join(clocks)}" if set(clocks) != set(CLOCKS) else "",
                    "--no-tuned" if not args.tuned else "",
                    *[f"--obstacle {o}" for o in args.obstacle],
                    f"--clutter-draws {args.clutter_draws}" if "clutter" in parts
                    and args.clutter_draws != CLUTTER_DRAWS else "",
                    f"--clutter-seed {args.clutter_seed}" if args.clutter_seed != CLUTTER_SEED else "",
                    f"--clutter-conditions {args.clutter_conditions}" if args.clutter_conditions != "all" else "",
                    *[f"--peer-coupling {c}" for c in args.peer_coupling], *[f"--reuse {f}" for f in args.reuse],
                    f"-j {args.jobs}", f"-o {args.output}" if args.output else ""] if a)
    result["meta"]["command"] = cmd
    md = render_markdown(result, cmd)
    _emit(args.output, md)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(_to_json(result), indent=1) + "\n")
        print(f"[experiment] runs -> {args.json_path}")
    for key, frac in experiment.summary(result).items():
        print(f"[experiment] {key}: {100 * frac:.0f} % of feasible new-start pairs grasped")
    print(f"[experiment] {result['meta']['n_runs']} runs in {result['meta']['wall_time_s']:.1f} s")
    return 0
