"""The run flags of `log`, `replay` and `info`, and the RunConfig they make with the file.

Each flag maps onto a configuration key (``FLAG_KEYS``); ``resolve_config``
reads the file, puts the flags on top and settles the adapter family (named,
implied by the keys, or by a ``fake://KIND`` URL). The device side of a run
is in ``devicesetup``, the log's in ``logsetup``.
"""

from __future__ import annotations

import argparse

from ranger_driver.assembler import INVALID_POLICIES, TIMESTAMP_MODES
from ranger_driver.commands.argtypes import finite_float, nonnegative_float
from ranger_driver.config import RECORD_CHOICES, ConfigError, RunConfig, load_config
from ranger_driver.devices import registry
from ranger_driver.fakes import serve
from ranger_driver.logformat import DEFAULT_HOST, DEFAULT_ROBOT


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by `log` and `replay` (each maps onto a config key)."""
    dev = parser.add_argument_group("device")
    dev.add_argument(
        "--adapter",
        choices=tuple(registry.FAMILIES),
        help=f"device adapter (default {registry.DEFAULT})",
    )
    dev.add_argument("--model", help="sensor model (Hokuyo; fallback when PP is missing)")
    dev.add_argument("--preset", help="rangefinder preset (e.g. tfmini)")
    dev.add_argument("--variant", help="SICK LMS variant, e.g. 180,0.5")
    dev.add_argument(
        "--sick-mean", type=int, metavar="N", help="SICK LMS: log the mean of every N scans"
    )
    dev.add_argument("--scan-mode", metavar="NAME", help="RPLIDAR scan mode (default: typical)")
    dev.add_argument("--motor-pwm", type=int, metavar="DUTY", help="RPLIDAR A2/A3 motor PWM")
    dev.add_argument("--motor-rpm", type=int, metavar="RPM", help="RPLIDAR S-series motor speed")
    dev.add_argument("--config", metavar="FILE.toml", help="configuration file")
    scan = parser.add_argument_group("scan")
    scan.add_argument(
        "--intensities", action="store_true", default=None, help="ask for intensities"
    )
    scan.add_argument("--min-angle", type=float, metavar="RAD", help="first angle (radians)")
    scan.add_argument("--max-angle", type=float, metavar="RAD", help="last angle (radians)")
    scan.add_argument("--cluster", type=int, help="steps grouped per value (Hokuyo)")
    scan.add_argument("--skip", type=int, help="revolutions skipped between scans (Hokuyo)")
    scan.add_argument("--invert", action="store_true", default=None, help="upside-down mounting")
    scan.add_argument("--bins", type=int, metavar="N", help="bins per revolution (rotating lidars)")
    scan.add_argument(
        "--zero-offset", type=float, metavar="RAD", help="mounting yaw (rotating lidars)"
    )
    scan.add_argument("--invalid", choices=INVALID_POLICIES, help="policy for error codes")
    scan.add_argument("--timestamps", choices=TIMESTAMP_MODES, help="device clock or host arrival")
    scan.add_argument(
        "--poll",
        action="store_const",
        const="poll",
        dest="mode",
        default=None,
        help="poll single scans (GD/GE) instead of streaming (MD/ME)",
    )
    out = parser.add_argument_group("log")
    out.add_argument("-o", "--output", metavar="OUT", help="log file ('-' = stdout, .gz = gzip)")
    out.add_argument("--records", choices=RECORD_CHOICES, help="plain (1:1/1:3), stamped, both")
    out.add_argument("--host", type=int, help=f"Player host field (default {DEFAULT_HOST})")
    out.add_argument("--robot", type=int, help=f"Player robot/port field (default {DEFAULT_ROBOT})")
    out.add_argument("--index", type=int, help="Player device index (default 0)")
    out.add_argument(
        "--force", action="store_true", help="replace existing output files (once data starts)"
    )
    out.add_argument("--pose", type=finite_float, nargs=6, metavar=("X", "Y", "Z", "R", "P", "YAW"))
    out.add_argument("--size", type=nonnegative_float, nargs=3, metavar=("W", "L", "H"))
    out.add_argument("-q", "--quiet", action="store_true", help="no progress or summary on stderr")


FLAG_KEYS = {
    "adapter": "device.adapter",
    "model": "device.model",
    "preset": "device.preset",
    "variant": "device.variant",
    "intensities": "scan.intensities",
    "min_angle": "scan.min_angle",
    "max_angle": "scan.max_angle",
    "cluster": "scan.cluster",
    "skip": "scan.skip",
    "invert": "scan.invert",
    "invalid": "scan.invalid",
    "timestamps": "scan.timestamps",
    "mode": "scan.mode",
    "output": "log.path",
    "records": "log.records",
    "host": "log.host",
    "robot": "log.robot",
    "index": "log.index",
    "rotate_size": "log.rotate_size",
    "rotate_time": "log.rotate_time",
    "keep": "log.keep",
    "fsync": "log.fsync",
    "pose": "geometry.pose",
    "size": "geometry.size",
    "bins": "scan.bins",
    "zero_offset": "geometry.zero_offset",
    "baud": "device.baud",
    "url": "device.url",
    "calibrate": "device.calibrate",
    "scan_mode": "device.scan_mode",
    "motor_pwm": "device.motor_pwm",
    "motor_rpm": "device.motor_rpm",
    "sick_mean": "device.sick_mean",
}


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """The config file, then flags on top; ConfigError names the key at fault."""
    config = load_config(getattr(args, "config", None))
    for attr, key in FLAG_KEYS.items():
        value = getattr(args, attr, None)
        if isinstance(value, list):
            value = list(value)
        config.set(key, value)
    config.check_angles()
    url = config.get("device.url") or ""
    if url.startswith(serve.SCHEME):
        # fake://rangefinder?preset=tfmini implies the adapter and preset the fake speaks
        for key, value in serve.url_settings(url).items():
            config.values.setdefault(key, value)
    fam = config.family()
    config.values.setdefault("device.adapter", fam.name)
    for other in registry.FAMILIES.values():
        for key in other.exclusive_keys:
            if key in config.values and key not in fam.keys:
                name = key.split(".", 1)[1].replace("_", "-")
                raise ConfigError(
                    f"--{name}: a {other.name} setting; the {fam.name} adapter has none"
                )
    return config
