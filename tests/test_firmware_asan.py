"""The loader and parity suites again, against the AddressSanitizer + UBSan builds of the runtime
(presets ``asan`` and ``asan-float``): the cffi module is compiled with -fsanitize=address,undefined, the
ASan runtime is preloaded into a child pytest, and PYTHONMALLOC=malloc puts every Python buffer (each blob
the loader sees is copied into one of exactly its length) under ASan's redzones. A negative control shows
that a read past a buffer is caught in this set-up. Builds the two libraries if needed (only the
``dsm_shared`` target, ~1 min); skips with the reason if the toolchain cannot."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

PRESETS = {"f64": "asan", "f32": "asan-float"}


def _asan_env(repo) -> dict[str, str]:
    lib = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True)
    lib = lib.stdout.strip()
    if not lib or not os.path.isabs(lib):
        pytest.skip("gcc's libasan.so not found")
    env = dict(os.environ)
    env.update(
        LD_PRELOAD=lib,
        PYTHONMALLOC="malloc",
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:exitcode=66",
        UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:exitcode=67",
        DSM_ASAN_CHILD="1",
        DSM_CRUNTIME_BUILD_F64=str(repo / "build" / PRESETS["f64"]),
        DSM_CRUNTIME_BUILD_F32=str(repo / "build" / PRESETS["f32"]),
    )
    return env


@pytest.fixture(scope="module")
def asan_builds(repo):
    if os.environ.get("DSM_ASAN_CHILD"):
        pytest.skip("already inside the sanitizer run")
    for preset in PRESETS.values():
        facts = repo / "build" / preset / "firmware" / "dsm_build.json"
        steps = [] if facts.is_file() else [["cmake", "--preset", preset]]
        steps.append(["cmake", "--build", "--preset", preset, "--target", "dsm_shared"])
        for cmd in steps:
            r = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=900)
            if r.returncode != 0:
                pytest.fail(f"{' '.join(cmd)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return _asan_env(repo)


def test_negative_control_overread_is_caught(repo, asan_builds) -> None:
    """Lie to the loader about the length of a 64-byte buffer: ASan must stop the process."""
    code = (
        "import struct\n"
        "from dsmod import cruntime\n"
        "rt = cruntime.load('f64')\n"
        "assert rt.info['sanitize']\n"
        "total = rt.lib.dsm_blob_length(1, 1, 0)\n"
        "hdr = struct.pack('<4s9I24x', b'DSMB', 1, 8, 0, 1, 1, 0, 10, 0, total)\n"
        "buf = rt.ffi.new('uint8_t[]', hdr)\n"
        "m = rt.ffi.new('dsm_model *')\n"
        "print('status', rt.lib.dsm_model_load(m, buf, total))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=repo, env=asan_builds, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 66, (r.returncode, r.stdout, r.stderr[-3000:])
    assert "heap-buffer-overflow" in r.stderr


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_loader_and_parity_under_asan(repo, asan_builds, real: str) -> None:
    tests = [f"tests/test_firmware_{name}.py" for name in ("loader", "stages", "reproduce")]
    r = subprocess.run(
        # all loader and stage tests; the closed-loop scenarios that the plain run already covers in full are
        # thinned out (ASan makes the interpreter ~3x slower)
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-k",
         f"{real} and not (paper1d or default_goal or target_switch or random_models)", *tests],
        cwd=repo, env=asan_builds, capture_output=True, text=True, timeout=900)
    tail = (r.stdout[-3000:] + r.stderr[-3000:])
    assert r.returncode == 0, tail
    assert " passed" in r.stdout and "skipped" not in r.stdout.splitlines()[-1], tail
