"""Modulation modes are registry entries (dsmod.core.modulation; the C table of firmware/src/dsm_modulation.c):
a toy mode registered here, and nowhere else, runs through the Python controller, reproduce, the export and the
CLI's choices; the C runtime, whose table lacks it, refuses its blob; the shipped modes have the same codes and
names in both tables."""

from __future__ import annotations

import dsmod
import numpy as np
import pytest
from dsmod.cli import build_parser
from dsmod.core import modulation as modes
from dsmod.core.controller import Controller, ControllerError
from dsmod.core.export import mode_code, mode_flags, parse_blob, to_blob
from dsmod.core.modulation import ModeStates, ModeStep, ModulationMode, TickInput, ds_update
from firmware_util import runtime

SEEN: list[TickInput] = []


def _open_loop_tick(t: TickInput, st: ModeStates) -> ModeStep:
    """A toy mode: command the GMR mean as it is (ξ̇^d = ξ̇^o), keep the reaching DS's state, integrate the
    path ξ^o by Δs·ξ̇^o. Records what it was given."""
    SEEN.append(t)
    v_s2 = ds_update(t.v_s2, t.xi, t.g2, t.alpha, t.beta)
    return ModeStep(e=t.mean.copy(), v_s2=v_s2, xi_dot_d=t.mean.copy(), gamma=0.0,
                    states=ModeStates(xi_s1=st.xi_s1, v_s1=st.v_s1, xi_o=st.xi_o + t.ds * t.mean,
                                      xdo_prev=t.mean.copy()))


TOY = ModulationMode("open_loop", 5, _open_loop_tick, summary="the GMR mean as the command (a test mode)")


@pytest.fixture
def toy():
    SEEN.clear()
    with modes.registered(TOY) as mode:
        yield mode
    assert not modes.is_known("open_loop")


def oracle_open_loop(model: dsmod.Model, start: np.ndarray, ticks: int) -> np.ndarray:
    """θ_{k+1} = θ_k + ξ̇^o(min(k, T)) for a joint-only model on the ideal plant (no limits: no clamp)."""
    th = [np.asarray(start, dtype=float)]
    for k in range(ticks):
        th.append(th[-1] + model.gmr(float(min(k, model.n_steps))).mean[0])
    return np.array(th)


def test_a_registered_mode_runs_through_the_controller(toy: ModulationMode, model_shape_s: dsmod.Model) -> None:
    model = model_shape_s
    assert model.m == 0
    ticks = model.n_steps + 20
    c = Controller(model, modulation="open_loop", gamma0=1.5)
    assert c.modulation == "open_loop" and c.config.modulation == "open_loop"
    start = model.start + np.array([0.01, -0.02])
    th = start.copy()
    xi_o = []
    for _ in range(ticks):
        cmd, _ = c.step(th)
        assert c.last is not None
        xi_o.append(c.last.xi_o)
        th = cmd
    want = oracle_open_loop(model, start, ticks)
    np.testing.assert_allclose(th, want[-1], rtol=0, atol=1e-12)
    # the mode's states are committed tick by tick: ξ^o = ξ̄_0 + Σ ξ̇^o
    np.testing.assert_allclose(xi_o[-1], model.start + (want[-1] - start), rtol=0, atol=1e-12)
    # what the controller handed the mode
    assert len(SEEN) == ticks
    assert [t.s for t in SEEN] == list(range(ticks)) and all(t.ds == 1.0 for t in SEEN)
    assert all(t.T == model.n_steps and t.gamma0 == 1.5 for t in SEEN)
    assert SEEN[0].alpha == pytest.approx(0.08 * 100 / model.n_steps, rel=1e-15)
    np.testing.assert_array_equal(SEEN[3].xi, want[3])


def test_a_failed_tick_commits_no_state_of_the_mode(toy: ModulationMode, model_shape_s: dsmod.Model) -> None:
    c = Controller(model_shape_s, modulation="open_loop")
    c.step(model_shape_s.start)
    before = c.state()
    with pytest.raises(ControllerError):
        c.step(np.array([np.nan, 0.0]))
    after = c.state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_a_registered_mode_runs_through_reproduce_export_and_the_cli(toy: ModulationMode,
                                                                     model_shape_s: dsmod.Model) -> None:
    model = model_shape_s
    traj = dsmod.reproduce(model, modulation="open_loop", n_ticks=50)
    assert traj.modulation == "open_loop"
    np.testing.assert_allclose(traj.theta, oracle_open_loop(model, model.start, 50), rtol=0, atol=1e-12)
    # the blob: the mode's code in the flags (bit 0 and bits 4-7), read back by name
    blob = to_blob(model, modulation="open_loop")
    parsed = parse_blob(blob)
    assert parsed.modulation == "open_loop" and mode_code(parsed.flags) == 5 and parsed.flags & 0xF1 == 0x21
    # the C runtime's table has no code 5: its loader refuses the blob
    rt = runtime("f64")
    from dsmod.cruntime import CModel

    with pytest.raises(ValueError, match="DSM_E_FORMAT"):
        CModel(rt, blob)
    # the CLI's choices come from the registry
    args = build_parser().parse_args(["reproduce", "model.npz", "-o", "out.csv", "--modulation", "open_loop"])
    assert args.modulation == "open_loop"


def test_a_mode_known_nowhere_is_refused(model_shape_s: dsmod.Model) -> None:
    with pytest.raises(ControllerError, match="modulation must be one of .*velocity.*acceleration.*open_loop"):
        Controller(model_shape_s, modulation="open_loop")
    with pytest.raises(ValueError, match="modulation must be one of"):
        to_blob(model_shape_s, modulation="open_loop")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "model.npz", "-o", "out.csv", "--modulation", "open_loop"])


def test_the_registry_refuses_clashes() -> None:
    with pytest.raises(ValueError, match="registered already"):
        modes.register(ModulationMode("velocity", 9, _open_loop_tick))
    with pytest.raises(ValueError, match="code 1 is the code of 'acceleration'"):
        modes.register(ModulationMode("other", 1, _open_loop_tick))
    with pytest.raises(ValueError, match="0..31"):
        modes.register(ModulationMode("other", 32, _open_loop_tick))
    with pytest.raises(ValueError, match="shipped"):
        modes.unregister("velocity")
    assert modes.names() == ("velocity", "acceleration", "autonomous")


@pytest.mark.parametrize("code", range(32))
def test_mode_flags_round_trip(code: int) -> None:
    flags = mode_flags(code)
    assert mode_code(flags) == code and flags & ~0xF1 == 0


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_the_c_table_has_the_shipped_modes_at_their_codes(real: str) -> None:
    rt = runtime(real)
    ffi, lib = rt.ffi, rt.lib
    out = ffi.new("dsm_modulation_mode **")
    found = {}
    for code in range(int(lib.DSM_MODULATION_CODES) if hasattr(lib, "DSM_MODULATION_CODES") else 32):
        if lib.dsm_modulation_get(code, out) == 0:
            found[code] = ffi.string(out[0].name).decode()
    assert found == {m.code: m.name for m in modes.BUILTIN}
    c = ffi.new("int32_t *")
    for m in modes.BUILTIN:
        assert lib.dsm_modulation_code(m.name.encode(), c) == 0 and c[0] == m.code
    assert lib.dsm_modulation_code(b"open_loop", c) != 0
