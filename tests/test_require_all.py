"""``DSM_REQUIRE_ALL=1`` turns every skip into a failure (tests/require_all.py), and leaves everything else
as it was: a child pytest runs a small test file with the plugin, with the switch off and on, and the
outcome of each test is read from its JUnit XML report."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from require_all import ENV

TESTS = Path(__file__).resolve().parent

SAMPLE = '''
import pytest

def test_passes():
    assert True

def test_skips_itself():
    pytest.skip("no frobnicator on this machine")

@pytest.fixture
def frobnicator():
    pytest.skip("frobnicator not built")

def test_fixture_skips(frobnicator):
    pass

@pytest.mark.skipif(True, reason="marker says no")
def test_marker_skips():
    pass

@pytest.mark.xfail(reason="a known bug", strict=True)
def test_expected_failure():
    assert False

def test_fails():
    assert False
'''

MODULE_SKIP = '''
import pytest

pytest.skip("the whole module needs a frobnicator", allow_module_level=True)

def test_never_collected():
    pass
'''


def _run(tmp_path: Path, name: str, source: str, switch: str | None) -> tuple[int, dict[str, str], str]:
    """Run ``source`` as test file ``name``; returns (exit status, {test: outcome}, report text)."""
    (tmp_path / name).write_text(source)
    env = dict(os.environ)
    env.pop(ENV, None)
    if switch is not None:
        env[ENV] = switch
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TESTS), env.get("PYTHONPATH")]))
    xml = tmp_path / f"{name}.{switch}.xml"
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "require_all",
                        "--rootdir", str(tmp_path), f"--junitxml={xml}", name],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    outcomes: dict[str, str] = {}
    for case in ET.parse(xml).getroot().iter("testcase"):
        kinds = [c.tag for c in case if c.tag in ("failure", "error", "skipped")]
        skipped = case.find("skipped")
        if skipped is not None and skipped.get("type") == "pytest.xfail":
            kinds = ["xfailed"]
        outcomes[case.get("name", "")] = kinds[0] if kinds else "passed"
    return r.returncode, outcomes, xml.read_text() + r.stdout


def test_without_the_switch_skips_stay_skips(tmp_path: Path) -> None:
    for switch in (None, "0"):
        rc, outcomes, _ = _run(tmp_path, "test_sample.py", SAMPLE, switch)
        assert rc == 1  # test_fails
        assert outcomes == {"test_passes": "passed", "test_skips_itself": "skipped",
                            "test_fixture_skips": "skipped", "test_marker_skips": "skipped",
                            "test_expected_failure": "xfailed", "test_fails": "failure"}, switch


def test_with_the_switch_every_skip_fails_with_its_reason(tmp_path: Path) -> None:
    rc, outcomes, report = _run(tmp_path, "test_sample.py", SAMPLE, "1")
    assert rc == 1
    # a skip in the test is a failure, a skip in a fixture or by a marker an error in set-up
    assert outcomes == {"test_passes": "passed", "test_skips_itself": "failure",
                        "test_fixture_skips": "error", "test_marker_skips": "error",
                        "test_expected_failure": "xfailed", "test_fails": "failure"}
    for reason in ("no frobnicator on this machine", "frobnicator not built", "marker says no"):
        assert f"{ENV}=1 makes every skip a failure: {reason}" in report, reason


def test_with_the_switch_a_skipped_module_fails_collection(tmp_path: Path) -> None:
    rc, _, _ = _run(tmp_path, "test_module.py", MODULE_SKIP, None)
    assert rc == 5  # no tests collected: the module was skipped
    rc, outcomes, report = _run(tmp_path, "test_module.py", MODULE_SKIP, "1")
    assert rc == 2  # interrupted: an error during collection
    assert f"{ENV}=1 makes every skip a failure: the whole module needs a frobnicator" in report
