"""Your robot in the loop: the joint server drives any robot description the host tools take (the shipped
Panda, an imported URDF), and the loop (``run_sim(robot_ref=...)``, ``dsmod sim --robot``) runs the kinematic
lockstep loop for it.

* The server's published hand (task status) against the URDF's own product of homogeneous transforms at the
  published joint state (tests/test_urdf.oracle_pose: the URDF read directly, not the description file), for
  the Panda and for a random URDF imported here; the state carries the robot's joint count.
* The server keeps every joint within the URDF's position limits and moves it at most the URDF's velocity
  limit per tick, and rejects a command with another joint count.
* One small Panda grasp end to end (bucket teacher → train K = 3 → export → hoap2_sim + dsm_node in lockstep):
  the grasp flag, and the hand's path checked against the bucket geometry with the host FK of every state.
* The run's spec refuses in one line a scene out of reach, a physics run of a robot without masses, the tray
  for a one-armed robot and an unknown robot; its command lines name the robot's file; a blob names its
  robot by its kinematic tables (the command line's errors: tests/test_robot_cli.py).

The LCM side of the server tests runs as ``python test_robot_loop.py SCENARIO BINARY`` inside one private
network namespace (tests/netns.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from netns import LCM_URL, Scenarios, module_namespace
from repo import REPO

PANDA_URDF = REPO / "data" / "robots" / "panda.urdf"
PANDA_JSON = REPO / "data" / "robots" / "panda.json"
H = 0.01  # controller tick, s


def find_binary() -> Path | None:
    from test_sim_server import find_binary as find

    return find()


def tree_files(folder: Path) -> tuple[Path, Path]:
    """A random one-tip URDF (general origins, axes, a fixed joint between movable ones, a continuous joint)
    and its import as a description file (dsmod robot import)."""
    from dsmod.core.urdf import import_urdf
    from test_urdf import random_tree_urdf

    urdf = folder / "tree.urdf"
    urdf.write_text(random_tree_urdf(np.random.default_rng(5), n_trunk=2, n_branch=3))
    desc = folder / "tree.json"
    import_urdf(urdf, "base", ["tip_a"], output=desc)
    return urdf, desc


# ==== driver side (runs inside the namespace) ==========================================================
class Client:
    """One hoap2_sim in lockstep for a description file (its only robot: no --robot) and an LCM endpoint."""

    def __init__(self, binary: str, robot_file: Path, n: int) -> None:
        import lcm
        from dsmod import msg as dsm
        from dsmod.loop.channels import CHANNELS

        self.dsm, self.ch, self.n = dsm, CHANNELS, n
        self.lc = lcm.LCM(LCM_URL)
        self.states: list[Any] = []
        self.tasks: dict[int, Any] = {}
        self.lc.subscribe(CHANNELS["state"], lambda c, d: self.states.append(dsm.joint_state_t.decode(d)))
        self.lc.subscribe(CHANNELS["task"], self._on_task)
        self.proc = subprocess.Popen([binary, "--lcm-url", LCM_URL, "--robot-file", str(robot_file),
                                      "--utime-base", "1000000"], stderr=subprocess.PIPE, text=True)
        self.last = self.wait_state(-1)

    def _on_task(self, c: str, d: bytes) -> None:
        t = self.dsm.task_status_t.decode(d)
        self.tasks[t.utime] = t

    def wait_state(self, after: int, timeout: float = 10.0) -> Any:
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            while self.states:
                s = self.states.pop(0)
                if s.utime > after:
                    while s.utime not in self.tasks and time.monotonic() < end:
                        self.lc.handle_timeout(50)
                    self.last = s
                    return s
            if self.proc.poll() is not None:
                raise RuntimeError(f"hoap2_sim exited: {self.proc.stderr.read() if self.proc.stderr else ''}")
            self.lc.handle_timeout(50)
        raise TimeoutError("no joint state from hoap2_sim")

    def send(self, q: Any, num: int | None = None) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass
        m = self.dsm.joint_command_t()
        m.utime = m.state_utime = self.last.utime
        m.num_joints = self.n if num is None else num
        q = [float(v) for v in q]
        m.position = q + [0.0] * (16 - len(q))
        m.velocity = [0.0] * 16
        self.lc.publish(self.ch["command"], m.encode())

    def step(self, q: Any) -> dict[str, Any]:
        self.send(q)
        s = self.wait_state(self.last.utime)
        t = self.tasks[s.utime]
        return {"num_joints": int(s.num_joints), "q": list(s.position[: self.n]), "hand": list(t.hand_position)}

    def quit(self) -> str:
        m = self.dsm.sim_control_t()
        m.command = self.dsm.sim_control_t.CMD_QUIT
        self.lc.publish(self.ch["control"], m.encode())
        self.proc.wait(timeout=10)
        return self.proc.stderr.read() if self.proc.stderr else ""


def scenario(name: str, binary: str) -> dict[str, Any]:
    import tempfile

    from dsmod.core.robot import load_robot

    if name in ("fk_panda", "fk_tree"):
        with tempfile.TemporaryDirectory() as tmp:
            desc = PANDA_JSON if name == "fk_panda" else tree_files(Path(tmp))[1]
            rob = load_robot(str(desc))
            c = Client(binary, desc, rob.n_joints)
            rng = np.random.default_rng(11)
            targets = rob.lower + (rob.upper - rob.lower) * rng.random((25, rob.n_joints))
            traj = [c.step(q) for q in targets for _ in range(3)]
            return {"traj": traj, "stderr": c.quit()}
    if name == "limits_panda":
        rob = load_robot(str(PANDA_JSON))
        c = Client(binary, PANDA_JSON, rob.n_joints)
        beyond = np.where(np.arange(rob.n_joints) % 2 == 0, rob.upper + 0.7, rob.lower - 0.7)
        traj = [c.step(beyond) for _ in range(250)]
        c.send(rob.rest[:5], num=5)  # another joint count: rejected, no tick
        back = c.step(rob.rest)
        return {"traj": traj, "back": back, "stderr": c.quit()}
    raise SystemExit(f"unknown scenario {name}")


# ==== pytest side =======================================================================================
BINARY = find_binary()
needs_server = pytest.mark.skipif(BINARY is None, reason="hoap2_sim not built (cmake --build --preset host)")
ns = pytest.fixture(scope="module")(module_namespace)
run = Scenarios(__file__, str(BINARY), timeout=300)


def urdf_limits(xml: str, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lower, upper, velocity of the named joints, read from the URDF itself."""
    by_name = {j.get("name"): j.find("limit") for j in ET.fromstring(xml).iter("joint")}
    lim = [by_name[n] for n in names]
    return (np.array([float(v.get("lower")) for v in lim]), np.array([float(v.get("upper")) for v in lim]),
            np.array([float(v.get("velocity")) for v in lim]))


