"""``dsmod view`` and ``dsmod sim --view`` in a real browser: Debian's chromium, headless, driven by Playwright
(tests/view_browser.py).

Oracles. The hand's place on the screen: the joint states are read from the LCM log here (lcm.EventLog and the
message class, not the view's reader), the hand put there by the robot's forward kinematics, and projected with
the camera the browser reported to the view (position and orientation in the OpenCV convention, vertical
field of view, image size: ``$DSMOD_VIEW_STATE``); the screenshot must have the hand marker's colour there. The
links' clearance: the controller node's own ``min_clearance`` (C, docs/numerics.md §8) in the same log. The
replays run with the view and the browser inside one private network namespace (loopback only): a page that
fetched anything from outside would fail to load it and say so on its console, which must have no error.
Screenshots are kept in out/view/ as artefacts.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from netns import NetNamespace, netns_available
from repo import REPO

ARTEFACTS = REPO / "out" / "view"
DEMOS = REPO / "data" / "bucket" / "demos.lcmlog"
OBSTACLE = "sphere:0.05,0.2,-0.01,0.015"  # beside the way up to the handle: the node steers round it


# ---- fixtures ------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def chromium() -> None:
    import view_browser

    if not os.access(view_browser.CHROMIUM, os.X_OK):
        pytest.skip(f"{view_browser.CHROMIUM} not installed (Debian's chromium: scripts/setup.sh installs it)")
    try:
        import playwright.sync_api  # noqa: F401
        import viser  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the view extra is not installed ({exc}): pip install -e .[dev]")


@pytest.fixture(scope="session")
def bucket_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bucket skill, K = 6 (the K dsmod sim's default training picks on the shipped log)."""
    from dsmod import load_demos, train

    path = tmp_path_factory.mktemp("view") / "bucket.npz"
    train(load_demos(DEMOS, robot="hoap2"), n_components=6, robot="hoap2").save(path)
    return path


