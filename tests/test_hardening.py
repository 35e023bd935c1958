"""Bad model files, bad blobs and bad options: one-line errors, never a traceback, never a run without end.

- The Python validation of a model (``Model.validate``) against the C loader, rule by rule: each mutation of
  a valid model is rejected by both, with the same status (the C side loads the bytes the exporter writes for
  the mutated model, unchecked, through cffi), and the boundary values are accepted by both.
- The limits the host tools share with the firmware (``dsmod.core.limits``) against the headers they mirror.
- Corrupt model files through every command that reads one (``dsmod reproduce`` with both engines,
  ``export``, ``info``, ``sim --model``): exit status non-zero, one line on stderr.
- Bounds on T, the tick, ``train --steps`` / ``--tick`` / ``-K``, a demonstration with a huge gap (run under a
  2 GiB address-space limit: the bound is checked before anything is allocated), ``reproduce --ticks``, and
  blobs with T = 2^31 - 1 or a tick of +inf given to ``dsmod sim``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import resource
import struct
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dsmod import cli
from dsmod.core import limits
from dsmod.core.export import BlobError, layout, parse_blob, reseal, to_blob
from dsmod.core.model import Model, ModelError, random_model
from firmware_util import runtime
from repo import REPO


def _copy(m: Model, **changes: Any) -> Model:
    f = dict(priors=m.priors.copy(), means=m.means.copy(), covs=m.covs.copy(), n_steps=m.n_steps, m=m.m, n=m.n,
             start=m.start.copy(), end=m.end.copy(), var_data=m.var_data.copy(), tick=m.tick, robot=m.robot,
             variance=m.variance, modulation=m.modulation, eps_rel=m.eps_rel, reg=m.reg)
    f.update(changes)
    return Model(**f)


def _robot(m: Model, **changes: Any) -> Model:
    assert m.robot is not None
    return _copy(m, robot=dataclasses.replace(m.robot, **changes))


def _arr(a: np.ndarray, idx: Any, v: float) -> np.ndarray:
    a = np.array(a, dtype=float)
    a[idx] = v
    return a


# (name, mutation of a valid hoap2 model, status both loaders give)
MUTATIONS: list[tuple[str, Callable[[Model], Model], str]] = [
    ("priors sum to 2", lambda m: _copy(m, priors=2 * m.priors), "DSM_E_WEIGHTS"),
    ("a zero prior", lambda m: _copy(m, priors=np.r_[0.0, m.priors[1:] / m.priors[1:].sum()]), "DSM_E_WEIGHTS"),
    ("a negative prior", lambda m: _copy(m, priors=np.r_[-0.1, m.priors[1:] * 1.1 / m.priors[1:].sum()]),
     "DSM_E_WEIGHTS"),
    ("priors off by 1e-6", lambda m: _copy(m, priors=m.priors * (1 + 1e-6)), "DSM_E_WEIGHTS"),
    ("a NaN prior", lambda m: _copy(m, priors=_arr(m.priors, 0, math.nan)), "DSM_E_NONFINITE"),
    ("an infinite covariance", lambda m: _copy(m, covs=_arr(m.covs, (0, 2, 2), math.inf)), "DSM_E_NONFINITE"),
    ("an infinite covariance in t", lambda m: _copy(m, covs=_arr(m.covs, (1, 0, 0), math.inf)),
     "DSM_E_NONFINITE"),
    ("a NaN cross covariance", lambda m: _copy(m, covs=_arr(m.covs, (0, 3, 0), math.nan)), "DSM_E_NONFINITE"),
    ("a zero variance in t", lambda m: _copy(m, covs=_arr(m.covs, (0, 0, 0), 0.0)), "DSM_E_NONFINITE"),
    ("a negative variance in t", lambda m: _copy(m, covs=_arr(m.covs, (0, 0, 0), -1.0)), "DSM_E_VARIANCE"),
    ("a variance in t of 1e308", lambda m: _copy(m, covs=_arr(m.covs, (0, 0, 0), 1e308)), "DSM_E_VARIANCE"),
    ("a NaN mean", lambda m: _copy(m, means=_arr(m.means, (2, 4), math.nan)), "DSM_E_NONFINITE"),
    ("a data variance of 0", lambda m: _copy(m, var_data=_arr(m.var_data, 1, 0.0)), "DSM_E_VARIANCE"),
    ("a negative data variance", lambda m: _copy(m, var_data=_arr(m.var_data, 0, -1e-6)), "DSM_E_VARIANCE"),
    ("an infinite data variance", lambda m: _copy(m, var_data=_arr(m.var_data, 0, math.inf)), "DSM_E_NONFINITE"),
    ("eps_rel 0", lambda m: _copy(m, eps_rel=0.0), "DSM_E_VARIANCE"),
    ("a NaN start", lambda m: _copy(m, start=_arr(m.start, 3, math.nan)), "DSM_E_NONFINITE"),
    ("an infinite end", lambda m: _copy(m, end=_arr(m.end, 0, -math.inf)), "DSM_E_NONFINITE"),
    ("tick 0", lambda m: _copy(m, tick=0.0), "DSM_E_FORMAT"),
    ("tick -0.01", lambda m: _copy(m, tick=-0.01), "DSM_E_FORMAT"),
    ("tick 1e-9", lambda m: _copy(m, tick=1e-9), "DSM_E_FORMAT"),
    ("tick just under the minimum", lambda m: _copy(m, tick=limits.MIN_TICK * (1 - 1e-9)), "DSM_E_FORMAT"),
    ("tick 11 s", lambda m: _copy(m, tick=11.0), "DSM_E_FORMAT"),
    ("tick +inf", lambda m: _copy(m, tick=math.inf), "DSM_E_NONFINITE"),
    ("tick NaN", lambda m: _copy(m, tick=math.nan), "DSM_E_NONFINITE"),
    ("T 0", lambda m: _copy(m, n_steps=0), "DSM_E_FORMAT"),
    ("T -5", lambda m: _copy(m, n_steps=-5), "DSM_E_FORMAT"),
    ("T over the maximum", lambda m: _copy(m, n_steps=limits.MAX_T + 1), "DSM_E_FORMAT"),
    ("T 2^31 - 1", lambda m: _copy(m, n_steps=2**31 - 1), "DSM_E_FORMAT"),
    ("T 10^9", lambda m: _copy(m, n_steps=10**9), "DSM_E_FORMAT"),
    ("vmax 0", lambda m: _robot(m, vmax=_arr(m.robot.vmax, 2, 0.0)), "DSM_E_FORMAT"),  # type: ignore[union-attr]
    ("a negative vmax", lambda m: _robot(m, vmax=_arr(m.robot.vmax, 0, -5.0)), "DSM_E_FORMAT"),  # type: ignore[union-attr]
    ("an infinite vmax", lambda m: _robot(m, vmax=_arr(m.robot.vmax, 0, math.inf)), "DSM_E_NONFINITE"),  # type: ignore[union-attr]
    ("a negative limit margin", lambda m: _robot(m, limit_margin=-0.01), "DSM_E_FORMAT"),
    ("limits narrower than the margins", lambda m: _robot(m, upper=_arr(m.robot.upper, 1, m.robot.lower[1] + 0.01)),  # type: ignore[union-attr]
     "DSM_E_FORMAT"),
    ("a zero joint axis", lambda m: _robot(m, axes=_arr(m.robot.axes, (1, 1), 0.0)), "DSM_E_FORMAT"),  # type: ignore[union-attr]
    ("an infinite translation", lambda m: _robot(m, translations=_arr(m.robot.translations, (1, 0), math.inf)),  # type: ignore[union-attr]
     "DSM_E_NONFINITE"),
    ("a parent after its child", lambda m: _robot(m, parents=np.array([-1, 2, 1, 2, 3])), "DSM_E_FORMAT"),
    ("an effector on a missing joint", lambda m: _robot(m, effector_joints=np.array([7])), "DSM_E_FORMAT"),
]

# boundary values both loaders accept
ACCEPTED: list[tuple[str, Callable[[Model], Model]]] = [
    ("T at the maximum", lambda m: _copy(m, n_steps=limits.MAX_T)),
    ("T 1", lambda m: _copy(m, n_steps=1)),
    ("tick at the minimum", lambda m: _copy(m, tick=limits.MIN_TICK)),
    ("tick at the maximum", lambda m: _copy(m, tick=limits.MAX_TICK)),
    ("priors off by 1e-12", lambda m: _copy(m, priors=m.priors * (1 + 1e-12))),
    ("limit margin 0", lambda m: _robot(m, limit_margin=0.0)),
]


def _c_status(rt: Any, model: Model) -> str:
    try:
        blob = to_blob(model, real="f64", check=False)
    except (ValueError, struct.error) as exc:  # not even writable: no blob holds it
        pytest.fail(f"mutation cannot be written as a blob: {exc}")
    return rt.status_name(rt.load_status(blob))


@pytest.mark.parametrize("name,mutate,code", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_each_mutation_is_rejected_by_python_and_by_the_c_loader(model_hoap2: Model, name: str,
                                                                  mutate: Callable[[Model], Model],
                                                                  code: str) -> None:
    rt = runtime("f64")
    bad = mutate(model_hoap2)
    with pytest.raises(ModelError) as exc:
        bad.validate()
    assert exc.value.code == code, str(exc.value)
    assert _c_status(rt, bad) == code
    with pytest.raises(BlobError) as bexc:  # the exporter refuses it too, with the same code
        to_blob(bad)
    assert bexc.value.code == code


@pytest.mark.parametrize("name,mutate", ACCEPTED, ids=[a[0] for a in ACCEPTED])
def test_boundary_values_are_accepted_by_both(model_hoap2: Model, name: str,
                                              mutate: Callable[[Model], Model]) -> None:
    rt = runtime("f64")
    good = mutate(model_hoap2)
    good.validate()
    assert _c_status(rt, good) == "DSM_OK"
    parse_blob(to_blob(good))


def test_k_over_the_firmware_maximum_is_rejected_by_both(hoap2: Any) -> None:
    rt = runtime("f64")
    for K, want in ((limits.MAX_COMPONENTS, "DSM_OK"), (limits.MAX_COMPONENTS + 1, "DSM_E_DIMENSION")):
        m = random_model(np.random.default_rng(K), hoap2, K=K, T=100)
        assert _c_status(rt, m) == want
        if want == "DSM_OK":
            m.validate()
        else:
            with pytest.raises(ModelError) as exc:
                m.validate()
            assert exc.value.code == want and "DSM_MAX_COMPONENTS" in str(exc.value)


def test_limits_match_the_firmware_headers() -> None:
    inc = REPO / "firmware/include/dsm"
    text = (inc / "dsm_types.h").read_text() + (inc / "dsm_model.h").read_text()

    def define(name: str) -> float:
        m = re.search(rf"#define {name} \(?([0-9.eE+-]+)u?\)?", text)
        assert m, name
        return float(m.group(1))

    assert define("DSM_MAX_COMPONENTS") == limits.MAX_COMPONENTS
    assert define("DSM_MAX_JOINTS") == limits.MAX_JOINTS
    assert define("DSM_MAX_EFFECTORS") == limits.MAX_EFFECTORS
    assert define("DSM_BLOB_MAX_IK_ITERS") == limits.MAX_IK_ITERS
    assert define("DSM_BLOB_MAX_T") == limits.MAX_T
    assert define("DSM_BLOB_MIN_TICK") == limits.MIN_TICK
    assert define("DSM_BLOB_MAX_TICK") == limits.MAX_TICK


# ---- blobs: T and tick in the header / scalars, both loaders -----------------------------------------------
def _blob_with(blob: bytes, *, T: int | None = None, tick: float | None = None) -> bytes:
    b, lay = bytearray(blob), layout(blob)
    if T is not None:
        struct.pack_into("<I", b, lay.header("T"), T & 0xFFFFFFFF)
    if tick is not None:
        struct.pack_into(lay.real_format, b, lay.real("tick"), tick)
    return reseal(b)


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("T,want", [(2**31 - 1, "DSM_E_FORMAT"), (limits.MAX_T + 1, "DSM_E_FORMAT"),
                                    (limits.MAX_T, "DSM_OK"), (2**32 - 5, "DSM_E_FORMAT")])
def test_blob_T_bound_in_both_loaders(model_hoap2: Model, real: str, T: int, want: str) -> None:
    rt = runtime(real)
    blob = _blob_with(to_blob(model_hoap2, real=real), T=T)
    assert rt.status_name(rt.load_status(blob)) == want
    if want == "DSM_OK":
        assert parse_blob(blob, real=real).T == T  # type: ignore[arg-type]
    else:
        with pytest.raises(BlobError) as exc:
            parse_blob(blob, real=real)  # type: ignore[arg-type]
        assert exc.value.code == want


@pytest.mark.parametrize("real", ["f64", "f32"])
@pytest.mark.parametrize("tick,want", [(math.inf, "DSM_E_NONFINITE"), (0.0, "DSM_E_FORMAT"),
                                       (-0.01, "DSM_E_FORMAT"), (5e-5, "DSM_E_FORMAT"), (10.5, "DSM_E_FORMAT"),
                                       (1e-4, "DSM_OK"), (10.0, "DSM_OK")])
def test_blob_tick_bound_in_both_loaders(model_hoap2: Model, real: str, tick: float, want: str) -> None:
    rt = runtime(real)
    blob = _blob_with(to_blob(model_hoap2, real=real), tick=tick)
    assert rt.status_name(rt.load_status(blob)) == want
    try:
        parse_blob(blob, real=real)  # type: ignore[arg-type]
        py = "DSM_OK"
    except BlobError as exc:
        py = exc.code
    assert py == want


def test_fuzz_corpus_holds_the_bound_blobs() -> None:
    corpus = REPO / "fuzz" / "corpus" / "fuzz_blob_loader"
    for real in ("f32", "f64"):
        for name in ("T_int32_max", "T_over_max", "tick_inf", "tick_under_min"):
            data = (corpus / f"{name}_{real}").read_bytes()
            with pytest.raises(BlobError):
                parse_blob(data, real=real)  # type: ignore[arg-type]


# ---- corrupt model files through every command ---------------------------------------------------------
def _rewrite_meta(src: Path, dst: Path, edit: Callable[[dict[str, Any]], Any]) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    new = edit(meta)
    meta = meta if new is None else new
    with open(dst, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    return dst


def _del(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda meta: meta.pop(key) and None


def _set(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    return lambda meta: meta.__setitem__(key, value)


def _robot_list(meta: dict[str, Any]) -> None:
    meta["robot"] = json.dumps([1, 2, 3])


def _robot_joints_broken(meta: dict[str, Any]) -> None:
    d = json.loads(meta["robot"])
    d["robot"]["joints"][2] = {"name": "j"}
    meta["robot"] = json.dumps(d)


CORRUPT: list[tuple[str, Callable[[dict[str, Any]], Any]]] = [
    ("metadata without robot", _del("robot")),
    ("n_steps null", _set("n_steps", None)),
    ("n_steps -5", _set("n_steps", -5)),
    ("n_steps 1.5", _set("n_steps", 1.5)),
    ("n_steps 10^9", _set("n_steps", 10**9)),
    ("metadata a JSON list", lambda meta: [meta]),
    ("robot description a JSON list", _robot_list),
    ("robot description a JSON number", _set("robot", 3)),
    ("robot joint without fields", _robot_joints_broken),
    ("tick 0", _set("tick", 0)),
    ("tick -0.01", _set("tick", -0.01)),
    ("tick a string", _set("tick", "fast")),
    ("modulation unknown", _set("modulation", "jerk")),
]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory, model_hoap2: Model) -> Path:
    p = tmp_path_factory.mktemp("model") / "ok.npz"
    model_hoap2.save(p)
    return p


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = cli.main(argv)
    err = capsys.readouterr().err
    return rc, err


def _one_line_error(err: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("dsmod: error:"), err
    assert "Traceback" not in err


def _corrupt_files(model_file: Path, tmp_path: Path) -> list[tuple[str, Path]]:
    out = [(name, _rewrite_meta(model_file, tmp_path / f"{i}.npz", edit)) for i, (name, edit) in enumerate(CORRUPT)]
    data = model_file.read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 100):
        p = tmp_path / f"trunc{cut}.npz"
        p.write_bytes(data[:cut])
        out.append((f"truncated at {cut} bytes", p))
    return out


@pytest.mark.parametrize("command", ["reproduce-python", "reproduce-c", "export", "info"])
def test_corrupt_model_files_give_one_line(model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          command: str) -> None:
    if command == "reproduce-c":
        runtime("f64")
    for name, path in _corrupt_files(model_file, tmp_path):
        if command.startswith("reproduce"):
            argv = ["reproduce", str(path), "-o", str(tmp_path / "t.csv"), "--engine", command.split("-")[1]]
        elif command == "export":
            argv = ["export", str(path), "-o", str(tmp_path / "p.bin")]
        else:
            argv = ["info", str(path)]
        rc, err = _cli(argv, capsys)
        assert rc != 0, f"{name}: accepted"
        if command == "info":
            assert rc == 1, name
        _one_line_error(err)
        assert str(path) in err, f"{name}: {err}"
        assert "unexpected key" not in err, f"{name}: {err}"
    # the valid file still works with each command
    ok = {"reproduce-python": ["reproduce", str(model_file), "-o", str(tmp_path / "t.csv"), "--ticks", "5"],
          "reproduce-c": ["reproduce", str(model_file), "-o", str(tmp_path / "t.csv"), "--ticks", "5",
                          "--engine", "c"],
          "export": ["export", str(model_file), "-o", str(tmp_path / "p.bin")],
          "info": ["info", str(model_file)]}[command]
    assert cli.main(ok) == 0


def test_negative_tick_no_longer_drives_the_python_reproduce(model_file: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """Both engines reject the file the C engine rejected alone before, with the loader's reason."""
    bad = _rewrite_meta(model_file, tmp_path / "neg.npz", _set("tick", -0.01))
    for engine in ("python", "c"):
        rc, err = _cli(["reproduce", str(bad), "-o", str(tmp_path / "t.csv"), "--engine", engine], capsys)
        assert rc == 2 and "tick" in err and "DSM_E_FORMAT" in err, err
        assert not (tmp_path / "t.csv").exists()


