"""`ranger-driver log URL -o OUT`: log a live scanner (or a built-in fake) to a Player ranger log.

Opens the port, runs the adapter's open sequence, streams scans through the
assembler into the log writer, and stops the device cleanly on exit,
SIGINT or SIGTERM. With ``--capture FILE`` every byte in both directions is
recorded with its host time, so ``ranger-driver replay FILE`` gives the same
log again.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import sys
import time

from ranger_driver import __version__
from ranger_driver.assembler import ScanAssembler
from ranger_driver.commands.argtypes import (
    nonnegative_float,
    positive_float,
    positive_int,
    positive_seconds,
)
from ranger_driver.config import ConfigError
from ranger_driver.console import warn
from ranger_driver.devicesetup import default_baud, make_adapter_factory, start_url_fake
from ranger_driver.logsetup import finish_log, open_writer
from ranger_driver.logwriter import LogWriteError
from ranger_driver.rotation import (
    RotatingCapture,
    RotatingLog,
    RotationPolicy,
    add_rotation_arguments,
    policy_for,
    refuse_existing_parts,
)
from ranger_driver.runsetup import add_run_arguments, resolve_config
from ranger_driver.safeoutput import OutputError, OutputGroup, check_distinct
from ranger_driver.session import LiveSession, ScanPipeline, SessionError
from ranger_driver.transport import SerialTransport, TransportError

HELP = "log a scanner to a Player ranger log"


def _backoff(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MIN,MAX seconds") from None
    if not (math.isfinite(hi) and 0 < lo <= hi):
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 < MIN <= MAX")
    return lo, hi


def _fsync_seconds(text: str) -> float | str:
    if text.strip().lower() in ("off", "never", "none"):
        return "off"
    return nonnegative_float(text)


#: ``--fsync`` default for a regular file (a power cut loses at most this much)
DEFAULT_FSYNC = 1.0


def _fsync_interval(config, in_place: bool = False) -> float | None:
    """The fsync period (``--fsync``/``log.fsync``), or 1 s for a regular file; never for
    stdout/pipes (``in_place`` outputs) or ``off``."""
    fsync = config.get("log.fsync")
    if fsync == "off" or in_place:
        return None
    return DEFAULT_FSYNC if fsync is None else fsync


def _rotation(config, out: str) -> RotationPolicy | None:
    keys = ("rotate_size", "rotate_time", "keep")
    return policy_for(*(config.get(f"log.{k}") for k in keys), out)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "url", nargs="?", help="port or URL: /dev/ttyACM0, socket://host:10940, fake://hokuyo?..."
    )
    limits = parser.add_mutually_exclusive_group()
    limits.add_argument("--scans", type=positive_int, metavar="N", help="stop after N scans")
    limits.add_argument(
        "--duration",
        type=positive_seconds,
        metavar="S",
        help="stop S seconds after the port opened (device start-up included)",
    )
    parser.add_argument("--baud", type=int, help="serial bit rate (ignored over USB/TCP)")
    parser.add_argument("--capture", metavar="FILE", help="record every byte to this capture")
    parser.add_argument(
        "--view", action="store_true", help="live view on stderr (when it is a terminal)"
    )
    parser.add_argument("--no-reconnect", action="store_true", help="fail when the port vanishes")
    parser.add_argument(
        "--backoff",
        type=_backoff,
        default=(0.1, 2.0),
        metavar="MIN,MAX",
        help="reconnect back-off: first and longest wait in seconds (default 0.1,2)",
    )
    parser.add_argument(
        "--watchdog",
        type=positive_float,
        default=3.0,
        metavar="PERIODS",
        help="restart the stream after this many scan periods without a scan (default 3)",
    )
    parser.add_argument(
        "--fsync",
        type=_fsync_seconds,
        metavar="S",
        help="fsync the log and capture at the first write S seconds after the last fsync"
        " (0: after every write; off: never); default 1 for files, never for stdout and pipes",
    )
    add_rotation_arguments(parser, "scans (SIGHUP: at once); the capture follows")
    parser.add_argument(
        "--no-calibrate",
        action="store_const",
        const=False,
        dest="calibrate",
        default=None,
        help="skip the TM clock calibration before scanning (Hokuyo SCIP 2.0)",
    )
    add_run_arguments(parser)


def _capture_metadata(config, url: str, start_ns: int, args) -> dict:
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
    return metadata


#: bench/bench_live.py sets this to a file path to measure read-to-written latency
LATENCY_ENV = "RANGER_DRIVER_LATENCY_LOG"


def _latency_probe(path: str, session):
    """Per written scan, one line "ARRIVAL WRITTEN" (host seconds, the transport's clock):
    when the read that completed the reply returned, and just after the scan's lines were
    written. Off unless the benchmark asks for it; the file is flushed at exit."""
    import atexit

    side = open(path, "w", buffering=1 << 16)
    atexit.register(side.close)

    def probe(arrival: float) -> None:
        clock = getattr(session.transport, "clock", None)
        now_ns = clock.now_ns() if clock is not None else time.time_ns()
        side.write(f"{arrival:.9f} {now_ns / 1e9:.9f}\n")

    return probe


class StatusLine:
    """One self-overwriting line on a terminal's stderr: scans, rate, rejects, reconnects,
    elapsed (and remaining) time; redrawn at most twice a second. Nothing when stderr is
    not a terminal (a pipe or file gets the end-of-run summary only)."""

    def __init__(self, enabled: bool, scans: int | None, duration: float | None) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.scans = scans
        self.duration = duration
        self.t0 = time.monotonic()
        self._next = 0.0
        self._width = 0

    def update(self, report) -> None:
        now = time.monotonic()
        if not self.enabled or now < self._next:
            return
        self._next = now + 0.5
        elapsed = now - self.t0
        span = (report.last_time - report.first_time) if report.scans > 1 else 0.0
        rate = (report.scans - 1) / span if span > 0 else 0.0
        text = (
            f"scans {report.scans}"
            + (f"/{self.scans}" if self.scans else "")
            + f", {rate:.1f} Hz, rejects {sum(report.rejected.values())},"
            f" reconnects {report.reconnects}, elapsed {elapsed:.0f} s"
        )
        if self.duration:
            text += f", remaining {max(self.duration - elapsed, 0.0):.0f} s"
        self._width = max(self._width, len(text))
        sys.stderr.write("\r" + text.ljust(self._width))
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self._width:
            sys.stderr.write("\r" + " " * self._width + "\r")
            sys.stderr.flush()


def _open_outputs(args: argparse.Namespace, out: str, url: str, rotating: bool):
    """The log's and the capture's safe outputs (refused before anything is changed).
    Rotated outputs are opened part by part later (their parts are checked here)."""
    check_distinct(
        [("config", getattr(args, "config", None)), ("port", url)],
        [("log", out), ("capture", args.capture)],
    )
    group = OutputGroup(force=args.force)
    if rotating:
        refuse_existing_parts(out, args.force, "log")
        if args.capture:
            refuse_existing_parts(args.capture, args.force, "capture")
        return group, None, None
    log_out = group.add(out, "log")
    cap_out = group.add(args.capture, "capture") if args.capture else None
    return group, log_out, cap_out


def run(args: argparse.Namespace) -> int:
    fake = None
    group = None
    try:
        config = resolve_config(args)
        url = config.get("device.url")
        if not url:
            raise ConfigError("no URL: give one on the command line or as device.url")
        out = config.get("log.path")
        if not out:
            raise ConfigError("no output: give -o OUT or log.path")
        policy = _rotation(config, out)
        make_adapter = make_adapter_factory(config)
        baud = default_baud(config)
        group, log_out, cap_out = _open_outputs(args, out, url, policy is not None)
        port = url
        if url.startswith("fake://"):
            fake = start_url_fake(url)
            port = fake.path
    except (ConfigError, OutputError) as exc:
        warn(str(exc))
        if group is not None:
            group.close()
        return 2

    def cleanup() -> None:
        group.close()
        if fake:
            fake.stop()

    def open_transport(same_as: SerialTransport | None = None) -> SerialTransport:
        return SerialTransport(port, baud, same_as=same_as)

    try:
        transport = open_transport()
    except TransportError as exc:
        warn(str(exc))
        cleanup()
        return 2 if exc.usage else 1

    start_wall = transport.clock.now_ns()
    deadline = start_wall / 1e9 + args.duration if args.duration else None
    try:
        if policy is None:
            fsync = _fsync_interval(config, log_out.in_place)
            writer = open_writer(config, log_out.path, fsync_interval=fsync, name=out)
        else:
            fsync = _fsync_interval(config)  # parts are regular files

            def make_part(path: str, name: str):
                return open_writer(config, path, fsync_interval=fsync, name=name)

            writer = RotatingLog(out, policy, make_part, force=args.force)
            group.outputs.append(writer)
    except (OSError, LogWriteError, OutputError) as exc:
        warn(f"{out}: cannot write the log: {exc}")
        transport.close()
        cleanup()
        return 2
    capture = None
    try:
        if args.capture:
            metadata = _capture_metadata(config, url, start_wall, args)
            if policy is None:
                from ranger_driver.capture import CaptureWriter

                fsync = _fsync_interval(config, cap_out.in_place)
                capture = CaptureWriter(cap_out.path, metadata, fsync_interval=fsync)
            else:
                capture = RotatingCapture(
                    args.capture,
                    metadata,
                    force=args.force,
                    keep=policy.keep,
                    fsync_interval=fsync,
                )
                group.outputs.append(capture)
                writer.on_rotate = capture.rotate
    except (OSError, TypeError, ValueError, OutputError) as exc:
        warn(f"{args.capture}: cannot write the capture: {exc}")
        transport.close()
        writer.close()
        cleanup()
        return 2

    pipeline = ScanPipeline(
        ScanAssembler(config.assembly_settings()),
        writer,
        records=config.get("log.records", "plain"),
        max_scans=args.scans,
        deadline=deadline,
    )
    view = None
    if args.view:
        from ranger_driver.liveview import LiveView

        view = LiveView()
    status_line = StatusLine(not (args.view or args.quiet), args.scans, args.duration)
    watch_next = [0.0]

    def on_scan(scan) -> None:
        if not group.committed:
            # the first scan is in the log: now the new files replace the old ones
            writer.flush()
            group.commit()
        now = time.monotonic()
        if now >= watch_next[0]:
            watch_next[0] = now + 0.5
            why = group.vanished()
            if why is not None:
                raise LogWriteError(out, why.split(": ", 1)[1])
        if view is not None:
            view.update(scan, pipeline.report)
        status_line.update(pipeline.report)

    pipeline.on_scan = on_scan
    first = [transport]

    latest = [transport]

    def reopen() -> SerialTransport:
        if first:
            return first.pop()
        latest[0] = open_transport(same_as=latest[0])
        return latest[0]

    session = LiveSession(
        reopen,
        make_adapter,
        pipeline,
        capture=capture,
        reconnect=not args.no_reconnect,
        backoff=args.backoff,
        watchdog_periods=args.watchdog,
    )
    if os.environ.get(LATENCY_ENV):
        pipeline.latency_probe = _latency_probe(os.environ[LATENCY_ENV], session)

    def on_signal(signum, frame):
        session.request_stop()

    def on_hangup(signum, frame):
        # logrotate's postrotate / systemctl reload: the next scan begins a new part
        # (one file without rotation: the run goes on rather than dying of SIGHUP)
        if isinstance(writer, RotatingLog):
            writer.request_rotate()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGHUP] = signal.signal(signal.SIGHUP, on_hangup)
    status = 0
    t0 = time.monotonic()
    # Everything made so far (modules, tables) lives for the whole run: out of the collector's
    # sight, a full collection no longer walks it, which kept a scan waiting for milliseconds.
    gc.freeze()
    try:
        report = session.run()
    except LogWriteError as exc:  # the session already sent the stop command
        warn(f"cannot write the log: {exc}; device stopped")
        report, status = pipeline.report, 1
    except OutputError as exc:
        warn(f"{exc}; device stopped")
        report, status = pipeline.report, 1
    except OSError as exc:  # the capture file (the log's errors are LogWriteError)
        warn(f"{args.capture}: cannot write the capture: {exc.strerror or exc}; device stopped")
        report, status = pipeline.report, 1
    except SessionError as exc:
        report = pipeline.report
        if report.frames == 0 and not (isinstance(exc.__cause__, TransportError) or exc.runtime):
            # The device never gave a scan: a wrong port, bit rate or device kind, which
            # retrying cannot fix (exit 2, like a port that does not exist).
            warn(f"{exc} (port {port}; --baud sets the first rate tried)")
            status = 2
        else:
            warn(str(exc))
            status = 1
    finally:
        status_line.close()
        for s, handler in old.items():
            signal.signal(s, handler)
        if fake:
            fake.stop()
        if capture is not None:
            capture.close()
    lost = getattr(report, "lost", None)
    if lost and status == 0:
        warn(lost)
        status = 1
    if not finish_log(writer, report, summary=status == 0 or report.scans > 0):
        status = 1
    if report.scans == 0:
        group.close()  # nothing was logged: the partial files go, the targets stay as they were
        if status == 0:
            warn("no scans were logged; " + _untouched(args, out))
            status = 1
    else:
        group.close()
    if not args.quiet:
        warn(f"{report.summary()} (elapsed {time.monotonic() - t0:.1f} s, start-up included)")
        if isinstance(writer, RotatingLog) and writer.part_names:
            names = writer.part_names
            warn(f"parts: {names[0]}" + (f" .. {names[-1]} ({len(names)})" if names[1:] else ""))
    return status


def _untouched(args, out: str) -> str:
    names = " and ".join(n for n in (out, args.capture) if n and n != "-")
    return f"{names} left as they were" if names else "nothing written"
