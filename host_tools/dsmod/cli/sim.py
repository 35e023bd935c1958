"""``dsmod sim``: the LCM simulation loop (:mod:`dsmod.loop.sim`) from the command line."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

from ..core import modulation as modes
from ..core.controller import CLOCKS, DEFAULT_RHO_FULL
from ..core.events import parse_vector
from ..core.obstacles import parse_obstacle
from ..core.robot import Robot
from ..loop.repertoire import chain, chain_skills, parse_sequence, parse_skill
from ..loop.sim import _checked, compare, compare_table, fitting_robot, simulate, with_model
from ..loop.spec import (
    DEFAULT_BUCKET_YAW,
    DEFAULT_HANDLE,
    PHYSICS,
    SCENE_ROBOT,
    SCENES,
    SHIPPED_ROBOT_FILES,
    SimSpec,
    parse_perturb,
    parse_switch,
    resolve_robot,
    scene_robot,
)
from ..loop.teacher import BucketPlace

#: what ``dsmod sim`` exits with (its --help says so)
EXIT_STATUS = ("exit status: 0 when the run grasps (with --compare: when the modulated run grasps), 1 when "
               "it ends without a grasp (the result says why), 2 on an error (one line; what is checked up "
               "front starts nothing), 130 when interrupted")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dsmod sim`` on an argparse subparsers object."""
    # one function: a declarative list of the command's options, read top to bottom as its --help
    p = subparsers.add_parser(
        "sim", help="run the LCM loop: joint server + controller node, grasp the bucket",
        description="Start the Hoap2 joint server and the controller node (inside a private network "
        "namespace by default), send the bucket handle as the goal, wait for the outcome and print it.",
        epilog=EXIT_STATUS)
    src = p.add_argument_group("controller parameters (default: train on data/bucket/demos.lcmlog)")
    src.add_argument("--blob", help="parameter blob (dsmod export; f64 or f32: the node of its type runs it)")
    src.add_argument("--model", help="model file (.npz, dsmod train): exported here")
    src.add_argument("--demos", help="demonstrations to train on when neither --blob nor --model is given")
    src.add_argument("-K", "--components", type=int, default=None, help="GMM components for that training")
    src.add_argument("--no-cache", dest="cache", action="store_false", default=True,
                     help="train again and leave the cache alone (default: a model trained on the same "
                     "demonstrations with the same -K by this version is taken from the cache, "
                     "$DSMOD_CACHE_DIR or $XDG_CACHE_HOME/dsmod/models, else ~/.cache/dsmod/models)")
    p.add_argument("--handle", help=f"bucket handle x,y,z in the robot's base frame (the Hoap2's chest) [m] "
                   f"(default {','.join(f'{v:g}' for v in DEFAULT_HANDLE)}: moved from the demonstrated one; "
                   "another robot: its demonstrated handle, dsmod.loop.teacher.default_bucket_handle, moved 3 cm "
                   "along y)")
    p.add_argument("--robot", metavar="NAME|FILE.json[:NAME]",
                   help="the robot the joint server drives: hoap2 (the bucket's default), hoap2_bimanual (the "
                   "tray's), "
                   + ", ".join(f"{k} (data/robots/{v.name})" for k, v in SHIPPED_ROBOT_FILES.items())
                   + ", or a description file of dsmod robot import; without --blob/--model/--demos a robot "
                   "other than the Hoap2 trains on the bucket teacher's demonstrations for it (default: the "
                   "scene's robot, or the shipped robot a --blob or --model is for)")
    p.add_argument("--bucket-at", metavar="REACH,AZIMUTH,HEIGHT",
                   help="place the bucket handle relative to the robot's base: REACH the horizontal distance from "
                   "the base's vertical axis as a fraction of the arm's reach, AZIMUTH [deg] about the base's z "
                   "axis from +x, HEIGHT [m] above the base origin (instead of --handle; a handle the hand does "
                   "not reach from above is refused for robots other than the Hoap2)")
    p.add_argument("--scene", choices=SCENES, default="bucket",
                   help="bucket (default; hoap2, one hand) or tray: the two-arm tray task on hoap2_bimanual, "
                   "--handle its centre (default 0.11,0,-0.03), both hands judged; trains on "
                   "data/tray/demos.lcmlog by default")
    p.add_argument("--bucket-yaw", type=float, default=DEFAULT_BUCKET_YAW,
                   help="direction of the handle bar about z [rad] (default pi/2: along y)")
    p.add_argument("--start-posture", help="start joint angles, comma-separated [rad], within the joint limits "
                   "(default: rest)")
    gain = p.add_mutually_exclusive_group()
    gain.add_argument("--gamma0", type=float, default=None, help="modulation gain (0 = no modulation)")
    gain.add_argument("--gamma-table", metavar="FILE",
                      help="pick gamma0 for the handle from a gamma table (dsmod tune-gamma --table): "
                      "inverse-distance weighting over the tuned goals (of the same start posture if any)")
    p.add_argument("--modulation", choices=modes.names(), default=None,
                   help="override the blob's modulation in the node: velocity (the paper's) or acceleration "
                   "(default: the blob's)")
    p.add_argument("--clock", choices=CLOCKS, default=None,
                   help="clock of the modulation: time (tick k) or phase (waits while the arm is held); the "
                   "blob exported here gets it, a --blob with another clock is refused (default: the blob's, "
                   "time when exporting)")
    p.add_argument("--rho-full", type=float, default=None,
                   help=f"phase clock: following ratio that counts as full rate (0..1, default "
                   f"{DEFAULT_RHO_FULL}); like --clock, exported or checked against --blob")
    p.add_argument("--perturb", action="append", default=[], metavar="TICK:J=D,...[@SECONDS]",
                   help="push the arm before controller tick TICK (>= 1): D rad on joint J (index or name), or "
                   "TICK:D0,D1,... in joint order; @SECONDS spreads the push over that time; TICK:hold@SECONDS "
                   "holds every joint where it is; repeatable")
    p.add_argument("--switch", action="append", default=[], metavar="TICK:[x=]X,Y,Z",
                   help="move the target (goal x) before controller tick TICK (>= 1); repeatable")
    rep = p.add_argument_group("the motor repertoire (docs/repertoire.md)")
    rep.add_argument("--skill", action="append", default=[], metavar="NAME=PATH",
                     help="one more skill for the node: a blob, a model file or demonstrations (trained here); "
                     "repeatable, at most 4 skills with the first")
    rep.add_argument("--skill-name", help="the node's name of the first skill (--blob/--model/--demos; "
                     "default 'default')")
    rep.add_argument("--sequence", metavar="STEPS|FILE.json",
                     help="the node runs these steps by itself instead of the one goal: "
                     "SKILL@X,Y,Z:UNTIL[=TOL]:TIMEOUT[:GRIPPER] separated by ';' (UNTIL grasped, at_goal, settled "
                     "or timeout; GRIPPER keep, close or open), or a JSON list of steps; exit 0 when it is done (and a "
                     "chain that sets the bucket down placed it within 2 cm, upright within 5 degrees)")
    rep.add_argument("--chain", action="store_true",
                     help="the shipped chain: grasp (data/bucket) -> lift-and-place (data/lift_place) -> retreat "
                     "(data/retreat) of the bucket at --handle to --place")
    rep.add_argument("--place", help="with --chain: where the bucket's handle is set down x,y,z "
                     "(default 0.1,0.06,-0.03)")
    add_obstacle_options(p)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="joint server advances one tick per command: deterministic, fast (default)")
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="run on the wall clock")
    p.add_argument("--max-ticks", type=int, default=None, help="tick limit (default 5 T)")
    p.add_argument("--timeout-ms", type=float, default=None, help="node's joint-state timeout")
    p.add_argument("--network", choices=["netns", "real"], default="netns",
                   help="netns: private network namespace (default); real: the real network (real robot)")
    p.add_argument("--with-sim", action="store_true",
                   help="with --network real: start the simulated joint server too")
    p.add_argument("--lcm-url", default=None, help="LCM URL for every process")
    p.add_argument("--json", dest="json_path", help="write the result as JSON here")
    p.add_argument("--log", help="record every message with lcm-logger into this file")
    p.add_argument("--stop-on-grasp", dest="stop_on_grasp", action="store_true", default=False,
                   help="stop at the first grasp flag (default: go on to rest and report the end)")
    p.add_argument("--no-stop-on-grasp", dest="stop_on_grasp", action="store_false",
                   help=argparse.SUPPRESS)  # the default; kept for old command lines
    p.add_argument("--compare", action="store_true",
                   help="run the scene twice, with modulation (the model's gamma0, or --gamma0) and without "
                   "(gamma0 = 0), and print both side by side (--json: both)")
    p.add_argument("--record", action="store_true", help="with --json: include the per-tick trace")
    p.add_argument("--node-bin", help="dsm_node executable")
    p.add_argument("--sim-bin", help="hoap2_sim executable")
    p.add_argument("--physics", choices=PHYSICS, default="kinematic",
                   help="the joint server's plant: kinematic (default: the servo model, geometric contact, "
                   "bit-exact) or mujoco (physics: gravity, torque limits, the bucket a free body)")
    p.add_argument("--verbose", action="store_true", help="children print to their logs")
    p.add_argument("--view", nargs="?", type=int, const=8080, default=None, metavar="PORT",
                   help="follow the run in the browser (dsmod view, on http://127.0.0.1:PORT/, default 8080), then "
                   "replay it until interrupted")
    p.add_argument("--no-open", action="store_true", help="with --view: do not open a browser")
    p.set_defaults(func=run)
    return p


