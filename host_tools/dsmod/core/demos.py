"""Demonstrations: a dataclass and loaders for CSV folders, single CSV files, ``.npz`` archives and LCM logs.

Formats
-------
CSV
    One demonstration per file, a header line ``t,q0,...,q{n-1}`` optionally followed by
    ``x0,...,x{m-1}``, then one row per sample (t in seconds, θ in radians, x in metres). A folder is read
    file by file in sorted name order (``*.csv`` only, not recursive).
NPZ
    Keys ``t_0, theta_0[, x_0], t_1, theta_1[, x_1], ...`` (numbered from 0 without gaps): ``t_i`` of shape
    (L,), ``theta_i`` (L, n), ``x_i`` (L, m). ``save_demos_npz`` writes this layout.
LCM log
    A file ending in ``.lcmlog`` or starting with LCM's log magic, holding ``dsm.joint_state_t`` messages on
    channel ``DSM_JOINT_STATE`` (t = utime·1e-6, θ = position[:num_joints]). ``dsm.demo_marker_t`` messages
    on ``DSM_DEMO_MARKER`` (EVENT_BEGIN / EVENT_END) cut it into demonstrations; without markers the whole
    log is one demonstration. A truncated final event is dropped with a warning; complete events are kept. A
    demonstration whose END marker is missing (the recording was interrupted) is not used, with a warning
    naming it: a partial movement would distort the time normalisation.

Every problem in the input raises ``ValueError`` with one line naming the file and the problem.
"""

from __future__ import annotations

import os
import struct
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .robot import Robot, load_robot

__all__ = [
    "Demonstration",
    "load_demos",
    "save_demos_csv",
    "save_demos_npz",
    "MIN_SAMPLES",
    "LCM_LOG_MAGIC",
    "JOINT_STATE_CHANNEL",
    "DEMO_MARKER_CHANNEL",
]

MIN_SAMPLES = 3  # fewer samples cannot describe a movement (start, middle, end)
LCM_LOG_MAGIC = 0xEDA1DA01
JOINT_STATE_CHANNEL = "DSM_JOINT_STATE"
DEMO_MARKER_CHANNEL = "DSM_DEMO_MARKER"


@dataclass(eq=False)
class Demonstration:
    """One demonstration: times t (L,) [s], joint angles theta (L, n), optional task positions x (L, m)."""

    t: NDArray[np.float64]
    theta: NDArray[np.float64]
    x: NDArray[np.float64] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        th = np.asarray(self.theta, dtype=float)
        self.theta = th.reshape(-1, 1) if th.ndim == 1 else th
        if self.x is not None:
            x = np.asarray(self.x, dtype=float)
            self.x = x.reshape(-1, 1) if x.ndim == 1 else x
            if self.x.shape[1] == 0:
                self.x = None
        self.validate()

    @property
    def n(self) -> int:
        return int(self.theta.shape[1])

    @property
    def m(self) -> int:
        return 0 if self.x is None else int(self.x.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def validate(self) -> None:
        """Raise ValueError (one line, naming the source) if the demonstration is unusable."""
        where = self.source or "demonstration"
        length = self.t.shape[0]
        if self.theta.ndim != 2 or self.theta.shape[0] != length or self.theta.shape[1] == 0:
            raise ValueError(f"{where}: theta has shape {self.theta.shape}, expected ({length}, n>=1)")
        if self.x is not None and (self.x.ndim != 2 or self.x.shape[0] != length):
            raise ValueError(f"{where}: x has shape {self.x.shape}, expected ({length}, m)")
        if length < MIN_SAMPLES:
            raise ValueError(f"{where}: only {length} samples, at least {MIN_SAMPLES} are needed")
        for name, arr in (("t", self.t), ("theta", self.theta), ("x", self.x)):
            if arr is not None and not np.all(np.isfinite(arr)):
                bad = np.argwhere(~np.isfinite(np.atleast_2d(arr.T).T))[0]
                raise ValueError(f"{where}: non-finite value (NaN or inf) in {name} at sample {int(bad[0])}")
        dt = np.diff(self.t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0])
            raise ValueError(f"{where}: time is not strictly increasing at sample {i + 1} "
                             f"(t={self.t[i]:g} then {self.t[i + 1]:g})")

    def with_fk(self, robot: Robot) -> Demonstration:
        """A copy whose x is FK(theta) for ``robot``."""
        if robot.n_joints != self.n:
            raise ValueError(f"{self.source or 'demonstration'}: {self.n} joints, robot {robot.name!r} "
                             f"has {robot.n_joints}")
        return Demonstration(self.t.copy(), self.theta.copy(), robot.fk(self.theta), source=self.source)


