"""The bare-metal board image (firmware/board, MPS2 AN386 Cortex-M4F) under QEMU: its whole reproduction,
reported over semihosting as the float bits of every command, must match the host FLOAT build of the same
runtime (cffi) on the same blob tick by tick, and the Python reference within the float bound. Skips, with
the reason, if QEMU or the cortex-m4 build is missing (it never passes without running the image)."""

from __future__ import annotations

import shutil
import struct
import subprocess

import numpy as np
import pytest
from dsmod.core.controller import Controller
from dsmod.core.export import parse_blob
from dsmod.core.model import Model
from dsmod.cruntime import CController
from firmware_util import F32_REL, runtime

BOARD = "build/cortex-m4/firmware/board"
# host float vs board: same IEEE single arithmetic, only libm (glibc vs newlib sinf/cosf/expf/logf) differs
BOARD_TOL = 2e-6  # rad (measured: 1 ulp, 1.2e-7)


def _floats(words: list[str]) -> np.ndarray:
    return np.array([struct.unpack("<f", struct.pack("<I", int(w, 16)))[0] for w in words], dtype=float)


@pytest.fixture(scope="module")
def board_run(repo):
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        pytest.skip("qemu-system-arm is not installed (Debian package qemu-system-arm): board image not run")
    elf = repo / BOARD / "dsm_board.elf"
    blob = repo / BOARD / "dsm_params.bin"
    if not elf.is_file() or not blob.is_file():
        pytest.skip(f"{elf} not built: run `cmake --preset cortex-m4 && cmake --build --preset cortex-m4`")
    proc = subprocess.run(
        [qemu, "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
         "-kernel", str(elf)],
        capture_output=True, text=True, timeout=120)
    return proc, blob.read_bytes(), repo / BOARD / "hoap2_reach.npz"


def _parse(stdout: str) -> tuple[dict[str, int], np.ndarray, np.ndarray, str]:
    lines = stdout.strip().splitlines()
    assert lines[0].startswith("DSM-BOARD v1"), lines[:2]
    head = dict(kv.split("=") for kv in lines[0].split()[2:])
    info = {k: int(v) for k, v in head.items()}
    assert lines[1].startswith("GOAL ")
    goal = _floats(lines[1].split()[1:])
    rows = []
    for i, ln in enumerate(lines[2:-1]):
        parts = ln.split()
        assert int(parts[0]) == i
        rows.append(_floats(parts[1:]))
    return info, goal, np.array(rows), lines[-1]


def test_board_image_matches_host_float_build(board_run) -> None:
    proc, blob, _ = board_run
    assert proc.returncode == 0, f"board exit status {proc.returncode}: {proc.stdout[-500:]}{proc.stderr}"
    info, goal, cmds, end = _parse(proc.stdout)
    assert end == "DSM-END errors=0 status=0"
    n, m, T = info["n"], info["m"], info["T"]
    assert cmds.shape == (info["ticks"], n) and info["ticks"] == 2 * T
    assert info["goal_status"] == 0
    b = parse_blob(blob, real="f32")
    assert (b.n, b.m, b.T) == (n, m, T)

    runtime("f32")
    host = CController(blob, real="f32")
    host.set_goal(x=goal[:m])
    # the board's goal posture (IK on the board) and the host's agree to float round-off
    np.testing.assert_allclose(host.g2, goal, atol=BOARD_TOL)
    theta = b.start[m:].copy()
    ref = []
    for _ in range(info["ticks"]):
        theta, _ = host.step(theta)
        ref.append(theta)
    ref = np.array(ref)
    err = np.max(np.abs(cmds - ref))
    assert err <= BOARD_TOL, f"board vs host float: max |Δθ| = {err:.3g} rad"
    # and the movement happened and reached the goal
    assert np.max(np.ptp(cmds, axis=0)) > 0.1
    x_final, _ = host.cmodel.fk_jacobian(cmds[-1])
    assert np.linalg.norm(x_final - goal[:m]) < 2e-3


def test_board_image_matches_python_reference(board_run) -> None:
    proc, blob, model_file = board_run
    if not model_file.is_file():
        pytest.skip(f"{model_file} missing (the cortex-m4 build trains it)")
    info, goal, cmds, _ = _parse(proc.stdout)
    b = parse_blob(blob, real="f32")
    model = Model.load(model_file)
    ctl = Controller(model, ik_iters=b.ik_iters, ik_mu=b.ik_mu, ik_damping=b.ik_damping,
                     alpha=b.alpha, beta=b.beta, gamma0=b.gamma0, t_ref=b.t_ref)
    ctl.set_goal(x=goal[: b.m])
    theta = model.start[b.m :].copy()
    ref = []
    for _ in range(info["ticks"]):
        theta, _ = ctl.step(theta)
        ref.append(theta)
    ref = np.array(ref)
    span = np.max(np.ptp(ref, axis=0))
    assert np.max(np.abs(cmds - ref)) <= F32_REL * span
