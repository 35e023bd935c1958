"""dsm_node --realtime: the node either locks its memory and runs under SCHED_FIFO (checked from /proc and the
scheduler), or, where the system does not permit it, exits at start-up with one line naming the refusal and
what grants it; a bad priority is a usage error. The node is judged by the line it prints (an event), never
by a wait."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from dsmod.core.export import to_blob
from dsmod.loop import netns


@pytest.mark.parametrize("bad", ["0", "100", "x", "5.5"])
def test_realtime_priority_is_checked(node_bin: Path, tmp_path: Path, model_hoap2, bad: str) -> None:
    blob = tmp_path / "m.bin"
    blob.write_bytes(to_blob(model_hoap2))
    r = subprocess.run([node_bin, "--blob", blob, f"--realtime={bad}"], capture_output=True, text=True, timeout=30,
                       check=False)
    assert r.returncode == 2
    assert r.stderr.splitlines()[0] == f"dsm_node: --realtime priority must be an integer in 1..99, got '{bad}'"


def test_realtime_locks_and_schedules_or_says_why(node_bin: Path, need_netns: None, tmp_path: Path,
                                                  model_hoap2) -> None:
    blob = tmp_path / "m.bin"
    blob.write_bytes(to_blob(model_hoap2))
    proc = netns.popen([node_bin, "--blob", blob, "--realtime=10"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("dsm_node: --realtime:"):  # refused: one line, then exit status 1
                assert "not permitted" in line
                assert ("RLIMIT_MEMLOCK" in line and "CAP_IPC_LOCK" in line) or (
                    "RLIMIT_RTPRIO" in line and "CAP_SYS_NICE" in line), line
                assert proc.wait() == 1
                return
            if line.startswith("dsm_node: SCHED_FIFO priority 10, memory locked"):
                # the namespace's first process is the node itself (netns.wrap execs it)
                assert os.sched_getscheduler(proc.pid) == os.SCHED_FIFO
                assert os.sched_getparam(proc.pid).sched_priority == 10
                status = Path(f"/proc/{proc.pid}/status").read_text()
                locked_kb = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("VmLck:")))
                assert locked_kb > 0
                return
        pytest.fail(f"dsm_node exited ({proc.wait()}) without saying whether --realtime took effect")
    finally:
        netns.stop_group(proc)
        proc.wait()
