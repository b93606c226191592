"""ranger_driver: serial laser scanners and rangefinders to Player ranger log files.

The flow runs one way: bytes -> device adapter (``ranger_driver.devices``) ->
device frames -> scan assembler -> records -> log writer.

Python API: ``read_scans(path)`` and ``read_log(path)`` read logs (``ranger_driver.scans``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = ["LogScan", "read_log", "read_scans"]

if TYPE_CHECKING:
    from ranger_driver.scans import LogScan, read_log, read_scans


def __getattr__(name: str) -> Any:
    # Imported on first use: the CLI and the fakes import this package and need no numpy
    # reading code at start-up.
    if name in __all__:
        from ranger_driver import scans

        return getattr(scans, name)
    raise AttributeError(f"module 'ranger_driver' has no attribute {name!r}")
