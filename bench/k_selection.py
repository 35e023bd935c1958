"""Which criterion for K picks a model that reproduces best: BIC, the BIC elbow or the held-out likelihood.

For each shipped demonstration set and each K of the range, the oracle is the leave-one-demonstration-out
reproduction error: a model trained on the other demonstrations (same T, same options as ``dsmod train``)
reproduces the left-out one from its start to its end against the ideal plant (the Python reference, ticks
0..T), and the error is the RMS over ticks of the distance between the reproduction and the left-out
demonstration resampled onto the same ticks (task space in metres when the model has a robot, joint space in
rad otherwise), divided by that demonstration's extent (its largest distance from its start), averaged over
the left-out demonstrations. Each criterion then picks its K on all demonstrations (``dsmod.core.gmm.choose_k``)
and is scored by the oracle's error at that K, beside the oracle's own best K.

    .venv/bin/python bench/k_selection.py [--range 2:16] [--sets bucket,paper1d,...] [--json OUT]

Deterministic (equal-time-slice initialisation, no random numbers): the same numbers on every run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from dsmod.core.gmm import CRITERIA, bic_elbow, choose_k
from dsmod.core.limits import MAX_COMPONENTS
from dsmod.core.paths import REPO
from dsmod.core.reproduce import reproduce
from dsmod.core.train import train, training_data
from dsmod.loop.lcmlog import load_demos

SETS: dict[str, tuple[Path, str | None]] = {
    "bucket": (REPO / "data/bucket/demos.lcmlog", "hoap2"),
    "hoap2_reach": (REPO / "data/demos/hoap2_reach", "hoap2"),
    "paper1d": (REPO / "data/demos/paper1d", None),
    "shapes2d/s": (REPO / "data/demos/shapes2d/s", None),
    "shapes2d/loop": (REPO / "data/demos/shapes2d/loop", None),
}


def loo_errors(demos: list, robot: str | None, ks: list[int], n_steps: int) -> dict[int, float | None]:
    """Mean normalised leave-one-out reproduction error per K (None if some fold cannot fit K)."""
    data = training_data(demos, n_steps=n_steps, robot=robot)
    m = data.m
    out: dict[int, float | None] = {}
    for k in ks:
        errs = []
        try:
            for i in range(len(demos)):
                rest = demos[:i] + demos[i + 1:]
                model = train(rest, n_components=k, n_steps=n_steps, robot=robot)
                path = data.positions[i]
                traj = reproduce(model, start_theta=path[0, m:], goal_theta=path[-1, m:], n_ticks=n_steps)
                rep = traj.x if m else traj.theta
                ref = path[:, :m] if m else path[:, m:]
                extent = float(np.max(np.linalg.norm(ref - ref[0], axis=1)))
                errs.append(float(np.sqrt(np.mean(np.sum((rep - ref) ** 2, axis=1)))) / extent)
        except ValueError:
            out[k] = None
            continue
        out[k] = float(np.mean(errs))
    return out


def _cell(k: int, loo: dict[int, float | None]) -> str:
    e = loo.get(k)
    return f"{k} (–)" if e is None else f"{k} ({100 * e:.2f} %)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--range", default=f"2:{MAX_COMPONENTS}", help="K range LO:HI")
    ap.add_argument("--sets", default=",".join(SETS), help="comma-separated names of " + ", ".join(SETS))
    ap.add_argument("--json", help="write the tables to this file too")
    args = ap.parse_args(argv)
    lo, hi = (int(v) for v in args.range.split(":"))
    ks = list(range(lo, hi + 1))
    report: dict[str, dict] = {}
    rows = []
    for name in args.sets.split(","):
        path, robot = SETS[name]
        demos = load_demos(path, robot=robot)
        t0 = time.process_time()
        data = training_data(demos, robot=robot)
        groups = np.repeat(np.arange(len(demos)), data.n_steps + 1)
        _, sel = choose_k(data.rows, (lo, hi), criterion="heldout", groups=groups)
        picks = {"bic": min((k for k, v in sel.bic.items() if v is not None), key=lambda k: (sel.bic[k], k)),
                 "elbow": bic_elbow(sel.bic), "heldout": sel.k}
        loo = loo_errors(demos, robot, ks, data.n_steps)
        fitted = {k: v for k, v in loo.items() if v is not None}
        oracle = min(fitted, key=lambda k: (fitted[k], k))
        report[name] = {"T": data.n_steps, "bic": sel.bic, "heldout": sel.heldout, "loo_error": loo,
                        "picks": picks, "oracle": oracle, "cpu_s": time.process_time() - t0}
        rows.append((name, picks, oracle, loo))
        print(f"{name}: T={data.n_steps}, {len(demos)} demonstrations ({time.process_time() - t0:.0f} s CPU)",
              file=sys.stderr, flush=True)
        for k in ks:
            b, h, e = sel.bic.get(k), sel.heldout.get(k), loo.get(k)
            print(f"  K={k:2d}  BIC {b if b is None else f'{b:10.1f}'}  held-out "
                  f"{h if h is None else f'{h:8.4f}'}  LOO error {e if e is None else f'{100 * e:6.2f} %'}",
                  file=sys.stderr)
    print("| set | " + " | ".join(f"{c}: K (error)" for c in CRITERIA) + " | best K (error) |")
    print("|---|" + "---:|" * (len(CRITERIA) + 1))
    for name, picks, oracle, loo in rows:
        print(f"| {name} | " + " | ".join(_cell(picks[c], loo) for c in CRITERIA) + f" | {_cell(oracle, loo)} |")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
