"""The motor repertoire from the host (docs/repertoire.md): the skills of one run (a name and a blob, a model
file or demonstrations each), a sequence of steps the controller node runs by itself from one
``dsm.sequence_t``, and what a sequence run ends with.

A :class:`Step` is (skill, goal x, condition to move on, timeout in ticks, tolerance, gripper action). The
command-line form (``dsmod sim --sequence``) is ``SKILL@X,Y,Z:UNTIL[=TOL]:TIMEOUT[:GRIPPER]``, steps separated
by ``;`` (or a JSON file: a list of objects with the fields of :class:`Step`); UNTIL is ``grasped``,
``at_goal``, ``settled`` or ``timeout``, GRIPPER ``keep`` (default), ``close`` or ``open``. :data:`CHAIN` is the
shipped chain grasp → lift-and-place → retreat, :func:`chain_skills` its skills' demonstrations.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ..core.paths import REPO

__all__ = [
    "CHAIN",
    "CHAIN_SKILLS",
    "GRIPPER",
    "MAX_SKILLS",
    "MAX_STEPS",
    "SETTLE_SPEED",
    "SETTLE_TICKS",
    "UNTIL",
    "Step",
    "chain",
    "chain_skills",
    "parse_sequence",
    "parse_skill",
    "parse_step",
    "place_of",
    "sequence_max_ticks",
    "sequence_message",
    "table_scene",
]

UNTIL = {"timeout": 0, "at_goal": 1, "grasped": 2, "settled": 3}  # sequence_t.UNTIL_*
#: "settled" (the node's NODE_SETTLE_TICKS and NODE_SETTLE_SPEED, firmware/desktop/node_repertoire.h): the hand
#: within the step's tolerance of its goal and still — every coordinate of the measured hand (a joint-only
#: model: every joint) moved at most SETTLE_SPEED × the model's tick since the tick before — on SETTLE_TICKS
#: consecutive ticks of the step
SETTLE_TICKS = 20
SETTLE_SPEED = 0.005  # m/s (rad/s for a joint-only model)
GRIPPER = {"keep": 0, "close": 1, "open": 2}  # sequence_t.GRIPPER_*
MAX_STEPS = 16  # sequence_t.MAX
MAX_SKILLS = 4  # NODE_MAX_SKILLS of firmware/desktop/node_repertoire.h (the first skill included)
NAME_LEN = 16


def _check_name(name: str, what: str, empty: bool = False) -> None:
    if name == "" and empty:
        return
    if not (1 <= len(name.encode()) <= NAME_LEN and all("!" <= c <= "~" and c != "=" for c in name)):
        raise ValueError(f"{what}: a skill name is 1..{NAME_LEN} printable characters without '=' or spaces, "
                         f"got {name!r}")


@dataclass(frozen=True)
class Step:
    """One step of a sequence: run ``skill`` ("" = the skill in use) toward the hand goal ``x`` until
    ``until`` holds ("grasped": the joint server's grasp flag; "at_goal": the hand within ``tolerance`` m of
    ``x``, per coordinate; "settled": the hand within ``tolerance`` of ``x`` and still, below
    :data:`SETTLE_SPEED`, for :data:`SETTLE_TICKS` ticks in a row; "timeout": ``timeout_ticks`` ticks), at
    most ``timeout_ticks`` ticks (a condition that has not held by then fails the sequence); ``gripper`` acts
    when the step starts."""

    skill: str
    x: tuple[float, ...]
    until: str = "timeout"
    timeout_ticks: int = 500
    tolerance: float = 0.005
    gripper: str = "keep"

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", tuple(float(v) for v in self.x))
        object.__setattr__(self, "timeout_ticks", int(self.timeout_ticks))
        object.__setattr__(self, "tolerance", float(self.tolerance))
        _check_name(self.skill, "sequence step", empty=True)
        if len(self.x) not in (3, 6) or not all(math.isfinite(v) for v in self.x):
            raise ValueError(f"sequence step {self.skill!r}: the goal needs 3 (or 6) finite numbers, got {self.x}")
        if self.until not in UNTIL:
            raise ValueError(f"sequence step {self.skill!r}: until must be one of {', '.join(UNTIL)}, "
                             f"got {self.until!r}")
        if self.timeout_ticks < 1:
            raise ValueError(f"sequence step {self.skill!r}: timeout must be at least 1 tick (a step without one "
                             f"could wait for ever), got {self.timeout_ticks}")
        if self.until in ("at_goal", "settled") and not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"sequence step {self.skill!r}: {self.until} needs a tolerance > 0, got "
                             f"{self.tolerance:g}")
        if self.gripper not in GRIPPER:
            raise ValueError(f"sequence step {self.skill!r}: gripper must be one of {', '.join(GRIPPER)}, "
                             f"got {self.gripper!r}")

    def spec(self) -> str:
        """The command-line form."""
        tol = f"={self.tolerance!r}" if self.until in ("at_goal", "settled") else ""
        grip = "" if self.gripper == "keep" else f":{self.gripper}"
        return f"{self.skill}@{','.join(repr(v) for v in self.x)}:{self.until}{tol}:{self.timeout_ticks}{grip}"


def parse_step(text: str) -> Step:
    """``SKILL@X,Y,Z:UNTIL[=TOL]:TIMEOUT[:GRIPPER]`` (ValueError, one line, naming what is wrong)."""
    what = f"--sequence step {text!r}"
    skill, at, rest = text.strip().partition("@")
    parts = rest.split(":")
    if not at or len(parts) not in (3, 4):
        raise ValueError(f"{what}: expected SKILL@X,Y,Z:UNTIL[=TOL]:TIMEOUT[:GRIPPER]")
    try:
        x = tuple(float(v) for v in parts[0].split(","))
        until, eq, tol = parts[1].partition("=")
        timeout = int(parts[2])
        tolerance = float(tol) if eq else 0.005
    except ValueError:
        raise ValueError(f"{what}: expected numbers in SKILL@X,Y,Z:UNTIL[=TOL]:TIMEOUT[:GRIPPER]") from None
    try:
        return Step(skill, x, until, timeout, tolerance, parts[3] if len(parts) == 4 else "keep")
    except ValueError as exc:
        raise ValueError(f"{what}: {str(exc).split(': ', 1)[-1]}") from None


def parse_sequence(text: str) -> tuple[Step, ...]:
    """Steps separated by ``;``, or a JSON file (a list of :class:`Step` fields); 1..MAX_STEPS steps."""
    path = Path(text)
    if text.endswith(".json") or ("@" not in text and path.is_file()):
        try:
            items = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"--sequence {text}: not a readable JSON list of steps ({exc})") from None
        if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
            raise ValueError(f"--sequence {text}: a JSON list of objects with the fields of a step is needed")
        try:
            steps = tuple(Step(**i) for i in items)
        except TypeError as exc:
            raise ValueError(f"--sequence {text}: {exc}") from None
    else:
        steps = tuple(parse_step(s) for s in text.split(";") if s.strip())
    if not 1 <= len(steps) <= MAX_STEPS:
        raise ValueError(f"--sequence: 1..{MAX_STEPS} steps, got {len(steps)}")
    return steps


def parse_skill(text: str) -> tuple[str, str]:
    """``NAME=PATH`` of ``--skill`` (PATH a blob, a model file or demonstrations)."""
    name, eq, path = text.partition("=")
    if not eq or not path:
        raise ValueError(f"--skill {text!r}: expected NAME=PATH")
    _check_name(name, f"--skill {text!r}")
    return name, path


def sequence_message(dsm: Any, steps: Sequence[Step], sequence_id: int, gamma0: float | None = None) -> Any:
    """The ``dsm.sequence_t`` of ``steps``, stamped now (``gamma0``: sent with every step)."""
    m = dsm.sequence_t()
    m.utime = int(time.time() * 1e6)
    m.sequence_id = int(sequence_id)
    m.num_steps = len(steps)
    m.num_x = len(steps[0].x) if steps else 0
    for k, s in enumerate(steps):
        raw = list(s.skill.encode())
        m.skill[k] = raw + [0] * (NAME_LEN - len(raw))
        m.has_x[k] = 1
        m.x[k] = list(s.x) + [0.0] * (6 - len(s.x))
        m.until[k] = UNTIL[s.until]
        m.timeout_ticks[k] = s.timeout_ticks
        m.tolerance[k] = s.tolerance
        m.gripper[k] = GRIPPER[s.gripper]
        if gamma0 is not None:
            m.has_gamma0[k] = 1
            m.gamma0[k] = float(gamma0)
    return m


def sequence_max_ticks(steps: Sequence[Step], T: int) -> int:
    """A tick limit for a sequence run: every step's timeout and 2 T to come to rest after the last."""
    return sum(s.timeout_ticks for s in steps) + 2 * int(T)


