"""Adapter names on the CLI and the modules that build them.

Each adapter module exposes ``create(settings: dict, *, passive: bool) -> Adapter``
where ``settings`` holds that adapter's options (model, preset, angles,
intensities...) already validated by the config layer.
"""

from __future__ import annotations

import importlib

from ranger_driver.devices.adapter import Adapter

ADAPTERS = {
    "hokuyo": "ranger_driver.devices.hokuyo",
    "rangefinder": "ranger_driver.devices.rangefinder",
    "sick": "ranger_driver.devices.sick_lms",
    "rplidar": "ranger_driver.devices.rplidar",
    "ydlidar": "ranger_driver.devices.ydlidar",
}


def create_adapter(name: str, settings: dict, *, passive: bool = False) -> Adapter:
    """Build the adapter called ``name``; KeyError names the unknown adapter."""
    try:
        module_name = ADAPTERS[name]
    except KeyError:
        raise KeyError(f"unknown adapter {name!r} (known: {', '.join(ADAPTERS)})") from None
    return importlib.import_module(module_name).create(settings, passive=passive)
