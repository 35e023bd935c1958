"""``dsmod train``'s progress: on a terminal a bar below the lines counts the fits (one per K of the range)
and the seconds; elsewhere (a pipe, a file, CI) the lines alone, exactly as without a bar; ``-q`` nothing.

The oracle is the K range asked for (2:5 on the paper's 1-D set, whose elbow is inside it: no warning):
one ``K=k: N EM iterations`` line per K, in order, and the bar at i/N after the i-th of them.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from dsmod.cli import main
from repo import REPO

DEMOS = REPO / "data" / "demos" / "paper1d"
FIT = re.compile(r"^\[train\] K=(\d+): \d+ EM iterations")
BAR = re.compile(r"^\[train\]  \[[#.]{24}\] (\d+)/(\d+) +(\d+) %  \d+ s")


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _train(tmp_path: Path, *extra: str) -> int:
    return main(["train", str(DEMOS), "--k-range", "2:5", "-o", str(tmp_path / "m.npz"), *extra])


def test_not_a_terminal_gets_the_lines_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _train(tmp_path) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err
    lines = err.splitlines()
    assert all(line.startswith("[train] ") for line in lines), lines
    assert [int(m.group(1)) for m in map(FIT.match, lines) if m] == [2, 3, 4, 5]


def test_quiet_prints_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              monkeypatch: pytest.MonkeyPatch) -> None:
    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert _train(tmp_path, "-q") == 0
    assert term.getvalue() == ""


def test_a_terminal_gets_a_bar_that_counts_the_fits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    term = Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert _train(tmp_path) == 0
    out = term.getvalue()
    # what stays on screen: each \r or erase starts a new piece; a piece ending in \n is a line above the bar
    pieces = [p for p in re.split(r"\r|\x1b\[K", out) if p]
    lines = [p.rstrip("\n") for p in pieces if p.endswith("\n") and not BAR.match(p)]
    assert [int(m.group(1)) for m in map(FIT.match, lines) if m] == [2, 3, 4, 5]
    bars = [BAR.match(p) for p in pieces if BAR.match(p)]
    counts = [(int(b.group(1)), int(b.group(2))) for b in bars if b]
    assert counts and all(total == 4 for _, total in counts)
    done = [c for c, _ in counts]
    assert done == sorted(done) and done[0] == 0 and done[-1] == 4  # 0/4 ... 4/4, never back
    last = [p for p in pieces if BAR.match(p)][-1]
    assert "4/4 100 %" in last and out.endswith(last + "\x1b[K\n")  # the bar's last state stays, its line ended
    # the bar steps from i-1 to i with the i-th fit's line above it
    order = [("fit", int(m.group(1))) if (m := FIT.match(p)) else ("bar", int(b.group(1)))
             for p in pieces if (FIT.match(p) or (b := BAR.match(p)))]
    for i, k in enumerate((2, 3, 4, 5), start=1):
        assert order.index(("fit", k)) < order.index(("bar", i))
