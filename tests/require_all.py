"""``DSM_REQUIRE_ALL=1`` (set by ``.ci/run``): a skip is a failure.

Every suite skips with its reason when something it needs is missing here (a binary not built, no private
network namespace, no QEMU or arm toolchain, no clang, no C runtime build). On a developer machine that is
what one wants; in CI it would let a machine without, say, ``unshare`` pass green with every LCM test
skipped. With the switch on, a skipped test (in collection, set-up or the test itself) is reported as
failed, with the skip's reason. An expected failure (xfail) stays what it is.

A pytest plugin: tests/conftest.py imports its hooks; ``pytest -p require_all`` loads it on its own.
"""

from __future__ import annotations

import os
from typing import Any

import pytest

ENV = "DSM_REQUIRE_ALL"

__all__ = ["ENV", "pytest_make_collect_report", "pytest_runtest_makereport", "required"]


def required() -> bool:
    """Whether skips are failures in this run."""
    return os.environ.get(ENV, "") == "1"


def _reason(longrepr: Any) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (file, line, "Skipped: reason")
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def _fail(rep: pytest.TestReport | pytest.CollectReport) -> None:
    rep.outcome = "failed"
    rep.longrepr = f"skipped, but {ENV}=1 makes every skip a failure: {_reason(rep.longrepr)}"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    rep = yield
    if rep.skipped and required() and not hasattr(rep, "wasxfail"):
        _fail(rep)
    return rep


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Any:
    rep = yield
    if rep.skipped and required():
        _fail(rep)
    return rep
