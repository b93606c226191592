"""Shared set-up of `log`, `replay` and `info`: flags into a RunConfig, adapters, writers.

The CLI is the one layer that knows the fakes: ``fake://KIND?key=value``
URLs start a built-in fake on a pty here, and the run opens that pty like
any other port.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from ranger_driver.assembler import INVALID_POLICIES, TIMESTAMP_MODES
from ranger_driver.commands.argtypes import finite_float, nonnegative_float
from ranger_driver.config import RECORD_CHOICES, ConfigError, RunConfig, load_config
from ranger_driver.devices.registry import ADAPTERS

DEFAULT_BAUD = {"hokuyo": 115200, "sick": 9600}


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by `log` and `replay` (each maps onto a config key)."""
    dev = parser.add_argument_group("device")
    dev.add_argument("--adapter", choices=tuple(ADAPTERS), help="device adapter (default hokuyo)")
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
    out.add_argument("--host", type=int, help="Player host field (default 16777343)")
    out.add_argument("--robot", type=int, help="Player robot/port field (default 6665)")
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
    _defaults_from_fake_url(config)
    if config.get("device.adapter") is None:
        if config.get("device.preset") is not None or config.rangefinder is not None:
            config.values["device.adapter"] = "rangefinder"
        elif config.get("device.variant") is not None:
            config.values["device.adapter"] = "sick"
        else:
            config.values["device.adapter"] = "hokuyo"
    adapter = config.get("device.adapter")
    if config.get("device.variant") is not None and adapter != "sick":
        raise ConfigError(f"--variant: a SICK LMS setting; the {adapter} adapter has none")
    if adapter == "rangefinder" and not (config.get("device.preset") or config.rangefinder):
        raise ConfigError("the rangefinder adapter needs --preset NAME or a [rangefinder] table")
    return config


def _defaults_from_fake_url(config: RunConfig) -> None:
    """``fake://rangefinder?preset=tfmini`` implies the adapter and preset the fake speaks."""
    url = config.get("device.url") or ""
    if not url.startswith("fake://"):
        return
    parts = urlsplit(url)
    kind = parts.netloc or parts.path.strip("/")
    query = dict(parse_qsl(parts.query))
    if kind in ADAPTERS:
        config.values.setdefault("device.adapter", kind)
    for key in ("preset", "variant", "model"):
        if key in query:
            config.values.setdefault(f"device.{key}", query[key])


def make_adapter_factory(config: RunConfig, *, passive: bool = False) -> Callable[[], Any]:
    """A function that builds a fresh adapter; raises ConfigError for bad settings now."""
    from ranger_driver.devices.registry import create_adapter

    name = config.get("device.adapter")
    settings = config.adapter_settings()

    def make(**extra: Any) -> Any:
        return create_adapter(name, {**settings, **extra}, passive=passive)

    try:
        make()
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{name}: {message}") from None
    except Exception as exc:  # adapters' own validation errors (FrameSpecError...)
        if type(exc).__name__.endswith("Error") and not isinstance(exc, RuntimeError):
            raise ConfigError(f"{name}: {exc}") from None
        raise
    return make


def default_baud(config: RunConfig) -> int:
    baud = config.get("device.baud")
    if baud:
        return baud
    adapter = config.get("device.adapter")
    if adapter == "rangefinder" and config.get("device.preset"):
        try:
            from ranger_driver.devices.rangefinder import load_preset

            return int(getattr(load_preset(config.get("device.preset")), "baud", 115200))
        except Exception:  # noqa: BLE001 - the adapter factory reports a bad preset
            return 115200
    if adapter in ADAPTERS and adapter not in DEFAULT_BAUD:
        # a family whose rate depends on the model (RPLIDAR A1 115200, A3 256000...)
        module = importlib.import_module(ADAPTERS[adapter])
        model_baud = getattr(module, "default_baud", None)
        if model_baud is not None:
            return model_baud(config.get("device.model"))
    return DEFAULT_BAUD.get(adapter, 115200)


class FakeHandle:
    """A built-in fake started for a ``fake://`` URL; ``path`` is its pty."""

    def __init__(self, host: Any) -> None:
        self.host = host
        self.path: str = host.path

    def stop(self) -> None:
        self.host.stop()


def start_url_fake(url: str) -> FakeHandle:
    """Start the fake a ``fake://KIND?key=value&...`` URL names and return its pty path."""
    parts = urlsplit(url)
    kind = parts.netloc or parts.path.strip("/")
    query = dict(parse_qsl(parts.query))
    try:
        module = importlib.import_module(f"ranger_driver.fakes.{kind}")
    except ImportError:
        raise ConfigError(
            f"{url}: unknown fake {kind!r} (hokuyo, rangefinder, sick, rplidar, ydlidar)"
        ) from None
    try:
        if hasattr(module, "start_fake"):
            return FakeHandle(module.start_fake(query))
        from ranger_driver.fakes.pty import PtyHost

        parser = argparse.ArgumentParser(prog=f"fake://{kind}", add_help=False)
        module.add_fake_arguments(parser)
        flags = [f"--{k.replace('_', '-')}={v}" for k, v in query.items()]
        ns, extra = parser.parse_known_args(flags)
        if extra:
            raise ConfigError(f"{url}: unknown fake option(s) {', '.join(extra)}")
        host = PtyHost(module.make_device(ns))
        host.start()
        return FakeHandle(host)
    except (ValueError, KeyError, SystemExit) as exc:
        raise ConfigError(f"{url}: {exc}") from None


def warn(message: str) -> None:
    print(f"ranger-driver: {message}", file=sys.stderr, flush=True)


def open_writer(config: RunConfig, out: str, **options: Any) -> Any:
    """The log writer for ``out`` ('-' = stdout) with the configured host/robot/index."""
    from ranger_driver.logwriter import LogWriter

    return LogWriter(
        sys.stdout.buffer if out == "-" else out,
        host=config.get("log.host", 16777343),
        robot=config.get("log.robot", 6665),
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
