"""What every subcommand module shares: one-line error messages."""

from __future__ import annotations

import sys

__all__ = ["err", "one_line"]


def err(msg: str) -> None:
    """``dsmod: <msg>`` on stderr."""
    print(f"dsmod: {msg}", file=sys.stderr)


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its class name if it has none)."""
    return " ".join(str(exc).split("\n")).strip() or exc.__class__.__name__
