"""``dsmod robot``: ``import`` turns a URDF's revolute chains into a robot description file, ``teach``
writes synthetic reach-from-above demonstrations for a robot with one end-effector, ``show`` describes one."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from ..core.demos import save_demos_csv
from ..core.events import parse_vector
from ..core.robot import load_robot
from ..core.urdf import import_urdf
from ..loop.teacher import HANDLE, TRAY_CENTER, teach_reach, teach_tray
from ..loop.teacher_chain import PLACE, teach_lift_place, teach_retreat


def _describe(rob: Any) -> str:
    lines = [f"robot {rob.name}: {rob.n_joints} joints, {rob.n_effectors} end-effector(s)"]
    for i, nm in enumerate(rob.joint_names):
        lines.append(f"  {i:2d} {nm:<24s} parent {int(rob.parents[i]):2d}  axis at zero "
                     f"({', '.join(f'{v:+.4g}' for v in rob.axes[i])})  [{rob.lower[i]:+.4f}, {rob.upper[i]:+.4f}] "
                     f"rad  vmax {rob.vmax[i]:g} rad/s")
    x = rob.fk(rob.rest)
    for e, nm in enumerate(rob.effector_names):
        lines.append(f"  end-effector {nm} on joint {int(rob.effector_joints[e])}: at rest "
                     f"({', '.join(f'{v:.4f}' for v in x[3 * e:3 * e + 3])}) m")
    return "\n".join(lines)


def _run_import(args: argparse.Namespace) -> int:
    tips = [t for t in args.tips.split(",") if t]
    rest = parse_vector(args.rest, None, "--rest") if args.rest else None
    rob = import_urdf(args.urdf, args.root, tips, name=args.name, output=args.output, rest=rest,
                      limit_margin=args.limit_margin)
    print(_describe(rob))
    print(f"wrote {args.output} (robot {rob.name}; use --robot {args.output})")
    return 0


def _run_teach(args: argparse.Namespace) -> int:
    rob = load_robot(args.robot)
    if args.task in ("lift-place", "retreat"):  # the skills after the bucket grasp (docs/repertoire.md)
        place = np.asarray(parse_vector(args.target, 3, "--target") if args.target else PLACE)
        if args.task == "lift-place":
            demos = teach_lift_place(n_demos=args.n, seed=args.seed, handle=HANDLE, place=place, robot=rob)
            what = "lifting the bucket from its handle and setting it down with the handle at"
        else:
            demos = teach_retreat(n_demos=args.n, seed=args.seed, place=place, robot=rob)
            what = "letting go of the handle and retreating from"
        files = save_demos_csv(demos, args.output)
        print(f"wrote {len(files)} demonstrations of robot {rob.name} {what} "
              f"({', '.join(f'{v:g}' for v in place)}) under {args.output}")
        return 0
    if args.task == "tray":
        target = np.asarray(parse_vector(args.target, 3, "--target") if args.target else TRAY_CENTER)
        demos = teach_tray(n_demos=args.n, seed=args.seed, center=target, robot=rob)
        what = "taking the tray centred at"
    else:
        if not args.target:
            raise ValueError("--target x,y,z is needed for the reach")
        target = np.asarray(parse_vector(args.target, 3, "--target"))
        demos = teach_reach(rob, target, n_demos=args.n, seed=args.seed,  # IK per sample: seconds each
                            progress=lambda msg: print(f"dsmod robot teach: {msg}", file=sys.stderr, flush=True))
        what = "reaching"
    files = save_demos_csv(demos, args.output)
    print(f"wrote {len(files)} demonstrations of robot {rob.name} {what} ({', '.join(f'{v:g}' for v in target)}) "
          f"from above under {args.output}")
    return 0


def _run_show(args: argparse.Namespace) -> int:
    print(_describe(load_robot(args.robot)))
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("robot", help="robot descriptions: import a URDF, teach a reach, show one",
                       description="Robot descriptions (docs/numerics.md §4).")
    rsub = p.add_subparsers(dest="robot_command", metavar="ACTION")
    rsub.required = True
    imp = rsub.add_parser(
        "import", help="the revolute chains of a URDF as a robot description file",
        description="Keep the joints from ROOT to each tip link (fixed joints folded in, continuous joints "
        "allowed; prismatic and mimic joints rejected), with their limits and velocity limits, and write the "
        "description file that --robot takes. At most 16 joints and 2 tips (the firmware's limits).")
    imp.add_argument("urdf", help="URDF file (plain XML; run xacro first)")
    imp.add_argument("--root", required=True, help="base link (the chest or the arm's base)")
    imp.add_argument("--tips", required=True, help="end-effector link(s), comma-separated (one or two)")
    imp.add_argument("-o", "--output", required=True, help="description file to write (e.g. panda.json)")
    imp.add_argument("--name", help="robot name (default the URDF's)")
    imp.add_argument("--rest", help="rest posture a,b,... in rad (default 0 clipped into the limits)")
    imp.add_argument("--limit-margin", type=float, default=0.01, help="joint limit margin in rad (default 0.01)")
    imp.set_defaults(func=_run_import)
    te = rsub.add_parser("teach", help="synthetic demonstrations: reach a target from above, or the two-arm tray",
                         description="Scripted kinesthetic teacher (minimum-jerk hand paths above the target, "
                         "then down onto it; damped least-squares IK per sample): --task reach for a robot with "
                         "one end-effector, --task tray for hoap2_bimanual (both hands onto a tray's two "
                         "handles); writes one CSV per demonstration (t, q0.., x0..).")
    te.add_argument("robot", help="robot name or description file (FILE.json or FILE.json:NAME)")
    te.add_argument("--task", choices=("reach", "tray", "lift-place", "retreat"), default="reach",
                    help="what to teach (default reach; lift-place, retreat: hoap2's skills after the bucket grasp, "
                    "--target the place)")
    te.add_argument("--target", help="reach: target x,y,z in the base frame [m]; tray: the tray's centre "
                    f"(default {','.join(f'{v:g}' for v in TRAY_CENTER)})")
    te.add_argument("-n", type=int, default=6, help="number of demonstrations (default 6)")
    te.add_argument("--seed", type=int, default=1, help="teacher seed (default 1)")
    te.add_argument("-o", "--output", required=True, help="output folder")
    te.set_defaults(func=_run_teach)
    sh = rsub.add_parser("show", help="describe a robot", description="Joints, limits and the rest posture's "
                         "end-effector positions of a robot.")
    sh.add_argument("robot", help="robot name or description file (FILE.json or FILE.json:NAME)")
    sh.set_defaults(func=_run_show)
    return p