# ---- CSV ---------------------------------------------------------------------------------------------
def _parse_header(path: Path, line: str) -> tuple[int, int]:
    cols = [c.strip() for c in line.strip().split(",")]
    if not cols or cols[0] != "t":
        raise ValueError(f"{path}: header must start with 't' (got {line.strip()[:60]!r})")
    q = [c for c in cols[1:] if c.startswith("q")]
    x = [c for c in cols[1:] if c.startswith("x")]
    n, m = len(q), len(x)
    expected = ["t"] + [f"q{i}" for i in range(n)] + [f"x{i}" for i in range(m)]
    if n == 0 or cols != expected:
        raise ValueError(f"{path}: header must be t,q0..q{{n-1}}[,x0..x{{m-1}}] (got {line.strip()[:60]!r})")
    return n, m


def _read_csv(path: Path) -> Demonstration:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise ValueError(f"{path}: empty file")
    n, m = _parse_header(path, lines[0])
    width = 1 + n + m
    rows = np.empty((len(lines) - 1, width))
    for i, line in enumerate(lines[1:]):
        fields = line.split(",")
        if len(fields) != width:
            raise ValueError(f"{path}: line {i + 2} has {len(fields)} columns, the header has {width}")
        try:
            rows[i] = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise ValueError(f"{path}: line {i + 2}: {bad.strip()[:30]!r} is not a number") from None
    return _make(path, rows[:, 0], rows[:, 1 : 1 + n], rows[:, 1 + n :] if m else None, lineoffset=2)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _make(path: Path | str, t: ArrayLike, theta: ArrayLike, x: ArrayLike | None, lineoffset: int = 0,
          label: str = "") -> Demonstration:
    """Build a Demonstration, rewording its validation error with the file (and CSV line) in it."""
    src = f"{path}{label}"
    try:
        return Demonstration(np.asarray(t, dtype=np.float64), np.asarray(theta, dtype=np.float64),
                             None if x is None else np.asarray(x, dtype=np.float64), source=src)
    except ValueError as exc:
        msg = str(exc)
        if lineoffset and " at sample " in msg:
            head, tail = msg.rsplit(" at sample ", 1)
            num = tail.split(" ")[0]
            if num.isdigit():
                msg = f"{head} at line {int(num) + lineoffset}" + tail[len(num):]
        raise ValueError(msg) from None


