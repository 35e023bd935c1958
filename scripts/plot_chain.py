"""docs/figures/chain.png: the chain grasp → lift-and-place → retreat of one recorded run (``dsmod sim --chain
--physics mujoco --handle 0.1,0.12,-0.03 --json RUN.json --record``): the hand's path and the bucket's handle from
the side (y, z) and from above (x, y), coloured by the step that ran, with the handle at the start and the place;
and the hand's and the handle's height over the ticks with the hold marked.

    .venv/bin/python scripts/plot_chain.py RUN.json [-o docs/figures/chain.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a dsmod sim --chain --json FILE --record result")
    ap.add_argument("-o", "--output", default="docs/figures/chain.png")
    args = ap.parse_args(argv)
    res = json.loads(Path(args.run).read_text())
    tr, seq = res["trace"], res["sequence"]
    hand, handle, held = (np.asarray(tr[k], dtype=float) for k in ("hand", "handle", "held"))
    began = [int(b) for b in seq["began_at"]] + [len(hand)]
    names = ["grasp", "lift-and-place (hand closed)", "retreat (hand open)"]
    colours = ["tab:blue", "tab:orange", "tab:green"]
    place = np.asarray(seq.get("place", handle[0]), dtype=float)
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.2))
    for k in range(len(began) - 1):
        a, b = max(began[k] - 1, 0), began[k + 1]
        lab = names[k] if k < len(names) else f"step {k + 1}"
        ax[0].plot(hand[a:b, 1], hand[a:b, 2], color=colours[k % 3], label=lab)
        ax[1].plot(hand[a:b, 0], hand[a:b, 1], color=colours[k % 3], label=lab)
    for a_ in (ax[0], ax[1]):
        i, j = (1, 2) if a_ is ax[0] else (0, 1)
        a_.plot(handle[:, i], handle[:, j], "k:", lw=1.5, label="bucket handle")
        a_.plot(handle[0, i], handle[0, j], "ko", label="handle at the start")
        a_.plot(place[i], place[j], "r*", ms=12, label="place")
        a_.set_aspect("equal")
    ax[0].set_xlabel("y [m]")
    ax[0].set_ylabel("z [m]")
    ax[0].set_title("from the side")
    ax[1].set_xlabel("x [m]")
    ax[1].set_ylabel("y [m]")
    ax[1].set_title("from above")
    ax[1].legend(fontsize=7, loc="best")
    t = np.arange(len(hand)) * 0.01
    ax[2].plot(t, hand[:, 2], label="hand z")
    ax[2].plot(t, handle[:, 2], label="bucket handle z")
    on = np.flatnonzero(held > 0)
    if on.size:
        ax[2].axvspan(t[on[0]], t[on[-1]], color="tab:orange", alpha=0.15, label="held")
    for b in began[1:-1]:
        ax[2].axvline(t[b], color="grey", lw=0.8)
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("z [m]")
    ax[2].legend(fontsize=7)
    ax[2].set_title(f"{seq['state']}: handle ends {1000 * seq.get('place_error', float('nan')):.1f} mm from the place")
    fig.suptitle(f"grasp -> lift-and-place -> retreat, {res['physics']} plant")
    fig.tight_layout()
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
