"""``dsmod train``: demonstrations in, a model file (.npz) out."""

from __future__ import annotations

import argparse
import inspect
import re
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..core import modulation as modes
from ..core.demos import Demonstration
from ..core.gmm import CRITERIA
from ..core.limits import MAX_COMPONENTS
from ..core.model import Model
from ..core.train import DEFAULT_CRITERION, DEFAULT_K_RANGE, KRangeWarning, check_limits, train
from ..loop.channels import CHANNELS
from ..loop.lcmlog import load_demos
from .progress import Progress

#: --verbose: EM iterations between two progress lines of one fit
VERBOSE_EVERY = 25
#: the progress line of a finished fit (dsmod.core.gmm.fit_gmm): one step of the bar
FIT_DONE = re.compile(r"^K=\d+: \d+ EM iterations")


def _is_tty(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty()) if callable(isatty) else False


def _k_range(text: str) -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI (e.g. 2:10), got {text!r}") from None
    if lo < 1 or hi < lo:
        raise argparse.ArgumentTypeError(f"need 1 <= LO <= HI, got {text!r}")
    return lo, hi


def run(args: argparse.Namespace) -> int:
    check_limits(n_components=args.K, k_range=None if args.K is not None else args.k_range, n_steps=args.steps,
                 tick=args.tick)  # before reading anything
    demos = load_demos(args.demos, channel=args.channel)
    lo, hi = (args.K, args.K) if args.K is not None else args.k_range
    # on a terminal a bar below the lines counts the fits (one per K) and the seconds; elsewhere the lines only
    bar = Progress(hi - lo + 1, "[train]", sys.stderr) if not args.quiet and _is_tty(sys.stderr) else None

    def progress(msg: str) -> None:
        if args.quiet:
            return
        if bar is None:
            sys.stderr.write(f"[train] {msg}\n")
            sys.stderr.flush()
            return
        bar.message(f"[train] {msg}")
        if FIT_DONE.match(msg) or msg.startswith("skipping"):
            bar.advance(note=f"{msg.split(':')[0]} fitted")

    if bar is not None:
        bar.follow(lambda: bar.done, 1.0)  # the seconds go on during a long fit
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", KRangeWarning)
            model = _train(demos, args, progress)
    finally:
        if bar is not None:
            bar.close()
    for w in caught:
        if issubclass(w.category, KRangeWarning):
            print(f"dsmod: warning: {w.message}", file=sys.stderr, flush=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.output)
    print(model.describe())
    print(f"wrote {args.output}")
    return 0


def _train(demos: Sequence[Demonstration], args: argparse.Namespace, progress: Callable[[str], None]) -> Model:
    return train(
        demos,
        n_components=args.K,
        k_range=args.k_range,
        n_steps=args.steps,
        robot=args.robot,
        seed=args.seed,
        tick=args.tick,
        init=args.init,
        variance=args.variance,
        modulation=args.modulation,
        eps_rel=args.eps_rel,
        reg=args.reg,
        progress=progress,
        criterion=args.criterion,
        progress_every=VERBOSE_EVERY if args.verbose else 0,
    )


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("train", help="train a model from demonstrations",
                       description="Resample, differentiate, fit a GMM by EM (K chosen over a range unless -K).")
    p.add_argument("demos", nargs="+", help="folders of CSV files, CSV files, .npz archives or LCM logs")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    k = p.add_mutually_exclusive_group()
    k.add_argument("-K", "--components", dest="K", type=int, default=None, help="number of components")
    lo, hi = DEFAULT_K_RANGE
    k.add_argument("--k-range", type=_k_range, default=DEFAULT_K_RANGE,
                   help=f"K search range LO:HI, within 1:{MAX_COMPONENTS} (the firmware's maximum, "
                   f"DSM_MAX_COMPONENTS; default {lo}:{hi}); a K chosen at an end of it is warned about")
    p.add_argument("--criterion", choices=CRITERIA, default=DEFAULT_CRITERION,
                   help="how K is chosen over --k-range: bic (lowest BIC), elbow (where the BIC curve bends "
                   "most), heldout (best likelihood of each demonstration left out of the fit; M times the "
                   f"fits) (default {DEFAULT_CRITERION})")
    p.add_argument("--steps", type=int, default=None,
                   help="T, ticks of the movement (default: mean duration / tick)")
    p.add_argument("--robot", default=None, help="robot name (hoap2, hoap2_bimanual) or FILE.json:NAME")
    dflt = {name: par.default for name, par in inspect.signature(train).parameters.items()}
    p.add_argument("--seed", type=int, default=dflt["seed"], help="seed of the k-means++ initialisation")
    p.add_argument("--init", choices=("slices", "kmeans++"), default=dflt["init"],
                   help="EM initialisation: slices (K equal time slices, deterministic) or kmeans++ (seeded by "
                   f"--seed) (default {dflt['init']})")
    p.add_argument("--modulation", choices=modes.names(), default=dflt["modulation"],
                   help="how the GMR modulates the DS: velocity (the paper's) or acceleration (the residual of the "
                   f"generalised path as an acceleration) (default {dflt['modulation']})")
    p.add_argument("--variance", choices=("paper", "moment"), default=dflt["variance"],
                   help="GMR variance behind the weights of Eq. 20: paper (sum of h_k^2 times the conditional "
                   "covariances, the paper's Eq. 7) or moment (the mixture's own variance) "
                   f"(default {dflt['variance']})")
    p.add_argument("--tick", type=float, default=dflt["tick"],
                   help=f"controller period in seconds (default {dflt['tick']:g})")
    p.add_argument("--eps-rel", type=float, default=dflt["eps_rel"],
                   help=f"relative variance floor of the weights (default {dflt['eps_rel']:g})")
    p.add_argument("--reg", type=float, default=dflt["reg"],
                   help=f"covariance prior, relative to the data variance (default {dflt['reg']:g})")
    p.add_argument("--channel", default=CHANNELS["state"], help="joint-state channel of LCM logs")
    say = p.add_mutually_exclusive_group()
    say.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    say.add_argument("--verbose", action="store_true",
                     help=f"EM's progress within each fit too (every {VERBOSE_EVERY} iterations); by default one "
                     "line per K tried, and the choice")
    p.set_defaults(func=run)
    return p