def place_of(steps: Sequence[Step]) -> tuple[float, ...] | None:
    """Where the sequence sets the bucket down: the goal of the step before the first that opens the
    gripper after one that closed it (None when it never does)."""
    closed = False
    for k, s in enumerate(steps):
        if s.gripper == "close":
            closed = True
        elif s.gripper == "open" and closed and k > 0:
            return steps[k - 1].x
    return None


TABLE_NEAR_MARGIN = 0.0  # m: the table's edge toward the robot this far in front of the bucket's wall


def table_scene(spec: Any) -> Any:
    """The physics scene (:class:`dsmod.loop.mjcf.Scene`) of a run whose sequence sets the bucket down
    (:func:`place_of`): the table under the bucket at the run's handle also holds the place (a rectangle
    holding the table's square around each), so the bucket set down at any place the chain is asked for
    stands on the table; its edge toward the robot (-x) runs under the bucket's wall where the bucket stands
    nearest the robot (the handle or the place, :data:`TABLE_NEAR_MARGIN` in front of it), no nearer, so the
    arm coming back to rest passes in front of it. None (the default scene, the square under the bucket) for
    any other run."""
    place = place_of(spec.sequence) if spec.sequence else None
    if place is None or spec.scene != "bucket":
        return None
    from .mjcf import Scene

    hx, hy, hz = (float(v) for v in spec.handle_or_default[:3])
    near = min(hx, float(place[0])) - Scene().bucket_radius - TABLE_NEAR_MARGIN
    return Scene(handle=(hx, hy, hz), yaw=float(spec.bucket_yaw), table_holds=((float(place[0]), float(place[1])),),
                 table_near=near)


