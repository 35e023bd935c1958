"""The ``dsmod`` command line: ``train``, ``export``, ``info``, ``demos make``, and subcommands registered by
other modules.

Extending: add ``(module, function)`` to ``SUBCOMMANDS`` (or ``DEMOS_SUBCOMMANDS`` for ``dsmod demos ...``).
The function receives the argparse sub-parsers object, adds its parser and sets ``func`` on it
(``parser.set_defaults(func=run)``, ``run(args) -> int``). Modules are imported when the CLI starts; one
that does not exist yet is skipped silently, one that fails to import is skipped with a warning.

Errors (ValueError, OSError, BlobError) are printed as ``dsmod: error: <one line>`` and exit with status 2,
without a traceback; ``dsmod info`` on a corrupt blob or model file prints the reason and exits with 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
import zipfile
from collections.abc import Sequence
from importlib.util import resolve_name
from pathlib import Path

__all__ = ["main", "build_parser", "SUBCOMMANDS", "DEMOS_SUBCOMMANDS"]

# (module relative to this package, function(subparsers)) — imported lazily, missing modules skipped
SUBCOMMANDS: list[tuple[str, str]] = [
    (".reproduce", "add_reproduce_parser"),
    (".sim", "add_sim_parser"),
    (".figures", "add_figures_parser"),
    (".experiment", "add_experiment_parser"),
]
DEMOS_SUBCOMMANDS: list[tuple[str, str]] = [
    (".record", "add_record_parser"),
]

DEFAULT_DEMOS_DIR = Path(__file__).resolve().parents[2] / "data" / "demos"


def _extra_user_errors() -> tuple[type[BaseException], ...]:
    """Error types of subcommand modules that are the user's problem, not a bug (printed in one line)."""
    out: list[type[BaseException]] = []
    try:
        from .sim import SimError

        out.append(SimError)
    except ImportError:
        pass
    return tuple(out)


def _err(msg: str) -> None:
    print(f"dsmod: {msg}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split("\n")).strip() or exc.__class__.__name__


def _k_range(text: str) -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI (e.g. 2:10), got {text!r}") from None
    if lo < 1 or hi < lo:
        raise argparse.ArgumentTypeError(f"need 1 <= LO <= HI, got {text!r}")
    return lo, hi


# ---- train -------------------------------------------------------------------------------------------
def _cmd_train(args: argparse.Namespace) -> int:
    from .demos import load_demos
    from .train import check_limits, train

    check_limits(n_components=args.K, k_range=None if args.K is not None else args.k_range, n_steps=args.steps,
                 tick=args.tick)  # before reading anything
    demos = load_demos(args.demos, channel=args.channel)
    progress = None if args.quiet else (lambda msg: print(f"[train] {msg}", file=sys.stderr, flush=True))
    model = train(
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
    )
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.output)
    print(model.describe())
    print(f"wrote {args.output}")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a model from demonstrations",
                       description="Resample, differentiate, fit a GMM by EM (BIC over a K range unless -K).")
    p.add_argument("demos", nargs="+", help="folders of CSV files, CSV files, .npz archives or LCM logs")
    p.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    k = p.add_mutually_exclusive_group()
    k.add_argument("-K", "--components", dest="K", type=int, default=None, help="number of components")
    k.add_argument("--k-range", type=_k_range, default=(2, 10), help="BIC search range LO:HI (default 2:10)")
    p.add_argument("--steps", type=int, default=None,
                   help="T, ticks of the movement (default: mean duration / tick)")
    p.add_argument("--robot", default=None, help="robot name (hoap2, hoap2_bimanual) or FILE.json:NAME")
    p.add_argument("--seed", type=int, default=0, help="seed of the k-means++ initialisation")
    p.add_argument("--init", choices=("slices", "kmeans++"), default="slices")
    p.add_argument("--modulation", choices=("velocity", "acceleration"), default="velocity")
    p.add_argument("--variance", choices=("paper", "moment"), default="paper")
    p.add_argument("--tick", type=float, default=0.01, help="controller period in seconds (default 0.01)")
    p.add_argument("--eps-rel", type=float, default=1e-4, help="relative variance floor of the weights")
    p.add_argument("--reg", type=float, default=1e-3, help="covariance prior, relative to the data variance")
    p.add_argument("--channel", default="DSM_JOINT_STATE", help="joint-state channel of LCM logs")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_train)


# ---- export ------------------------------------------------------------------------------------------
def _cmd_export(args: argparse.Namespace) -> int:
    from .export import describe_blob, parse_blob, to_blob, write_header
    from .model import Model

    model = Model.load(args.model)
    blob = to_blob(model, real=args.real, alpha=args.alpha, beta=args.beta, gamma0=args.gamma0,
                   ik_iters=args.ik_iters, modulation=args.modulation, variance=args.variance)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_bytes(blob)
    if args.header:
        write_header(blob, args.header, args.real)
    print(describe_blob(parse_blob(blob)))
    print(f"wrote {args.output}" + (f" and {args.header}" if args.header else ""))
    return 0


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write the parameter blob (and C header) of a model",
                       description="Write the parameter blob of docs/blob-format.md.")
    p.add_argument("model", help="model file (.npz) from dsmod train")
    p.add_argument("-o", "--output", required=True, help="blob file to write (e.g. params.bin)")
    p.add_argument("--header", default=None, help="also write a C header with the blob and its tables")
    p.add_argument("--real", choices=("f32", "f64"), default="f64", help="scalar type of the runtime")
    p.add_argument("--alpha", type=float, default=0.08)
    p.add_argument("--beta", type=float, default=0.02)
    p.add_argument("--gamma0", type=float, default=2.0)
    p.add_argument("--ik-iters", type=int, default=40)
    p.add_argument("--modulation", choices=("velocity", "acceleration"), default=None,
                   help="override the model's modulation")
    p.add_argument("--variance", choices=("paper", "moment"), default=None,
                   help="override the model's variance")
    p.set_defaults(func=_cmd_export)


