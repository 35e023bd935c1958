"""The command-line grammar of scheduled events, one parser for ``dsmod reproduce`` and ``dsmod sim``.

An event is ``TICK:BODY``: TICK, a decimal integer, is the controller tick the event applies before (0 or more;
``dsmod sim`` counts from 1, its first tick). The body depends on the option::

    --perturb  TICK:D0,D1,...            add D0 rad to joint 0, D1 to joint 1, ... (joints not given: 0)
               TICK:J=D,J=D,...          add D to joint J (J: the joint's index or name)
               either of them @SECONDS   the push spread over SECONDS (the LCM loop only)
               TICK:hold@SECONDS         hold every joint where it is for SECONDS (the LCM loop only)
    --switch   TICK:x=X,Y,Z              new end-effector target
               TICK:X,Y,Z                the same (x is the default)
               TICK:theta=T0,T1,...      new joint target (the ideal plant only)
               TICK:x=X,Y,Z:theta=...    both
    --hold     TICK:COUNT                the plant stays where it is for COUNT ticks (the ideal plant only)

Numbers are comma-separated and finite; empty items (``60:0.1,``) are ignored. Every error is a ValueError
with one line that names the option.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = [
    "PerturbEvent",
    "parse_hold",
    "parse_perturb",
    "parse_switch",
    "parse_vector",
    "split_tick",
]


def parse_vector(text: str, size: int | None = None, what: str = "vector") -> tuple[float, ...]:
    """'a,b,c' → (a, b, c): finite numbers, empty items ignored, ``size`` of them if given; ValueError with
    the problem otherwise."""
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip() != "")
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ValueError(f"{what}: no numbers in {text!r}")
    if size is not None and len(vals) != size:
        raise ValueError(f"{what}: expected {size} numbers, got {len(vals)} in {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: numbers must be finite, got {text!r}")
    return vals


def split_tick(text: str, what: str, first: int = 0) -> tuple[int, str]:
    """'TICK:BODY' → (TICK, BODY), TICK an integer >= ``first`` and BODY not empty."""
    head, sep, rest = text.partition(":")
    if not sep or not rest.strip():
        raise ValueError(f"{what}: expected TICK:..., got {text!r}")
    try:
        tick = int(head)
    except ValueError:
        raise ValueError(f"{what}: tick must be an integer, got {head!r}") from None
    if tick < first:
        raise ValueError(f"{what}: tick must be >= {first}, got {tick}")
    return tick, rest


@dataclass(frozen=True)
class PerturbEvent:
    """A parsed ``--perturb``: joint offsets in rad by joint index (``hold``: none, every joint held), and the
    duration in seconds (0: added at once)."""

    tick: int
    offsets: dict[int, float] = field(default_factory=dict)
    duration: float = 0.0
    hold: bool = False

    def vector(self, n: int) -> list[float]:
        """The offsets as n joint values (0 where none is given)."""
        out = [0.0] * n
        for j, d in self.offsets.items():
            out[j] = d
        return out


def _seconds(text: str, what: str, positive: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: expected @SECONDS, got {text!r}") from None
    if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{what}: the duration must be a finite number of seconds {'>' if positive else '>='} 0, "
                         f"got {text!r}")
    return value


def parse_perturb(text: str, joint_names: Sequence[str] = (), n_joints: int | None = None, first: int = 0,
                  what: str = "--perturb") -> PerturbEvent:
    """``TICK:D0,D1,...[@SECONDS]``, ``TICK:J=D,...[@SECONDS]`` or ``TICK:hold@SECONDS`` (module docstring).
    ``joint_names`` are the names J may take; ``n_joints`` (if given) bounds the indices and the number of
    positional offsets."""
    tick, rest = split_tick(text, what, first)
    body, at, dur = rest.partition("@")
    if body.strip() == "hold":
        if not at:
            raise ValueError(f"{what}: hold needs @SECONDS, got {text!r}")
        return PerturbEvent(tick, {}, _seconds(dur, what, positive=True), hold=True)
    duration = _seconds(dur, what, positive=False) if at else 0.0
    offsets: dict[int, float] = {}
    names = list(joint_names)
    if "=" not in body:
        vals = parse_vector(body, None, what)
        if n_joints is not None and len(vals) > n_joints:
            raise ValueError(f"{what}: {len(vals)} offsets for {n_joints} joints in {text!r}")
        return PerturbEvent(tick, dict(enumerate(vals)), duration)
    for item in body.split(","):
        if item.strip() == "":
            continue
        joint, sep, delta = item.partition("=")
        if not sep:
            raise ValueError(f"{what}: expected joint=delta, got {item!r} (all joints by name or index, or "
                             "all offsets in joint order)")
        joint = joint.strip()
        if joint.lstrip("-").isdigit():
            j = int(joint)
        elif joint in names:
            j = names.index(joint)
        else:
            known = f" (index or one of {', '.join(names)})" if names else " (a joint index)"
            raise ValueError(f"{what}: unknown joint {joint!r}{known}")
        if j < 0 or (n_joints is not None and j >= n_joints):
            bound = f"0..{n_joints - 1}" if n_joints is not None else ">= 0"
            raise ValueError(f"{what}: joint index {j} out of range {bound}")
        try:
            offsets[j] = float(delta)
        except ValueError:
            raise ValueError(f"{what}: delta must be a number, got {delta!r}") from None
        if not math.isfinite(offsets[j]):
            raise ValueError(f"{what}: delta must be finite, got {delta!r}")
    return PerturbEvent(tick, offsets, duration)


def parse_switch(text: str, first: int = 0, what: str = "--switch") -> tuple[int, dict[str, tuple[float, ...]]]:
    """``TICK:x=X,Y,Z``, ``TICK:X,Y,Z``, ``TICK:theta=...`` or both targets (module docstring) → (TICK,
    {"x": ..., "theta": ...} with the targets given)."""
    tick, rest = split_tick(text, what, first)
    goal: dict[str, tuple[float, ...]] = {}
    for part in rest.split(":"):
        key, sep, val = part.partition("=")
        key = key.strip() if sep else "x"
        val = val if sep else part
        if key not in ("x", "theta"):
            raise ValueError(f"{what}: expected TICK:x=a,b,c and/or :theta=a,b,..., got {text!r}")
        if key in goal:
            raise ValueError(f"{what}: {key} given twice in {text!r}")
        goal[key] = parse_vector(val, None, f"{what} {key}")
    return tick, goal


def parse_hold(text: str, first: int = 0, what: str = "--hold") -> tuple[int, int]:
    """``TICK:COUNT`` → (TICK, COUNT), COUNT ticks >= 0."""
    tick, rest = split_tick(text, what, first)
    try:
        count = int(rest)
    except ValueError:
        raise ValueError(f"{what}: expected TICK:COUNT (ticks), got {text!r}") from None
    if count < 0:
        raise ValueError(f"{what}: the tick count must be >= 0, got {count}")
    return tick, count