def save_demos_csv(demos: Sequence[Demonstration], folder: str | Path, prefix: str = "demo",
                   fmt: str = "%.6g") -> list[Path]:
    """Write one CSV per demonstration (``{prefix}_{i:02d}.csv``) into ``folder``; returns the paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, d in enumerate(demos):
        cols = ["t"] + [f"q{j}" for j in range(d.n)] + [f"x{j}" for j in range(d.m)]
        data = np.column_stack([d.t, d.theta] + ([d.x] if d.x is not None else []))
        p = out / f"{prefix}_{i:02d}.csv"
        np.savetxt(p, data, fmt=fmt, delimiter=",", header=",".join(cols), comments="")
        paths.append(p)
    return paths


# ---- NPZ ---------------------------------------------------------------------------------------------
def save_demos_npz(demos: Sequence[Demonstration], path: str | Path) -> None:
    """Write ``t_i, theta_i[, x_i]`` for i = 0..M−1 into one ``.npz``."""
    arrays: dict[str, NDArray[np.float64]] = {}
    for i, d in enumerate(demos):
        arrays[f"t_{i}"] = d.t
        arrays[f"theta_{i}"] = d.theta
        if d.x is not None:
            arrays[f"x_{i}"] = d.x
    with open(path, "wb") as fh:
        # the stub lets a keyword array land on allow_pickle: bool; the keys are t_i, theta_i, x_i only
        np.savez(fh, **arrays)  # type: ignore[arg-type]


def _read_npz(path: Path) -> list[Demonstration]:
    try:
        z = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise ValueError(f"{path}: not a readable .npz archive ({exc})") from None
    with z:
        keys = set(z.files)
        demos = []
        i = 0
        while f"t_{i}" in keys:
            if f"theta_{i}" not in keys:
                raise ValueError(f"{path}: key t_{i} without theta_{i}")
            try:
                t = np.asarray(z[f"t_{i}"], dtype=float)
                th = np.asarray(z[f"theta_{i}"], dtype=float)
                x = np.asarray(z[f"x_{i}"], dtype=float) if f"x_{i}" in keys else None
            except (ValueError, TypeError):
                raise ValueError(f"{path}: demonstration {i} holds non-numeric arrays") from None
            if t.ndim != 1:
                raise ValueError(f"{path}: t_{i} has shape {t.shape}, expected (L,)")
            demos.append(_make(path, t, th, x, label=f"[{i}]"))
            i += 1
        known = {f"{p}_{j}" for j in range(i) for p in ("t", "theta", "x")}
        extra = sorted(keys - known)
        if extra:
            raise ValueError(f"{path}: unexpected key {extra[0]!r} (keys: t_i, theta_i[, x_i])")
        if not demos:
            raise ValueError(f"{path}: no demonstrations (expected keys t_0, theta_0[, x_0], ...)")
    return demos


# ---- LCM log -----------------------------------------------------------------------------------------
def _is_lcm_log(path: Path) -> bool:
    if path.suffix == ".lcmlog":
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError:
        return False
    return len(head) == 4 and struct.unpack(">I", head)[0] == LCM_LOG_MAGIC


def _scan_lcm_log(path: Path) -> tuple[list[tuple[str, bytes]], str | None]:
    """Complete events (channel, data) of an LCM log, and a description of a truncated tail if any.

    The event layout (magic u32, event number i64, timestamp i64, channel length u32, data length u32,
    channel, data; big-endian) is LCM's; lcm.EventLog reads the file, and this scan first checks how much of
    it is complete so that a truncated recording keeps every whole event.
    """
    raw = path.read_bytes()
    good_end = 0
    pos = 0
    problem = None
    while pos < len(raw):
        if len(raw) - pos < 28:
            problem = f"truncated event header at byte {pos}"
            break
        magic, _num, _ts, clen, dlen = struct.unpack_from(">IqqII", raw, pos)
        if magic != LCM_LOG_MAGIC:
            if pos == 0:
                raise ValueError(f"{path}: not an LCM log (bad magic)")
            problem = f"bad event magic at byte {pos}"
            break
        end = pos + 28 + clen + dlen
        if end > len(raw):
            problem = f"truncated event at byte {pos}"
            break
        pos = good_end = end
    if good_end == 0 and problem is not None:
        raise ValueError(f"{path}: LCM log has no complete event ({problem})")
    events = _read_events(path, raw[:good_end])
    return events, problem


def _read_events(path: Path, raw: bytes) -> list[tuple[str, bytes]]:
    """Read complete events with lcm.EventLog (from a temporary copy when the file had a truncated tail)."""
    import os
    import tempfile

    import lcm

    if len(raw) == path.stat().st_size:
        src = str(path)
        tmp = None
    else:
        fd, tmp = tempfile.mkstemp(suffix=".lcmlog")
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        src = tmp
    try:
        log = lcm.EventLog(src, "r")
        events = []
        try:
            for ev in log:
                events.append((ev.channel, bytes(ev.data)))
        finally:
            log.close()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read LCM log ({exc})") from None
    finally:
        if tmp is not None:
            os.unlink(tmp)
    return events


def _incomplete(path: Path, index: int, n_samples: int, why: str) -> None:
    warnings.warn(f"{path}: demonstration {index} ({n_samples} samples) is incomplete, {why}: not used",
                  stacklevel=4)


def _read_lcm(path: Path, channel: str, marker_channel: str) -> list[Demonstration]:
    from dsm import demo_marker_t, joint_state_t  # generated by lcm-gen into host_tools/dsm

    events, problem = _scan_lcm_log(path)
    if problem is not None:
        warnings.warn(f"{path}: {problem}; keeping the {len(events)} complete events", stacklevel=3)
    segments: list[list[tuple[float, NDArray[np.float64]]]] = []
    current: list[tuple[float, NDArray[np.float64]]] | None = None
    saw_marker = False
    dropped = 0
    whole: list[tuple[float, NDArray[np.float64]]] = []
    for ch, data in events:
        if ch == channel:
            try:
                msg = joint_state_t.decode(data)
            except (ValueError, struct.error):
                raise ValueError(f"{path}: a message on {channel} is not a dsm.joint_state_t") from None
            nj = int(msg.num_joints)
            if not 1 <= nj <= len(msg.position):
                raise ValueError(f"{path}: joint state with num_joints = {nj}")
            sample = (msg.utime * 1e-6, np.array(msg.position[:nj], dtype=float))
            whole.append(sample)
            if current is not None:
                current.append(sample)
        elif ch == marker_channel:
            try:
                mk = demo_marker_t.decode(data)
            except (ValueError, struct.error):
                raise ValueError(f"{path}: a message on {marker_channel} is not a demo_marker_t") from None
            saw_marker = True
            if mk.event == demo_marker_t.EVENT_BEGIN:
                if current:
                    _incomplete(path, len(segments) + dropped, len(current), "a new BEGIN before its END")
                    dropped += 1
                current = []
            elif mk.event == demo_marker_t.EVENT_END:
                if current is not None:
                    segments.append(current)
                current = None
            else:
                raise ValueError(f"{path}: demo marker with unknown event {mk.event}")
    if current:  # a BEGIN without END: the recording stopped mid-demonstration
        _incomplete(path, len(segments) + dropped, len(current), "no END marker (recording interrupted)")
    if not saw_marker:
        segments = [whole]
    segments = [s for s in segments if s] if saw_marker else segments
    if not segments or not segments[0]:
        raise ValueError(f"{path}: no dsm.joint_state_t messages on channel {channel!r}")
    demos = []
    for i, seg in enumerate(segments):
        label = f"[segment {i}]" if saw_marker else ""
        counts = {s[1].shape[0] for s in seg}
        if len(counts) > 1:
            raise ValueError(f"{path}{label}: joint count changes inside a demonstration ({sorted(counts)})")
        t = np.array([s[0] for s in seg])
        theta = np.stack([s[1] for s in seg])
        demos.append(_make(path, t, theta, None, label=label))
    return demos


# ---- entry point -------------------------------------------------------------------------------------
def _load_one(path: Path, channel: str, marker_channel: str) -> list[Demonstration]:
    if not path.exists():
        raise ValueError(f"{path}: no such file or folder")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() == ".csv")
        if not files:
            subs = sorted(p.name for p in path.iterdir() if p.is_dir())
            hint = f" (sub-folders: {', '.join(subs)})" if subs else ""
            raise ValueError(f"{path}: folder holds no .csv demonstrations{hint}")
        return [_read_csv(f) for f in files]
    if path.suffix.lower() == ".npz":
        return _read_npz(path)
    if _is_lcm_log(path):
        return _read_lcm(path, channel, marker_channel)
    if path.suffix.lower() == ".csv":
        return [_read_csv(path)]
    raise ValueError(f"{path}: unknown demonstration format (expected a folder, .csv, .npz or an LCM log)")


def load_demos(
    path_or_paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    robot: Robot | str | None = None,
    channel: str = JOINT_STATE_CHANNEL,
    marker_channel: str = DEMO_MARKER_CHANNEL,
) -> list[Demonstration]:
    """Load demonstrations from one or several folders / files (see the module docstring for formats).

    With ``robot`` (a :class:`Robot` or a name such as ``"hoap2"``), x = robot.fk(theta) replaces any x in
    the files. All demonstrations must have the same number of joints (and of task dimensions).
    """
    paths = [path_or_paths] if isinstance(path_or_paths, (str, os.PathLike)) else list(path_or_paths)
    if not paths:
        raise ValueError("no demonstration files given")
    demos: list[Demonstration] = []
    for p in paths:
        demos.extend(_load_one(Path(p), channel, marker_channel))
    first = demos[0]
    for d in demos[1:]:
        if d.n != first.n:
            raise ValueError(f"{d.source}: {d.n} joints, but {first.source} has {first.n}")
        if d.m != first.m:
            raise ValueError(f"{d.source}: {d.m} task columns (x), but {first.source} has {first.m}")
    if robot is not None:
        rob = load_robot(robot)
        demos = [d.with_fk(rob) for d in demos]
    return demos