# ---- info --------------------------------------------------------------------------------------------
def _cmd_info(args: argparse.Namespace) -> int:
    from .demos import load_demos
    from .export import BlobError, describe_blob, load_blob
    from .model import Model

    path = Path(args.file)
    if not path.exists():
        raise ValueError(f"{path}: no such file or folder")
    head = b"" if path.is_dir() else path.open("rb").read(4)
    if path.is_dir() or path.suffix.lower() in (".csv", ".lcmlog") or head == b"\xed\xa1\xda\x01":
        demos = load_demos(path)
        durations = [d.duration for d in demos]
        print(f"{len(demos)} demonstration(s): n={demos[0].n} joints, m={demos[0].m} task columns, "
              f"{sum(len(d) for d in demos)} samples, durations {min(durations):.3g}-{max(durations):.3g} s")
        return 0
    if head[:2] == b"PK":
        try:
            with zipfile.ZipFile(path) as zf:
                is_model = "meta.npy" in zf.namelist()
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            _err(f"error: {path}: not a readable .npz archive (truncated or corrupt: {_one_line(exc)})")
            return 1
        if not is_model:
            demos = load_demos(path)  # an .npz of demonstrations
            print(f"{len(demos)} demonstration(s) in {path}: n={demos[0].n}, m={demos[0].m}")
            return 0
        try:
            model = Model.load(path)
        except ValueError as exc:  # a corrupt model: the reason, as for a corrupt blob
            _err(f"error: {_one_line(exc)}")
            return 1
        print(model.describe())
        return 0
    try:
        blob = load_blob(path)
    except BlobError as exc:
        _err(f"error: {_one_line(exc)}")
        return 1
    print(describe_blob(blob))
    return 0


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="describe a model, a parameter blob or demonstrations",
                       description="Describe a model (.npz), a blob (rejected with the reason if corrupt) or "
                                   "a demonstration set.")
    p.add_argument("file")
    p.set_defaults(func=_cmd_info)


# ---- demos -------------------------------------------------------------------------------------------
def _cmd_demos_make(args: argparse.Namespace) -> int:
    from .teacher import make_shipped_sets

    files = make_shipped_sets(args.output)
    total = sum(f.stat().st_size for f in files)
    print(f"wrote {len(files)} files ({total / 1024:.0f} KiB) under {args.output}")
    return 0


def _add_demos(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demos", help="demonstration sets", description="Demonstration sets.")
    dsub = p.add_subparsers(dest="demos_command", metavar="ACTION")
    dsub.required = True
    mk = dsub.add_parser("make", help="regenerate the shipped sets (fixed seeds)",
                         description="Regenerate data/demos/{seed1d, shapes2d/s, shapes2d/loop, "
                                     "hoap2_reach}.")
    mk.add_argument("-o", "--output", default=str(DEFAULT_DEMOS_DIR),
                    help="output folder (default data/demos)")
    mk.set_defaults(func=_cmd_demos_make)
    _register(dsub, DEMOS_SUBCOMMANDS)


# ---- registry ----------------------------------------------------------------------------------------
def _register(sub: argparse._SubParsersAction, entries: Sequence[tuple[str, str]]) -> None:
    for module, function in entries:
        full = resolve_name(module, __package__ or "dsmod")
        try:
            mod = importlib.import_module(full)
        except ImportError as exc:
            if exc.name != full:  # the module exists but something it imports is broken
                _err(f"warning: {full} not available ({_one_line(exc)})")
            continue
        add = getattr(mod, function, None)
        if add is None:
            continue
        add(sub)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="dsmod", description="GMR-modulated dynamical systems: train, "
                                     "export and reproduce imitation models.")
    parser.add_argument("--version", action="version", version=f"dsmod {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    _add_train(sub)
    _add_export(sub)
    _add_info(sub)
    _add_demos(sub)
    _register(sub, SUBCOMMANDS)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    _err(f"warning: {_one_line(Warning(str(message)))}")


def main(argv: Sequence[str] | None = None) -> int:
    from .export import BlobError

    parser = build_parser()
    args = parser.parse_args(None if argv is None else list(argv))
    user_errors: tuple[type[BaseException], ...] = (ValueError, OSError, BlobError, *_extra_user_errors())
    old = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except user_errors as exc:
        _err(f"error: {_one_line(exc)}")
        return 2
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    finally:
        warnings.showwarning = old


if __name__ == "__main__":
    raise SystemExit(main())
