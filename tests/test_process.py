"""Tests for ranger_driver.process: the command line's process-wide settings."""

from __future__ import annotations

import os
import subprocess
import sys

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