def add_obstacle_options(p: argparse.ArgumentParser) -> None:
    """``--obstacle`` and ``--avoid``, as ``dsmod sim`` and ``dsmod tune-gamma`` take them."""
    p.add_argument("--obstacle", action="append", default=[], metavar="SHAPE:...",
                   help="an object in the arm's way, chest frame [m]: sphere:X,Y,Z,R, box:X,Y,Z,HX,HY,HZ[,YAW], "
                   "cylinder:X,Y,Z,R,H (axis +z from its base) or capsule:X1,Y1,Z1,X2,Y2,Z2,R; the joint server "
                   "puts it in the scene and publishes it, the node avoids it; repeatable")
    p.add_argument("--avoid", choices=("on", "off"), default="on",
                   help="the node's obstacle avoidance (default on: it avoids every obstacle it receives; off: "
                   "it runs as without the avoidance stage, the obstacles stay in the scene)")


def obstacles_of(args: argparse.Namespace) -> tuple[Any, ...]:
    """The --obstacle arguments, parsed (one-line ValueError naming the one that is wrong)."""
    return tuple(parse_obstacle(s) for s in args.obstacle)


def gamma0_from_table(path: str, handle: Sequence[float] | None, posture: Sequence[float] | None,
                      say: Callable[[str], None], robot: Robot | None = None) -> float:
    """γ0 for this handle and start posture from a γ table (:func:`dsmod.apps.tune.lookup`)."""
    from ..apps.tune import load_table, lookup

    robot = robot if robot is not None else scene_robot("bucket")
    goal = list(handle) if handle is not None else list(DEFAULT_HANDLE)
    start = list(posture) if posture is not None else list(robot.rest)
    table = load_table(path)
    g = lookup(table, goal, start)
    if g is None:
        raise ValueError(f"--gamma-table {path}: no entry with a tuned gamma0")
    say(f"gamma0 {g:.6g} from the gamma table {path} ({len(table)} entries)")
    return g


