"""Tests for ranger_driver.process: the command line's process-wide settings."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ranger_driver import process


def test_one_blas_thread_unless_the_caller_chose(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    process.tune()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    process.tune()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


def test_the_command_line_applies_them_before_numpy_loads() -> None:
    # OpenBLAS reads the variable when numpy loads it: tune() must come first
    probe = (
        "import sys\n"
        "from ranger_driver import cli, process\n"
        "seen, real = [], process.tune\n"
        "process.tune = lambda: (seen.append('numpy' in sys.modules), real())\n"
        "cli.main(['check', '/nonexistent.log'])\n"
        "print(seen)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert out.stdout.split() == ["[False]"], out.stderr  # called once, numpy not loaded yet


def test_no_collection_while_loading_then_the_start_frozen() -> None:
    was = gc.isenabled()
    try:
        process.loading()
        assert not gc.isenabled()
        process.loaded()
        assert gc.isenabled()
        assert gc.get_freeze_count() > 0  # what start-up made: out of the collector's way
    finally:
        gc.unfreeze()
        if not was:
            gc.disable()


def test_only_a_command_that_is_the_process_holds_the_collector() -> None:
    probe = (
        "import gc, sys\n"
        "from ranger_driver import cli, process\n"
        "calls = []\n"
        "process.loading = lambda: (calls.append('loading'), gc.disable())\n"
        "process.loaded = lambda: (calls.append(gc.isenabled()), gc.enable())\n"
        "cli.main(['check', '/nonexistent.log'])\n"
        "print(calls)\n"
        "sys.argv = ['ranger-driver', 'check', '/nonexistent.log']\n"
        "cli.main()\n"
        "print(calls, gc.isenabled())\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    lines = out.stdout.splitlines()
    assert lines == ["[]", "['loading', False] True"], out.stderr


def test_reading_a_log_keeps_freed_heap_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ranger_driver import logreader

    calls: list[int] = []
    monkeypatch.setattr(logreader, "keep_freed_heap", lambda: calls.append(1))
    log = tmp_path / "a.log"
    log.write_bytes(b"## Player version 3.0.2 \n")
    assert list(logreader.iter_records(log)) == []
    assert calls == [1]
    monkeypatch.setattr(process, "_kept", [])
    process.keep_freed_heap()
    process.keep_freed_heap()
    assert process._kept == [True]  # the second call does nothing