@needs_server
@pytest.mark.parametrize("which", ["panda", "tree"])
def test_server_hand_is_the_urdf_product_of_transforms(ns: Any, which: str, tmp_path: Path) -> None:
    from dsmod.core.robot import load_robot
    from test_urdf import oracle_pose

    r = run(ns, f"fk_{which}")
    if which == "panda":
        xml, desc, root, tip = PANDA_URDF.read_text(), PANDA_JSON, "panda_link0", "panda_hand_tcp"
    else:
        urdf, desc = tree_files(tmp_path)  # the same seed: the URDF the scenario imported
        xml, root, tip = urdf.read_text(), "base", "tip_a"
    rob = load_robot(str(desc))
    assert f"robot {rob.name} ({rob.n_joints} joints)" in r["stderr"]  # the file's only robot, no --robot
    assert len(r["traj"]) == 75
    worst = 0.0
    for rec in r["traj"]:
        assert rec["num_joints"] == rob.n_joints
        pose = oracle_pose(xml, root, tip, dict(zip(rob.joint_names, rec["q"], strict=True)))
        worst = max(worst, float(np.max(np.abs(np.array(rec["hand"]) - pose[:3, 3]))))
    assert worst < 1e-12


@needs_server
def test_server_enforces_the_panda_joint_limits(ns: Any) -> None:
    from dsmod.core.robot import load_robot

    rob = load_robot(str(PANDA_JSON))
    lower, upper, vel = urdf_limits(PANDA_URDF.read_text(), rob.joint_names)
    r = run(ns, "limits_panda")
    q = np.array([rec["q"] for rec in r["traj"]])
    assert np.all(q >= lower) and np.all(q <= upper)
    # every joint was driven 0.7 rad beyond a limit: it ends exactly there (a hard stop)
    end = np.where(np.arange(rob.n_joints) % 2 == 0, upper, lower)
    np.testing.assert_array_equal(q[-1], end)
    # never faster than the URDF's velocity limit, and at it while the servo saturates
    step = np.abs(np.diff(np.vstack([rob.rest, q]), axis=0))
    assert np.all(step <= vel * H + 1e-12)
    np.testing.assert_allclose(step[0], vel * H, rtol=0, atol=1e-12)
    # the command with 5 joints was rejected (no tick); the one with 7 was taken
    assert "rejected 1" in r["stderr"] and "commands 251" in r["stderr"]
    assert r["back"]["num_joints"] == 7


# ---- the loop: dsmod sim --robot panda ---------------------------------------------------------------
def _bucket_depth(p: np.ndarray, handle: np.ndarray, radius: float = 0.04, rim_drop: float = 0.015,
                  height: float = 0.06) -> np.ndarray:
    """Signed distance of points (N, 3) to the bucket body (a solid vertical cylinder under the rim)."""
    top = handle[2] - rim_drop
    zc = top - height / 2
    dr = np.hypot(p[:, 0] - handle[0], p[:, 1] - handle[1]) - radius
    dz = np.abs(p[:, 2] - zc) - height / 2
    outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
    return np.minimum(np.maximum(dr, dz), 0.0) + outside


