"""``dsmod info``: describe a model, a parameter blob or a demonstration set."""

from __future__ import annotations

import argparse
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..core.demos import Demonstration
from ..core.export import BlobError, describe_blob, load_blob
from ..core.model import Model
from ..loop.lcmlog import LCM_LOG_MAGIC, load_demos
from .common import err, one_line

#: At most this many demonstrations are listed one per line (then how many more there are).
MAX_LISTED = 20


def _each(demos: Sequence[Demonstration]) -> None:
    """One line per demonstration, counted from 1 as ``dsmod demos record`` counts them: its samples (the
    joint states between its markers in an LCM log, the rows of a CSV file) and duration (last minus first
    time)."""
    for i, d in enumerate(demos[:MAX_LISTED], start=1):
        print(f"  demonstration {i} of {len(demos)}: {len(d)} samples, {d.duration:.2f} s")
    if len(demos) > MAX_LISTED:
        print(f"  ... and {len(demos) - MAX_LISTED} more")


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.exists():
        raise ValueError(f"{path}: no such file or folder")
    head = b"" if path.is_dir() else path.open("rb").read(4)
    if path.is_dir() or path.suffix.lower() in (".csv", ".lcmlog") or head == LCM_LOG_MAGIC.to_bytes(4, "big"):
        demos = load_demos(path)
        durations = [d.duration for d in demos]
        print(f"{len(demos)} demonstration(s): n={demos[0].n} joints, m={demos[0].m} task columns, "
              f"{sum(len(d) for d in demos)} samples, durations {min(durations):.3g}-{max(durations):.3g} s")
        _each(demos)
        return 0
    if head[:2] == b"PK":
        try:
            with zipfile.ZipFile(path) as zf:
                is_model = "meta.npy" in zf.namelist()
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            err(f"error: {path}: not a readable .npz archive (truncated or corrupt: {one_line(exc)})")
            return 1
        if not is_model:
            demos = load_demos(path)  # an .npz of demonstrations
            print(f"{len(demos)} demonstration(s) in {path}: n={demos[0].n}, m={demos[0].m}")
            _each(demos)
            return 0
        try:
            model = Model.load(path)
        except ValueError as exc:  # a corrupt model: the reason, as for a corrupt blob
            err(f"error: {one_line(exc)}")
            return 1
        print(model.describe())
        return 0
    try:
        blob = load_blob(path)
    except BlobError as exc:
        err(f"error: {one_line(exc)}")
        return 1
    print(describe_blob(blob))
    return 0


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("info", help="describe a model, a parameter blob or demonstrations",
                       description="Describe a model (.npz), a blob (rejected with the reason if corrupt) or "
                                   "a demonstration set.")
    p.add_argument("file", help="a model file (.npz, dsmod train), a parameter blob (dsmod export) or "
                   "demonstrations (a folder of CSV files, a CSV file, an .npz archive or an LCM log)")
    p.set_defaults(func=run)
    return p
