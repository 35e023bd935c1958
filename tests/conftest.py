"""Shared fixtures. Stable names other suites rely on:

``repo`` (Path of the repository root), ``demos_dir`` (data/demos), ``hoap2`` (the 5-DOF Robot),
``paper1d_demos``, ``hoap2_demos``, ``shape_s_demos``, ``shape_loop_demos`` (lists of Demonstration from the
shipped sets), and session-scoped trained models with a fixed K (fast, deterministic):
``model_paper1d`` (K=6, joint-only n=1), ``model_hoap2`` (K=5, hoap2 m=3 n=5), ``model_shape_s`` and
``model_shape_loop`` (K=6, joint-only n=2). The models are shared across the session: do not mutate them
(copy with ``Model.load`` of a saved file, or train your own, if a test must change one).

Skips say why (a binary not built, no private network namespace, ...); with ``DSM_REQUIRE_ALL=1`` (CI:
``.ci/run``) every skip is a failure (tests/require_all.py).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import dsmod
import pytest
from dsmod import load_demos
from dsmod.core.demos import Demonstration
from dsmod.core.train import train
from repo import REPO
from require_all import pytest_make_collect_report, pytest_runtest_makereport  # noqa: F401  (DSM_REQUIRE_ALL=1)

DEMOS = REPO / "data" / "demos"

MODEL_K = {"paper1d": 6, "hoap2": 5, "shape_s": 6, "shape_loop": 6}


@pytest.fixture(scope="session", autouse=True)
def _model_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """``dsmod sim`` without a blob keeps the models it trains (dsmod.loop.model_cache): in the session's own
    folder here, never the user's cache (the child processes inherit it)."""
    old = os.environ.get("DSMOD_CACHE_DIR")
    os.environ["DSMOD_CACHE_DIR"] = str(tmp_path_factory.mktemp("model-cache"))
    yield
    if old is None:
        os.environ.pop("DSMOD_CACHE_DIR", None)
    else:
        os.environ["DSMOD_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def demos_dir() -> Path:
    return DEMOS


@pytest.fixture(scope="session")
def hoap2() -> dsmod.Robot:
    return dsmod.load_robot("hoap2")


@pytest.fixture(scope="session")
def paper1d_demos() -> list[Demonstration]:
    return load_demos(DEMOS / "paper1d")


@pytest.fixture(scope="session")
def hoap2_demos() -> list[Demonstration]:
    return load_demos(DEMOS / "hoap2_reach")


@pytest.fixture(scope="session")
def shape_s_demos() -> list[Demonstration]:
    return load_demos(DEMOS / "shapes2d" / "s")


@pytest.fixture(scope="session")
def shape_loop_demos() -> list[Demonstration]:
    return load_demos(DEMOS / "shapes2d" / "loop")


@pytest.fixture(scope="session")
def model_paper1d(paper1d_demos: list[Demonstration]) -> dsmod.Model:
    return train(paper1d_demos, n_components=MODEL_K["paper1d"])


@pytest.fixture(scope="session")
def model_hoap2(hoap2_demos: list[Demonstration]) -> dsmod.Model:
    return train(hoap2_demos, n_components=MODEL_K["hoap2"], robot="hoap2")


@pytest.fixture(scope="session")
def model_shape_s(shape_s_demos: list[Demonstration]) -> dsmod.Model:
    return train(shape_s_demos, n_components=MODEL_K["shape_s"])


@pytest.fixture(scope="session")
def model_shape_loop(shape_loop_demos: list[Demonstration]) -> dsmod.Model:
    return train(shape_loop_demos, n_components=MODEL_K["shape_loop"])


# ---- the LCM loop: binaries and the private network namespace (skip with the reason, never pass silently) --
@pytest.fixture(scope="session")
def node_bin() -> Path:
    from dsmod.loop.process import find_binary

    try:
        return find_binary("dsm_node")
    except ValueError as exc:
        pytest.skip(f"dsm_node not built: {exc}")


@pytest.fixture(scope="session")
def need_netns() -> None:
    from dsmod.loop import netns

    why = netns.reason_unavailable()
    if why is not None:
        pytest.skip(f"no private network namespace on this machine ({why}): LCM udpm tests need one")


@pytest.fixture(scope="session")
def loop_binaries(node_bin: Path, need_netns: None) -> None:
    """The whole loop can run: controller node, joint server and a private network namespace."""
    from dsmod.loop.process import find_binary

    try:
        find_binary("hoap2_sim")
    except ValueError as exc:
        pytest.skip(f"hoap2_sim not built: {exc}")