@pytest.fixture(scope="session")
def run_log(loop_binaries: None, bucket_model: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An LCM log of one dsmod sim run (lockstep) with an obstacle the joint server publishes."""
    log = tmp_path_factory.mktemp("view") / "run.lcmlog"
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", "--model", str(bucket_model), "--obstacle", OBSTACLE,
                        "--log", str(log)], capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode in (0, 1) and "GRASP" in r.stdout, r.stdout + r.stderr
    assert log.stat().st_size > 0
    return log


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    env.update(extra)
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---- oracles -------------------------------------------------------------------------------------------
def log_joint_states(path: Path) -> list[tuple[int, np.ndarray]]:
    """(utime, joint positions) of every dsm.joint_state_t in the log, in order (read here, not by the view)."""
    import lcm
    from dsmod.msg import joint_state_t

    out = []
    log = lcm.EventLog(str(path), "r")
    try:
        for ev in log:
            if ev.channel == "DSM_JOINT_STATE":
                m = joint_state_t.decode(ev.data)
                out.append((int(m.utime), np.array(m.position[: m.num_joints])))
    finally:
        log.close()
    return out


def log_states(path: Path) -> list[np.ndarray]:
    """The joint positions of every dsm.joint_state_t in the log, in order."""
    return [th for _u, th in log_joint_states(path)]


def project(cam: dict[str, Any], p: np.ndarray) -> tuple[float, float]:
    """Pixel (u, v) of world point ``p`` for a camera reported by the browser: pose T_world_camera (OpenCV: +z
    forward, +y down), vertical field of view, image size."""
    w, x, y, z = cam["wxyz"]
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    pc = R.T @ (np.asarray(p, dtype=float) - np.asarray(cam["position"], dtype=float))
    assert pc[2] > 0, "the point is behind the camera"
    W, H = cam["image_width"], cam["image_height"]
    f = 0.5 * H / math.tan(0.5 * cam["fov"])
    return 0.5 * W + f * pc[0] / pc[2], 0.5 * H + f * pc[1] / pc[2]


def load_png(path: Path) -> np.ndarray:
    import imageio.v3 as iio

    return np.asarray(iio.imread(path))[..., :3].astype(int)


def magenta(img: np.ndarray) -> np.ndarray:
    """The hand marker's pixels (HAND_COLOR, shaded)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 150) & (b > 150) & (g < 110) & (np.abs(r - b) < 90)


def marker_near(img: np.ndarray, cam: dict[str, Any], uv: tuple[float, float], radius: float = 14.0) -> int:
    """How many hand-marker pixels lie within ``radius`` pixels of ``uv`` (camera pixels → screenshot pixels)."""
    sx = img.shape[1] / cam["image_width"]
    sy = img.shape[0] / cam["image_height"]
    u, v = uv[0] * sx, uv[1] * sy
    yy, xx = np.mgrid[0: img.shape[0], 0: img.shape[1]]
    near = (xx - u) ** 2 + (yy - v) ** 2 <= (radius * sx) ** 2
    return int(np.sum(magenta(img) & near))


def hand_fk(theta: np.ndarray) -> np.ndarray:
    from dsmod import load_robot

    return load_robot("hoap2").fk(theta)[:3]


def errors(console: list[dict[str, str]]) -> list[str]:
    return [f"{m['type']}: {m['text']}" for m in console if m["type"] in ("error", "pageerror")]


# ---- the view served from a log, with the browser, in one private network namespace ---------------------
@pytest.fixture(scope="module")
def replay(chromium: None, run_log: Path, bucket_model: Path, tmp_path_factory: pytest.TempPathFactory
           ) -> Iterator[dict[str, Any]]:
    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    out = tmp_path_factory.mktemp("replay")
    state = out / "state.json"
    port = 8765
    with NetNamespace() as ns:
        view = ns.popen([sys.executable, "-m", "dsmod.cli", "view", str(run_log), "--model", str(bucket_model),
                         "--no-open", "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                        text=True, env=_env(DSMOD_VIEW_STATE=str(state)))
        assert view.stdout is not None
        first = view.stdout.readline().strip()
        drive = ns.python(REPO / "tests" / "view_browser.py", "replay", f"http://127.0.0.1:{port}/", str(state),
                          str(out), capture_output=True, text=True, timeout=600, env=_env())
        view.send_signal(signal.SIGTERM)
        code = view.wait(timeout=30)
        rest, err = view.communicate()
    assert drive.returncode == 0, f"browser driver failed:\n{drive.stdout}\n{drive.stderr}\nview: {err}"
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    for name in ("end", "start"):
        shutil.copy(out / f"{name}.png", ARTEFACTS / f"replay_{name}.png")
    yield {"first": first, "code": code, "stdout": rest, "stderr": err, "out": out, "port": port,
           "console": json.loads((out / "console.json").read_text()), "states": log_states(run_log),
           "end": json.loads((out / "end.json").read_text()), "start": json.loads((out / "start.json").read_text())}


def test_view_prints_its_address_first_and_stops_cleanly_on_sigterm(replay: dict[str, Any]) -> None:
    assert replay["first"] == f"serving on http://127.0.0.1:{replay['port']}/"
    assert replay["code"] == 0, replay["stderr"]
    assert "Traceback" not in replay["stderr"]


def test_page_loads_without_console_errors(replay: dict[str, Any]) -> None:
    assert any("Connected" in m["text"] for m in replay["console"]), replay["console"]
    assert errors(replay["console"]) == []


def test_canvas_is_not_blank(replay: dict[str, Any]) -> None:
    img = load_png(replay["out"] / "end.png")
    canvas = img[:, : img.shape[1] * 2 // 3]  # left of the panel
    colours = np.unique(canvas.reshape(-1, 3) // 8, axis=0)
    assert len(colours) > 100
    background = np.all(canvas > 245, axis=-1)
    assert background.mean() < 0.95


def test_hand_is_drawn_where_forward_kinematics_puts_it(replay: dict[str, Any]) -> None:
    states = replay["states"]
    end = replay["end"]
    assert end["n_frames"] == len(states) and end["frame"] == len(states) - 1
    img = load_png(replay["out"] / "end.png")
    for cam in end["clients"].values():
        uv = project(cam, hand_fk(states[-1]))
        assert marker_near(img, cam, uv) >= 30, f"no hand marker at {uv}"
    assert magenta(img).sum() < 4000  # one marker, not a magenta screen


def test_moving_the_scrubber_moves_the_hand(replay: dict[str, Any]) -> None:
    states = replay["states"]
    start, end = replay["start"], replay["end"]
    assert start["frame"] == 0
    img0 = load_png(replay["out"] / "start.png")
    img1 = load_png(replay["out"] / "end.png")
    for cid, cam in start["clients"].items():
        uv0 = project(cam, hand_fk(states[0]))
        uv1 = project(end["clients"][cid], hand_fk(states[-1]))
        assert math.dist(uv0, uv1) > 40  # the two places are apart on the screen
        assert marker_near(img0, cam, uv0) >= 30, f"no hand marker at the first frame's {uv0}"
        assert marker_near(img0, cam, uv1) < 5, "the marker is still where the last frame had it"
        assert marker_near(img1, end["clients"][cid], uv1) >= 30


# ---- the view's numbers against independent ones (no browser) -----------------------------------------
def test_recording_has_every_joint_state_of_the_log(run_log: Path) -> None:
    from dsmod.apps.view.record import read_log

    rec = read_log(run_log)
    states = log_states(run_log)
    assert len(rec) == len(states)
    assert all(np.array_equal(a, b) for a, b in zip(rec.theta, states, strict=True))
    assert rec.obstacle_lists and rec.goals and rec.scenes


def test_link_clearance_is_the_controllers_min_clearance(run_log: Path) -> None:
    """The view's per-link clearance (the Python reference's distance functions on the control points), its
    smallest value per frame, equals the C node's min_clearance of the tick computed from that frame's joint
    state, to round-off."""
    from dsmod import load_robot
    from dsmod.apps.view import geometry as geo
    from dsmod.apps.view.record import read_log

    rec = read_log(run_log)
    robot = load_robot("hoap2")
    lks = geo.links(robot)
    checked = 0
    for f in range(1, len(rec)):
        st, obs, prev = rec.status(f), rec.obstacles(f), rec.status(f - 1)
        if st is None or prev is None or not obs or not math.isfinite(st["min_clearance"]) or st["state"] != 1:
            continue
        # lcm-logger may drop a message in lockstep: only frames whose status is the next one after the previous
        # frame's (state k, then status k) are pairs of a state and the tick computed from it
        if rec.status_of[f] != rec.status_of[f - 1] + 1 or st["tick"] != prev["tick"] + 1:
            continue
        mine = min(c.delta for c in geo.link_clearances(robot, rec.theta[f], obs, lks))
        assert mine == pytest.approx(st["min_clearance"], abs=1e-12), f"frame {f}"
        checked += 1
    assert checked > 100


def test_links_are_rigid_and_as_long_as_the_description_says() -> None:
    """Each drawn link keeps one length over random postures: the norm of its joint translation (or tip
    offset) in the description file."""
    from dsmod import load_robot
    from dsmod.apps.view import geometry as geo
    from dsmod.core.robot import ROBOT_FILE

    desc = json.loads(ROBOT_FILE.read_text())["robots"]["hoap2_bimanual"]
    robot = load_robot("hoap2_bimanual")
    lks = geo.links(robot)
    want = []
    for lk in lks:
        v = desc["effectors"][lk.effector]["tip"] if lk.b < 0 else desc["joints"][lk.b]["translation"]
        want.append(float(np.linalg.norm(v)))
    rng = np.random.default_rng(3)
    for _ in range(20):
        th = rng.uniform(robot.lower, robot.upper)
        A, B, _o = geo.link_points(robot, th, lks)
        assert np.linalg.norm(B - A, axis=1) == pytest.approx(want, abs=1e-12)
    assert len(lks) == sum(np.linalg.norm(j["translation"]) > 0 for j in desc["joints"]) + len(desc["effectors"])


def test_the_view_package_has_no_import_cycle() -> None:
    """The view's modules import each other without a cycle (the analysis of tests/test_layers.py: every runtime
    import, function-local ones included), and so does the whole applications layer they are part of."""
    from test_layers import PACKAGE, import_cycle, layer_files

    cycle = import_cycle(sorted((PACKAGE / "apps" / "view").glob("*.py")))
    assert cycle is None, " -> ".join(cycle or [])
    cycle = import_cycle(layer_files("apps"))
    assert cycle is None, " -> ".join(cycle or [])


# ---- bad input: one line each -----------------------------------------------------------------------------
def _write_log(path: Path, events: list[tuple[str, bytes]]) -> None:
    import lcm

    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i, (ch, data) in enumerate(events):
        log.write_event(1000 * i, ch, data)
    log.close()


def _view(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "dsmod.cli", "view", *args, "--no-open"], capture_output=True,
                          text=True, timeout=120, env=env or _env())


def _one_error_line(r: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dsmod: error: "), lines
    for n in needles:
        assert n in lines[0], lines[0]
    assert r.stdout == ""


def test_log_without_joint_states(tmp_path: Path) -> None:
    from dsmod.msg import goal_t

    g = goal_t()
    g.has_x, g.num_x, g.x, g.start = 1, 3, [0.1, 0.15, -0.03, 0.0, 0.0, 0.0], 1
    log = tmp_path / "goals.lcmlog"
    _write_log(log, [("DSM_GOAL", g.encode())])
    _one_error_line(_view(str(log), "--port", str(_free_port())), str(log), "no dsm.joint_state_t")


def test_corrupt_log(tmp_path: Path) -> None:
    log = tmp_path / "corrupt.lcmlog"
    log.write_bytes(bytes(range(256)) * 8)
    _one_error_line(_view(str(log), "--port", str(_free_port())), str(log), "not an LCM log")


def test_port_in_use(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _one_error_line(_view(str(DEMOS), "--port", str(port)), f"port {port}", "in use")


def test_robot_without_a_description(tmp_path: Path) -> None:
    from dsmod.msg import joint_state_t

    m = joint_state_t()
    m.num_joints = 7
    m.position = [0.1] * 7 + [0.0] * 9
    log = tmp_path / "seven.lcmlog"
    _write_log(log, [("DSM_JOINT_STATE", m.encode())] * 3)
    _one_error_line(_view(str(log), "--port", str(_free_port())), "7 joints", "no robot description has 7",
                    "--robot")
    _one_error_line(_view(str(log), "--robot", str(tmp_path / "nothere.json"), "--port", str(_free_port())),
                    "nothere.json", "not found")


def test_without_the_viewer_one_line_says_how_to_install_it(tmp_path: Path) -> None:
    block = tmp_path / "block"
    block.mkdir()
    (block / "viser.py").write_text("raise ImportError('No module named viser')\n")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(block), env["PYTHONPATH"]])
    _one_error_line(_view(str(DEMOS), "--port", str(_free_port()), env=env), "pip install -e .[view]")


# ---- dsmod sim --view: the view follows a live run ----------------------------------------------------------
LIVE_VIEWPORT = {"width": 960, "height": 600}  # fewer pixels for software WebGL to draw while the run goes on


def set_follow(page: Any, on: bool) -> None:
    """Tick (or untick) the live view's "Follow live" box in the page."""
    import view_browser as vb

    # a click event on the box itself, not a mouse click at its place: the panel's text above it is rewritten a
    # few times a second and moves it (the view's state says whether the click took)
    box = page.page.get_by_label("Follow live")
    if box.is_checked(timeout=vb.TIMEOUT_S * 1000) != on:
        box.dispatch_event("click", timeout=vb.TIMEOUT_S * 1000)


def hold_live(page: Any, state: Path, png: Path) -> dict[str, Any]:
    """Untick "Follow live" and screenshot the frame the view holds then (the run goes on): once the view
    reports the hold while live (its state: live, not following, a frame, a client's camera) and the panel shows
    that frame live. The view's state after the screenshot (still that frame, held; the run may have ended since,
    which leaves the frame shown as it is)."""
    import view_browser as vb

    set_follow(page, False)
    s = vb.wait_state(state, lambda s: s["live"] and not s["follow"] and vb.has_camera(s))
    f = s["frame"]
    page.wait_text(rf"live — frame {f} of")
    page.dismiss_notifications()
    page.settle()
    page.screenshot(png)
    return vb.wait_state(state, lambda s: s["frame"] == f and not s["follow"] and vb.has_camera(s))


TARGET_A = (0.10, 0.12, -0.03)  # the live test's targets: 6 cm apart along y, each where the hand comes to rest
TARGET_B = (0.10, 0.18, -0.03)
LIVE_RUN_TICKS = 90_000  # 15 min of real time: the hang guard of the live run (the test ends it sooner)
GOAL = '''
import sys, time
from dsmod.loop import lcmbus
from dsmod.msg import goal_t

g = goal_t()
g.utime = int(time.time() * 1e6)
g.goal_id = int(sys.argv[2])
g.has_x, g.num_x = 1, 3
g.x = [float(v) for v in sys.argv[1].split(",")] + [0.0] * 3
g.start = 0  # a target switch of the running movement, as the orchestrator sends one
lc = lcmbus.LCM("")
for _ in range(3):  # the same goal three times: a datagram lost on the way changes nothing
    lc.publish("DSM_GOAL", g.encode())
    time.sleep(0.05)
lc.close()
'''


def orchestrator_pid(report: Path) -> int:
    """The run's orchestrator, from its first report line (``orchestrator PID``, passed on by the view to the file
    ``$DSMOD_SIM_REPORT`` names); its network namespace is the loop's."""
    import view_browser as vb

    t_end = time.monotonic() + vb.TIMEOUT_S  # a hang guard
    while True:
        with contextlib.suppress(OSError):
            for line in report.read_text().splitlines():
                parts = line.split()
                if len(parts) == 2 and parts[0] == "orchestrator":
                    return int(parts[1])
        assert time.monotonic() < t_end, "the run never reported its orchestrator"
        time.sleep(0.05)


def move_target(pid: int, x: tuple[float, ...], goal_id: int) -> None:
    """Send the running movement a target switch to ``x`` on the loop's bus (in its network namespace)."""
    subprocess.run(["nsenter", "-t", str(pid), "-U", "-n", "--preserve-credentials", "--", sys.executable, "-c", GOAL,
                    ",".join(f"{v:g}" for v in x), str(goal_id)], check=True, timeout=120, env=_env())


def at(x: tuple[float, ...]) -> Any:
    """A condition on the view's state: live, following, the hand drawn within 2 mm of ``x``."""
    return lambda s: (s["live"] and s["follow"]
                      and float(np.linalg.norm(np.array(s["hands"][0]) - np.array(x))) < 0.002)


def test_sim_view_updates_while_the_run_runs(chromium: None, loop_binaries: None, bucket_model: Path,
                                              tmp_path: Path) -> None:
    """A real-time run that lasts until the test stops it (it cannot come to rest before its last target switch,
    near its tick limit of 15 min, the hang guard) and whose target the test moves (target switches it publishes
    on the loop's bus), its view in the browser: the page shows live frames; once the hand drawn is at target A,
    "Follow live" unticked holds a frame (the run goes on) and the screenshot has the hand marker where FK of
    the joint state the view names for that draw (its utime, looked up in the run's own log) projects; ticked
    again, target B, 6 cm away: the view follows the hand there and a second hold shows the marker there, away
    from the first place; ticked again, the view follows the run 500 frames past the first live one. Every hand
    the view drew live is FK of the log's joint state with the utime the view names for that draw, in the run's
    order. Then SIGTERM stops the run: the command says so (``stopped by SIGTERM at tick K``) and exits with 1,
    its log closed. Every wait is on what the page or the view reports; how fast the browser draws decides only
    how long the test takes."""
    import view_browser as vb

    port = _free_port()
    state = tmp_path / "state.json"
    log = tmp_path / "live.lcmlog"
    report = tmp_path / "report.txt"
    proc = subprocess.Popen([sys.executable, "-m", "dsmod.cli", "sim", "--view", str(port), "--no-open", "--realtime",
                             "--model", str(bucket_model), "--log", str(log), "--max-ticks", str(LIVE_RUN_TICKS),
                             "--switch", f"{LIVE_RUN_TICKS - 1000}:{','.join(f'{v:g}' for v in TARGET_A)}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(DSMOD_VIEW_STATE=str(state), DSMOD_SIM_REPORT=str(report)),
                            start_new_session=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == f"serving on http://127.0.0.1:{port}/"
        seen: list[dict[str, Any]] = []  # what the view drew, as it went (its state file)
        done = threading.Event()

        def follow() -> None:
            last = None
            while not done.is_set():
                st = vb.read_state(state)
                if st is not None and st["frame"] != last:
                    seen.append(st)
                    last = st["frame"]
                done.wait(0.02)

        watcher = threading.Thread(target=follow, daemon=True)
        watcher.start()
        held: list[dict[str, Any]] = []
        with vb.browser() as ctx:
            page = vb.Page(ctx, f"http://127.0.0.1:{port}/")
            page.page.set_viewport_size(LIVE_VIEWPORT)
            first = page.wait_frame("live", 50)
            pid = orchestrator_pid(report)
            for k, target in enumerate((TARGET_A, TARGET_B)):
                move_target(pid, target, 1000 + k)
                vb.wait_state(state, at(target))  # the hand stays there until the test moves the target again
                held.append(hold_live(page, state, tmp_path / f"live{k}.png"))
                set_follow(page, True)
            f1 = held[1]["frame"]
            vb.wait_state(state, lambda s: s["live"] and s["follow"] and s["frame"] > max(f1, first + 500))
            console = page.console
        done.set()
        watcher.join()
        assert errors(console) == []
        proc.send_signal(signal.SIGTERM)  # the run still runs: this stops it
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert "Traceback" not in err
    assert proc.returncode == 1, (out, err)
    stop = re.search(r"^stopped by SIGTERM at tick (\d+) \((\d+) joint states followed live\): no outcome$", out,
                     re.MULTILINE)
    assert stop is not None, (out, err)
    live = [s for s in seen if s["live"]]
    assert int(stop[2]) >= live[-1]["n_frames"]
    # each draw names the joint state it drew by that state's utime (the joint server's clock, one state per
    # tick): the state with that utime in the run's log (lcm-logger, closed when the run was stopped), put
    # through FK here, is the hand drawn
    states = log_joint_states(log)
    by_utime = {u: th for u, th in states}
    assert len(by_utime) == len(states), "the run's joint states do not have one utime each"
    assert len(live) > 20 and live[-1]["frame"] > first + 500  # (the watcher samples what the view drew)
    utimes = [s["utime"] for s in live]
    assert all(a < b for a, b in zip(utimes, utimes[1:], strict=False)), "the live view went back in time"
    compared = 0
    for s in live:
        th = by_utime.get(s["utime"])
        if th is None:  # lcm-logger had not subscribed yet, or dropped it: no oracle
            continue
        np.testing.assert_allclose(s["hands"][0], hand_fk(th), atol=1e-12, err_msg=f"frame {s['frame']}")
        compared += 1
    assert compared > 20, f"{compared} of {len(live)} drawn states are in the run's log"
    # the held frames on the screen: the marker at FK of the log's state with the draw's utime, not elsewhere
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    imgs, uvs = [], []
    for k, (s, target) in enumerate(zip(held, (TARGET_A, TARGET_B), strict=True)):
        assert s["live"] and not s["follow"], f"hold {k}: {s}"
        th = by_utime.get(s["utime"])
        assert th is not None, f"hold {k}: frame {s['frame']} is not in the run's log"
        hand = hand_fk(th)
        assert float(np.linalg.norm(hand - np.array(target))) < 0.002, f"hold {k}: the hand is not at its target"
        shutil.copy(tmp_path / f"live{k}.png", ARTEFACTS / f"live{k}.png")
        imgs.append(load_png(tmp_path / f"live{k}.png"))
        uvs.append({cid: project(cam, hand) for cid, cam in s["clients"].items()})
        for cid, cam in s["clients"].items():
            assert marker_near(imgs[k], cam, uvs[k][cid]) >= 30, f"hold {k}: no hand marker at {uvs[k][cid]}"
        assert magenta(imgs[k]).sum() < 4000
    assert held[1]["frame"] > held[0]["frame"]
    for cid, cam in held[0]["clients"].items():
        assert math.dist(uvs[0][cid], uvs[1][cid]) > 40  # 6 cm apart in the world, apart on the screen
        assert marker_near(imgs[0], cam, uvs[1][cid], radius=3.0) == 0, "the first hold has the marker of the second"
    canvas = slice(0, imgs[0].shape[1] * 2 // 3)
    assert np.mean(np.abs(imgs[0][:, canvas] - imgs[1][:, canvas]) > 30) > 0.001  # the picture moved


def test_sim_view_replays_the_run_once_it_has_ended(chromium: None, loop_binaries: None, bucket_model: Path,
                                                     tmp_path: Path) -> None:
    """A lockstep run with its view (it starts once the browser has drawn the page, and ends by its outcome):
    the page turns into a replay of it at its last frame, the hand drawn there FK of the joint state with the
    utime the view names, looked up in the run's log; SIGTERM then ends the command with the run's status."""
    import view_browser as vb

    port = _free_port()
    state = tmp_path / "state.json"
    log = tmp_path / "run.lcmlog"
    proc = subprocess.Popen([sys.executable, "-m", "dsmod.cli", "sim", "--view", str(port), "--no-open",
                             "--model", str(bucket_model), "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(DSMOD_VIEW_STATE=str(state)), start_new_session=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == f"serving on http://127.0.0.1:{port}/"
        with vb.browser() as ctx:
            page = vb.Page(ctx, f"http://127.0.0.1:{port}/")
            shown = page.wait_text(r"replay — frame (\d+) of (\d+)")
            s = vb.wait_state(state, lambda s: not s["live"] and s["frame"] == s["n_frames"] - 1 and vb.has_camera(s))
            console = page.console
        proc.send_signal(signal.SIGTERM)  # the replay: the command ends with the run's status
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert "Traceback" not in err
    assert errors(console) == []
    assert "GRASP" in out, (out, err)  # the run's result line
    assert proc.returncode == 0, err
    assert shown[1] == shown[2] == str(s["n_frames"] - 1)
    by_utime = dict(log_joint_states(log))
    assert s["utime"] in by_utime
    np.testing.assert_allclose(s["hands"][0], hand_fk(by_utime[s["utime"]]), atol=1e-12)


# ---- dsmod view --experiment: one situation of an experiment's JSON, run again --------------------------------
def test_experiment_situation_is_run_again_and_replayed(chromium: None, loop_binaries: None, bucket_model: Path,
                                                        tmp_path: Path) -> None:
    """An experiment file (the format of dsmod experiment bucket --json: RunOutcome records and the design's
    start postures) whose one run was made here through the loop; the view runs that situation again (the file
    has no trajectory), says so, and the re-run's outcome is the recorded one (lockstep is deterministic)."""
    from dataclasses import asdict

    import view_browser as vb
    from dsmod import load_robot
    from dsmod.apps.experiment import RunOutcome, start_postures
    from dsmod.core.export import to_blob
    from dsmod.core.model import Model
    from dsmod.loop.sim import run_sim

    robot = load_robot("hoap2")
    starts = start_postures(1, robot)
    handle = (0.10, 0.15, -0.03)
    blob = tmp_path / "params.bin"
    blob.write_bytes(to_blob(Model.load(bucket_model), real="f64"))
    res = run_sim(blob=blob, handle=handle, start_posture=starts[1], gamma0=2.0, modulation="velocity")
    run = RunOutcome(handle, 1, "dsmod", 2.0, "velocity", "time", "", "inside", "", res.success, res.outcome,
                     res.ticks, res.grasp_tick, res.final_error, res.contact_ticks, res.max_penetration, res.at_handle,
                     res.from_above, res.orientation_ok, res.deadline_misses, res.wall_time_s,
                     avoid=True)  # run_sim's default: the node avoids what the joint server publishes
    runs = tmp_path / "runs.json"
    runs.write_text(json.dumps({"meta": {"starts": starts.tolist(), "demos": str(DEMOS), "K": 6, "T": 214},
                                "runs": {"rows": [{**asdict(run), "failure": run.failure}]}}))
    bad = _view("--experiment", str(runs), "--pick", "0.3,0.3,0", "--port", str(_free_port()))
    _one_error_line(bad, "no run at handle x,y = 0.3,0.3 with start 0", "0.1,0.15", "starts 1")
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "dsmod.cli", "view", "--experiment", str(runs), "--pick",
                             "0.1,0.15,1", "--model", str(bucket_model), "--no-open", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                            start_new_session=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == f"serving on http://127.0.0.1:{port}/"
        with vb.browser() as ctx:
            page = vb.Page(ctx, f"http://127.0.0.1:{port}/")
            note = page.wait_text(r"recorded in the experiment: ([^\n]*); re-run: ([^\n]*)")
            assert "holds no joint trajectory" in page.page.inner_text("body")
            page.frame_shown("replay")
            ARTEFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(ARTEFACTS / "experiment.png")
            console = page.console
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err
    assert errors(console) == []
    recorded, again = note[1], note[2]
    assert recorded.split(" contact")[0] == again.split(" contact")[0]  # grasp or not, ticks
    assert f"{res.ticks} ticks" in recorded and f"{res.ticks} ticks" in again


def test_demonstration_log_has_every_demonstration() -> None:
    """The shipped demonstration log: the view's segments are the demonstrations dsmod.load_demos reads (their
    joint states, in order)."""
    from dsmod import load_demos
    from dsmod.apps.view.record import read_log

    rec = read_log(DEMOS)
    demos = load_demos(DEMOS)
    assert len(rec.demos) == len(demos) == 6
    for (a, b), d in zip(rec.demos, demos, strict=True):
        assert np.array_equal(np.array(rec.theta[a: b + 1]), d.theta)


PUBLISHER = '''
import sys, time
import numpy as np
import lcm
from dsmod import load_robot
from dsmod.msg import joint_state_t

robot = load_robot("hoap2")
lc = lcm.LCM(sys.argv[1])
for k in range(3000):  # at most 60 s; the test ends it sooner
    m = joint_state_t()
    m.utime = 20000 * k
    m.num_joints = robot.n_joints
    th = robot.clamp(robot.rest + 0.002 * k * np.array([0.0, -1.0, 0.5, 0.5, 1.0]))
    m.position = [float(v) for v in th] + [0.0] * (16 - robot.n_joints)
    m.velocity = [0.0] * 16
    lc.publish("DSM_JOINT_STATE", m.encode())
    time.sleep(0.02)
'''


def test_view_follows_the_bus_of_its_namespace_live(chromium: None, tmp_path: Path) -> None:
    """dsmod view without a log, beside a publisher of joint states in one private network namespace: the page
    shows live frames, the hand drawn where FK of the posture published with that state's utime puts it."""
    from netns import LCM_URL

    ok, why = netns_available()
    if not ok:
        pytest.skip(why)
    from dsmod import load_robot

    script = tmp_path / "publish.py"
    script.write_text(PUBLISHER)
    state = tmp_path / "state.json"
    port = 8766
    with NetNamespace() as ns:
        view = ns.popen([sys.executable, "-m", "dsmod.cli", "view", "--no-open", "--port", str(port), "--lcm-url",
                         LCM_URL], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                        env=_env(DSMOD_VIEW_STATE=str(state)))
        assert view.stdout is not None
        assert view.stdout.readline().strip() == f"serving on http://127.0.0.1:{port}/"
        pub = ns.popen([sys.executable, str(script), LCM_URL], env=_env())
        drive = ns.python(REPO / "tests" / "view_browser.py", "live", f"http://127.0.0.1:{port}/", str(state),
                          str(tmp_path), capture_output=True, text=True, timeout=600, env=_env())
        pub.terminate()
        view.send_signal(signal.SIGTERM)
        code = view.wait(timeout=30)
        _out, err = view.communicate()
    assert drive.returncode == 0, f"{drive.stdout}\n{drive.stderr}\nview: {err}"
    assert code == 0, err
    assert errors(json.loads((tmp_path / "console.json").read_text())) == []
    s = json.loads((tmp_path / "live.json").read_text())
    robot = load_robot("hoap2")
    # the draw names the state it drew by its utime, 20000 k for the publisher's k-th posture (the frame index
    # is not k when the bus drops a datagram under load)
    k, rest = divmod(s["utime"], 20000)
    assert rest == 0 and 50 <= k < 3000 and s["frame"] <= k, s
    th = robot.clamp(robot.rest + 0.002 * k * np.array([0.0, -1.0, 0.5, 0.5, 1.0]))
    np.testing.assert_allclose(s["hands"][0], robot.fk(th)[:3], atol=1e-12)
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    shutil.copy(tmp_path / "live.png", ARTEFACTS / "bus_live.png")


def test_mcap_export_of_a_run(run_log: Path, tmp_path: Path) -> None:
    """dsmod view LOG --mcap: one foxglove.SceneUpdate of the robot and one JSON status per joint state of the
    log; the status's hand is FK of that joint state and its tick the controller status the log holds then."""
    import lcm
    from dsmod.msg import controller_status_t
    from mcap.reader import make_reader

    out = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "view", str(run_log), "--mcap", str(out)],
                       capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, r.stderr
    states = log_states(run_log)
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        chans = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name if c.schema_id else "",
                           summary.statistics.channel_message_counts[cid]) for cid, c in summary.channels.items()}
        assert chans["/dsmod/robot"] == ("protobuf", "foxglove.SceneUpdate", len(states))
        assert chans["/dsmod/scene"][:2] == ("protobuf", "foxglove.SceneUpdate")
        status = [json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=["/dsmod/status"])]
    assert [s["frame"] for s in status] == list(range(len(states)))
    for s, th in zip(status, states, strict=True):
        np.testing.assert_allclose(s["hands"][0], hand_fk(th), atol=1e-12)
    # the controller status in force at each joint state, straight from the log: the last one before the next state
    ticks: list[float | None] = []
    last = None
    log = lcm.EventLog(str(run_log), "r")
    for ev in log:
        if ev.channel == "DSM_JOINT_STATE":
            ticks.append(last)
        elif ev.channel == "DSM_CONTROLLER_STATUS" and ticks:
            last = float(controller_status_t.decode(ev.data).tick)
            ticks[-1] = last
    log.close()
    assert [s.get("tick") for s in status] == ticks
