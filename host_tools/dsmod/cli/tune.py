"""``dsmod tune-gamma``: γ0 by trial and error for one task situation (:mod:`dsmod.apps.tune`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..apps.tune import (
    COLLAPSE_RATIO,
    DEFAULT_MAX_TRIALS,
    GAMMA_MAX,
    GAMMA_MIN,
    RIM_DESCENT_LESS_M,
    STEP,
    TableEntry,
    Trial,
    load_table,
    record,
    save_table,
    sim_trial_runner,
    tune_gamma,
)
from ..core.events import parse_vector
from ..loop.spec import DEFAULT_HANDLE, SimSpec, scene_robot
from .sim import add_obstacle_options, obstacles_of


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod tune-gamma`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "tune-gamma", help="find a modulation gain gamma0 for one situation by trial and error",
        description="Run the situation (blob, start posture, handle) through the LCM loop from the blob's "
        "gamma0, read the outcome (the simulator's task status, or --ask) and update gamma0 by why the trial "
        "failed: contact or not from above while the hand was still rising over the rim: too little (more "
        f"modulation, x{STEP:g}); the same after the hand had come down >= {1000 * RIM_DESCENT_LESS_M:g} mm "
        "from its peak before the rim (early descent), short, overshoot or out of reach: too much (less, "
        f"/{STEP:g}); once bracketed, the geometric mean of the bounds; a step out of "
        f"[{GAMMA_MIN:g}, {GAMMA_MAX:g}] turns to the other side. Stops at a success, when the bracket has "
        f"collapsed (too little and too much within a factor {COLLAPSE_RATIO:g}: 'no gamma0 in [lo, hi] "
        "succeeds'), when nothing is left to try, or after --max-trials. Prints every trial; exit status 0 "
        "only when tuned.",
        epilog="exit status: 0 when tuned, 1 when no trial grasped, 2 on an error (one line; nothing started), "
        "130 when interrupted")
    p.add_argument("--blob", required=True, help="parameter blob (dsmod export; f64 or f32)")
    p.add_argument("--handle", help="bucket handle / goal x,y,z [m] (default "
                   f"{','.join(f'{v:g}' for v in DEFAULT_HANDLE)})")
    p.add_argument("--start-posture", help="start joint angles, comma-separated [rad], within the joint limits "
                   "(default: rest)")
    add_obstacle_options(p)
    p.add_argument("--gamma0", type=float, default=None, help="first gamma0 (default: the blob's)")
    p.add_argument("--max-trials", type=int, default=DEFAULT_MAX_TRIALS,
                   help=f"trials at most, each a run of the loop (default {DEFAULT_MAX_TRIALS})")
    p.add_argument("--ask", action="store_true", help="ask the operator for each trial's outcome on stdin")
    p.add_argument("--json", dest="json_path", help="write the trials as JSON here")
    p.add_argument("--table", help="gamma table (JSON, e.g. params.gamma.json next to the blob): add this "
                   "situation's result, replacing an entry of the same goal and start (created if missing); "
                   "dsmod sim --gamma-table reads it")
    p.add_argument("--node-bin", help="dsm_node executable")
    p.add_argument("--sim-bin", help="hoap2_sim executable")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..core.export import load_blob

    robot = scene_robot("bucket")
    handle = parse_vector(args.handle, 3, "--handle") if args.handle else tuple(DEFAULT_HANDLE)
    posture = (parse_vector(args.start_posture, robot.n_joints, "--start-posture")
               if args.start_posture else None)
    spec = SimSpec(blob=args.blob, handle=handle, start_posture=posture, obstacles=obstacles_of(args),
                   avoid=args.avoid == "on", node_bin=args.node_bin, sim_bin=args.sim_bin)  # checked here, once
    g0 = float(load_blob(args.blob).gamma0) if args.gamma0 is None else float(args.gamma0)
    table = load_table(args.table, missing_ok=True) if args.table else None  # a bad table: before any trial
    runner = sim_trial_runner(spec, ask=args.ask)

    def report(t: Trial, i: int) -> None:
        print(f"trial {i}: gamma0 {t.gamma0:.4g}: {t.outcome} ({t.why})", flush=True)

    from ..loop import workers

    with workers.pool(1):  # every trial through one persistent worker (reset between trials, not restarted)
        res = tune_gamma(runner, g0, max_trials=args.max_trials, handle=handle, start_posture=spec.posture,
                         report=report)
    print(res.message)
    if args.table and table is not None:
        table = record(table, TableEntry.from_result(res))
        save_table(args.table, table)
        print(f"table {args.table}: {len(table)} entries")
    if args.json_path:
        with open(args.json_path, "w") as f:
            json.dump(res.to_dict(), f, indent=1)
            f.write("\n")
    return 0 if res.gamma0 is not None else 1