# ---- the shipped chain --------------------------------------------------------------------------------
PLACE_TOL_M = 0.02  # the chain's target: the bucket placed within 2 cm of the place
UPRIGHT_TOL_RAD = math.radians(5.0)  # and upright within 5 degrees
CHAIN_SKILLS = {"grasp": "data/bucket/demos.lcmlog", "lift": "data/lift_place/demos",
                "retreat": "data/retreat/demos"}


def chain_skills() -> dict[str, Path]:
    """The shipped chain's skills: name → demonstrations in the repository."""
    return {k: REPO / v for k, v in CHAIN_SKILLS.items()}


LIFT_TICKS = 900  # the lift-and-place step's timeout: the skill's T (2.2-2.8 s demonstrated) 3.5 times over


def chain(handle: Sequence[float] = (0.10, 0.12, -0.03), place: Sequence[float] = (0.10, 0.06, -0.03),
          retreat_to: Sequence[float] | None = None) -> tuple[Step, ...]:
    """grasp → lift-and-place → retreat: grasp the handle (until the grasp flag), close the hand and carry
    the bucket to ``place`` until the hand has settled there (within :data:`PLACE_TOL_M`, the chain's own
    target, and still: on the physics plant the loaded arm comes to rest up to 15 mm short of its goal, which
    "at goal" within a few mm never accepts), at most :data:`LIFT_TICKS` ticks, open the hand and retreat to
    ``retreat_to`` (default: the hand's rest position of hoap2) for 400 ticks."""
    if retreat_to is None:
        from ..core.robot import load_robot

        rob = load_robot("hoap2")
        retreat_to = tuple(float(v) for v in rob.fk(rob.rest)[:3])
    return (Step("grasp", tuple(handle), "grasped", 900),
            Step("lift", tuple(place), "settled", LIFT_TICKS, PLACE_TOL_M, gripper="close"),
            Step("retreat", tuple(retreat_to), "timeout", 400, gripper="open"))


