"""Where the arm touched the scene in the failed runs of a bucket-experiment JSON (``dsmod experiment bucket
--json``): each failed feasible new-start run of one condition is made again through the LCM loop with its
trace recorded, the joint server's limb spheres (the hand sphere and 11 forearm samples elbow → tip, 1 cm)
are placed by FK at every joint state the joint server flagged as contact, and the touch is classified: the
bucket body (a sphere within 1 cm of the body), else the clutter object (within 1 cm of it), else the handle
bar (the only other contact geometry; the joint server's bar rule: the forearm, or the hand arriving from the
side). The model must be the run's (same demonstrations, same K): a re-made run whose contact ticks differ
from the JSON's is reported.

    python scripts/bucket_contacts.py RUNS.json PART CONDITION [LIMIT] [MODEL.npz]

PART: rows or clutter; CONDITION: MODE or MODE+obstacles (velocity, acceleration; γ0 = 2, the time clock).
"""

from __future__ import annotations

import collections
import json
import sys

import numpy as np
from dsmod.apps.peer_obstacle import bucket_obstacles
from dsmod.core.controller import DEFAULT_GAMMA0
from dsmod.core.model import Model
from dsmod.core.obstacles import distance, parse_obstacle
from dsmod.core.robot import load_robot
from dsmod.loop.sim import run_sim

LIMB_RADIUS = 0.01
FOREARM_SAMPLES = 11


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__)
        return 2
    data = json.loads(open(argv[0]).read())
    part, want = argv[1], argv[2]
    limit = int(argv[3]) if len(argv) > 3 else 10
    model = Model.load(argv[4]) if len(argv) > 4 else None
    robot = load_robot("hoap2")
    starts = np.asarray(data["meta"]["starts"])
    mode, _, ob = want.partition("+")
    sel = [r for r in data["runs"][part] if r["kind"] == "dsmod" and r["modulation"] == mode
           and r["gamma0"] == DEFAULT_GAMMA0 and r["avoid"] == (ob == "obstacles") and r["clock"] == "time"
           and r["start"] > 0 and not r["feasible"] and not r["success"]]
    print(f"{len(sel)} failed feasible new-start runs of {want} in {part}; looking at {min(limit, len(sel))}")
    tally: collections.Counter[str] = collections.Counter()
    for r in sel[:limit]:
        h = tuple(r["handle"])
        extra = [parse_obstacle(r["clutter"])] if r["clutter"] else []
        res = run_sim(model=model, handle=h, start_posture=starts[r["start"]], gamma0=DEFAULT_GAMMA0, modulation=mode,
                      avoid=r["avoid"], obstacles=extra, record=True)
        pos = np.asarray(res.trace["state_position"])[:, : robot.n_joints]
        con = np.asarray(res.trace["contact"])
        body = bucket_obstacles(h)[0]
        where: collections.Counter[str] = collections.Counter()
        first = None
        for k in np.flatnonzero(con > 0):
            origins, _axes, _rots = robot.frames(pos[k])
            elbow, tip = origins[robot.effector_joints[0]], robot.fk(pos[k])[:3]
            spheres = [elbow + f * (tip - elbow) for f in np.linspace(0.0, 1.0, FOREARM_SAMPLES)]
            if min(distance(body, p) for p in spheres) < LIMB_RADIUS:
                w = "body"
            elif extra and min(distance(extra[0], p) for p in spheres) < LIMB_RADIUS:
                w = "clutter"
            else:
                w = "bar"
            where[w] += 1
            first = first or (w, int(k))
        tally[first[0] if first else "none"] += 1
        same = ("" if res.contact_ticks == r["contact_ticks"]
                else f" (the JSON has {r['contact_ticks']}: another model?)")
        print(f"handle {h[:2]} start {r['start']}{' clutter ' + r['clutter'] if r['clutter'] else ''}: "
              f"{res.contact_ticks} contact ticks{same}, first at state {first[1] if first else '-'} "
              f"({first[0] if first else '-'}), by state {dict(where)}, from above {res.from_above}, "
              f"node's min clearance {res.min_clearance}")
    print("first touch:", dict(tally))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
