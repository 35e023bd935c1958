"""The libFuzzer harnesses of fuzz/ in CI: built with clang-14 (-fsanitize=fuzzer,address,undefined) in
double and float, each run briefly and deterministically (a fixed -seed and -runs, on the seed corpus of
fuzz/corpus/<harness>/, read-only); any finding fails. Every input in fuzz/regressions/<harness>/ (inputs
that once broke an invariant, named ..._f64 / ..._f32 for their precision) must run clean, and a
negative control shows a violation is reported. Plus minimal cffi cases of the kept regressions.

Budget: ``DSMOD_FUZZ_RUNS`` scales the runs (default 1: 20000 loader inputs, 400 controller runs, a few
seconds each); ``DSMOD_FUZZ_SECONDS`` runs each harness for that long instead (fuzz/run.sh does the long
runs). Skips with the reason if clang-14 or its fuzzer runtime is missing.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from dsmod.core.export import layout, reseal
from firmware_util import runtime
from repo import REPO

FUZZ = REPO / "fuzz"
OUT = REPO / "build" / "fuzz-pytest"
HARNESSES = ["fuzz_blob_loader", "fuzz_controller"]
REALS = ["f64", "f32"]
RUNS = {"fuzz_blob_loader": 20000, "fuzz_controller": 400}
MAX_LEN = {"fuzz_blob_loader": 4096, "fuzz_controller": 1024}


@pytest.fixture(scope="module")
def harnesses() -> Path:
    if shutil.which("clang-14") is None:
        pytest.skip("clang-14 not installed (apt-get install clang-14 libclang-rt-14-dev)")
    # a guard against a hung build only: building every harness with ASan and UBSan takes minutes, far longer on a
    # loaded machine (900 s was exceeded at a load average of 25 on 2 cores)
    r = subprocess.run(["bash", str(FUZZ / "build.sh"), str(OUT)], cwd=REPO, capture_output=True, text=True,
                       timeout=3600)
    if r.returncode != 0:
        pytest.fail(f"fuzz/build.sh failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return OUT


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("DSMOD_FUZZ_KNOWN", None)  # CI never skips a known finding
    env.update(ASAN_OPTIONS="detect_leaks=1:abort_on_error=1", UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return env


def _finding(out: str) -> str:
    for line in out.splitlines():
        if "invariant violated" in line or "ERROR:" in line or "runtime error" in line:
            return line
    return out[-1500:]


@pytest.mark.parametrize("harness", HARNESSES)
@pytest.mark.parametrize("real", REALS)
def test_harness_finds_nothing(harnesses: Path, harness: str, real: str, tmp_path: Path) -> None:
    exe = harnesses / real / harness
    work = tmp_path / "corpus"  # new units go here, the repository's seed corpus is only read
    work.mkdir()
    seconds = os.environ.get("DSMOD_FUZZ_SECONDS")
    budget = [f"-max_total_time={int(seconds)}"] if seconds else [
        f"-runs={RUNS[harness] * int(os.environ.get('DSMOD_FUZZ_RUNS', '1'))}"]
    cmd = [str(exe), str(work), str(FUZZ / "corpus" / harness), "-seed=1", f"-max_len={MAX_LEN[harness]}",
           "-timeout=10", "-rss_limit_mb=2048", f"-artifact_prefix={tmp_path}/", *budget]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=1800)
    artifacts = sorted(p.name for p in tmp_path.iterdir() if p.is_file())
    assert r.returncode == 0 and not artifacts, (
        f"{real} {harness}: finding {artifacts}: {_finding(r.stderr)}\nreproduce: {exe} <artifact>")
    assert "DONE" in r.stderr and "cov:" in r.stderr  # it really ran


def _regressions() -> list[tuple[str, str, Path]]:
    out = []
    for h in HARNESSES:
        for p in sorted((FUZZ / "regressions" / h).glob("*")):
            if p.is_file():
                out.append((h, "f32" if p.name.endswith("_f32") else "f64", p))
    return out


@pytest.mark.parametrize(("harness", "real", "path"), _regressions(), ids=lambda v: getattr(v, "name", v))
def test_regression_input_runs_clean(harnesses: Path, harness: str, real: str, path: Path) -> None:
    """Every kept regression input (fuzz/README.md) runs clean: no invariant violated, no sanitizer report."""
    r = subprocess.run([str(harnesses / real / harness), str(path)], capture_output=True, text=True, env=_env(),
                       timeout=300)
    assert r.returncode == 0, f"{path.name}: {_finding(r.stderr)}"


@pytest.mark.parametrize("harness", HARNESSES)
def test_negative_control_violation_is_reported(harnesses: Path, harness: str, tmp_path: Path) -> None:
    """The chain invariant → abort() → libFuzzer crash report → non-zero exit works."""
    f = tmp_path / "selftest"
    f.write_bytes(b"SELFTEST" + bytes(64))
    env = _env() | {"DSMOD_FUZZ_SELFTEST": "1"}
    r = subprocess.run([str(harnesses / "f64" / harness), str(f)], capture_output=True, text=True, env=env,
                       timeout=60)
    assert r.returncode != 0 and "invariant violated" in r.stderr


# ---- minimal cases of the kept regressions, through cffi ----------------------------------------------
def _set_real(blob: bytearray, table: str, index: int, value: float) -> None:
    """Set element ``index`` of a real table and fix the CRC, in place."""
    lay = layout(blob)
    struct.pack_into(lay.real_format, blob, lay.real(table, index), value)
    blob[:] = reseal(blob)


@pytest.mark.parametrize("real", REALS)
def test_nonfinite_gmr_mean_is_an_error_not_a_full_speed_command(real: str) -> None:
    """A non-finite GMR mean is an error, never a full-speed command. A blob the loader accepts (every
    number finite) whose component 0 has mu_out = slope = huge on the first joint output: the GMR mean is
    -inf and Eq. 21 gives NaN, which the velocity clip alone would turn into -vmax·tick on every joint.
    Contract (dsm_controller.h; the Python reference raises): DSM_E_NONFINITE, the last command held,
    θ̇* = 0."""
    from dsmod import cruntime

    rt = runtime(real)
    blob = bytearray((FUZZ / "corpus" / "fuzz_blob_loader" / f"valid_hoap2_{real}").read_bytes())
    lay = layout(blob)
    n, m = lay.n, 3 * lay.E
    huge = 1e308 if real == "f64" else 3e38
    _set_real(blob, "mu_out", m, huge)  # mu_out[0][m]: the first joint's velocity
    _set_real(blob, "slope", m, huge)  # slope[0][m]
    assert rt.load_status(bytes(blob)) == 0  # the loader accepts it: all finite
    c = cruntime.CController(bytes(blob), runtime=rt)
    held = c.last_command
    cmd, dth = c.step(held, hold_on_error=True)
    status = int(c.ptr.last_status)
    raw = c._vec(c.ptr.dtheta_raw, n)
    assert status == 9, (f"status {rt.status_name(status)} with Eq. 21 solution {raw} and θ̇* {dth} "
                         f"(expected DSM_E_NONFINITE)")
    np.testing.assert_array_equal(cmd, held)
    np.testing.assert_array_equal(dth, np.zeros(n))


def test_python_nonfinite_desired_velocity_is_nonfinite_status(model_hoap2) -> None:  # noqa: ANN001
    """The model of the test above in the Python reference: the tick is held and reported as
    DSM_E_NONFINITE, not as DSM_E_NOT_SPD (12) (scipy's cho_solve rejects a non-finite right-hand side with a
    ValueError, which must not be read as "not positive definite").
    numerics.md §5 / dsm_controller.h: a non-finite intermediate is DSM_E_NONFINITE (9)."""
    import dsmod
    from dsmod.core.model import Model

    mdl = model_hoap2
    means = mdl.means.copy()
    covs = mdl.covs.copy()
    means[0, 1 + mdl.m] = 1e308  # mu_out[0][m]
    covs[0, 1 + mdl.m, 0] = covs[0, 0, 1 + mdl.m] = 1e300  # slope[0][m] huge
    bad = Model(priors=mdl.priors, means=means, covs=covs, n_steps=mdl.n_steps, m=mdl.m, n=mdl.n,
                start=mdl.start, end=mdl.end, var_data=mdl.var_data, robot=mdl.robot)
    c = dsmod.Controller(bad)
    held = c.last_command
    with np.errstate(all="ignore"):
        cmd, dth = c.step(held, hold_on_error=True)
    np.testing.assert_array_equal(cmd, held)
    np.testing.assert_array_equal(dth, np.zeros(mdl.n))
    assert c.last is not None and c.last.status == 9, f"status {c.last.status}: {c.last.message}"
