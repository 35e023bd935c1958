"""``dsmod demos record`` and ``dsmod info`` count a recording's samples alike: what the log holds.

In real time the joint server ticks on the wall clock, so a demonstration's log holds as many joint states
as the server published between its BEGIN and END markers, not one per teacher sample. The oracle here is
independent of dsmod's reader: the log is walked event by event with the ``lcm`` package's ``EventLog`` and
the ``dsm.joint_state_t`` events between each BEGIN / END pair are counted (with the first and last
utime). Every count the tools print — the recorder's progress lines, its per-demonstration summary lines and
JSON, ``dsmod info``'s lines — must equal it, for a complete recording, for one written by an
``lcm-logger`` child and for the ``OUT.partial`` an interrupted recording leaves.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import lcm
import pytest
from dsmod.loop.channels import CHANNELS
from dsmod.msg import demo_marker_t, joint_state_t
from repo import REPO
from test_record_interrupt import PROGRESS, Recorder

SUMMARY = re.compile(r"^demo (\d+): (\d+) samples, ([0-9.]+) s, ")
INFO_EACH = re.compile(r"^  demonstration (\d+) of (\d+): (\d+) samples, ([0-9.]+) s$")
INFO_TOTAL = re.compile(r"^(\d+) demonstration\(s\): .*, (\d+) samples, durations ")


def _framed(log: Path) -> list[tuple[int, int, int]]:
    """(joint states, first utime, last utime) of each BEGIN ... END frame of ``log``, read with EventLog."""
    frames: list[tuple[int, int, int]] = []
    current: list[int] | None = None
    ev_log = lcm.EventLog(str(log), "r")
    try:
        for ev in ev_log:
            if ev.channel == CHANNELS["marker"]:
                mk = demo_marker_t.decode(ev.data)
                if mk.event == demo_marker_t.EVENT_BEGIN:
                    current = []
                elif mk.event == demo_marker_t.EVENT_END and current is not None:
                    frames.append((len(current), current[0], current[-1]))
                    current = None
            elif ev.channel == CHANNELS["state"] and current is not None:
                current.append(int(joint_state_t.decode(ev.data).utime))
    finally:
        ev_log.close()
    return frames


def _assert_durations(printed: list[float], frames: list[tuple[int, int, int]]) -> None:
    """Durations printed with 2 decimals are last minus first utime of each frame (to the rounding)."""
    assert len(printed) == len(frames)
    for p, f in zip(printed, frames, strict=True):
        assert abs(p - (f[2] - f[1]) * 1e-6) <= 0.005 + 1e-9, (p, f)


def _dsmod(*argv: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "dsmod.cli", *argv], env=env, capture_output=True, text=True,
                          timeout=300, stdin=subprocess.DEVNULL)


def _assert_info_counts(log: Path, frames: list[tuple[int, int, int]]) -> None:
    info = _dsmod("info", str(log))
    assert info.returncode == 0, info.stderr
    lines = info.stdout.splitlines()
    total = INFO_TOTAL.match(lines[0])
    assert total, lines
    assert (int(total.group(1)), int(total.group(2))) == (len(frames), sum(f[0] for f in frames))
    each = [INFO_EACH.match(line) for line in lines[1:]]
    assert all(each), lines
    assert [(int(m.group(1)), int(m.group(2)), int(m.group(3))) for m in each if m] == \
        [(i, len(frames), f[0]) for i, f in enumerate(frames, start=1)]
    _assert_durations([float(m.group(4)) for m in each if m], frames)


def test_realtime_recording_reports_the_samples_its_log_holds(loop_binaries: None, tmp_path: Path) -> None:
    out, js = tmp_path / "rt.lcmlog", tmp_path / "rt.json"
    rec = _dsmod("demos", "record", "-n", "2", "--realtime", "-o", str(out), "--json", str(js))
    assert rec.returncode == 0, rec.stderr
    frames = _framed(out)
    assert len(frames) == 2 and all(f[0] > 100 for f in frames), frames
    progress = [m for m in map(PROGRESS.search, rec.stderr.splitlines()) if m]
    assert [(int(m.group(1)), int(m.group(3)), m.group(4)) for m in progress] == \
        [(i, f[0], "written") for i, f in enumerate(frames, start=1)], rec.stderr
    summary = [m for m in map(SUMMARY.match, rec.stdout.splitlines()) if m]
    assert [(int(m.group(1)), int(m.group(2))) for m in summary] == [(i, f[0]) for i, f in enumerate(frames)]
    _assert_durations([float(m.group(3)) for m in summary], frames)
    demos = json.loads(js.read_text())["demos"]
    assert [d["samples"] for d in demos] == [f[0] for f in frames]
    # t = utime·1e-6 in float64: a real-time log's epoch times (~1.8e9 s) are resolved to ~2.4e-7 s
    assert [d["duration_s"] for d in demos] == pytest.approx([(f[2] - f[1]) * 1e-6 for f in frames], abs=1e-6)
    # the teacher's own samples (commands sent), for a seed the same in real time as in lockstep
    shipped = _framed(REPO / "data" / "bucket" / "demos.lcmlog")
    assert [d["sent"] for d in demos] == [f[0] for f in shipped[:2]]
    _assert_info_counts(out, frames)


def test_lcm_logger_recording_reports_the_samples_its_log_holds(loop_binaries: None, tmp_path: Path) -> None:
    out, js = tmp_path / "lg.lcmlog", tmp_path / "lg.json"
    rec = _dsmod("demos", "record", "-n", "1", "--realtime", "--logger", "lcm-logger", "-o", str(out),
                 "--json", str(js))
    assert rec.returncode == 0, rec.stderr
    frames = _framed(out)
    assert len(frames) == 1, frames
    assert [d["samples"] for d in json.loads(js.read_text())["demos"]] == [frames[0][0]]
    summary = [m for m in map(SUMMARY.match, rec.stdout.splitlines()) if m]
    assert [int(m.group(2)) for m in summary] == [frames[0][0]], rec.stdout
    _assert_info_counts(out, frames)


def test_interrupted_realtime_recording_partial_holds_what_progress_said(loop_binaries: None,
                                                                         tmp_path: Path) -> None:
    out = tmp_path / "demos.lcmlog"
    rec = Recorder(out, "--realtime")
    try:
        rec.wait_completed(0)
        rec.wait_completed(1)
        os.killpg(rec.proc.pid, signal.SIGINT)
        rc, err = rec.finish()
    finally:
        rec.kill()
    assert rc == 130, err
    partial = out.with_name(out.name + ".partial")
    frames = _framed(partial)
    assert len(frames) >= 2, err  # the interrupt may land after a third was complete: it is kept too
    said = [int(m.group(3)) for m in map(PROGRESS.search, rec.lines) if m]  # every progress line printed
    # each demonstration said complete is in the partial with the count said; one more may be there if the
    # interrupt came between its writing and its line
    assert len(said) >= 2 and len(frames) - len(said) in (0, 1), (said, frames)
    assert [f[0] for f in frames[: len(said)]] == said, err
    _assert_info_counts(partial, frames)
