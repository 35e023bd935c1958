"""``dsmod reproduce``: a trained model against the ideal plant, the trajectory as CSV."""

from __future__ import annotations

import argparse
import warnings
from typing import Any

from ..core import modulation as modes
from ..core.controller import CLOCKS, DEFAULT_GAMMA0
from ..core.events import parse_hold, parse_perturb, parse_switch, parse_vector
from ..core.limits import MAX_RUN_TICKS
from ..core.model import Model
from ..core.obstacles import parse_obstacle
from ..core.plot import require_matplotlib
from ..core.reproduce import reproduce
from ..core.robot import Robot, load_robot
from ..core.shape import generalised_path
from ..loop.preflight import check_posture, check_reach, goal_missed


def _floats(text: str, what: str) -> list[float]:
    return list(parse_vector(text, None, what))


def _perturb(text: str, model: Model, robot: Robot | None) -> tuple[int, list[float]]:
    """--perturb in the events grammar (dsmod.core.events); the ideal plant takes offsets only."""
    rob = robot if robot is not None else model.robot
    ev = parse_perturb(text, joint_names=rob.joint_names if rob is not None else (), n_joints=model.n)
    if ev.hold or ev.duration:
        raise ValueError(f"--perturb: the ideal plant takes joint offsets only (hold / @SECONDS: dsmod sim; "
                         f"--hold TICK:COUNT holds it), got {text!r}")
    return ev.tick, ev.vector(model.n)


def _switch(text: str) -> tuple[int, dict[str, list[float]]]:
    tick, goal = parse_switch(text)
    return tick, {k: list(v) for k, v in goal.items()}


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod reproduce`` on an argparse subparsers object; the handler is ``args.func(args)``
    (returns the exit status; raises ValueError with one line on bad input)."""
    p = subparsers.add_parser(
        "reproduce",
        help="run the reference controller against an ideal plant",
        description="Reproduce a trained model from a start posture to a goal against the ideal plant "
        "(theta*_{k+1} = theta_cmd,k) and write the trajectory as CSV.",
    )
    p.add_argument("model", help="model file (.npz from dsmod train)")
    p.add_argument(
        "--start-theta", metavar="A,B,...", help="start posture [rad]; default the mean demonstrated start"
    )
    p.add_argument("--goal-x", metavar="X,Y,Z,...", help="end-effector goal [m] (joint goal by IK)")
    p.add_argument("--goal-theta", metavar="A,B,...", help="joint goal [rad]")
    p.add_argument("--robot", help="robot description (name or FILE.json:NAME); default the model's")
    p.add_argument("--gamma0", type=float, default=DEFAULT_GAMMA0,
                   help=f"modulation gain gamma0 (default {DEFAULT_GAMMA0:g})")
    p.add_argument("--modulation", choices=modes.names(), help="default: the model's")
    p.add_argument("--ticks", type=int,
                   help=f"number of ticks, 1..{MAX_RUN_TICKS} (default: until settled, at most 20 T)")
    p.add_argument(
        "--perturb", action="append", metavar="TICK:D0,D1,...|TICK:J=D,...",
        help="add D rad to the joints before tick TICK: in joint order, or by joint index or name (J=D); "
        "repeatable"
    )
    p.add_argument(
        "--switch", action="append", metavar="TICK:x=X,Y,Z[:theta=T0,...]",
        help="new goal before tick TICK: end-effector target (x= may be left out) and/or joint target; "
        "repeatable"
    )
    p.add_argument("--hold", action="append", metavar="TICK:COUNT",
                   help="the plant stays where it is for COUNT ticks from TICK (an obstruction; repeatable)")
    p.add_argument("--clock", choices=CLOCKS,
                   help="clock of the modulation: time (default) or phase (waits while the plant is held)")
    p.add_argument("--obstacle", action="append", metavar="SHAPE:...",
                   help="an obstacle in the robot's base frame, metres (repeatable): sphere:X,Y,Z,R, "
                   "box:X,Y,Z,HX,HY,HZ[,YAW], cylinder:X,Y,Z,R,H (base centre, axis +z), "
                   "capsule:X1,Y1,Z1,X2,Y2,Z2,R; a trailing :grasp marks the object the hand grasps "
                   "(the hand may touch it, the links avoid it)")
    p.add_argument("--avoid", choices=("on", "off"),
                   help="the obstacle-avoidance stage (default on when obstacles are given; off: the "
                   "clearance is only measured)")
    p.add_argument("--engine", default="python", help="python (reference, default), c (the C runtime via cffi, "
                   "double build) or c-f32 (the float build)")
    p.add_argument("-o", "--output", required=True, help="trajectory CSV to write")
    p.add_argument("--plot", metavar="PNG",
                   help="also write a plot (PNG, SVG, PDF by the suffix; needs matplotlib): joints and the "
                   "end-effector (or the planar path) with the goal dotted and the generalised demonstration "
                   "dashed, gamma (velocity modulation, before T) and max |dtheta|; perturbation and switch "
                   "ticks as vertical lines, held ticks shaded")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``dsmod reproduce``: prints a one-line summary."""
    if args.plot:
        require_matplotlib("--plot")  # before the run
    obstacles = [parse_obstacle(s) for s in args.obstacle or []]  # before loading anything: one-line errors
    model = Model.load(args.model)
    robot = load_robot(args.robot) if args.robot else None
    if obstacles and model.m == 0:
        raise ValueError("--obstacle: the model is joint-only (no end-effector, no control points)")
    goal_x = None if args.goal_x is None else _floats(args.goal_x, "--goal-x")
    if goal_x is not None:  # up front: no posture reaches a goal beyond the arm's reach
        check_reach(goal_x, robot if robot is not None else model.robot, "--goal-x")
    limits_of = robot if robot is not None else model.robot
    if args.start_theta is not None and limits_of is not None:  # up front: within the joint limits
        check_posture(_floats(args.start_theta, "--start-theta"), limits_of, "--start-theta")
    traj = reproduce(
        model,
        start_theta=None if args.start_theta is None else _floats(args.start_theta, "--start-theta"),
        goal_x=goal_x,
        goal_theta=None if args.goal_theta is None else _floats(args.goal_theta, "--goal-theta"),
        robot=robot,
        gamma0=args.gamma0,
        modulation=args.modulation,
        n_ticks=args.ticks,
        perturb=[_perturb(s, model, robot) for s in args.perturb or []] or None,
        goal_switch=[_switch(s) for s in args.switch or []] or None,
        engine=args.engine,
        clock=args.clock,
        hold=[parse_hold(s) for s in args.hold or []] or None,
        obstacles=obstacles or None,
        avoid=args.avoid != "off",
    )
    traj.save(args.output)
    if args.plot:
        traj.save_plot(args.plot, reference=generalised_path(model))
    print(f"reproduced {traj.summary()} -> {args.output}")
    missed = goal_missed(traj.final_error, traj.m)
    if missed is not None:
        warnings.warn(missed, stacklevel=1)
    return 0
