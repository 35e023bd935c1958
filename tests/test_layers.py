"""The package's layers are folders, and each imports only the layers before it (static analysis of every
module file: every ``import`` / ``from ... import`` anywhere in the module, function-local ones included).

    dsmod.core      nothing of dsmod.loop, dsmod.cli, dsmod.apps, dsmod.msg, nor lcm or argparse
    dsmod.cruntime  nothing of dsmod.loop, dsmod.cli, dsmod.apps
    dsmod.loop      nothing of dsmod.cli, dsmod.apps
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from repo import REPO

PACKAGE = REPO / "host_tools" / "dsmod"

FORBIDDEN: dict[str, tuple[str, ...]] = {
    "core": ("dsmod.loop", "dsmod.cli", "dsmod.apps", "dsmod.msg", "lcm", "argparse"),
    "cruntime": ("dsmod.loop", "dsmod.cli", "dsmod.apps"),
    "loop": ("dsmod.cli", "dsmod.apps"),
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file; ``from X import a`` gives X and X.a (a may be
    a module), relative imports resolved against the file's package."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def violations(path: Path, forbidden: tuple[str, ...]) -> list[str]:
    return [f"{path.relative_to(PACKAGE.parent)}:{line}: imports {mod}"
            for line, mod in imported_modules(path)
            if any(mod == f or mod.startswith(f + ".") for f in forbidden)]


def layer_files(layer: str) -> list[Path]:
    return sorted((PACKAGE / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_only_the_layers_before_it(layer: str) -> None:
    files = layer_files(layer)
    assert files, f"dsmod/{layer} has no modules"
    found = [v for f in files for v in violations(f, FORBIDDEN[layer])]
    assert not found, "\n".join(found)


def test_every_module_is_in_a_layer() -> None:
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert top == ["__init__.py"], f"modules outside the layer folders: {top}"
    layers = sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert layers == ["apps", "cli", "core", "cruntime", "loop", "msg"]


@pytest.mark.parametrize(("layer", "line"), [
    ("core", "from ..loop import netns"),
    ("core", "from dsmod.cli import main"),
    ("core", "import lcm"),
    ("core", "from .. import msg"),
    ("core", "    from argparse import Namespace"),
    ("cruntime", "from ..apps.figures import FIGURES"),
    ("loop", "from ..cli import sim"),
    ("loop", "import dsmod.apps.experiment"),
])
def test_the_check_catches_a_forbidden_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, layer: str,
                                              line: str) -> None:
    """The same analysis on a copy of a layer's module with one forbidden import added fails."""
    module = layer_files(layer)[-1]
    copy = tmp_path / "dsmod" / layer / module.name
    copy.parent.mkdir(parents=True)
    body = f"def late() -> None:\n{line}\n" if line.startswith(" ") else line + "\n"
    copy.write_text(module.read_text() + "\n" + body)
    monkeypatch.setattr(f"{__name__}.PACKAGE", tmp_path / "dsmod")
    assert violations(copy, FORBIDDEN[layer]), f"{line!r} in dsmod/{layer} was not caught"


def test_the_package_finds_the_checkout() -> None:
    """dsmod.core.paths.REPO, which the C binding, the loop and the applications use, is this checkout."""
    from dsmod.core import paths

    assert paths.REPO == REPO and paths.in_checkout()
    assert (paths.REPO / "firmware").is_dir() and (paths.REPO / "data" / "demos").is_dir()
