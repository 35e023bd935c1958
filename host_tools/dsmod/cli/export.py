"""``dsmod export``: the parameter blob (and C header) of a model."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..core.controller import CLOCKS, DEFAULT_RHO_FULL
from ..core.export import describe_blob, parse_blob, to_blob, write_header
from ..core.model import Model


def run(args: argparse.Namespace) -> int:
    model = Model.load(args.model)
    blob = to_blob(model, real=args.real, alpha=args.alpha, beta=args.beta, gamma0=args.gamma0,
                   ik_iters=args.ik_iters, modulation=args.modulation, variance=args.variance,
                   clock=args.clock, rho_full=args.rho_full)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_bytes(blob)
    if args.header:
        write_header(blob, args.header, args.real)
    print(describe_blob(parse_blob(blob)))
    print(f"wrote {args.output}" + (f" and {args.header}" if args.header else ""))
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="write the parameter blob (and C header) of a model",
                       description="Write the parameter blob of docs/blob-format.md.")
    p.add_argument("model", help="model file (.npz) from dsmod train")
    p.add_argument("-o", "--output", required=True, help="blob file to write (e.g. params.bin)")
    p.add_argument("--header", default=None, help="also write a C header with the blob and its tables")
    p.add_argument("--real", choices=("f32", "f64"), default="f64", help="scalar type of the runtime")
    p.add_argument("--alpha", type=float, default=0.08)
    p.add_argument("--beta", type=float, default=0.02)
    p.add_argument("--gamma0", type=float, default=2.0)
    p.add_argument("--ik-iters", type=int, default=40)
    p.add_argument("--modulation", choices=("velocity", "acceleration"), default=None,
                   help="override the model's modulation")
    p.add_argument("--variance", choices=("paper", "moment"), default=None,
                   help="override the model's variance")
    p.add_argument("--clock", choices=CLOCKS, default="time",
                   help="clock of the modulation: time (tick k) or phase (waits while the robot is held)")
    p.add_argument("--rho-full", type=float, default=DEFAULT_RHO_FULL,
                   help=f"phase clock: following ratio that counts as full rate (0..1, default {DEFAULT_RHO_FULL})")
    p.set_defaults(func=run)
    return p
