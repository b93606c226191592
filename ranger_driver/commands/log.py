"""`ranger-driver log URL -o OUT`: log a live scanner (or a built-in fake) to a Player ranger log.

Opens the port, runs the adapter's open sequence, streams scans through the
assembler into the log writer, and stops the device cleanly on exit,
SIGINT or SIGTERM. With ``--capture FILE`` every byte in both directions is
recorded with its host time, so ``ranger-driver replay FILE`` gives the same
log again.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from ranger_driver import __version__
from ranger_driver.assembler import ScanAssembler
from ranger_driver.config import ConfigError
from ranger_driver.runsetup import (
    add_run_arguments,
    default_baud,
    make_adapter_factory,
    resolve_config,
    start_url_fake,
    warn,
)
from ranger_driver.session import LiveSession, ScanPipeline, SessionError
from ranger_driver.transport import SerialTransport, TransportError

HELP = "log a scanner to a Player ranger log"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "url", nargs="?", help="port or URL: /dev/ttyACM0, socket://host:10940, fake://hokuyo?..."
    )
    limits = parser.add_mutually_exclusive_group()
    limits.add_argument("--scans", type=int, metavar="N", help="stop after N scans")
    limits.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--baud", type=int, help="serial bit rate (ignored over USB/TCP)")
    parser.add_argument("--capture", metavar="FILE", help="record every byte to this capture")
    parser.add_argument(
        "--view", action="store_true", help="live view on stderr (when it is a terminal)"
    )
    parser.add_argument("--no-reconnect", action="store_true", help="fail when the port vanishes")
    parser.add_argument(
        "--fsync", type=float, metavar="S", help="fsync the log every S seconds (default: never)"
    )
    add_run_arguments(parser)


def _open_capture(path: str, config, url: str, start_ns: int, args):
    from ranger_driver.capture import CaptureWriter

    metadata = {
        "url": url,
        "adapter": config.get("device.adapter"),
        "settings": config.adapter_settings(),
        "config": {k: v for k, v in config.values.items() if k != "log.path"},
        "start_ns": start_ns,
        "scans": args.scans,
        "duration": args.duration,
        "tool": f"ranger-driver {__version__}",
    }
    json.dumps(metadata)  # fail early on anything not serialisable
    return CaptureWriter(path, metadata)


def run(args: argparse.Namespace) -> int:
    from ranger_driver.logwriter import LogWriteError, LogWriter

    fake = None
    try:
        config = resolve_config(args)
        url = config.get("device.url")
        if not url:
            raise ConfigError("no URL: give one on the command line or as device.url")
        out = config.get("log.path")
        if not out:
            raise ConfigError("no output: give -o OUT or log.path")
        if args.scans is not None and args.scans < 1:
            raise ConfigError(f"--scans: expected a positive count, got {args.scans}")
        if args.duration is not None and args.duration <= 0:
            raise ConfigError(f"--duration: expected a positive time, got {args.duration}")
        make_adapter = make_adapter_factory(config)
        baud = default_baud(config)
        port = url
        if url.startswith("fake://"):
            fake = start_url_fake(url)
            port = fake.path
    except ConfigError as exc:
        warn(str(exc))
        return 2

    def open_transport() -> SerialTransport:
        return SerialTransport(port, baud)

    try:
        transport = open_transport()
    except TransportError as exc:
        warn(str(exc))
        if fake:
            fake.stop()
        return 2 if exc.usage else 1

    start_wall = transport.clock.now_ns()
    deadline = start_wall / 1e9 + args.duration if args.duration else None
    try:
        writer = LogWriter(
            sys.stdout.buffer if out == "-" else out,
            host=config.get("log.host", 16777343),
            robot=config.get("log.robot", 6665),
            index=config.get("log.index", 0),
            fsync_interval=args.fsync,
        )
    except (OSError, LogWriteError) as exc:
        warn(f"{out}: cannot write the log: {exc}")
        transport.close()
        if fake:
            fake.stop()
        return 2
    capture = None
    try:
        if args.capture:
            capture = _open_capture(args.capture, config, url, start_wall, args)
    except (OSError, TypeError, ValueError) as exc:
        warn(f"{args.capture}: cannot write the capture: {exc}")
        return 2

    pipeline = ScanPipeline(
        ScanAssembler(config.assembly_settings()),
        writer,
        records=config.get("log.records", "plain"),
        max_scans=args.scans,
        deadline=deadline,
    )
    if args.view:
        from ranger_driver.liveview import LiveView

        view = LiveView()
        pipeline.on_scan = lambda scan: view.update(scan, pipeline.report)
    first = [transport]

    def reopen() -> SerialTransport:
        if first:
            return first.pop()
        return open_transport()

    session = LiveSession(
        reopen, make_adapter, pipeline, capture=capture, reconnect=not args.no_reconnect
    )

    def on_signal(signum, frame):  # noqa: ARG001
        session.request_stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    t0 = time.monotonic()
    try:
        report = session.run()
    except LogWriteError as exc:
        session.emergency_stop()
        warn(f"cannot write the log: {exc}; device stopped")
        report, status = pipeline.report, 1
    except SessionError as exc:
        warn(str(exc))
        report, status = pipeline.report, 1
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if fake:
            fake.stop()
        if capture is not None:
            capture.close()
    summary = report.summary()
    try:
        if status == 0 or report.scans:
            writer.write_comment(f"end of run: {summary}")
        writer.close()
    except (OSError, LogWriteError) as exc:
        warn(f"cannot finish the log: {exc}")
        status = 1
    if not args.quiet:
        warn(f"{summary} ({time.monotonic() - t0:.1f} s)")
    if status == 0 and report.scans == 0:
        warn("no scans were logged")
        status = 1
    return status
