"""``dsmod export``: the parameter blob (and C header) of a model."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..core import modulation as modes
from ..core.controller import (
    CLOCKS,
    DEFAULT_ALPHA,
    DEFAULT_BETA,
    DEFAULT_GAMMA0,
    DEFAULT_IK_ITERS,
    DEFAULT_RHO_FULL,
    DEFAULT_T_REF,
)
from ..core.export import describe_blob, parse_blob, to_blob, write_header
from ..core.limits import MAX_IK_ITERS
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
    t_ref = f"{DEFAULT_T_REF:g}"
    p.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"DS stiffness gain of Eq. 8 at T = {t_ref} ticks; the controller runs alpha * {t_ref} / T "
                   f"per tick (default {DEFAULT_ALPHA:g}; with --beta the default is critically damped)")
    p.add_argument("--beta", type=float, default=DEFAULT_BETA,
                   help=f"DS damping gain of Eq. 8 at T = {t_ref} ticks, scaled by {t_ref} / T like --alpha "
                   f"(default {DEFAULT_BETA:g})")
    p.add_argument("--gamma0", type=float, default=DEFAULT_GAMMA0,
                   help="modulation gain: gamma = gamma0 * (max(T - k, 0) / T)^2, 0 = no modulation "
                   f"(default {DEFAULT_GAMMA0:g}; dsmod sim --gamma0 overrides it per goal)")
    p.add_argument("--ik-iters", type=int, default=DEFAULT_IK_ITERS,
                   help=f"damped Gauss-Newton steps of the goal IK (task goal to joint goal; 0..{MAX_IK_ITERS}, "
                   f"default {DEFAULT_IK_ITERS})")
    p.add_argument("--modulation", choices=modes.names(), default=None,
                   help="override the model's modulation")
    p.add_argument("--variance", choices=("paper", "moment"), default=None,
                   help="override the model's variance")
    p.add_argument("--clock", choices=CLOCKS, default="time",
                   help="clock of the modulation: time (tick k) or phase (waits while the robot is held)")
    p.add_argument("--rho-full", type=float, default=DEFAULT_RHO_FULL,
                   help=f"phase clock: following ratio that counts as full rate (0..1, default {DEFAULT_RHO_FULL})")
    p.set_defaults(func=run)
    return p
