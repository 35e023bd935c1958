"""``dsmod experiment``: the experiments of :mod:`dsmod.apps.experiment` through the LCM loop."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..apps import experiment
from ..apps.experiment import (
    CONDITIONS,
    DEFAULT_NEAR,
    DEFAULT_SPACING,
    parse_grid,
    render_markdown,
    run_bucket_experiment,
    write_markdown,
)


def _to_json(result: dict[str, Any]) -> dict[str, Any]:
    return {"meta": result["meta"], "runs": [{**asdict(r), "failure": r.failure} for r in result["runs"]]}


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod experiment``."""
    p = subparsers.add_parser(
        "experiment", help="run the seed's experiments through the LCM loop and tabulate them",
        description="Run an experiment through the LCM loop (dsmod sim, lockstep, private network namespaces) "
        "and write a markdown table.")
    sub = p.add_subparsers(dest="experiment", required=True)
    b = sub.add_parser("bucket", help="the bucket grasp (seed §5.2) over a grid of bucket positions",
                       description=experiment.__doc__.split("\n\n")[1] if experiment.__doc__ else None)
    b.add_argument("-o", "--output", help="markdown file to write (default: print to stdout)")
    b.add_argument("--grid", default="5x5", help="NXxNY handle positions (default 5x5)")
    b.add_argument("--spacing", type=float, default=DEFAULT_SPACING,
                   help=f"grid spacing in x and y [m] (default {DEFAULT_SPACING:g})")
    b.add_argument("--starts", type=int, default=3, help="number of start postures (default 3; 0 = rest)")
    b.add_argument("--near", type=float, default=DEFAULT_NEAR,
                   help=f"'near' region: up to this far outside the demonstrated box [m] (default {DEFAULT_NEAR:g})")
    b.add_argument("--demos", help="demonstrations to train on (default data/bucket/demos.lcmlog)")
    b.add_argument("--model", help="model file (.npz) instead of training")
    b.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (default 2, at most the cores)")
    b.add_argument("--conditions", default=",".join(c[0] for c in CONDITIONS),
                   help="comma-separated subset of " + ", ".join(f"{c[0]}" for c in CONDITIONS) + " (default all: "
                   "the seed's modulation γ0 = 2, none γ0 = 0, and acceleration mode)")
    b.add_argument("--json", dest="json_path", help="also write every run as JSON here")
    b.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    grid = parse_grid(args.grid)
    if args.starts < 1:
        raise ValueError(f"--starts must be >= 1, got {args.starts}")
    known = {c[0]: c for c in CONDITIONS}
    names = [c.strip() for c in args.conditions.split(",") if c.strip()]
    bad = [c for c in names if c not in known]
    if bad or not names:
        raise ValueError(f"--conditions: unknown {', '.join(bad) or '(none given)'}; known: {', '.join(known)}")
    result = run_bucket_experiment(
        grid=grid, n_starts=args.starts, spacing=args.spacing, near=args.near, demos=args.demos,
        model=args.model, jobs=args.jobs, conditions=[known[c] for c in names],
        progress=lambda msg: print(f"[experiment] {msg}", flush=True))
    cmd = "dsmod experiment bucket " + " ".join(
        a for a in [f"--grid {args.grid}", f"--starts {args.starts}",
                    f"--spacing {args.spacing:g}" if args.spacing != DEFAULT_SPACING else "",
                    f"--model {args.model}" if args.model else "", f"--demos {args.demos}" if args.demos else "",
                    f"--conditions {','.join(names)}" if len(names) != len(CONDITIONS) else "",
                    f"-o {args.output}" if args.output else ""] if a)
    md = render_markdown(result, cmd)
    if args.output:
        write_markdown(args.output, md)
        print(f"[experiment] table -> {args.output}")
    else:
        sys.stdout.write(md)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(_to_json(result), indent=1) + "\n")
        print(f"[experiment] runs -> {args.json_path}")
    runs = result["runs"]
    for name in names:
        sel = [r for r in runs if r.condition == name]
        if sel:
            print(f"[experiment] {name}: {sum(r.success for r in sel)}/{len(sel)} grasps")
    print(f"[experiment] {len(runs)} runs in {result['meta']['wall_time_s']:.1f} s")
    return 0
