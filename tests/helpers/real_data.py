"""Recordings of real scanners, which live outside the project and are optional.

They are looked for in ``$RANGER_DRIVER_REAL_DATA``, else in ``../shared/data/real``
beside the checkout; a test that needs one skips, saying where it looked, when it
is absent (a user's clone has none).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REAL_DATA_ENV = "RANGER_DRIVER_REAL_DATA"


def real_data_dir() -> Path:
    """Where the real recordings are expected (they may not be there)."""
    env = os.environ.get(REAL_DATA_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"


def real_data(name: str | os.PathLike[str]) -> Path:
    """The real recording ``name`` (relative to ``real_data_dir()``); skips the test if absent."""
    path = real_data_dir() / name
    if not path.exists():
        pytest.skip(
            f"real recording {path} is absent (set {REAL_DATA_ENV} to the directory that holds it)"
        )
    return path
