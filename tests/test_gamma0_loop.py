"""γ0 travels with the goal through the LCM loop (goal_t has_gamma0 / gamma0, lockstep, private network
namespace): the node's controller_status γ of every tick is the reference γ(k) of the sent γ0, not of the
blob's; a γ0 out of range is refused before the run."""

from __future__ import annotations

from pathlib import Path

import pytest
from dsmod.core import limits
from dsmod.core.controller import gamma
from dsmod.core.export import parse_blob, to_blob
from dsmod.loop.sim import run_sim

HANDLE = (0.095, 0.110, -0.029)


@pytest.fixture(scope="module")
def blob_file(model_hoap2, tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("g0loop") / "params.bin"
    p.write_bytes(to_blob(model_hoap2, real="f64"))
    return p


@pytest.mark.usefixtures("loop_binaries")
def test_node_status_gamma_follows_the_goal_gamma0(blob_file: Path) -> None:
    T = parse_blob(blob_file.read_bytes()).T
    blob_g0 = float(parse_blob(blob_file.read_bytes()).gamma0)
    g0 = 3.25
    assert g0 != blob_g0
    res = run_sim(blob_file, handle=HANDLE, gamma0=g0, record=True, max_ticks=T + 20)
    ticks, gams, states = (res.trace[k] for k in ("status_tick", "status_gamma", "status_state"))
    running = [(k, g) for k, g, s in zip(ticks, gams, states, strict=True) if s == 1 and k > 0]
    assert len(running) > T // 2
    # status after tick k reports γ of tick k - 1
    for k, g in running:
        assert g == pytest.approx(gamma(k - 1, T, g0), rel=1e-12, abs=1e-15)
    assert max(g for _, g in running) == pytest.approx(g0, rel=0.05)
    assert res.rejected_goals == 0 and res.gamma0 == g0


@pytest.mark.parametrize("g0", [-1.0, float("nan"), limits.MAX_GAMMA0 + 1])
def test_gamma0_out_of_range_refused(blob_file: Path, g0: float) -> None:
    with pytest.raises(ValueError, match="gamma0"):
        run_sim(blob_file, handle=HANDLE, gamma0=g0)
