"""``dsmod soak``: a load run of the real-time loop (:mod:`dsmod.loop.soak`), its figures as JSON and markdown."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..loop import soak


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod soak``."""
    p = subparsers.add_parser(
        "soak", help="load run of the real-time LCM loop: deadline misses, jitter, unsafe commands",
        description="Run the real-time loop (joint server on its own clock, controller node on its own timer, "
        "in a private network namespace) at --rate Hz for --seconds with a CPU-bound process beside it, the goal "
        "alternating between two handle positions; check every command (finite, within the limits, within "
        "vmax*tick of the state it answers) and measure deadline misses, command intervals and jitter, joint "
        "server overruns. Exit status 1 if any command was unsafe.")
    p.add_argument("--seconds", type=float, default=300.0, help="duration (default 300)")
    p.add_argument("--rate", type=float, default=500.0, help="loop rate in Hz (default 500)")
    p.add_argument("--no-hog", dest="hog", action="store_false", help="without the CPU-bound process")
    p.add_argument("--out", default="out/soak", help="write OUT.json and OUT.md (default out/soak)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Exit status 0 when no command was unsafe, 1 otherwise."""
    def say(msg: str) -> None:
        print(f"soak: {msg}", file=sys.stderr, flush=True)

    r = soak.run_soak(args.seconds, args.rate, hog=args.hog, progress=say)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(r, indent=1) + "\n")
    md = soak.soak_markdown(r)
    out.with_suffix(".md").write_text(md)
    print(md)
    say(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}")
    return 0 if r["unsafe_commands"] == 0 else 1
