"""The motor repertoire from the host (dsmod.loop.repertoire, docs/repertoire.md): the sequence's command-line
and JSON forms and what a run's spec refuses before anything starts; and, through the whole LCM loop
(hoap2_sim's kinematic plant + dsm_node, lockstep, private network namespace), the shipped chain grasp →
lift-and-place → retreat at a small size (K = 6 for the grasp, 3 for the others): the node moves on by itself,
the closed hand carries the bucket rigidly (the handle keeps its offset to the hand tip while held, checked
per tick), the bucket ends within 2 cm of the place; and a sequence that cannot move on fails with the arm at rest.
On the physics plant (MuJoCo): the table of a chain's run holds its place for every handle of the experiment's
grid (the table's geometry in the compiled model, and a bucket dropped there stands), and the chain at a handle
whose place lies off the 14 cm table under the bucket places it; the lift moves on settled, short of its goal."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dsmod import load_demos
from dsmod.core.export import to_blob
from dsmod.core.train import train
from dsmod.loop.repertoire import (
    CHAIN,
    PLACE_TOL_M,
    Step,
    chain,
    chain_skills,
    parse_sequence,
    parse_skill,
    parse_step,
    place_of,
    sequence_message,
)
from dsmod.loop.spec import SimSpec

HANDLE = (0.10, 0.12, -0.03)  # the demonstrated handle: the small models are sure of it
PLACE = (0.10, 0.06, -0.03)


# ---- forms and refusals (no loop) ----------------------------------------------------------------------
def test_step_forms_round_trip_and_refusals(tmp_path: Path) -> None:
    s = parse_step("lift@0.1,0.06,-0.03:at_goal=0.004:800:close")
    assert s == Step("lift", (0.1, 0.06, -0.03), "at_goal", 800, 0.004, "close")
    assert parse_step(s.spec()) == s
    s = parse_step("lift@0.1,0.06,-0.03:settled=0.02:900:close")
    assert s == Step("lift", (0.1, 0.06, -0.03), "settled", 900, 0.02, "close")
    assert parse_step(s.spec()) == s
    assert CHAIN[1].until == "settled" and CHAIN[1].tolerance == PLACE_TOL_M
    assert parse_sequence(";".join(x.spec() for x in CHAIN)) == CHAIN
    (tmp_path / "seq.json").write_text(json.dumps([{"skill": "grasp", "x": list(HANDLE), "until": "grasped",
                                                     "timeout_ticks": 50}]))
    assert parse_sequence(str(tmp_path / "seq.json")) == (Step("grasp", HANDLE, "grasped", 50),)
    for bad, why in [("lift@0.1,0.06:timeout:10", r"3 \(or 6\)"), ("lift@0.1,0.06,0:soon:10", "until"),
                     ("lift@0.1,0.06,0:grasped:0", "timeout"), ("lift@0.1,0.06,0:at_goal=0:10", "tolerance"),
                     ("lift@0.1,0.06,0:settled=-1:10", "tolerance"), ("lift@0.1,0.06,0:settled=nan:10", "tolerance"),
                     ("lift@0.1,0.06,0:timeout:10:squeeze", "gripper"), ("lift:0.1", "expected"),
                     ("a b@0.1,0.06,0:timeout:10", "name"), ("lift@x,0,0:timeout:10", "numbers")]:
        with pytest.raises(ValueError, match=why):
            parse_step(bad)
    with pytest.raises(ValueError, match="1..16 steps"):
        parse_sequence(";".join(["a@0,0,0:timeout:1"] * 17))
    assert parse_skill("lift=data/lift_place/demos") == ("lift", "data/lift_place/demos")
    with pytest.raises(ValueError, match="NAME=PATH"):
        parse_skill("lift")
    assert place_of(CHAIN) == PLACE
    assert place_of(CHAIN[:2]) is None  # never opens: never sets the bucket down


def test_spec_refuses_what_the_node_would(tmp_path: Path) -> None:
    skills = (("lift", "a.bin"), ("retreat", "b.bin"))
    SimSpec(skill_name="grasp", skills=skills, sequence=CHAIN)  # fine
    with pytest.raises(ValueError, match="no skill 'carry'"):
        SimSpec(skill_name="grasp", skills=skills, sequence=(Step("carry", PLACE),))
    with pytest.raises(ValueError, match="at most 4 skills"):
        SimSpec(skills=tuple((f"s{i}", "a.bin") for i in range(4)))
    with pytest.raises(ValueError, match="there already"):
        SimSpec(skill_name="grasp", skills=(("grasp", "a.bin"),))
    with pytest.raises(ValueError, match="no --switch"):
        SimSpec(skill_name="grasp", skills=skills, sequence=CHAIN, switch=({"tick": 5, "x": PLACE},))  # type: ignore
    with pytest.raises(ValueError, match="3 numbers"):
        SimSpec(skill_name="grasp", skills=skills, sequence=(Step("grasp", PLACE + PLACE),))
    # the spec serialises with its steps (the orchestrator reads it back inside the namespace)
    s = SimSpec(skill_name="grasp", skills=skills, sequence=CHAIN)
    assert SimSpec.from_dict(s.to_dict()).sequence == CHAIN
    assert s.ticks_limit(200) == sum(x.timeout_ticks for x in CHAIN) + 400


def test_sequence_message_fields() -> None:
    from dsmod import msg as dsm

    m = sequence_message(dsm, CHAIN, 5, gamma0=1.5)
    back = dsm.sequence_t.decode(m.encode())
    assert back.sequence_id == 5 and back.num_steps == 3 and back.num_x == 3
    assert bytes(b & 0xFF for b in back.skill[1]).rstrip(b"\0") == b"lift"
    assert list(back.until[:3]) == [2, 3, 0] and list(back.gripper[:3]) == [0, 1, 2]
    assert back.tolerance[1] == PLACE_TOL_M  # the lift: settled within the chain's own target
    assert list(back.timeout_ticks[:3]) == [s.timeout_ticks for s in CHAIN]
    assert all(back.has_gamma0[k] == 1 and back.gamma0[k] == 1.5 for k in range(3))


# ---- the chain through the loop -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chain_blobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("chain")
    out = {}
    for name, demos in chain_skills().items():
        model = train(load_demos(demos, robot="hoap2"), n_components=6 if name == "grasp" else 3, robot="hoap2")
        out[name] = d / f"{name}.bin"
        out[name].write_bytes(to_blob(model, real="f64"))
    return out


def _spec(blobs: dict[str, Path], steps: tuple[Step, ...], **kw: Any) -> SimSpec:
    return SimSpec(blob=str(blobs["grasp"]), skill_name="grasp", handle=HANDLE,
                   skills=(("lift", str(blobs["lift"])), ("retreat", str(blobs["retreat"]))), sequence=steps,
                   record=True, **kw)


@pytest.fixture(scope="module")
def chain_run(chain_blobs: dict[str, Path], loop_binaries: None) -> Any:
    from dsmod.loop.sim import simulate

    return simulate(_spec(chain_blobs, chain(HANDLE, PLACE)))


def test_chain_places_the_bucket(chain_run: Any) -> None:
    res = chain_run
    seq = res.sequence
    assert seq["state"] == "done", (seq, res.notes)
    assert len(seq["began_at"]) == 3 and seq["began_at"][0] < seq["began_at"][1] < seq["began_at"][2]
    assert res.success and seq["placed"]
    assert seq["place_error"] <= PLACE_TOL_M and seq["bucket_tilt"] == 0.0  # the kinematic carry keeps it upright
    assert not seq["held"]  # let go at the retreat
    assert res.unsafe_commands == 0 and res.commands_checked > 0 and res.deadline_misses == 0
    assert res.rejected_goals == 0


def test_the_closed_hand_carries_the_bucket_rigidly(chain_run: Any) -> None:
    tr = chain_run.trace
    hand, handle, held = (np.asarray(tr[k], dtype=float) for k in ("hand", "handle", "held"))
    on = np.flatnonzero(held > 0)
    assert on.size > 50, "the bucket was never held"
    assert np.all(np.diff(on) == 1)  # held once, from the grasp to the release
    offset = handle[on] - hand[on]
    assert np.max(np.abs(offset - offset[0])) < 1e-12  # rigidly, in position
    assert float(np.linalg.norm(offset[0])) <= 0.015  # taken at the grasp: within the grasp radius
    lift = float(np.max(handle[on, 2]) - handle[on[0], 2])
    assert 0.05 <= lift <= 0.12, lift  # lifted (the demonstrations: 10 cm)
    # before the grasp and after the release the bucket stands still
    assert np.all(handle[: on[0]] == handle[0])
    assert np.all(handle[on[-1] + 1:] == handle[on[-1] + 1])
    assert math.dist(handle[-1], PLACE) <= PLACE_TOL_M
    # the grasp came without a contact; the forearm touches the rim of the carried bucket on the way (the
    # kinematic carry keeps the bucket upright while the wristless hand tilts: measured 85 ticks, 8 mm), and
    # nothing after the release
    contact = np.asarray(tr["contact"])
    assert not contact[: on[0] + 1].any() and not contact[on[-1] + 1:].any()


def test_a_sequence_that_cannot_move_on_fails_at_rest(chain_blobs: dict[str, Path], loop_binaries: None) -> None:
    from dsmod.loop.sim import simulate

    # the grasp never comes within 40 ticks (the movement takes about 200): the step times out
    steps = (Step("grasp", HANDLE, "grasped", 40), Step("lift", PLACE, "at_goal", 300, 0.005, "close"))
    res = simulate(_spec(chain_blobs, steps))
    assert res.sequence["state"] == "failed" and res.sequence["began_at"] == [1]
    assert not res.success  # the grasp skill ran on to its goal, and to rest there
    assert res.final_error < 0.005 and res.unsafe_commands == 0
    assert float(np.max(np.abs(res.trace["command_velocity"][-1]))) < 1e-3  # rad/s
    assert res.sequence.get("held") is False


def test_chain_on_physics_lifts_and_places(chain_blobs: dict[str, Path], loop_binaries: None) -> None:
    """The MuJoCo plant: the closed hand welds the bucket (0.3 kg) to itself at the grasp, the lift carries its
    real mass 10 cm up and over, the open hand lets it down on the table; the judge is the bucket's body where
    the physics left it."""
    from dsmod.loop.sim import simulate

    res = simulate(_spec(chain_blobs, chain(HANDLE, PLACE), physics="mujoco"))
    seq = res.sequence
    assert seq["state"] == "done" and res.success, (seq, res.notes)
    tr = res.trace
    held = np.asarray(tr["held"])
    handle = np.asarray(tr["handle"], dtype=float)
    on = np.flatnonzero(held > 0)
    assert on.size > 100 and np.all(np.diff(on) == 1)
    assert on[0] >= seq["began_at"][1] - 1 and on[-1] < seq["began_at"][2] + 1  # welded from close to open
    assert float(np.max(handle[on, 2]) - handle[on[0], 2]) >= 0.05  # the bucket itself went up
    # where the physics left it: at the place, upright, at rest on the table after the release
    assert seq["place_error"] <= PLACE_TOL_M and seq["bucket_tilt"] <= math.radians(5.0)
    assert float(np.max(np.abs(handle[-20:] - handle[-1]))) < 1e-4
    assert res.unsafe_commands == 0



# ---- the physics table holds the place ------------------------------------------------------------------
GRID = [(x, y, -0.03) for x in (0.07, 0.10, 0.13) for y in (0.09, 0.12, 0.15)]  # the experiment's 3 x 3


def _table_box(scene: Any, handle: Any) -> tuple[Any, Any, float]:
    """The compiled table top's world box (lo, hi in x, y; top z) with the table put under the bucket at
    ``handle`` as hoap2_sim does at a reset (the mocap body at the handle, the handle's height - rim drop -
    bucket height)."""
    import mujoco
    from dsmod.loop.mjcf import mjcf_xml

    m = mujoco.MjModel.from_xml_string(mjcf_xml("hoap2", scene))
    d = mujoco.MjData(m)
    mid = m.body_mocapid[m.body("table").id]
    d.mocap_pos[mid] = [handle[0], handle[1], handle[2] - m.numeric("dsm_rim_drop").data[0]
                        - m.numeric("dsm_bucket_height").data[0]]
    mujoco.mj_forward(m, d)
    g = m.geom("table_top").id
    c, h = d.geom_xpos[g], m.geom_size[g]
    return c[:2] - h[:2], c[:2] + h[:2], float(c[2] + h[2])


def hoap2_rest_hand() -> Any:
    from dsmod.core.robot import load_robot

    rob = load_robot("hoap2")
    return rob.fk(rob.rest)[:3]


def test_the_chains_table_holds_its_place_for_every_grid_handle() -> None:
    from dsmod.loop.mjcf import Scene
    from dsmod.loop.repertoire import table_scene

    r = Scene().bucket_radius
    for h in GRID:
        spec = SimSpec(skill_name="grasp", skills=(("lift", "a.bin"), ("retreat", "b.bin")), handle=h,
                       sequence=chain(h, PLACE), physics="mujoco")
        lo, hi, _ = _table_box(table_scene(spec), h)
        for p in (PLACE, h):  # the bucket's bottom disc at the place and where it stands at the reset
            assert np.all(lo <= np.array(p[:2]) - r + 1e-9) and np.all(np.array(p[:2]) + r <= hi + 1e-9), (h, p)
        # toward the robot the edge runs under the bucket's wall nearest to it, no nearer: clear of the hand at
        # rest (x = 0.0155 m, the palm 1 cm thick) by 4 mm or more
        assert lo[0] == pytest.approx(min(h[0], PLACE[0]) - r, abs=1e-9)
        assert lo[0] - (hoap2_rest_hand()[0] + Scene().hand_radius) >= 0.004
        # the default table (the 14 cm square under the bucket) does not hold the place for the far row
        lo0, hi0, _ = _table_box(None, h)
        inside = bool(np.all(lo0 <= np.array(PLACE[:2])) and np.all(np.array(PLACE[:2]) <= hi0))
        assert inside == (abs(h[1] - PLACE[1]) <= Scene().table_half), h
    # a run that sets nothing down keeps the default scene (the square under the bucket)
    assert table_scene(SimSpec(handle=GRID[2], physics="mujoco")) is None


@pytest.mark.parametrize("extended", [True, False])
def test_a_bucket_set_down_at_the_place_stands_on_the_chains_table(extended: bool) -> None:
    """MuJoCo alone: the bucket (a free body) let go 2 mm above the table top at the place, the bucket's reset
    handle in the far row (0.10, 0.15): on the chain's table it stands upright at the place after 2 s; on the
    default table (the 14 cm square under the reset pose) it tips over its edge."""
    import mujoco
    from dsmod.loop.mjcf import mjcf_xml
    from dsmod.loop.repertoire import table_scene

    h = (0.10, 0.15, -0.03)
    spec = SimSpec(skill_name="grasp", skills=(("lift", "a.bin"), ("retreat", "b.bin")), handle=h,
                   sequence=chain(h, PLACE), physics="mujoco")
    scene = table_scene(spec) if extended else None
    m = mujoco.MjModel.from_xml_string(mjcf_xml("hoap2", scene))
    d = mujoco.MjData(m)
    _, _, top = _table_box(scene, h)
    d.mocap_pos[m.body_mocapid[m.body("table").id]] = [h[0], h[1], top]
    j = m.joint("bucket")
    q0 = np.array([PLACE[0], PLACE[1], PLACE[2] + 0.002, np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    d.qpos[j.qposadr[0]: j.qposadr[0] + 7] = q0
    for _ in range(int(round(2.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    pos = d.qpos[j.qposadr[0]: j.qposadr[0] + 3]
    zaxis = d.xmat[m.body("bucket").id].reshape(3, 3)[:, 2]
    if extended:
        assert math.dist(pos, PLACE) < 0.005 and zaxis[2] > math.cos(math.radians(1.0)), (pos, zaxis)
    else:  # tipped over the table's edge
        assert zaxis[2] < math.cos(math.radians(30.0)) or pos[2] < PLACE[2] - 0.05, (pos, zaxis)


def test_chain_on_physics_places_where_the_square_table_ended(chain_blobs: dict[str, Path],
                                                              loop_binaries: None) -> None:
    """The far row's handle (0.10, 0.15), 9 cm from the place (beyond the 14 cm table under the bucket): the
    chain places the bucket; the lift moved on settled, before its timeout and with the loaded hand short of
    the place by more than a few-mm 'at goal' accepts; the retreat ends at the hand's rest position."""
    from dsmod.loop.repertoire import LIFT_TICKS, SETTLE_TICKS
    from dsmod.loop.sim import simulate

    h = (0.10, 0.15, -0.03)
    res = simulate(_spec(chain_blobs, chain(h, PLACE), physics="mujoco").replace(handle=h))
    seq = res.sequence
    assert seq["state"] == "done" and res.success, (seq, res.notes)
    assert seq["place_error"] <= PLACE_TOL_M and seq["bucket_tilt"] <= math.radians(5.0)
    b = seq["began_at"]
    assert SETTLE_TICKS < b[2] - b[1] < LIFT_TICKS
    hand = np.asarray(res.trace["hand"], dtype=float)
    short = float(np.max(np.abs(hand[b[2] - 2] - PLACE)))
    assert 0.005 < short <= PLACE_TOL_M, short
    # the retreat comes down in front of the table (its edge under the bucket's wall) to the rest position
    assert res.goal_error < 0.002, res.goal_error
