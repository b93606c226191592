"""``devices.accel``: RANGER_DRIVER_PURE selects the pure path (anything but empty or ``0``),
a kernel that is not built (or a stale build that lacks a function) gives None, and STATE says which is in use. In-process: ``load``
reads the variable when it is called, i.e. when the module that asks imports."""

from __future__ import annotations

import importlib.util

import pytest

from ranger_driver.devices import accel

BUILT = "ranger_driver._logfast"


@pytest.fixture(autouse=True)
def _own_state(monkeypatch):
    """What these tests load is not what the modules under test use: a STATE of their own."""
    monkeypatch.setattr(accel, "STATE", dict(accel.STATE))


@pytest.mark.parametrize("value", ["1", "yes", "true"])
def test_the_variable_selects_the_pure_path(monkeypatch, value):
    monkeypatch.setenv(accel.PURE_ENV, value)
    assert accel.load(BUILT) is None
    assert accel.STATE[BUILT] == f"pure ({accel.PURE_ENV})"


@pytest.mark.parametrize("value", [None, "", "0"])
def test_without_the_variable_a_built_kernel_is_used(monkeypatch, value):
    if value is None:
        monkeypatch.delenv(accel.PURE_ENV, raising=False)
    else:
        monkeypatch.setenv(accel.PURE_ENV, value)
    if importlib.util.find_spec(BUILT) is None:
        pytest.skip("the kernels are not built (no C compiler)")
    assert accel.load(BUILT) is importlib.import_module(BUILT)
    assert accel.STATE[BUILT] == "native"


def test_a_kernel_that_is_not_there_is_the_pure_path(monkeypatch):
    monkeypatch.delenv(accel.PURE_ENV, raising=False)
    name = "ranger_driver.devices._no_such_kernel"
    assert accel.load(name) is None
    assert accel.STATE[name] == "pure (not built)"


def test_a_stale_build_without_a_needed_function_is_the_pure_path(monkeypatch):
    """An editable install whose C file gained a function since it was built: the module
    imports but lacks it, and the caller gets the pure path, not an AttributeError later."""
    monkeypatch.delenv(accel.PURE_ENV, raising=False)
    name = "json"  # any importable module stands in for the old build
    assert accel.load(name, "dumps") is importlib.import_module(name)
    assert accel.STATE[name] == "native"
    assert accel.load(name, "dumps", "no_such_function") is None
    assert accel.STATE[name].startswith("pure (stale build without no_such_function")
    assert accel.load(name, "dumps") is not None  # another caller's needs are there ...
    assert accel.STATE[name].startswith("pure (stale")  # ... but the build is still stale