# ---- bounds of the commands ----------------------------------------------------------------------------
@pytest.mark.parametrize("ticks", ["0", "-1", str(limits.MAX_RUN_TICKS + 1)])
def test_reproduce_ticks_bounds(model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                ticks: str) -> None:
    rc, err = _cli(["reproduce", str(model_file), "-o", str(tmp_path / "t.csv"), "--ticks", ticks], capsys)
    assert rc == 2
    _one_line_error(err)
    assert f"1..{limits.MAX_RUN_TICKS}" in err


@pytest.mark.parametrize("args,needle", [
    (["-K", "17"], "DSM_MAX_COMPONENTS"),
    (["--k-range", "2:17"], "DSM_MAX_COMPONENTS"),
    (["--steps", "1000000000"], "DSM_BLOB_MAX_T"),
    (["--steps", "0"], "DSM_BLOB_MAX_T"),
    (["--tick", "1e-9"], "DSM_BLOB_MIN_TICK"),
    (["--tick", "0"], "DSM_BLOB_MIN_TICK"),
    (["--tick", "nan"], "DSM_BLOB_MIN_TICK"),
    (["--tick", "100"], "DSM_BLOB_MIN_TICK"),
])
def test_train_refuses_what_the_firmware_cannot_take(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     args: list[str], needle: str) -> None:
    out = tmp_path / "m.npz"
    rc, err = _cli(["train", str(REPO / "data/demos/paper1d"), "-o", str(out), "-q", *args], capsys)
    assert rc == 2 and not out.exists()
    _one_line_error(err)
    assert needle in err
    if "-K" in args:
        assert str(limits.MAX_COMPONENTS) in err


