"""Shared fixtures and options; the helpers tests import are in the ``helpers`` package.

``fakes``: a ``helpers.FakeProcesses`` in the test's ``tmp_path``; every fake it
started is stopped after the test. ``--run-slow`` runs the tests marked
``@pytest.mark.slow``. Hypothesis runs without deadlines (see the profile below).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import FakeProcesses
from hypothesis import HealthCheck, settings

# The suite must pass on a machine whose cores other processes keep busy: a property's
# correctness never depends on how fast an example runs, so no per-example deadline and no
# "too slow" health check (both fail only under load). Per-test settings still apply.
settings.register_profile(
    "loaded-machine", deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("loaded-machine")


@pytest.fixture
def fakes(tmp_path: Path) -> Iterator[FakeProcesses]:
    procs = FakeProcesses(tmp_path)
    try:
        yield procs
    finally:
        procs.close()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--run-slow", action="store_true", default=False, help="also run @pytest.mark.slow tests"
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow (soak) variant: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
