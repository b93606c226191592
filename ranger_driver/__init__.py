"""ranger_driver: serial laser scanners and rangefinders to Player ranger log files.

The flow runs one way: bytes -> device adapter (``ranger_driver.devices``) ->
device frames -> scan assembler -> records -> log writer.

Python API: ``read_scans(path)`` and ``read_log(path)`` read logs (``ranger_driver.scans``);
``open_device(url, **settings)`` iterates a live device's scans (``ranger_driver.live``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_HOMES = {
    "LogScan": "scans",
    "read_log": "scans",
    "read_scans": "scans",
    "open_device": "live",
    "DeviceError": "live",
    "LiveDevice": "live",
}
__all__ = ["DeviceError", "LiveDevice", "LogScan", "open_device", "read_log", "read_scans"]

if TYPE_CHECKING:
    from ranger_driver.live import DeviceError, LiveDevice, open_device
    from ranger_driver.scans import LogScan, read_log, read_scans


def __getattr__(name: str) -> Any:
    # Imported on first use: the CLI and the fakes import this package and need none of
    # the API's modules at start-up.
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'ranger_driver' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"ranger_driver.{home}"), name)
