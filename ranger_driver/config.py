"""Run configuration: a TOML file (``--config``) merged with command-line flags.

Sections and keys (flags override the file; unknown keys and wrong types are
errors naming the key, e.g. ``scan.cluster: expected an integer, got "two"``):

    [device]   url, adapter ("hokuyo"|"rangefinder"|"sick"), model, preset, baud, variant, units,
               calibrate (Hokuyo TM clock calibration before scanning, default true)
    [scan]     min_angle, max_angle (radians), cluster, skip, intensities, invert,
               invalid ("raw"|"zero"|"max"|"last-valid"), timestamps ("device"|"host"),
               mode ("stream"|"poll"), min_range, max_range (metres), frequency (Hz),
               bins (rotating lidars: bins per revolution)
    [geometry] pose = [x, y, z, roll, pitch, yaw], size = [w, l, h],
               zero_offset (rotating lidars: mounting yaw, radians)
    [log]      path, records ("plain"|"stamped"|"both"), host, robot, index
    [rangefinder]  a custom frame description, checked by the rangefinder adapter
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ranger_driver.assembler import INVALID_POLICIES, TIMESTAMP_MODES, AssemblySettings
from ranger_driver.model import Geometry, Pose, Size

RECORD_CHOICES = ("plain", "stamped", "both")
ADAPTER_CHOICES = ("hokuyo", "rangefinder", "sick", "rplidar", "ydlidar")


class ConfigError(Exception):
    """A configuration value is missing, unknown or of the wrong type; names the key."""


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _integer(lo: int, hi: int):
    def check(key: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        if not lo <= value <= hi:
            raise ConfigError(f"{key}: expected an integer in {lo}..{hi}, got {value}")
        return value

    return check


def _string(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    return value


def _boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    return value


def _choice(choices: tuple[str, ...]):
    def check(key: str, value: Any) -> str:
        if value not in choices:
            raise ConfigError(f"{key}: expected one of {', '.join(choices)}, got {value!r}")
        return value

    return check


def _vector(n: int):
    def check(key: str, value: Any) -> tuple[float, ...]:
        if not isinstance(value, list | tuple) or len(value) != n:
            raise ConfigError(f"{key}: expected a list of {n} numbers, got {value!r}")
        return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))

    return check


SCHEMA: dict[str, dict[str, Any]] = {
    "device": {
        "url": _string,
        "adapter": _choice(ADAPTER_CHOICES),
        "model": _string,
        "preset": _string,
        "baud": _integer(300, 12_000_000),
        "variant": _string,
        "units": _choice(("mm", "cm")),
        "calibrate": _boolean,
        "scan_mode": _string,
        "motor_pwm": _integer(0, 1023),
        "motor_rpm": _integer(0, 65535),
    },
    "scan": {
        "min_angle": _number,
        "max_angle": _number,
        "cluster": _integer(1, 99),
        "skip": _integer(0, 9),
        "intensities": _boolean,
        "invert": _boolean,
        "invalid": _choice(INVALID_POLICIES),
        "timestamps": _choice(TIMESTAMP_MODES),
        "mode": _choice(("stream", "poll")),
        "min_range": _number,
        "max_range": _number,
        "frequency": _number,
        "bins": _integer(1, 100_000),
    },
    "geometry": {"pose": _vector(6), "size": _vector(3), "zero_offset": _number},
    "log": {
        "path": _string,
        "records": _choice(RECORD_CHOICES),
        "host": _integer(0, 2**32 - 1),
        "robot": _integer(0, 2**32 - 1),
        "index": _integer(0, 99),  # the format's 2-digit index field (%02u)
    },
}


@dataclass
class RunConfig:
    """Everything a run needs, validated. ``values`` maps "section.key" to its value."""

    values: dict[str, Any] = field(default_factory=dict)
    rangefinder: dict[str, Any] | None = None

    def get(self, key: str, default: Any = None) -> Any:
        return self.values.get(key, default)

    def set(self, key: str, value: Any) -> None:
        """Set ``section.key`` from a flag (checked like a file value); None leaves it."""
        if value is None:
            return
        section, name = key.split(".")
        self.values[key] = SCHEMA[section][name](f"--{name.replace('_', '-')}", value)

    def assembly_settings(self) -> AssemblySettings:
        pose = Pose(*self.get("geometry.pose", (0.0,) * 6))
        size = Size(*self.get("geometry.size", (0.0,) * 3))
        return AssemblySettings(
            invert=self.get("scan.invert", False),
            invalid=self.get("scan.invalid", "raw"),
            timestamps=self.get("scan.timestamps", "device"),
            geometry=Geometry.single_element(pose, size),
            min_range=self.get("scan.min_range"),
            max_range=self.get("scan.max_range"),
            frequency=self.get("scan.frequency"),
            bins=self.get("scan.bins"),
            zero_offset=self.get("geometry.zero_offset", 0.0),
        )

    def adapter_settings(self) -> dict[str, Any]:
        """The options the device adapter takes (see devices/registry.py)."""
        settings = {
            name: self.values[f"{section}.{name}"]
            for section, names in (
                ("device", ("model", "preset", "baud", "variant", "units")),
                ("device", ("scan_mode", "motor_pwm", "motor_rpm")),
                ("scan", ("min_angle", "max_angle", "cluster", "skip", "intensities", "mode")),
            )
            for name in names
            if f"{section}.{name}" in self.values
        }
        for key in ("min_range", "max_range"):
            if f"scan.{key}" in self.values:
                settings[key] = self.values[f"scan.{key}"]
        # a Hokuyo option (TM clock calibration); the other adapters have no such step
        if "device.calibrate" in self.values and self.get("device.adapter", "hokuyo") == "hokuyo":
            settings["calibrate"] = self.values["device.calibrate"]
        if self.rangefinder is not None:
            settings["rangefinder"] = self.rangefinder
        return settings

    def check_angles(self) -> None:
        lo, hi = self.get("scan.min_angle"), self.get("scan.max_angle")
        for key, value in (("scan.min_angle", lo), ("scan.max_angle", hi)):
            if value is not None and not -math.pi <= value <= math.pi:
                raise ConfigError(f"{key}: expected radians in -pi..pi, got {value}")
        if lo is not None and hi is not None and lo >= hi:
            raise ConfigError(f"scan.min_angle ({lo}) must be less than scan.max_angle ({hi})")


def parse_config(table: dict[str, Any], source: str = "config") -> RunConfig:
    """Validate a TOML table; ConfigError messages start with ``source``."""
    config = RunConfig()
    for section, body in table.items():
        if section == "rangefinder":
            if not isinstance(body, dict):
                raise ConfigError(f"{source}: [rangefinder] must be a table")
            config.rangefinder = body
            continue
        keys = SCHEMA.get(section)
        if keys is None:
            known = ", ".join([*SCHEMA, "rangefinder"])
            raise ConfigError(f"{source}: unknown section [{section}] (known: {known})")
        if not isinstance(body, dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
        for name, value in body.items():
            check = keys.get(name)
            if check is None:
                raise ConfigError(
                    f"{source}: unknown key {section}.{name} (known: {', '.join(keys)})"
                )
            try:
                config.values[f"{section}.{name}"] = check(f"{section}.{name}", value)
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
    try:
        config.check_angles()
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return config


def load_config(path: str | Path | None) -> RunConfig:
    """Read and validate a TOML file; no path gives the defaults."""
    if path is None:
        return RunConfig()
    try:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_config(table, str(path))
