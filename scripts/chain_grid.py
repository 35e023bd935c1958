"""The chain grasp → lift-and-place → retreat over the bucket experiment's grid (docs/repertoire.md, "The chain
over the grid"): every handle of the 3 × 3 grid (3 cm apart around (0.10, 0.12, -0.03) m) × the rest posture and
the experiment's new starts (seed 11), each through the whole LCM loop (dsm_node with the three skills,
hoap2_sim, lockstep, private network namespace), on the physics plant by default. The skills are the shipped
demonstrations' models (K by dsmod train's default criterion, from the model cache), the place the demonstrated
one, (0.10, 0.06, -0.03) m, for every handle (the physics scene's table holds it: dsmod.loop.repertoire.table_scene).
A pair the experiment calls infeasible (its feasible_pair: the handle out of reach, or the start hand under the
bucket) is run and reported but not counted. Success: the node's sequence done and the bucket's handle where the
physics left it within 2 cm of the place, upright within 5 degrees.

    .venv/bin/python scripts/chain_grid.py [--physics mujoco|kinematic] [--starts 8] [-j 2] [--json OUT.json]

"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from dsmod import load_demos
    from dsmod.apps.experiment import bucket_grid, feasible_pair, start_postures
    from dsmod.core.export import load_blob, to_blob
    from dsmod.core.model import Model
    from dsmod.core.robot import load_robot
    from dsmod.loop.model_cache import cached_model
    from dsmod.loop.repertoire import PLACE_TOL_M, UPRIGHT_TOL_RAD, chain, chain_skills
    from dsmod.loop.sim import goal_ik_residual, simulate
    from dsmod.loop.spec import SimSpec
    from dsmod.loop.teacher_chain import PLACE

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--physics", choices=("mujoco", "kinematic"), default="mujoco")
    ap.add_argument("--starts", type=int, default=8, help="new starts beside the rest posture (default 8)")
    ap.add_argument("--grid", default="3x3")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--json", help="write every run here")
    args = ap.parse_args(argv)
    robot = load_robot("hoap2")
    work = Path(tempfile.mkdtemp(prefix="chain_grid_"))
    blobs: dict[str, Path] = {}
    for name, demos in chain_skills().items():
        got = cached_model(demos, None, "hoap2", lambda m, name=name: print(f"[{name}] {m}", file=sys.stderr))
        model = Model.load(got.model) if isinstance(got.model, str) else got.model
        blobs[name] = work / f"{name}.bin"
        blobs[name].write_bytes(to_blob(model, real="f64"))
    params = load_blob(blobs["grasp"])
    demos = load_demos(chain_skills()["grasp"], robot="hoap2")
    mean_start = np.mean([np.asarray(d.theta[0], dtype=float) for d in demos], axis=0)
    starts = start_postures(args.starts, robot, mean_start)
    nx, ny = (int(v) for v in args.grid.split("x"))
    handles = bucket_grid(nx, ny)

    def one(job: tuple[int, int]) -> dict[str, Any]:
        hi, si = job
        h = tuple(float(v) for v in handles[hi])
        why = feasible_pair(robot, h, starts[si], goal_ik_residual(params, robot, h))
        spec = SimSpec(blob=str(blobs["grasp"]), skill_name="grasp", handle=h,
                       start_posture=tuple(float(v) for v in starts[si]),
                       skills=(("lift", str(blobs["lift"])), ("retreat", str(blobs["retreat"]))),
                       sequence=chain(h, PLACE), physics=args.physics)
        t0 = time.monotonic()
        try:
            res = simulate(spec)
            seq, ok, note = res.sequence, bool(res.success), res.summary()
            contacts = res.contact_ticks
        except Exception as exc:  # a run that fails to run is a failure of the run, reported
            seq, ok, note, contacts = {}, False, f"error: {exc}", -1
        out = {"handle": h, "start": si, "feasible": why == "", "why": why, "success": ok,
               "state": seq.get("state"), "place_error": seq.get("place_error"), "tilt": seq.get("bucket_tilt"),
               "began_at": seq.get("began_at"), "contact_ticks": contacts, "wall_s": time.monotonic() - t0,
               "summary": note}
        inf = "" if why == "" else f" (infeasible: {why})"
        print(f"handle ({h[0]:.2f}, {h[1]:.2f}) start {si}: {'ok' if ok else 'FAIL'} {seq.get('state')} "
              f"place error {1000 * (seq.get('place_error') or math.nan):.1f} mm, tilt "
              f"{math.degrees(seq.get('bucket_tilt') or math.nan):.1f} deg{inf}", file=sys.stderr, flush=True)
        return out

    jobs = [(hi, si) for hi in range(len(handles)) for si in range(len(starts))]
    t0 = time.monotonic()
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        runs = list(ex.map(one, jobs))
    wall = time.monotonic() - t0
    feas = [r for r in runs if r["feasible"]]
    ok = [r for r in feas if r["success"]]
    errs = [r["place_error"] for r in ok]
    tilts = [r["tilt"] for r in ok]
    print(f"chain on the {args.physics} plant, {args.grid} handles x {len(starts)} starts: {len(ok)}/{len(feas)} "
          f"feasible pairs placed ({100.0 * len(ok) / max(1, len(feas)):.0f} %), {len(runs) - len(feas)} infeasible "
          f"pairs run as well ({sum(r['success'] for r in runs if not r['feasible'])} placed); place error of the "
          f"placed: median {1000 * float(np.median(errs)) if errs else math.nan:.1f} mm, max "
          f"{1000 * max(errs) if errs else math.nan:.1f} mm (target {1000 * PLACE_TOL_M:.0f}); tilt max "
          f"{math.degrees(max(tilts)) if tilts else math.nan:.1f} deg (target {math.degrees(UPRIGHT_TOL_RAD):.0f}); "
          f"{wall:.0f} s wall")
    # the table: handles as rows, starts as columns
    print("\n| handle (x, y) | " + " | ".join(f"start {s}" for s in range(len(starts))) + " |")
    print("|---|" + "---|" * len(starts))
    for hi, h in enumerate(handles):
        cells = []
        for si in range(len(starts)):
            r = runs[hi * len(starts) + si]
            mark = "placed" if r["success"] else (r["state"] or "error")
            err = "" if r["place_error"] is None else f" {1000 * r['place_error']:.0f} mm"
            cells.append(f"{mark}{err}" + ("" if r["feasible"] else " (inf.)"))
        print(f"| ({h[0]:.2f}, {h[1]:.2f}) | " + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps({"physics": args.physics, "grid": args.grid, "starts": len(starts),
                                               "wall_s": wall, "runs": runs}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
