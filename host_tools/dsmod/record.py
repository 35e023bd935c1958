"""``dsmod demos record``: kinesthetic demonstrations recorded from the joint server, as an LCM log.

The joint server (``hoap2_sim``) is put in passive mode (``dsm.sim_control_t`` CMD_MODE passive): its
joints follow a teacher. The scripted teacher of :mod:`dsmod.teacher` (:func:`~dsmod.teacher.plan_bucket`
and :func:`~dsmod.teacher.bucket_trajectory`: via-points above the handle, natural variability of timing,
path and start posture) publishes its joint trajectory on ``DSM_TEACH`` at the tick rate, one
``dsm.joint_command_t`` per tick; each demonstration is framed by ``dsm.demo_marker_t`` BEGIN / END on
``DSM_DEMO_MARKER``; ``lcm-logger`` records the joint states and the markers. Before each demonstration
the scene is reset (CMD_RESET) to the bucket pose and the start posture of that demonstration.

Lockstep (default): the server advances one tick per teacher command; the recorder sends the next one when
the joint state of the previous has arrived, so the log is the same on every machine for a seed (up to the
utime base, the wall clock at the server's start). ``--realtime`` plays the teacher on the wall clock.

Everything runs in a private network namespace (:mod:`dsmod.netns`), like ``dsmod sim``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import netns
from .sim import (
    BOOT_TIMEOUT_S,
    CHANNELS,
    DEFAULT_BUCKET_YAW,
    Children,
    SimError,
    _lcm_logger,
    _pythonpath,
    _signals_raise,
    _sim_options,
    find_binary,
    parse_vector,
)

__all__ = ["add_record_parser", "complete_demonstrations", "record_demos", "run_record_cli"]

DEFAULT_SEED = 7
DEFAULT_N = 6
LOG_CHANNELS = f"^({CHANNELS['state']}|{CHANNELS['marker']})$"


def _inside(spec: dict[str, Any]) -> dict[str, Any]:
    import dsm
    import lcm

    from .robot import load_robot
    from .teacher import HANDLE, bucket_trajectory, plan_bucket

    robot = load_robot("hoap2")
    work = Path(spec["workdir"])
    tick = float(spec["tick"])
    lockstep = bool(spec["lockstep"])
    rng = np.random.default_rng(int(spec["seed"]))
    handle = tuple(spec["handle"]) if spec.get("handle") else HANDLE
    plans = [plan_bucket(rng, handle, robot) for _ in range(int(spec["n"]))]
    trajs = [bucket_trajectory(p, tick, robot) for p in plans]
    ch = CHANNELS
    lc = lcm.LCM(spec.get("lcm_url") or "")
    latest: dict[str, Any] = {"state": None, "n_states": 0, "task": None}

    def on_state(channel: str, data: bytes) -> None:
        latest["state"] = dsm.joint_state_t.decode(data)
        latest["n_states"] += 1

    def on_task(channel: str, data: bytes) -> None:
        latest["task"] = dsm.task_status_t.decode(data)

    lc.subscribe(ch["state"], on_state)
    lc.subscribe(ch["task"], on_task)

    def wait(cond: Any, what: str, children: Children, watch: Sequence[str]) -> None:
        t_end = time.monotonic() + BOOT_TIMEOUT_S
        while not cond():
            if time.monotonic() > t_end:
                raise SimError(f"timed out waiting for {what} ("
                               + "; ".join(f"{w}: {children.tail(w)}" for w in watch) + ")")
            children.check(watch)
            lc.handle_timeout(20)

    def control(command: int, **kw: Any) -> None:
        m = dsm.sim_control_t()
        m.utime = int(time.time() * 1e6)
        m.command = command
        m.mode = kw.get("mode", 0)
        if "handle" in kw:
            m.bucket_position = [float(v) for v in kw["handle"]]
        m.bucket_yaw = float(spec.get("bucket_yaw", DEFAULT_BUCKET_YAW))
        if "posture" in kw:
            post = [float(v) for v in kw["posture"]]
            m.num_joints = len(post)
            m.posture = post + [0.0] * (16 - len(post))
        lc.publish(ch["control"], m.encode())

    def marker(event: int, index: int) -> None:
        mk = dsm.demo_marker_t()
        mk.utime = int(latest["state"].utime)  # the joint server's clock: the log content is reproducible
        mk.event = event
        mk.index = index
        lc.publish(ch["marker"], mk.encode())

    summary: dict[str, Any] = {"demos": [], "log": spec["out_log"]}
    with _signals_raise(), Children(work) as children:
        children.start("lcm-logger", spec["logger_argv"])
        time.sleep(0.3)  # the logger subscribes before anything is sent
        children.start("hoap2_sim", spec["sim_argv"])
        watch = ["lcm-logger", "hoap2_sim"]
        wait(lambda: latest["n_states"] > 0, "the first joint state", children, watch)
        for i, (plan, (_t, theta)) in enumerate(zip(plans, trajs, strict=True)):
            start = theta[0]
            n0 = latest["n_states"]

            def reset_done(n0: int = n0, start: Any = start, plan: Any = plan) -> bool:
                s, tk = latest["state"], latest["task"]
                return (latest["n_states"] > n0 and s is not None and tk is not None
                        and s.mode == dsm.joint_state_t.MODE_PASSIVE
                        and float(np.max(np.abs(np.array(s.position[: robot.n_joints]) - start))) < 1e-9
                        and float(np.max(np.abs(np.array(tk.handle_position) - plan.handle))) < 1e-12)

            control(dsm.sim_control_t.CMD_RESET, handle=plan.handle, posture=start)
            control(dsm.sim_control_t.CMD_MODE, mode=dsm.joint_state_t.MODE_PASSIVE)
            wait(reset_done, f"the reset before demonstration {i}", children, watch)
            marker(dsm.demo_marker_t.EVENT_BEGIN, i)
            vel = np.vstack([np.diff(theta, axis=0), np.zeros((1, theta.shape[1]))]) / tick
            t_next = time.monotonic()
            for j in range(theta.shape[0]):
                cmd = dsm.joint_command_t()
                cmd.utime = int(time.time() * 1e6)
                # lockstep: answer the newest state (the server ignores a command for an older one)
                cmd.state_utime = int(latest["state"].utime) if lockstep else 0
                cmd.num_joints = robot.n_joints
                # the segment of tick j ends at θ_j and has the velocity of the way there
                v = vel[j - 1] if j > 0 else np.zeros(robot.n_joints)
                cmd.position = list(theta[j]) + [0.0] * (16 - robot.n_joints)
                cmd.velocity = list(v) + [0.0] * (16 - robot.n_joints)
                n_before = latest["n_states"]
                lc.publish(ch["teach"], cmd.encode())
                if lockstep:
                    wait(lambda n_before=n_before: latest["n_states"] > n_before,
                         f"the joint state of sample {j} of demonstration {i}", children, watch)
                else:
                    t_next += tick
                    while time.monotonic() < t_next:
                        lc.handle_timeout(max(1, int(1000 * (t_next - time.monotonic()))))
            if not lockstep:
                t_end = time.monotonic() + 3 * tick
                while time.monotonic() < t_end:
                    lc.handle_timeout(5)
            marker(dsm.demo_marker_t.EVENT_END, i)
            tk = latest["task"]
            summary["demos"].append({
                "index": i, "samples": int(theta.shape[0]), "duration_s": float(plan.duration),
                "handle": [float(v) for v in plan.handle],
                "contact_ticks": int(tk.contact_ticks) if tk else -1,
                "max_penetration": float(tk.max_penetration) if tk else float("nan"),
                "grasp": bool(tk.grasp) if tk else False,
            })
        control(dsm.sim_control_t.CMD_QUIT)
        time.sleep(0.4)  # lcm-logger flushes every 100 ms
        children.stop("lcm-logger", sig=2)  # SIGINT: the logger closes its file
    return summary


def record_demos(
    out: str | os.PathLike[str],
    n: int = DEFAULT_N,
    seed: int = DEFAULT_SEED,
    *,
    handle: Sequence[float] | None = None,
    bucket_yaw: float = DEFAULT_BUCKET_YAW,
    lockstep: bool = True,
    tick: float = 0.01,
    sim_bin: str | os.PathLike[str] | None = None,
    lcm_url: str | None = None,
    timeout_s: float = 300.0,
) -> dict[str, Any]:
    """Record ``n`` scripted bucket demonstrations (seed ``seed``) into the LCM log ``out``; returns a
    summary (per demonstration: samples, duration, handle, contact ticks seen by the joint server)."""
    if n < 1:
        raise ValueError(f"-n must be at least 1, got {n}")
    out_path = Path(out).resolve()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    from .robot import load_robot

    robot = load_robot("hoap2")
    # lcm-logger writes next to the output (OUT.partial), so that an interruption (Ctrl-C, a killed logger
    # or recorder) leaves the demonstrations completed so far on disk; a complete recording replaces OUT
    partial = out_path.with_name(out_path.name + ".partial")
    with tempfile.TemporaryDirectory(prefix="dsmod-record-") as tmp:
        work = Path(tmp)
        spec = {
            "workdir": str(work), "n": int(n), "seed": int(seed), "tick": float(tick),
            "lockstep": lockstep, "handle": list(handle) if handle is not None else None,
            "bucket_yaw": float(bucket_yaw), "lcm_url": lcm_url, "out_log": str(out_path),
            "sim_argv": [str(find_binary("hoap2_sim", sim_bin)),
                         *_sim_options(robot, 1000.0 * tick, lockstep, lcm_url)]
            + (["--utime-base", "0"] if lockstep else []),
            # flushed every 10 ms: a killed logger loses at most that much of the log
            "logger_argv": [_lcm_logger(), "-f", "-q", "--flush-interval", "10", "-c", LOG_CHANNELS, str(partial)]
            + (["-l", lcm_url] if lcm_url else []),
        }
        spec_path = work / "spec.json"
        res_path = work / "result.json"
        spec["result"] = str(res_path)
        spec_path.write_text(json.dumps(spec))
        try:
            if not netns.inside():
                env = dict(os.environ)
                env["PYTHONPATH"] = _pythonpath(env)
                try:
                    r = netns.run([sys.executable, "-m", "dsmod.record", "--inside", str(spec_path)], env=env,
                                  timeout=timeout_s, capture_output=True)
                except subprocess.TimeoutExpired:
                    raise SimError(f"recording did not finish within {timeout_s:g} s") from None
                if r.returncode != 0 or not res_path.exists():
                    msg = (r.stderr or "").strip().splitlines()
                    raise SimError(f"recording failed (exit {r.returncode}): {msg[-1] if msg else 'no message'}")
                summary = json.loads(res_path.read_text())
            else:
                summary = _inside(spec)
        except KeyboardInterrupt:
            kept = _salvage(partial, out_path)
            print(f"dsmod demos record: interrupted: {kept}", file=sys.stderr, flush=True)
            raise
        except SimError as exc:
            raise SimError(f"{exc}; {_salvage(partial, out_path)}") from None
        if not partial.exists():
            raise SimError("lcm-logger wrote no log")
        os.replace(partial, out_path)
    # check: dsmod reads it back
    from .demos import load_demos

    demos = load_demos(out_path, robot="hoap2")
    if len(demos) != n:
        raise SimError(f"{out_path}: {len(demos)} demonstrations read back, {n} recorded")
    if lockstep:  # one joint state per teacher sample: a shorter demonstration lost messages on the way
        short = [f"demonstration {i}: {len(d)} of {s['samples']} samples"
                 for i, (d, s) in enumerate(zip(demos, summary["demos"], strict=True)) if len(d) != s["samples"]]
        if short:
            raise SimError(f"{out_path}: lcm-logger lost joint states ({'; '.join(short)}): record again on a "
                           "less loaded machine")
    summary["read_back"] = len(demos)
    summary["bytes"] = out_path.stat().st_size
    return summary


def complete_demonstrations(log: str | os.PathLike[str]) -> int:
    """How many complete demonstrations (BEGIN ... END markers, whole events) an LCM log holds."""
    import warnings

    from .demos import load_demos

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the incomplete last one and a truncated tail are expected here
        try:
            return len(load_demos(log))
        except ValueError:
            return 0


def _salvage(partial: Path, out: Path) -> str:
    """After an interruption: keep the partial log as the output if it holds a complete demonstration."""
    if not partial.exists():
        return "no log was written"
    k = complete_demonstrations(partial)
    if k == 0:
        partial.unlink()
        return "no demonstration was complete, nothing kept"
    os.replace(partial, out)
    return f"the {k} complete demonstration{'s' if k != 1 else ''} recorded so far kept in {out}"


def add_record_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``record`` on the subparsers of ``dsmod demos`` (``dsmod demos record``)."""
    p = subparsers.add_parser(
        "record", help="record scripted kinesthetic bucket demonstrations from the joint server (LCM log)",
        description="Drive hoap2_sim in passive mode with the scripted bucket teacher and record the joint "
        "states with lcm-logger, each demonstration framed by demo markers (inside a private network "
        "namespace).")
    p.add_argument("-n", type=int, default=DEFAULT_N, help=f"number of demonstrations (default {DEFAULT_N})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"teacher seed (default {DEFAULT_SEED})")
    p.add_argument("-o", "--output", required=True, help="LCM log to write (e.g. data/bucket/demos.lcmlog)")
    p.add_argument("--handle", help="demonstrated handle position x,y,z (default the teacher's)")
    p.add_argument("--bucket-yaw", type=float, default=DEFAULT_BUCKET_YAW, help="handle bar direction [rad]")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="one server tick per teacher sample (default; deterministic)")
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="play on the wall clock")
    p.add_argument("--sim-bin", help="hoap2_sim executable")
    p.add_argument("--json", dest="json_path", help="write the summary as JSON here")
    p.set_defaults(func=run_record_cli)
    return p


