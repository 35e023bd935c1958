"""The README and docs/*.md are self-contained: every link and every path they name resolves inside the
repository and exists.

Checked per page: the targets of markdown links and images (``[text](target)``, ``![alt](target)``,
``[ref]: target``) must be relative, stay inside the repository and exist (an anchor ``#...`` is allowed;
``http(s)://`` addresses are citations, not paths); code spans that name a path must not leave the
repository (``../``, absolute paths, ``~``), and those that name a file or folder of it (first component a
top-level entry of the repository) must exist, unless they are a pattern (``<...>``, ``{...}``, ``*``,
``$``, ``…``), a build output (``build/``, ``out/``) or a file a command writes (``_OUTPUTS``). Fenced code
blocks are command lines and program output, not references, and are left out. Negative controls show that
each rule reports what it should.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from repo import REPO

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
_LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$", re.M)
_SPAN = re.compile(r"(`+)(.+?)\1", re.S)
_URL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)
_PATTERN = re.compile(r"[<>{}*$…\[\]|]")
_GENERATED = ("build/", "out/")
#: files the pages name as what a command writes, not as part of the repository
_OUTPUTS = {"data/bucket/demos.lcmlog.partial"}  # dsmod demos record, interrupted


def _prose(text: str) -> str:
    """The page without its fenced code blocks (their line count kept, for line numbers)."""
    return _FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _inside(p: Path, root: Path) -> bool:
    try:
        p.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True


def link_problems(page: Path, text: str, root: Path = REPO) -> list[str]:
    """Problems with the link targets of ``text`` (the markdown of ``page``)."""
    prose = _prose(text)
    out = []
    targets = [(m.group(1), m.start()) for m in _LINK.finditer(prose)]
    targets += [(m.group(1), m.start()) for m in _REF.finditer(prose)]
    for target, pos in targets:
        where = f"{page.relative_to(root)}:{_line(prose, pos)}: link {target!r}"
        if re.match(r"^https?://", target):
            continue
        if _URL.match(target):
            out.append(f"{where}: not a repository path")
            continue
        path = target.split("#", 1)[0]
        if not path:
            continue  # an anchor on the same page
        if path.startswith(("/", "~")):
            out.append(f"{where}: absolute path")
            continue
        dest = page.parent / path
        if not _inside(dest, root):
            out.append(f"{where}: outside the repository")
        elif not dest.exists():
            out.append(f"{where}: no such file in the repository")
    return out


def span_problems(page: Path, text: str, root: Path = REPO) -> list[str]:
    """Problems with the paths that the code spans of ``text`` name."""
    prose = _prose(text)
    top = {p.name for p in root.iterdir()} - {".git"}
    out = []
    for m in _SPAN.finditer(prose):
        span = m.group(2).strip()
        if not span or " " in span or _URL.match(span) or "/" not in span:
            continue
        where = f"{page.relative_to(root)}:{_line(prose, m.start())}: `{span}`"
        if span.startswith(("../", "/", "~")):
            out.append(f"{where}: a path outside the repository")
            continue
        head = span.split("/", 1)[0]
        if head not in top or _PATTERN.search(span) or span.startswith(_GENERATED) or span in _OUTPUTS:
            continue
        path = span.split("::", 1)[0].split(":", 1)[0]  # tests/x.py::test_y, file.c:123
        if not (root / path).exists():
            out.append(f"{where}: no such file in the repository")
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_links_stay_inside_the_repository_and_exist(page: Path) -> None:
    problems = link_problems(page, page.read_text(encoding="utf-8"))
    assert not problems, "\n".join(problems)


_HASH_LABEL = re.compile(r"`[0-9a-f]{7,40}`")


def hash_labels(text: str) -> list[str]:
    """The commit hashes a page quotes as code spans (``abc1234``): a label a reader cannot resolve to a release
    or a date; pages name the state of the code (a feature, a date) instead."""
    prose = _prose(text)
    return [f"line {_line(prose, m.start())}: {m.group(0)}" for m in _HASH_LABEL.finditer(prose)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_pages_quote_no_commit_hash_as_a_label(page: Path) -> None:
    found = hash_labels(page.read_text(encoding="utf-8"))
    assert not found, "\n".join(found)


def test_hash_labels_are_found() -> None:
    assert hash_labels("measured on `9b95a03` and `deadbeefcafe`.") == ["line 1: `9b95a03`", "line 1: `deadbeefcafe`"]
    assert hash_labels("a `dsm_node` run, `0.25` s, `abc123` (6 digits)\n```\n`1234567`\n```\n") == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_named_paths_stay_inside_the_repository_and_exist(page: Path) -> None:
    problems = span_problems(page, page.read_text(encoding="utf-8"))
    assert not problems, "\n".join(problems)


def test_pages_are_found() -> None:
    names = {p.name for p in PAGES}
    assert {"README.md", "numerics.md", "blob-format.md", "design.md"} <= names


# ---- negative controls: each rule reports what it should -----------------------------------------------
@pytest.mark.parametrize(("markdown", "expected"), [
    ("see [the card](../shared/DESIGN.md)", "outside the repository"),
    ("see [the card](../../elsewhere.md#x)", "outside the repository"),
    ("see [x](/etc/passwd)", "absolute path"),
    ("see [x](file:///etc/passwd)", "not a repository path"),
    ("see [x](no_such_page.md)", "no such file"),
    ("![f](figures/no_such_figure.png)", "no such file"),
    ("[card]: ../shared/DESIGN.md", "outside the repository"),
])
def test_bad_links_are_reported(markdown: str, expected: str) -> None:
    problems = link_problems(REPO / "README.md", markdown + "\n")
    assert len(problems) == 1 and expected in problems[0], problems


@pytest.mark.parametrize(("markdown", "expected"), [
    ("the card `../shared/DESIGN.md`", "outside the repository"),
    ("the paper `/work/shared/seed/x.txt`", "outside the repository"),
    ("the header `firmware/include/dsm/no_such.h`", "no such file"),
    ("the test `tests/no_such_test.py::test_x`", "no such file"),
])
def test_bad_paths_are_reported(markdown: str, expected: str) -> None:
    problems = span_problems(REPO / "README.md", markdown + "\n")
    assert len(problems) == 1 and expected in problems[0], problems


@pytest.mark.parametrize("markdown", [
    "[numerics](numerics.md#5-controller) and [top](#the-design) and [web](https://example.org/a)",
    "`firmware/include/dsm/dsm.h`, `fuzz/corpus/<harness>/`, `build/host/x`, `data/*.lcmlog`",
    "```\n../sysdeps/x86_64/memmove.S:836\n[x](../outside.md)\n```",
])
def test_good_references_pass(markdown: str) -> None:
    page = REPO / "docs" / "page.md"
    assert link_problems(page, markdown + "\n") == [] and span_problems(page, markdown + "\n") == []