CHAIN = chain()


def steps_to_jsonable(steps: Sequence[Step]) -> list[dict[str, Any]]:
    return [asdict(s) for s in steps]


# ---- a run of the loop with skills and a sequence (SimSpec.skills / skill_name / sequence) -----------------
DEFAULT_SKILL_NAME = "default"  # the node's name of its --blob skill unless told (dsm_node --skill-name)


def check_spec(spec: Any) -> None:
    """ValueError (one line) unless the spec's skills and sequence can run: names valid and distinct, at most
    MAX_SKILLS skills with the first, every step's skill one of them, goals of the scene's size."""
    first = spec.skill_name or DEFAULT_SKILL_NAME
    _check_name(first, "--skill-name")
    names = [first]
    for name, path in spec.skills:
        _check_name(name, f"--skill {name}={path}")
        if name in names:
            raise ValueError(f"--skill {name}={path}: a skill of that name is there already")
        names.append(name)
    if len(names) > MAX_SKILLS:
        raise ValueError(f"--skill: at most {MAX_SKILLS} skills with the first one (the node's NODE_MAX_SKILLS), "
                         f"got {len(names)}")
    if not spec.sequence:
        return
    if len(spec.sequence) > MAX_STEPS:
        raise ValueError(f"--sequence: at most {MAX_STEPS} steps, got {len(spec.sequence)}")
    m = len(spec.goal)
    for s in spec.sequence:
        if not isinstance(s, Step):
            raise ValueError(f"--sequence: expected a Step, got {s!r}")
        if s.skill and s.skill not in names:
            raise ValueError(f"--sequence step {s.spec()!r}: no skill {s.skill!r} (the run has "
                             f"{', '.join(names)})")
        if len(s.x) != m:
            raise ValueError(f"--sequence step {s.spec()!r}: the goal needs {m} numbers for this scene")
    if spec.switch:
        raise ValueError("--sequence: the node moves the goals itself (no --switch with it)")


def prepare_skills(spec: Any, work: Path, real: str, say: Any, robot: str = "hoap2") -> Any:
    """The spec with every extra skill as a blob file: a blob as it is, a model file exported, demonstrations
    trained for ``robot`` (the scene's; the model cache's model, :func:`dsmod.loop.model_cache.cached_model`)
    and exported into ``work``."""
    from ..core.export import to_blob
    from ..core.model import Model
    from .model_cache import cached_model

    out = []
    for name, path in spec.skills:
        p = Path(path)
        if not p.exists():
            raise ValueError(f"--skill {name}={path}: no such file or folder")
        if p.is_file() and p.read_bytes()[:4] == b"DSMB":
            out.append((name, str(p.resolve())))
            continue
        if p.suffix == ".npz":
            model = Model.load(p)
        else:
            got = cached_model(p, None, robot, say)
            model = got.model if not isinstance(got.model, str) else Model.load(got.model)
        blob = work / f"skill_{name}.bin"
        blob.write_bytes(to_blob(model, real="f32" if real == "f32" else "f64"))
        say(f"skill {name}: {blob.stat().st_size} bytes ({path})")
        out.append((name, str(blob)))
    return spec.replace(skills=tuple(out))


