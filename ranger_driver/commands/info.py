"""`ranger-driver info URL`: identify a device (model, firmware, serial, parameters, status).

Runs the adapter's open sequence until the device has described itself,
prints what it said, and stops the device again.
"""

from __future__ import annotations

import argparse
import sys

from ranger_driver.config import ConfigError
from ranger_driver.console import warn
from ranger_driver.devices.events import DeviceFailure, DeviceInfo, DeviceWarning, SensorSpec
from ranger_driver.devices.registry import FAMILIES
from ranger_driver.devicesetup import default_baud, make_adapter_factory, start_url_fake
from ranger_driver.session import send_pending
from ranger_driver.transport import SerialTransport, TransportError

HELP = "print a device's model, firmware, serial, parameters and status"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", help="port or URL (as for `log`)")
    parser.add_argument("--adapter", choices=tuple(FAMILIES))
    parser.add_argument("--model")
    parser.add_argument("--preset")
    parser.add_argument("--variant")
    parser.add_argument("--baud", type=int)
    parser.add_argument("--config", metavar="FILE.toml")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait (default 10)")


def _print_info(infos: list[DeviceInfo], spec: SensorSpec | None) -> None:
    kinds: dict[str, dict[str, str]] = {}  # one section per kind (scan modes come one by one)
    for info in infos:
        kinds.setdefault(info.kind, {}).update(info.fields)
    for kind, fields in kinds.items():
        print(f"[{kind}]")
        for key, value in fields.items():
            print(f"  {key:<5} {value}")
    if spec is not None:
        print("[parameters]")
        for name in (
            "model",
            "unit",
            "min_value",
            "max_value",
            "steps_per_rev",
            "front_step",
            "first_step",
            "last_step",
            "scan_rate",
            "samples_per_rev",
        ):
            value = getattr(spec, name)
            if name.endswith("_step") or name == "steps_per_rev":
                if spec.steps_per_rev is None:
                    continue  # a rotating lidar or a rangefinder: no Hokuyo steps
            if name != "samples_per_rev" or value:
                print(
                    f"  {name:<13} {value:g}"
                    if isinstance(value, float)
                    else f"  {name:<13} {value}"
                )
        if spec.samples_per_rev:  # a rotating lidar: its scan mode, motor control, ...
            for key, value in spec.extra.items():
                print(f"  {key:<13} {value}")


def run(args: argparse.Namespace) -> int:
    from ranger_driver.runsetup import resolve_config

    fake = None
    try:
        config = resolve_config(args)
        make_adapter = make_adapter_factory(config)
        port = args.url
        if port.startswith("fake://"):
            fake = start_url_fake(port)
            port = fake.path
        transport = SerialTransport(port, default_baud(config))
    except ConfigError as exc:
        warn(str(exc))
        return 2
    except TransportError as exc:
        warn(str(exc))
        if fake:
            fake.stop()
        return 2 if exc.usage else 1
    adapter = make_adapter()
    infos: list[DeviceInfo] = []
    spec: SensorSpec | None = None
    status = 1
    try:
        start = transport.clock.now_ns() / 1e9
        adapter.start(start)
        stop_at: float | None = None
        while True:
            send_pending(adapter, transport)
            data, now = transport.read(0.02)
            if data:
                adapter.receive_data(data, now)
            else:
                adapter.tick(now)
            for event in adapter.next_events():
                if isinstance(event, DeviceInfo):
                    infos.append(event)
                elif isinstance(event, SensorSpec):
                    spec = event
                elif isinstance(event, DeviceWarning):
                    warn(f"warning: {event.message}")
                elif isinstance(event, DeviceFailure):
                    warn(event.message)
                    stop_at = now
            if stop_at is None and (adapter.state == "streaming" or now - start > args.timeout):
                adapter.stop(now)
                stop_at = now
            if stop_at is not None and (
                adapter.state in ("stopped", "failed") or now - stop_at > 2
            ):
                break
        if spec is not None or infos:
            _print_info(infos, spec)
            status = 0
        else:
            warn(f"{args.url}: the device did not describe itself within {args.timeout:g} s")
    except TransportError as exc:
        warn(str(exc))
    finally:
        transport.close()
        if fake:
            fake.stop()
    sys.stdout.flush()
    return status