@needs_server
def test_panda_grasps_the_bucket_in_lockstep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dsmod.core.robot import load_robot
    from dsmod.loop.netns import reason_unavailable
    from dsmod.loop.sim import run_sim

    if reason_unavailable() is not None:
        pytest.skip(str(reason_unavailable()))
    monkeypatch.setenv("DSMOD_CACHE_DIR", str(tmp_path / "cache"))
    said: list[str] = []
    res = run_sim(robot_ref="panda", n_components=3, record=True, progress=said.append)
    assert any("teaching 6 demonstrations of panda in the bucket scene" in s for s in said)
    assert res.robot == "panda" and res.success and res.outcome == "converged", res.summary()
    assert res.from_above and res.orientation_ok and res.contact_ticks == 0
    assert res.unsafe_commands == 0 and res.commands_checked > 100
    # independent of the server's judgement: the host FK of every published state
    rob = load_robot(str(PANDA_JSON))
    q = np.array(res.trace["state_position"])
    assert q.shape[1] == 7
    hand = rob.fk(q)
    handle = np.array(res.handle)
    assert np.linalg.norm(hand[-1] - handle) < 1e-3
    assert np.min(_bucket_depth(hand, handle)) > 0.01  # the hand sphere (1 cm) never in the body
    near = np.linalg.norm(hand - handle, axis=1) < 0.03
    first = int(np.argmax(near))
    assert np.all(hand[first:, 2] >= handle[2] - 0.005)  # the last 3 cm from above


# ---- the run's spec: one line before anything starts --------------------------------------------------
def write_blobs(out: Path) -> dict[str, Path]:
    """A Hoap2 and a Panda parameter blob (random models of each robot) under ``out``."""
    from dsmod.core.export import to_blob
    from dsmod.core.robot import load_robot
    from firmware_util import random_model

    rng = np.random.default_rng(3)
    paths = {}
    for name, ref in (("hoap2", "hoap2"), ("panda", str(PANDA_JSON))):
        paths[name] = out / f"{name}.bin"
        paths[name].write_bytes(to_blob(random_model(rng, load_robot(ref))))
    return paths


@pytest.fixture(scope="module")
def blobs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_blobs(tmp_path_factory.mktemp("blobs"))


@pytest.mark.parametrize("kw,message", [
    ({"handle": (0.95, 0.0, 0.3)}, "out of reach of panda's hand from above"),  # within Robot.reach() (1.42 m)
    ({"physics": "mujoco"}, "the MuJoCo model has the Hoap2's masses only"),
    ({"scene": "tray"}, "the tray scene needs a robot with two end-effectors, it has 1"),
])
def test_spec_refuses_in_one_line(kw: dict[str, Any], message: str) -> None:
    from dsmod.loop.spec import SimSpec

    with pytest.raises(ValueError, match=message) as exc:
        SimSpec(robot_ref="panda", **kw)
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="--robot: unknown robot 'nao'"):
        SimSpec(robot_ref="nao")


def test_spec_of_the_panda_and_its_command_lines(blobs: dict[str, Path]) -> None:
    from dsmod.core.robot import ROBOT_FILE
    from dsmod.loop.sim import fitting_robot, sim_argv
    from dsmod.loop.spec import DEFAULT_HANDLE, SimSpec
    from dsmod.loop.teacher import bucket_reach_residual

    spec = SimSpec(robot_ref="panda")
    assert spec.robot.name == "panda" and spec.taught
    # the default handle: the demonstrated one moved 3 cm along y, reached from above by the teacher's IK
    np.testing.assert_allclose(np.subtract(spec.handle_or_default, spec.demonstrated_handle), [0, 0.03, 0],
                               atol=1e-15)
    assert bucket_reach_residual(str(PANDA_JSON), spec.handle_or_default) < 1e-6
    argv = sim_argv(spec, "hoap2_sim", 10.0)
    assert argv[argv.index("--robot-file") + 1] == str(PANDA_JSON) and argv[argv.index("--robot") + 1] == "panda"
    assert SimSpec.from_dict(spec.to_dict()) == spec
    # the Hoap2 as before: the package's file, its default handle, its shipped log
    hoap2 = SimSpec()
    argv = sim_argv(hoap2, "hoap2_sim", 10.0)
    assert argv[argv.index("--robot-file") + 1] == str(ROBOT_FILE) and argv[argv.index("--robot") + 1] == "hoap2"
    assert hoap2.handle_or_default == DEFAULT_HANDLE and not hoap2.taught
    # a blob names its robot by its kinematic tables
    assert fitting_robot(blobs["panda"], None) == "panda" and fitting_robot(blobs["hoap2"], None) == "hoap2"


if __name__ == "__main__":
    print(json.dumps(scenario(sys.argv[1], sys.argv[2]), default=float))
