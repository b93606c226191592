"""Shared set-up of `log`, `replay` and `info`: flags into a RunConfig, adapters, writers.

The CLI is the one layer that knows the fakes: ``fake://KIND?key=value``
URLs start a built-in fake on a pty here, and the run opens that pty like
any other port.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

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


def make_adapter_factory(config: RunConfig, *, passive: bool = False) -> Callable[..., Any]:
    """A function that builds a fresh adapter (see ``registry.adapter_factory``); the
    settings are built now, so bad ones raise ConfigError now."""
    name = config.get("device.adapter")
    try:
        return registry.adapter_factory(name, config.adapter_settings(), passive=passive)
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{name}: {message}") from None
    except Exception as exc:  # adapters' own validation errors (FrameSpecError...)
        if type(exc).__name__.endswith("Error") and not isinstance(exc, RuntimeError):
            raise ConfigError(f"{name}: {exc}") from None
        raise


def default_baud(config: RunConfig) -> int:
    """The configured bit rate, else the adapter family's default."""
    return config.get("device.baud") or config.family().baud(config.adapter_settings())


def start_url_fake(url: str) -> Any:
    """Start the fake a ``fake://KIND?key=value&...`` URL names; ``.path`` is what to open."""
    try:
        return serve.start_url(url)
    except (ValueError, KeyError, SystemExit) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{url}: {message}") from None
    except OSError as exc:  # no pty to be had
        raise ConfigError(f"{url}: cannot start the fake: {exc.strerror or exc}") from None


def warn(message: str) -> None:
    print(f"ranger-driver: {message}", file=sys.stderr, flush=True)


def open_writer(config: RunConfig, out: str, **options: Any) -> Any:
    """The log writer for ``out`` ('-' = stdout) with the configured host/robot/index."""
    from ranger_driver.logwriter import LogWriter

    return LogWriter(
        sys.stdout.buffer if out == "-" else out,
        host=config.get("log.host", DEFAULT_HOST),
        robot=config.get("log.robot", DEFAULT_ROBOT),
        index=config.get("log.index", 0),
        **options,
    )


def finish_log(writer: Any, report: Any, *, summary: bool) -> bool:
    """Append the end-of-run comment (when ``summary``) and close; False if that failed."""
    from ranger_driver.logwriter import LogWriteError

    try:
        if summary:
            writer.write_comment(f"end of run: {report.summary()}")
        writer.close()
    except (OSError, LogWriteError) as exc:
        warn(f"cannot finish the log: {exc}")
        return False
    return True
