"""``dsmod demos``: ``make`` regenerates the shipped sets, ``record`` records bucket demonstrations over LCM."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..core.events import parse_vector
from ..core.paths import REPO
from ..loop.record import DEFAULT_N, DEFAULT_SEED, LOGGERS, TASKS, record_demos
from ..loop.sim import DEFAULT_BUCKET_YAW
from ..loop.teacher import make_shipped_sets

DEFAULT_DEMOS_DIR = REPO / "data" / "demos"


def _run_make(args: argparse.Namespace) -> int:
    files = make_shipped_sets(args.output)
    total = sum(f.stat().st_size for f in files)
    print(f"wrote {len(files)} files ({total / 1024:.0f} KiB) under {args.output}")
    return 0


def _add_record(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``record`` on the subparsers of ``dsmod demos`` (``dsmod demos record``)."""
    p = subparsers.add_parser(
        "record", help="record scripted kinesthetic bucket demonstrations from the joint server (LCM log)",
        description="Drive hoap2_sim in passive mode with the scripted bucket teacher and record the joint "
        "states, each demonstration framed by demo markers (inside a private network namespace). OUTPUT is "
        "replaced only by a complete recording that reads back correctly; an interrupted or failed run "
        "keeps the demonstrations completed so far in OUTPUT.partial.")
    p.add_argument("-n", type=int, default=DEFAULT_N, help=f"number of demonstrations (default {DEFAULT_N})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"teacher seed (default {DEFAULT_SEED})")
    p.add_argument("-o", "--output", required=True, help="LCM log to write (e.g. data/bucket/demos.lcmlog)")
    p.add_argument("--task", choices=TASKS, default="bucket",
                   help="bucket (default; hoap2) or tray (the two-arm tray task on hoap2_bimanual)")
    p.add_argument("--handle", help="demonstrated handle position x,y,z (tray: its centre; default the teacher's)")
    p.add_argument("--bucket-yaw", type=float, default=DEFAULT_BUCKET_YAW, help="handle bar direction [rad]")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="one server tick per teacher sample (default; deterministic)")
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="play on the wall clock")
    p.add_argument("--logger", choices=LOGGERS, default="inprocess",
                   help="who writes the log: the recorder itself (default; lossless in lockstep) or an "
                   "lcm-logger child, as next to a real robot")
    p.add_argument("--sim-bin", help="hoap2_sim executable")
    p.add_argument("--json", dest="json_path", help="write the summary as JSON here")
    p.set_defaults(func=_run_record)
    return p


def _run_record(args: argparse.Namespace) -> int:
    handle = parse_vector(args.handle, 3, "--handle") if args.handle else None

    def say(msg: str) -> None:
        print(f"dsmod demos record: {msg}", file=sys.stderr, flush=True)

    summary = record_demos(args.output, args.n, args.seed, task=args.task, handle=handle, bucket_yaw=args.bucket_yaw,
                           lockstep=args.lockstep, logger=args.logger, sim_bin=args.sim_bin, progress=say)
    for d in summary["demos"]:
        print(f"demo {d['index']}: {d['samples']} samples, {d['duration_s']:.2f} s, handle "
              f"({', '.join(f'{v:.3f}' for v in d['handle'])}), contact ticks {d['contact_ticks']}, "
              f"grasp {'yes' if d['grasp'] else 'no'}")
    print(f"wrote {args.output}: {summary['read_back']} demonstrations, {summary['bytes']} bytes")
    if summary["dropped_datagrams"]:
        print(f"  note: {summary['dropped_datagrams']} malformed LCM datagrams dropped (dsmod.loop.lcmbus)")
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("demos", help="demonstration sets", description="Demonstration sets.")
    dsub = p.add_subparsers(dest="demos_command", metavar="ACTION")
    dsub.required = True
    mk = dsub.add_parser("make", help="regenerate the shipped sets (fixed seeds)",
                         description="Regenerate data/demos/{paper1d, shapes2d/s, shapes2d/loop, "
                                     "hoap2_reach}.")
    mk.add_argument("-o", "--output", default=str(DEFAULT_DEMOS_DIR),
                    help="output folder (default data/demos)")
    mk.set_defaults(func=_run_make)
    _add_record(dsub)
    return p
