"""The real-time loop under load: joint server and controller node at 500 Hz (node
``--period-ms 2``, hoap2_sim ``--rate 500``) for 5 minutes in CI (20 s in a local run; ``DSM_LOAD_SECONDS``
overrides) in a private network namespace, with a CPU-bound
process beside it and the goal alternating between two handles every 2 s (``dsmod.loop.soak.run_soak``, the
same run as ``scripts/soak.sh``, which goes on for 5 minutes and writes the timing figures).

Asserted: safety only — no unsafe command (every command checked as it arrived: finite, within the joint
limits with margin, within vmax·tick of the joint state it answers), no crash (the loop raises if a child
dies), a sane node status. Deadline misses and jitter are reported, not asserted (real time on a shared
machine).
"""

from __future__ import annotations

import os

import pytest
from dsmod.loop.soak import run_soak

SECONDS = float(os.environ.get("DSM_LOAD_SECONDS", "300" if os.environ.get("CI") else "20"))
RATE = 500.0


@pytest.fixture(scope="module")
def soak(loop_binaries: None) -> dict:
    return run_soak(SECONDS, RATE, hog=True)


def test_loaded_realtime_loop_is_safe(soak: dict) -> None:
    r = soak
    print({k: r[k] for k in ("ticks", "deadline_misses", "tick_jitter_us", "sim_overruns", "timeouts")})
    expected = int(SECONDS * RATE)
    assert r["unsafe_commands"] == 0, r["notes"]
    # the loop ran (it ends at the tick count, or at its wall limit if the node fell behind)
    assert r["commands_checked"] >= expected // 2 and expected // 2 <= r["ticks"] <= expected + 1, r
    assert r["rejected_states"] == 0 and r["rejected_goals"] == 0
    assert r["deadline_misses"] >= 0 and r["timeouts"] >= 0 and r["holding_ticks"] >= 0
    assert r["outcome"] in ("tick_limit", "converged")


def test_the_load_was_there(soak: dict) -> None:
    # the CPU-bound process really ran beside the loop (else the test above proves little)
    assert r_hog(soak) > 0.25 * SECONDS


def r_hog(r: dict) -> float:
    v = r["cpu_hog_cpu_s"]
    assert v is not None, "cannot read the CPU time of the load process"
    return float(v)
