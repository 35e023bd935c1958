"""docs/notebook.py runs as a notebook (docs/notebook_render.py, the kernel) and docs/notebook.md is its
current rendering: the same cells, the same outputs (re-render with ``python docs/notebook_render.py`` when
the code's output changes)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

from repo import REPO

NOTEBOOK = REPO / "docs" / "notebook.py"
RENDERED = REPO / "docs" / "notebook.md"


def _blocks(md: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)\n```$", md, re.S | re.M)


def test_notebook_runs_and_its_markdown_is_current(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "data").symlink_to(REPO / "data")
    out = tmp_path / "notebook.md"
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    r = subprocess.run([sys.executable, str(REPO / "docs" / "notebook_render.py"), str(NOTEBOOK), "-o", str(out),
                        "--workdir", str(work)], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    fresh = out.read_text()
    code = _blocks(fresh, "python")
    text = _blocks(fresh, "text")
    src = NOTEBOOK.read_text()
    assert code == [c.strip("\n") for c in re.split(r"^# %%.*$", src, flags=re.M)[1:]
                    if not c.lstrip("\n").startswith("#")]
    assert any(re.search(r"BIC elbow selects K=\d+\nModel\(K=\d+, T=214 ticks", t) for t in text), text
    assert any(t.startswith("Trajectory(") and "1 perturbation" in t for t in text), text
    assert "C and Python end within 1 µm of each other: True" in text
    images = re.findall(r"!\[[^]]*\]\((notebook_files/[^)]+\.png)\)", fresh)
    assert len(images) == 2
    for img in images:
        assert (tmp_path / img).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (REPO / "docs" / img).is_file(), f"docs/{img} missing: re-run python docs/notebook_render.py"
    assert (work / "out" / "bucket.npz").is_file()  # the cells ran in the scratch folder
    assert RENDERED.read_text() == fresh, "docs/notebook.md is stale: re-run python docs/notebook_render.py"
