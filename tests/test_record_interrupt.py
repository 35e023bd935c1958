"""An interrupted ``dsmod demos record`` (SIGINT, as Ctrl-C sends it) and a killed ``lcm-logger`` leave every
completed demonstration readable (issue 6 item 6).

The recording runs in lockstep with the default seed, so its demonstrations are, sample for sample, those
of the shipped log (tests/test_sim_e2e.py checks that regeneration): the oracle for "every completed
demonstration" is: as many demonstrations as END markers in the log that was left, the first of them (up to
six) equal to those of data/bucket/demos.lcmlog.
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from dsmod import netns
from dsmod.demos import load_demos
from dsmod.sim import find_binary

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "data" / "bucket" / "demos.lcmlog"
# Many more than will be recorded before the interruption (the teacher's plans come one after the other from
# the seed, so the first six are those of the shipped log whatever N is).
N = 12


@pytest.fixture(scope="module")
def recorder_ready() -> None:
    try:
        find_binary("hoap2_sim")
    except ValueError as exc:
        pytest.skip(f"hoap2_sim not built: {exc}")
    why = netns.reason_unavailable()
    if why is not None:
        pytest.skip(f"no private network namespace on this machine ({why})")


def _start(out: Path) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    # a session of its own: SIGINT to its process group is what a terminal's Ctrl-C does
    return subprocess.Popen([sys.executable, "-m", "dsmod.record", "-n", str(N), "-o", str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_complete(partial: Path, proc: subprocess.Popen, k: int, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            pytest.fail(f"the recording ended before it could be interrupted: {proc.stderr.read()}")
        if partial.exists() and _markers(partial).count(1) >= k:  # END markers: cheap, no decoding
            return
        time.sleep(0.02)
    pytest.fail("no complete demonstration appeared in the partial log")


def _markers(path: Path) -> list[int]:
    """The events (BEGIN 0 / END 1) of the demo markers in an LCM log, whole events only."""
    from dsm import demo_marker_t

    raw = path.read_bytes()
    pos, out = 0, []
    while len(raw) - pos >= 28:
        magic, _n, _t, clen, dlen = struct.unpack_from(">IqqII", raw, pos)
        end = pos + 28 + clen + dlen
        if magic != 0xEDA1DA01 or end > len(raw):
            break
        if raw[pos + 28: pos + 28 + clen] == b"DSM_DEMO_MARKER":
            out.append(int(demo_marker_t.decode(raw[pos + 28 + clen: end]).event))
        pos = end
    return out


def _assert_completed_equal_shipped(log: Path) -> int:
    marks = _markers(log)
    k = marks.count(1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        demos = load_demos(log, robot="hoap2")
    assert len(demos) == k >= 1
    if marks.count(0) > k:  # interrupted inside a demonstration: it is named and not used
        assert any("not used" in str(w.message) for w in caught), [str(w.message) for w in caught]
    shipped = load_demos(SHIPPED, robot="hoap2")
    for a, b in zip(demos, shipped, strict=False):
        assert a.theta.shape == b.theta.shape
        np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-12)
    return k


def test_sigint_mid_recording_keeps_completed_demonstrations(recorder_ready: None, tmp_path: Path) -> None:
    out = tmp_path / "demos.lcmlog"
    proc = _start(out)
    try:
        _wait_for_complete(out.with_name(out.name + ".partial"), proc, 1)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "kept in" in err, err
    k = _assert_completed_equal_shipped(out)
    assert k < N  # it really was interrupted
    assert not out.with_name(out.name + ".partial").exists()


def _logger_pid(partial: Path) -> int | None:
    """The lcm-logger of this recording: the process whose command line names its partial log."""
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(a.endswith(b"lcm-logger") for a in argv) and str(partial).encode() in argv:
            return int(d.name)
    return None


def test_killed_logger_keeps_completed_demonstrations(recorder_ready: None, tmp_path: Path) -> None:
    out = tmp_path / "demos.lcmlog"
    partial = out.with_name(out.name + ".partial")
    proc = _start(out)
    try:
        _wait_for_complete(partial, proc, 2)
        pid = _logger_pid(partial)
        assert pid is not None, "the recording's lcm-logger was not found"
        os.kill(pid, signal.SIGKILL)  # no chance to flush or close
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode != 0
    assert "lcm-logger" in err and "kept in" in err, err
    k = _assert_completed_equal_shipped(out)
    assert 2 <= k < N
