"""``dsmod sim`` without ``--blob`` / ``--model`` keeps the model it trains (dsmod.loop.model_cache).

* An entry is used only for the same demonstrations (their content), the same options (-K, the robot) and
  the same code: the model it gives equals one trained directly by ``dsmod.train`` on the same data (the
  oracle: the training call itself, not the cache's own earlier output); a demonstration changed by one
  sample, another -K or another code digest misses and trains; an entry whose record names other parts or
  whose model file is corrupt is warned about and never used.
* The command line says which it did (``using the cached model`` / ``cached the trained model``),
  ``--no-cache`` trains and leaves the cache as it was, and a run that cannot start (a missing node) fails
  before anything is trained.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import lcm
import numpy as np
import pytest
from dsmod import load_demos, train
from dsmod.core.model import Model
from dsmod.loop import model_cache
from dsmod.loop.channels import CHANNELS
from dsmod.msg import demo_marker_t, joint_state_t
from repo import REPO

SHIPPED = REPO / "data" / "bucket" / "demos.lcmlog"
K = 2  # one EM fit: fast


def _small_log(path: Path, n: int = 3, nudge: float = 0.0) -> Path:
    """The first ``n`` demonstrations of the shipped log; ``nudge`` added to one joint angle of one sample
    of the last one (a changed demonstration)."""
    src = lcm.EventLog(str(SHIPPED), "r")
    dst = lcm.EventLog(str(path), "w", overwrite=True)
    ends = states = 0
    try:
        for ev in src:
            data = bytes(ev.data)
            if ev.channel == CHANNELS["state"]:
                states += 1
                if nudge and ends == n - 1 and states % 50 == 0:
                    m = joint_state_t.decode(data)
                    m.position = [m.position[0] + nudge, *m.position[1:]]
                    data = m.encode()
            dst.write_event(ev.timestamp, ev.channel, data)
            if ev.channel == CHANNELS["marker"] and demo_marker_t.decode(data).event == demo_marker_t.EVENT_END:
                ends += 1
                if ends == n:
                    break
    finally:
        src.close()
        dst.close()
    return path


def _assert_same_model(a: Model, b: Model) -> None:
    for name in ("priors", "means", "covs", "start", "end"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.n_steps, a.tick, a.modulation) == (b.n_steps, b.tick, b.modulation)


def _direct(log: Path, k: int | None = K) -> Model:
    return train(load_demos(log, robot="hoap2"), n_components=k, robot="hoap2")


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _small_log(tmp_path_factory.mktemp("demos") / "small.lcmlog")


def test_the_same_demonstrations_and_options_hit_and_give_the_trained_model(small: Path, tmp_path: Path) -> None:
    lines: list[str] = []
    first = model_cache.cached_model(small, K, "hoap2", lines.append, folder=tmp_path)
    assert not first.hit and first.path is not None and first.path.parent == tmp_path
    assert any(line.startswith("training on") for line in lines)
    assert lines[-1].startswith(f"cached the trained model in {first.path}")
    lines.clear()
    moved = tmp_path / "elsewhere.lcmlog"
    moved.write_bytes(small.read_bytes())  # the same content under another name: the same entry
    second = model_cache.cached_model(moved, K, "hoap2", lines.append, folder=tmp_path)
    assert second.hit and second.path == first.path
    assert len(lines) == 1 and lines[0].startswith(f"using the cached model {first.path}"), lines
    assert "--no-cache" in lines[0]
    _assert_same_model(Model.load(second.path), _direct(small))


def test_changed_demonstrations_other_options_or_code_never_use_the_entry(small: Path, tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    base = model_cache.cached_model(small, K, "hoap2", folder=tmp_path)
    changed = _small_log(tmp_path / "changed.lcmlog", nudge=1e-6)
    assert len(load_demos(changed)) == len(load_demos(small))
    got = model_cache.cached_model(changed, K, "hoap2", folder=tmp_path)
    assert not got.hit and got.path != base.path
    _assert_same_model(Model.load(got.path), _direct(changed))
    other_k = model_cache.cached_model(small, K + 1, "hoap2", folder=tmp_path)
    assert not other_k.hit and other_k.path not in (base.path, got.path)
    assert Model.load(other_k.path).n_components == K + 1
    monkeypatch.setattr(model_cache, "code_digest", lambda: "another version of the training code")
    other_code = model_cache.cached_model(small, K, "hoap2", folder=tmp_path)
    assert not other_code.hit and other_code.path != base.path
    assert len(list(tmp_path.glob("*.npz"))) == 4


def test_an_entry_that_does_not_match_or_is_corrupt_is_not_used(small: Path, tmp_path: Path) -> None:
    base = model_cache.cached_model(small, K, "hoap2", folder=tmp_path)
    assert base.path is not None
    meta = base.path.with_suffix(".json")
    record = meta.read_text()
    meta.write_text(record.replace(base.meta["demos_sha256"], "0" * 64))  # names other demonstrations
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = model_cache.cached_model(small, K, "hoap2", folder=tmp_path)
    assert not again.hit and any("made from other demonstrations" in str(w.message) for w in caught)
    assert meta.read_text() != record.replace(base.meta["demos_sha256"], "0" * 64)  # replaced
    base.path.write_bytes(base.path.read_bytes()[:100])  # a truncated model file
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fixed = model_cache.cached_model(small, K, "hoap2", folder=tmp_path)
    assert not fixed.hit and any("ignoring the cache entry" in str(w.message) for w in caught)
    _assert_same_model(Model.load(base.path), _direct(small))


def test_the_cache_folder_is_documented_and_overridable(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(model_cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert model_cache.cache_dir() == tmp_path / "xdg" / "dsmod" / "models"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG spec: relative paths are ignored
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert model_cache.cache_dir() == tmp_path / "home" / ".cache" / "dsmod" / "models"
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path / "mine"))
    assert model_cache.cache_dir() == tmp_path / "mine"


def _sim(cache: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    env[model_cache.CACHE_ENV] = str(cache)
    return subprocess.run([sys.executable, "-m", "dsmod.cli", "sim", *argv], env=env, capture_output=True,
                          text=True, timeout=600, stdin=subprocess.DEVNULL)


def _listing(folder: Path) -> dict[str, tuple[int, bytes]]:
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.iterdir())}


def test_dsmod_sim_says_when_it_uses_the_cache(loop_binaries: None, small: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    argv = ("--demos", str(small), "-K", str(K), "--max-ticks", "60")
    first = _sim(cache, *argv)
    assert first.returncode in (0, 1), first.stderr
    assert "dsmod sim: training on" in first.stderr and "dsmod sim: cached the trained model in" in first.stderr
    second = _sim(cache, *argv)
    assert second.returncode == first.returncode, second.stderr
    assert "dsmod sim: using the cached model" in second.stderr and "training on" not in second.stderr
    assert second.stdout == first.stdout  # the same model, the same lockstep run
    before = _listing(cache)
    bypass = _sim(cache, *argv, "--no-cache")
    assert bypass.returncode == first.returncode, bypass.stderr
    assert "dsmod sim: training on" in bypass.stderr and "cache" not in bypass.stderr
    assert bypass.stdout == first.stdout
    assert _listing(cache) == before  # neither read (no utime) nor written


def test_a_run_that_cannot_start_trains_nothing(need_netns: None, small: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    res = _sim(cache, "--demos", str(small), "-K", str(K), "--node-bin", str(tmp_path / "no_node"))
    assert res.returncode == 2
    assert res.stderr.startswith("dsmod: error: ") and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "training" not in res.stderr and not cache.exists()
