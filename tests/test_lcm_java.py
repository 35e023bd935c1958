"""The Java type jar for lcm-spy (scripts/build_lcm_jar.sh) and the README's ways of reading the shipped log.

The jar holds a class for every type of lcm_types/; a Java program against it and the wheel's lcm.jar reads
data/bucket/demos.lcmlog with ``lcm.logging.Log`` and decodes every joint state and demonstration marker
(decoding checks each message's fingerprint, which is how lcm-spy picks the class): the numbers are the
ones the Python types (dsmod.msg) decode from the same bytes with ``lcm.EventLog``, the oracle being the
independently generated Python code. Needs a JDK (scripts/setup.sh installs default-jdk-headless)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import lcm
import pytest
from repo import REPO

LOG = REPO / "data" / "bucket" / "demos.lcmlog"
LCM_JAR = Path(lcm.__file__).resolve().parent.parent / "share" / "java" / "lcm.jar"

DECODE = """
import lcm.logging.Log;

public class DecodeLog {
    public static void main(String[] args) throws Exception {
        Log log = new Log(args[0], "r");
        StringBuilder out = new StringBuilder();
        while (true) {
            Log.Event ev;
            try { ev = log.readNext(); } catch (java.io.EOFException e) { break; }
            if (ev.channel.equals("DSM_JOINT_STATE")) {
                dsm.joint_state_t m = new dsm.joint_state_t(ev.data);
                out.append("S ").append(m.utime).append(' ').append(m.mode).append(' ').append(m.num_joints);
                for (int i = 0; i < m.num_joints; i++) out.append(' ').append(Double.toString(m.position[i]));
                out.append('\\n');
            } else if (ev.channel.equals("DSM_DEMO_MARKER")) {
                dsm.demo_marker_t m = new dsm.demo_marker_t(ev.data);
                out.append("M ").append(m.utime).append(' ').append(m.event).append(' ').append(m.index).append('\\n');
            }
        }
        System.out.print(out);
    }
}
"""


def _java_tools() -> None:
    missing = [t for t in ("javac", "jar", "java") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"no JDK ({', '.join(missing)} not found; scripts/setup.sh installs default-jdk-headless)")


@pytest.fixture(scope="module")
def jar(tmp_path_factory: pytest.TempPathFactory) -> Path:
    _java_tools()
    out = tmp_path_factory.mktemp("jar") / "dsm_lcmtypes.jar"
    env = dict(os.environ, PYTHON=sys.executable)
    r = subprocess.run(["bash", str(REPO / "scripts" / "build_lcm_jar.sh"), str(out)], capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out)
    return out


def test_jar_has_every_type(jar: Path) -> None:
    types = sorted(p.stem for p in (REPO / "lcm_types").glob("*.lcm"))
    assert types
    names = set(zipfile.ZipFile(jar).namelist())
    assert {f"dsm/{t}.class" for t in types} <= names


def _python_decoding() -> list[str]:
    from dsmod.msg import demo_marker_t, joint_state_t

    lines = []
    for ev in lcm.EventLog(str(LOG), "r"):
        if ev.channel == "DSM_JOINT_STATE":
            m = joint_state_t.decode(ev.data)
            lines.append(["S", m.utime, m.mode, m.num_joints, *m.position[: m.num_joints]])
        elif ev.channel == "DSM_DEMO_MARKER":
            mk = demo_marker_t.decode(ev.data)
            lines.append(["M", mk.utime, mk.event, mk.index])
    return [" ".join(str(v) for v in line) for line in lines]


def test_java_decodes_the_shipped_log_as_python_does(jar: Path, tmp_path: Path) -> None:
    src = tmp_path / "DecodeLog.java"
    src.write_text(DECODE)
    r = subprocess.run(["java", "-cp", f"{LCM_JAR}{os.pathsep}{jar}", str(src), str(LOG)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    java = r.stdout.splitlines()
    py = _python_decoding()
    assert len(java) == len(py) and sum(ln.startswith("M ") for ln in py) == 12  # 6 demonstrations
    for a, b in zip(java, py, strict=True):
        ja, pa = a.split(), b.split()
        assert ja[:4] == pa[:4]  # kind, utime, mode/event, count/index
        assert [float(v) for v in ja[4:]] == [float(v) for v in pa[4:]]  # shortest round-trip text, both


def test_readme_eventlog_snippet() -> None:
    """The README's Python lines on the shipped log run as printed and count what the log holds."""
    text = (REPO / "README.md").read_text()
    start = text.index("```python\nimport lcm\n")
    snippet = text[start + len("```python\n"): text.index("```", start + 3)]
    r = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True, cwd=REPO, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(REPO / "host_tools")))
    assert r.returncode == 0, r.stderr
    states = sum(1 for ln in _python_decoding() if ln.startswith("S "))
    assert f"{states} joint states" in r.stdout, r.stdout
