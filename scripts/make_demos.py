#!/usr/bin/env python3
"""Regenerate the shipped demonstration sets under data/demos/ with fixed seeds (same as `dsmod demos make`).

    .venv/bin/python scripts/make_demos.py [OUT_DIR]     # default: data/demos next to this script
"""

from __future__ import annotations

import sys
from pathlib import Path

from dsmod.loop.teacher import make_shipped_sets


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else Path(__file__).resolve().parents[1] / "data" / "demos"
    files = make_shipped_sets(out)
    total = sum(f.stat().st_size for f in files)
    print(f"wrote {len(files)} files ({total / 1024:.0f} KiB) under {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