def run_record_cli(args: argparse.Namespace) -> int:
    handle = parse_vector(args.handle, 3, "--handle") if args.handle else None
    summary = record_demos(args.output, args.n, args.seed, handle=handle, bucket_yaw=args.bucket_yaw,
                           lockstep=args.lockstep, sim_bin=args.sim_bin)
    for d in summary["demos"]:
        print(f"demo {d['index']}: {d['samples']} samples, {d['duration_s']:.2f} s, handle "
              f"({', '.join(f'{v:.3f}' for v in d['handle'])}), contact ticks {d['contact_ticks']}, "
              f"grasp {'yes' if d['grasp'] else 'no'}")
    print(f"wrote {args.output}: {summary['read_back']} demonstrations, {summary['bytes']} bytes")
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--inside"] and len(argv) == 2:
        spec = json.loads(Path(argv[1]).read_text())
        try:
            summary = _inside(spec)
        except KeyboardInterrupt:
            return 130
        except (SimError, ValueError) as exc:
            print(f"dsmod demos record: {exc}", file=sys.stderr)
            return 1
        Path(spec["result"]).write_text(json.dumps(summary))
        return 0
    parser = argparse.ArgumentParser(prog="dsmod demos")
    sub = parser.add_subparsers(dest="command", required=True)
    add_record_parser(sub)
    args = parser.parse_args(["record", *argv])
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except (SimError, ValueError) as exc:
        print(f"dsmod demos record: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
