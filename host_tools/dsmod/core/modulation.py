"""Modulation modes: what the tick does with the GMR's velocity ξ̇^o between the GMR and Eq. 21 (steps 2–5 of
docs/numerics.md §5), one registry entry per mode.

A mode is a :class:`ModulationMode`: its name (the ``modulation`` of a model, a controller, a blob and the
CLI's ``--modulation``), its blob code (docs/blob-format.md, the flags' mode bits), its tick function and what
it needs from training. The controller (:class:`dsmod.core.controller.Controller`), the exporter and the
parser of blobs (:mod:`dsmod.core.export`), the model's and the loop's validation, the CLI's choices and the
C runtime's binding look modes up here and nowhere else; the C runtime has the same table in
``firmware/src/dsm_modulation.c`` (the codes must agree: tests/test_modulation.py checks them).

The tick function takes a :class:`TickInput` (the GMR mean, the measured state, the goals, the reaching DS's
v^s2, the scaled gains, the clock) and the mode's states before the tick (:class:`ModeStates`) and returns a
:class:`ModeStep`: the modulation term e, v^s2 and the mode's states after the tick, ξ̇^d and the γ reported.
It must not change its arguments. The controller commits the returned states only when the whole tick
succeeds. docs/design.md ("Adding a modulation mode") lists every place a new mode touches.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "AUTONOMOUS",
    "BUILTIN",
    "ModeStates",
    "ModeStep",
    "ModulationMode",
    "TickInput",
    "by_code",
    "ds_update",
    "gamma",
    "get",
    "is_known",
    "names",
    "register",
    "registered",
    "unregister",
]


def ds_update(v: ArrayLike, xi: ArrayLike, goal: ArrayLike, alpha: float, beta: float) -> NDArray[np.float64]:
    """One tick of the point-attractor DS (Eq. 9, 12, 14, 16): ``v + α(−v + β(goal − ξ))``."""
    v = np.asarray(v, dtype=float)
    return v + alpha * (-v + beta * (np.asarray(goal, dtype=float) - np.asarray(xi, dtype=float)))


def gamma(k: float, T: int, gamma0: float) -> float:
    """Modulation factor γ_k = γ0 · (max(T − k, 0) / T)² (the paper's misprinted formula, corrected); k is
    the tick or, with the phase clock, the phase s."""
    r = max(T - k, 0) / T
    return float(gamma0 * (r * r))


@dataclass(frozen=True)
class TickInput:
    """What a mode's tick reads (numerics.md §5; d = m + n outputs, [x; θ] order)."""

    mean: NDArray[np.float64]  # (d,) the GMR mean ξ̇^o(τ)
    xi: NDArray[np.float64]  # (d,) the measured state ξ*_k = [FK(θ*_k); θ*_k]
    g1: NDArray[np.float64]  # (d,) the goal of the unmodulated replay, ξ̄_T
    g2: NDArray[np.float64]  # (d,) the goal of the reaching DS
    v_s2: NDArray[np.float64]  # (d,) v^s2 before the tick
    alpha: float  # α scaled to the model's T
    beta: float  # β scaled to the model's T
    s: float  # the clock: tick k (time) or phase s (phase) of this tick
    ds: float  # Δs of this tick (1 with the time clock)
    T: int  # the model's T
    gamma0: float  # γ0 in use


@dataclass(frozen=True)
class ModeStates:
    """The states a mode carries besides v^s2: the unmodulated replay s1 (ξ^s1, v^s1) and the integrated
    generalised path (ξ^o, ξ̇^o_prev). reset(): ξ^s1 = ξ^o = ξ̄_0, v^s1 = ξ̇^o_prev = 0. A mode that uses only
    some of them returns the others unchanged."""

    xi_s1: NDArray[np.float64]
    v_s1: NDArray[np.float64]
    xi_o: NDArray[np.float64]
    xdo_prev: NDArray[np.float64]


@dataclass(frozen=True)
class ModeStep:
    """What a mode's tick gives: e, v^s2 after the tick, ξ̇^d for Eq. 21, the γ reported and the mode's
    states after the tick."""

    e: NDArray[np.float64]
    v_s2: NDArray[np.float64]
    xi_dot_d: NDArray[np.float64]
    gamma: float
    states: ModeStates


TickFunction = Callable[[TickInput, ModeStates], ModeStep]


@dataclass(frozen=True)
class ModulationMode:
    """One modulation mode. ``code`` is its blob code (0..MAX_CODE; docs/blob-format.md: bit 0 of the flags
    is the code's lowest bit, flag bits 4–7 the others). ``uses_gamma``: γ0 and the reported γ mean something
    (plots and tables show γ only then). ``training_input``: the GMM input the mode needs from training
    (``"time"``: v = [t, ξ̇], numerics.md §1; ``"state"``: the time GMM and the learnt field of the state,
    numerics.md §9, which replaces the tick's steps 1–6a)."""

    name: str
    code: int
    tick: TickFunction
    uses_gamma: bool = False
    training_input: str = "time"
    summary: str = ""


#: Largest blob code (flag bit 0 and bits 4–7: five bits).
MAX_CODE = 31


# ---- the two shipped modes (numerics.md §5 steps 2–5) ----------------------------------------------------
def _velocity_tick(t: TickInput, st: ModeStates) -> ModeStep:
    """The paper's modulation: e = ξ̇^o − v^s1; s1 advanced by Δs; ξ̇^d = v^s2 + γ e."""
    e = t.mean - st.v_s1
    v_s1 = ds_update(st.v_s1, st.xi_s1, t.g1, t.ds * t.alpha, t.beta)
    xi_s1 = st.xi_s1 + t.ds * v_s1
    v_s2 = ds_update(t.v_s2, t.xi, t.g2, t.alpha, t.beta)
    gam = gamma(t.s, t.T, t.gamma0)
    return ModeStep(e=e, v_s2=v_s2, xi_dot_d=v_s2 + gam * e, gamma=gam,
                    states=ModeStates(xi_s1=xi_s1, v_s1=v_s1, xi_o=st.xi_o, xdo_prev=st.xdo_prev))


def _acceleration_tick(t: TickInput, st: ModeStates) -> ModeStep:
    """The path's residual as an acceleration while s < T; ξ̇^d = v^s2; γ reported as 0."""
    xi_o, xdo_prev = st.xi_o, st.xdo_prev
    if t.s < t.T:
        # full α, not Δs·α: the term cancels the reaching DS's own step below, which runs every
        # tick, so a held arm keeps v^s2 at the path's velocity (numerics.md §5, the phase clock)
        e = (t.mean - xdo_prev) - t.alpha * (-xdo_prev + t.beta * (t.g1 - xi_o))
        xi_o = xi_o + t.ds * t.mean
        xdo_prev = t.mean.copy()
    else:
        e = np.zeros(t.mean.shape[0])
    v_s2 = ds_update(t.v_s2, t.xi, t.g2, t.alpha, t.beta) + e
    return ModeStep(e=e, v_s2=v_s2, xi_dot_d=v_s2, gamma=0.0,
                    states=ModeStates(xi_s1=st.xi_s1, v_s1=st.v_s1, xi_o=xi_o, xdo_prev=xdo_prev))


def _autonomous_tick(t: TickInput, st: ModeStates) -> ModeStep:
    """The autonomous mode has no steps 2–5: the controller replaces steps 1–6a by the learnt field of the
    state (numerics.md §9, :func:`dsmod.core.autonomous.autonomous_step`); this entry reports e = 0, γ = 0,
    ξ̇^d = the field's step (given as ``mean``) and leaves every state unchanged."""
    return ModeStep(e=np.zeros(t.mean.shape[0]), v_s2=t.v_s2, xi_dot_d=t.mean.copy(), gamma=0.0, states=st)


VELOCITY = ModulationMode("velocity", 0, _velocity_tick, uses_gamma=True,
                          summary="the paper's: ξ̇^d = v^s2 + γ (ξ̇^o − v^s1)")
ACCELERATION = ModulationMode("acceleration", 1, _acceleration_tick,
                              summary="the generalised path's residual as an acceleration of v^s2")
AUTONOMOUS = ModulationMode("autonomous", 2, _autonomous_tick, training_input="state",
                            summary="a learnt time-invariant field of the state, stable by construction")
#: The shipped modes, in code order (the first is the default of training and export).
BUILTIN: tuple[ModulationMode, ...] = (VELOCITY, ACCELERATION, AUTONOMOUS)

_MODES: dict[str, ModulationMode] = {m.name: m for m in BUILTIN}


# ---- the registry ----------------------------------------------------------------------------------------
def names() -> tuple[str, ...]:
    """The registered modes' names, in code order (the CLI's ``--modulation`` choices)."""
    return tuple(m.name for m in sorted(_MODES.values(), key=lambda m: m.code))


def is_known(name: object) -> bool:
    return isinstance(name, str) and name in _MODES


def get(name: str) -> ModulationMode:
    """The mode called ``name``; ValueError naming the known ones otherwise."""
    if not is_known(name):
        raise ValueError(f"modulation must be one of {', '.join(names())}, got {name!r}")
    return _MODES[name]


def by_code(code: int) -> ModulationMode | None:
    """The mode with blob code ``code``, None when no mode has it."""
    return next((m for m in _MODES.values() if m.code == code), None)


def register(mode: ModulationMode) -> None:
    """Add ``mode``. ValueError if its name or code is taken or the code is outside 0..MAX_CODE."""
    if not (isinstance(mode.name, str) and mode.name.isidentifier()):
        raise ValueError(f"a mode's name is an identifier, got {mode.name!r}")
    if not 0 <= mode.code <= MAX_CODE:
        raise ValueError(f"a mode's code is in 0..{MAX_CODE}, got {mode.code}")
    if mode.name in _MODES:
        raise ValueError(f"modulation {mode.name!r} is registered already")
    other = by_code(mode.code)
    if other is not None:
        raise ValueError(f"code {mode.code} is the code of {other.name!r}")
    _MODES[mode.name] = mode


def unregister(name: str) -> None:
    """Remove a mode added with :func:`register` (the shipped ones stay)."""
    if any(m.name == name for m in BUILTIN):
        raise ValueError(f"{name!r} is a shipped mode")
    _MODES.pop(name, None)


@contextlib.contextmanager
def registered(mode: ModulationMode) -> Iterator[ModulationMode]:
    """``with registered(mode):`` — the mode is known inside the block only."""
    register(mode)
    try:
        yield mode
    finally:
        unregister(mode.name)