def test_train_at_the_component_maximum_writes_a_model_every_command_takes(tmp_path: Path) -> None:
    out = tmp_path / "m16.npz"
    assert cli.main(["train", str(REPO / "data/demos/paper1d"), "-o", str(out), "-q", "-K", "16"]) == 0
    assert Model.load(out).n_components == limits.MAX_COMPONENTS
    assert cli.main(["export", str(out), "-o", str(tmp_path / "p.bin")]) == 0


def _limit_memory() -> None:  # in the child: 2 GiB of address space
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


def test_a_demonstration_gap_is_refused_before_allocating(tmp_path: Path) -> None:
    demos = tmp_path / "gap"
    demos.mkdir()
    for i in range(3):
        t = np.r_[0.0, 0.5, 1.0, 1e7 + i]  # a 10^7 s gap before the last sample
        np.savetxt(demos / f"d{i}.csv", np.c_[t, np.linspace(0, 1, 4)], delimiter=",", header="t,q0",
                   comments="")
    r = subprocess.run([sys.executable, "-m", "dsmod.cli", "train", str(demos), "-o", str(tmp_path / "m.npz"),
                        "-q"], capture_output=True, text=True, preexec_fn=_limit_memory, timeout=300,
                       env={"PYTHONPATH": str(REPO / "host_tools"), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 2, r.stderr[-2000:]
    _one_line_error(r.stderr)
    assert "DSM_BLOB_MAX_T" in r.stderr and "MemoryError" not in r.stderr


# ---- dsmod info on npz files ------------------------------------------------------------------------------
def test_info_tells_a_model_from_demonstrations(tmp_path: Path, model_file: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from dsmod import load_demos
    from dsmod.core.demos import save_demos_npz

    demos = tmp_path / "demos.npz"
    save_demos_npz(load_demos(REPO / "data/demos/paper1d"), demos)
    rc, _ = _cli(["info", str(demos)], capsys)
    assert rc == 0
    bad = _rewrite_meta(model_file, tmp_path / "bad.npz", _set("n_steps", None))
    rc, err = _cli(["info", str(bad)], capsys)
    assert rc == 1 and "n_steps" in err and "unexpected key" not in err
    with zipfile.ZipFile(bad) as zf:
        assert "meta.npy" in zf.namelist()  # the oracle: it is a model file, and reported as one


# ---- dsmod sim: option checks and blobs, before anything is started --------------------------------------
@pytest.mark.parametrize("args,needle", [
    (["--perturb", "60:0=nan"], "finite"),
    (["--perturb", "60:0=inf"], "finite"),
    (["--perturb", "60:0=0.1@nan"], "duration"),
    (["--perturb", "60:0=0.1@-1"], "duration"),
    (["--max-ticks", "0"], "--max-ticks"),
    (["--max-ticks", "-1"], "--max-ticks"),
    (["--max-ticks", str(limits.MAX_RUN_TICKS + 1)], "--max-ticks"),
    (["--switch", "0:0.1,0.1,0.1"], "tick"),
])
def test_sim_option_checks(capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    rc, err = _cli(["sim", "--blob", "/nonexistent.bin", *args], capsys)
    assert rc == 2
    _one_line_error(err)
    assert needle in err and "nonexistent" not in err  # the option is refused before the blob is read


@pytest.mark.parametrize("what", ["T_int32_max", "tick_inf"])
def test_sim_reports_a_bad_blob_as_a_bad_blob(need_netns: None, model_hoap2: Model, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str], what: str) -> None:
    blob = tmp_path / "bad.bin"
    good = to_blob(model_hoap2)
    blob.write_bytes(_blob_with(good, T=2**31 - 1) if what == "T_int32_max" else _blob_with(good, tick=math.inf))
    rc, err = _cli(["sim", "--blob", str(blob)], capsys)
    assert rc == 2
    _one_line_error(err)
    assert str(blob) in err and ("DSM_E_FORMAT" if what == "T_int32_max" else "DSM_E_NONFINITE") in err
    assert "rate" not in err


# ---- dsmod sim: an unreachable goal ends the run at once ---------------------------------------------
def test_sim_refuses_an_unreachable_handle_up_front(capsys: pytest.CaptureFixture[str], hoap2: Any) -> None:
    rc, err = _cli(["sim", "--blob", "/nonexistent.bin", "--handle", "10,10,10"], capsys)
    assert rc == 2
    _one_line_error(err)
    assert "out of the arm's reach" in err and "nonexistent" not in err
    rc, err = _cli(["sim", "--blob", "/nonexistent.bin", "--switch", "50:0,0.5,0"], capsys)
    assert rc == 2 and "--switch at tick 50" in err
    # the bound is a true bound: no posture puts the hand farther (the oracle: FK over random postures)
    rng = np.random.default_rng(3)
    th = rng.uniform(hoap2.lower, hoap2.upper, size=(20000, hoap2.n_joints))
    assert np.max(np.linalg.norm(hoap2.fk(th), axis=1)) <= hoap2.reach()[0]


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_sim_stops_at_once_when_the_node_rejects_the_goal(loop_binaries: None, model_hoap2: Model,
                                                           tmp_path: Path, lockstep: bool) -> None:
    from dsmod.loop.process import SimError
    from dsmod.loop.sim import run_sim

    blob = tmp_path / "p.bin"
    blob.write_bytes(to_blob(model_hoap2))
    with pytest.raises(SimError) as exc:  # sent as given: the node's own check rejects it
        run_sim(blob, handle=(10.0, 10.0, 10.0), check_goals=False, lockstep=lockstep, timeout_s=120)
    msg = str(exc.value)
    assert "did not finish" not in msg, msg  # ended by the rejection, not by the time-out
    assert "goal 1 (x = 10, 10, 10)" in msg
    assert ("did not start the movement" if lockstep else "rejected goal 1") in msg