def node_args(spec: Any) -> list[str]:
    """The node's repertoire options of the spec (none for a run of one skill: the node as before)."""
    argv: list[str] = []
    if spec.skill_name:
        argv += ["--skill-name", spec.skill_name]
    for name, path in spec.skills:
        argv += ["--skill", f"{name}={Path(path).resolve()}"]
    if spec.skills or spec.sequence:
        ch = spec.channel_map
        argv += ["--channel-sequence", ch["sequence"], "--channel-task", ch["task"], "--channel-gripper",
                 ch["gripper"]]
    return argv


class SequenceWatch:
    """What the node reports of the sequence a run sent: the tick (node command count) each step began at,
    the state, a refusal (the node's rejected_sequences grew)."""

    SEQUENCE_ID = 1

    def __init__(self, steps: Sequence[Step]) -> None:
        self.steps = tuple(steps)
        self.state = 0
        self.step = -1
        self.began: list[int] = []
        self.rejected = 0
        self.failure: str | None = None
        self.ended_at: int | None = None

    @property
    def over(self) -> bool:
        """The sequence is done or failed: the last skill runs on to rest."""
        return self.state in (2, 3)

    def on_status(self, msg: Any, commands: int) -> None:
        if not self.steps:
            return
        if int(msg.rejected_sequences) > self.rejected:
            self.rejected = int(msg.rejected_sequences)
            if self.failure is None and not self.began:
                self.failure = ("the controller node refused the sequence (its stderr says why: an unknown skill, a "
                                "goal out of bounds, a step with no way to move on)")
        if int(msg.sequence_id) != self.SEQUENCE_ID:
            return
        step = int(msg.sequence_step)
        if int(msg.sequence_state) == 1 and step != self.step:
            self.began += [commands] * (step - self.step)  # one entry per step (a skipped one begins there too)
            self.step = step
        state = int(msg.sequence_state)
        if state != self.state and state in (2, 3):
            self.ended_at = commands
        self.state = state

    def send(self, lc: Any, dsm: Any, channel: str, gamma0: float | None) -> None:
        lc.publish(channel, sequence_message(dsm, self.steps, self.SEQUENCE_ID, gamma0).encode())

    def result(self, task: Any) -> dict[str, Any]:
        """The sequence's end: its state, where each step began, the bucket's handle and tilt at the end, and
        (a chain that sets the bucket down) how far from the place it ended."""
        names = {0: "none", 1: "running", 2: "done", 3: "failed"}
        out: dict[str, Any] = {"state": names.get(self.state, str(self.state)), "steps": [s.spec() for s in self.steps],
                               "began_at": list(self.began), "ended_at": self.ended_at}
        place = place_of(self.steps)
        if task is not None:
            handle = [float(v) for v in getattr(task, "bucket_handle", task.handle_position)]
            out.update(bucket_handle=handle, bucket_tilt=float(task.bucket_tilt), held=bool(getattr(task, "held", 0)))
            if place is not None:
                err = math.dist(handle, place[:3])
                out.update(place=list(place[:3]), place_error=err,
                           placed=err <= PLACE_TOL_M and float(task.bucket_tilt) <= UPRIGHT_TOL_RAD)
        return out

    def success(self, res: dict[str, Any]) -> bool:
        """Done, and the bucket placed (when the chain sets it down)."""
        return res["state"] == "done" and bool(res.get("placed", "place" not in res))

    @staticmethod
    def summary(res: dict[str, Any]) -> str:
        s = f"sequence {res['state']}: steps began at ticks {res['began_at']}"
        if "place_error" in res:
            s += (f"; the bucket's handle ends {1000 * res['place_error']:.1f} mm from the place (tilt "
                  f"{math.degrees(res['bucket_tilt']):.1f} deg): {'placed' if res['placed'] else 'not placed'}")
        return s
