"""``dsmod robot teach`` (the reach) says each demonstration as it is made, on stderr — ``demonstration I of
N: S samples, D s, IK residual R m`` — and the counts are those of the CSV files it writes (read here with
the csv module, not dsmod's reader: rows after the header, the last t)."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

from repo import REPO

LINE = re.compile(r"^dsmod robot teach: demonstration (\d+) of (\d+): (\d+) samples, ([0-9.]+) s, IK residual (\S+) m$")


def test_teach_says_each_demonstration_with_its_samples(tmp_path: Path) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    out = tmp_path / "demos"
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "robot", "teach", "hoap2", "--target", "0.1,0.15,-0.03",
                        "-n", "3", "-o", str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    said = [LINE.match(line) for line in r.stderr.splitlines()]
    assert all(said) and len(said) == 3, r.stderr
    files = sorted(out.glob("*.csv"))
    assert len(files) == 3
    for i, (m, f) in enumerate(zip(said, files, strict=True), start=1):
        assert m is not None
        with open(f, newline="") as fh:
            rows = list(csv.reader(fh))[1:]
        assert (int(m.group(1)), int(m.group(2)), int(m.group(3))) == (i, 3, len(rows))
        assert abs(float(m.group(4)) - float(rows[-1][0])) <= 0.005 + 1e-9
        assert float(m.group(5)) <= 1e-3  # the teacher's own bound (max_residual)
    assert r.stdout.startswith("wrote 3 demonstrations of robot hoap2 reaching")