def sayer(prog: str) -> Callable[[str], None]:
    """Progress lines on stderr, ``PROG: message``, each written whole (never two on one line)."""
    def say(msg: str) -> None:
        sys.stderr.write(f"{prog}: {msg}\n")
        sys.stderr.flush()

    return say


def spec_of(args: argparse.Namespace) -> SimSpec:
    """The run the command line asks for: every option parsed against the scene's robot (loaded once) and
    validated once, by :class:`~dsmod.loop.spec.SimSpec`."""
    robot_ref = getattr(args, "robot", None)
    asked = robot_ref
    if args.scene == "bucket" and (args.blob or args.model):
        fits = fitting_robot(args.blob, None if args.blob else args.model, args.scene)
        if robot_ref is None:
            robot_ref = fits if fits != SCENE_ROBOT[args.scene] else None  # the blob names its robot
        elif fits is not None and (resolve_robot(fits, args.scene).robot.name
                                   != resolve_robot(robot_ref, args.scene).robot.name):
            what = "--blob" if args.blob else "--model"
            raise ValueError(f"{args.blob or args.model}: a {what} for {fits}, but --robot {asked} was asked for "
                             f"(run it with --robot {fits}, or train one for {asked})")
    robot = resolve_robot(robot_ref, args.scene).robot
    if getattr(args, "bucket_at", None):
        if args.handle:
            raise ValueError("--bucket-at places the handle: give it or --handle, not both")
        f, az, z = parse_vector(args.bucket_at, 3, "--bucket-at")
        if not 0.0 < f <= 1.0:
            raise ValueError(f"--bucket-at: REACH is a fraction of the arm's reach in (0, 1], got {f:g}")
        handle: tuple[float, ...] | None = tuple(float(v) for v in BucketPlace(f, math.radians(az), z).handle(robot))
    else:
        handle = parse_vector(args.handle, 3, "--handle") if args.handle else None
    posture = (parse_vector(args.start_posture, robot.n_joints, "--start-posture")
               if args.start_posture else None)
    gamma0 = args.gamma0
    if args.gamma_table:
        gamma0 = gamma0_from_table(args.gamma_table, handle, posture, sayer("dsmod sim"), robot)
    if args.compare and args.log:
        raise ValueError("--compare: --log is for one run (run without --compare to record it)")
    skills = tuple(parse_skill(s) for s in args.skill)
    skill_name = args.skill_name
    sequence: tuple[Any, ...] = ()
    if args.chain:
        if robot_ref is not None and robot.name != "hoap2":
            raise ValueError(f"--chain: the shipped chain's skills are the Hoap2's, not {robot.name}'s")
        if args.sequence or args.skill:
            raise ValueError("--chain: the shipped chain's skills and steps (no --sequence or --skill with it)")
        place = parse_vector(args.place, 3, "--place") if args.place else None
        sequence = chain(handle if handle is not None else DEFAULT_HANDLE, *([place] if place else []))
        paths = chain_skills()
        skill_name = "grasp"
        skills = (("lift", str(paths["lift"])), ("retreat", str(paths["retreat"])))
    elif args.place:
        raise ValueError("--place goes with --chain")
    elif args.sequence:
        sequence = parse_sequence(args.sequence)
    return SimSpec(
        blob=args.blob, model=args.model, demos=args.demos, n_components=args.components, scene=args.scene,
        robot_ref=robot_ref,
        handle=handle, bucket_yaw=args.bucket_yaw, start_posture=posture, gamma0=gamma0,
        modulation=args.modulation, clock=args.clock, rho_full=args.rho_full,
        perturb=tuple(parse_perturb(s, robot) for s in args.perturb),
        switch=tuple(parse_switch(s) for s in args.switch), obstacles=obstacles_of(args),
        skills=skills, skill_name=skill_name, sequence=sequence,
        avoid=args.avoid == "on", physics=args.physics, lockstep=args.lockstep, max_ticks=args.max_ticks,
        timeout_ms=args.timeout_ms, stop_on_grasp=args.stop_on_grasp, network=args.network,
        with_sim=args.network == "netns" or args.with_sim, lcm_url=args.lcm_url, node_bin=args.node_bin,
        sim_bin=args.sim_bin, log=args.log, json_path=args.json_path, record=args.record, quiet=not args.verbose)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "view", None) is not None and not getattr(args, "_in_view", False):
        from ..apps.view.live import sim_with_view

        return sim_with_view(args, run)
    say = sayer("dsmod sim")
    spec = spec_of(args)
    if getattr(args, "_in_view", False):  # --view: a watched run, no wall-clock limit (dsmod.apps.view.live)
        from ..apps.view.live import watched

        spec = watched(spec)
    if getattr(args, "cache", True):  # neither --blob nor --model: the trained model from the cache
        spec = with_model(spec, say, check=_checked)  # the loop's checks first: nothing trains in vain
    if args.compare:
        cmp = compare(spec, progress=say)
        print(compare_table(cmp))
        for name in ("modulated", "unmodulated"):
            for note in cmp[name].notes:
                print(f"  note ({name}): {note}")
        if args.json_path:
            say(f"wrote {args.json_path}")
        return 0 if cmp["modulated"].success else 1
    res = simulate(spec, say)
    print(res.summary())
    for note in res.notes:
        print(f"  note: {note}")
    return 0 if res.success else 1
