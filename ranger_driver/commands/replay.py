"""`ranger-driver replay CAPTURE -o OUT`: a recorded serial stream through the live decoding path.

Reads our capture format, flexiport ``.logr`` (+ ``.logw``) logs or raw
device->host bytes, feeds the device->host chunks with their recorded times
to the same adapter (in passive mode: it sends nothing), assembler and log
writer that live logging uses. The same capture gives the same log, byte for
byte; a capture made by ``log --capture`` replays to the log that run wrote.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Iterable, Iterator

from ranger_driver.assembler import DEVICE_ONLY, ScanAssembler
from ranger_driver.capture import Chunk
from ranger_driver.config import ConfigError, parse_config
from ranger_driver.runsetup import (
    add_run_arguments,
    finish_log,
    make_adapter_factory,
    open_writer,
    resolve_config,
    warn,
)
from ranger_driver.session import ScanPipeline, run_replay

HELP = "replay a captured serial stream into a Player ranger log"
FORMATS = ("auto", "capture", "flexiport", "raw")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture", help="capture file (ours, flexiport .logr, or raw bytes)")
    parser.add_argument("--format", choices=FORMATS, default="auto", help="input format")
    parser.add_argument(
        "--start-time",
        type=float,
        default=0.0,
        metavar="T",
        help="epoch seconds added to relative times (flexiport, raw); default 0",
    )
    parser.add_argument("--scans", type=int, metavar="N", help="stop after N scans")
    add_run_arguments(parser)


def _config_from_capture(metadata: dict, args: argparse.Namespace):
    """The recorded run's configuration, with this command's flags on top."""
    table: dict = {}
    for dotted, value in (metadata.get("config") or {}).items():
        section, key = dotted.split(".", 1)
        table.setdefault(section, {})[key] = value
    recorded = parse_config(table, f"{args.capture} (recorded configuration)")
    flagged = resolve_config(args)
    explicit = {k: v for k, v in flagged.values.items() if k != "device.adapter"}
    if getattr(args, "adapter", None):
        explicit["device.adapter"] = args.adapter
    recorded.values.update(explicit)
    recorded.values.setdefault("device.adapter", flagged.get("device.adapter"))
    if flagged.rangefinder is not None:
        recorded.rangefinder = flagged.rangefinder
    return recorded


#: raw dumps are fed in pieces this big: the parser decodes runs of replies together
RAW_FEED = 4 << 20


def _coalesce_raw(chunks: Iterable[Chunk], limit: int = RAW_FEED) -> Iterator[Chunk]:
    """A raw dump's chunks (all device->host, all at the one start time) joined into bigger
    feeds. Decoding does not depend on how bytes are cut and every byte keeps its time, so
    the events are the same; fewer, bigger feeds let the parser batch more replies."""
    pending: list[Chunk] = []
    size = 0
    for chunk in chunks:
        if pending and (
            chunk.direction != "r" or chunk.time_ns != pending[0].time_ns or size >= limit
        ):
            yield _joined(pending)
            pending, size = [], 0
        if chunk.direction != "r":
            yield chunk
            continue
        pending.append(chunk)
        size += len(chunk.data)
    if pending:
        yield _joined(pending)


def _joined(chunks: list[Chunk]) -> Chunk:
    first = chunks[0]
    if len(chunks) == 1:
        return first
    return Chunk(first.direction, first.time_ns, b"".join(c.data for c in chunks), first.offset)


class _Progress:
    """A tqdm bar on stderr for long replays; nothing when stderr is not a terminal."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="B", unit_scale=True, delay=1.0, file=sys.stderr)

    def wrap(self, source, pipeline: ScanPipeline):
        for chunk in source:
            yield chunk
            if self.bar is not None:
                self.bar.update(source.bytes_done - self.bar.n)
                self.bar.set_postfix(scans=pipeline.report.scans, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: argparse.Namespace) -> int:
    from ranger_driver.logwriter import LogWriteError
    from ranger_driver.replay_source import open_replay

    try:
        source = open_replay(args.capture, args.format, start_time=args.start_time)
    except FileNotFoundError:
        warn(f"{args.capture}: no such file")
        return 2
    except (OSError, ValueError) as exc:
        warn(f"{args.capture}: {exc}")
        return 2
    try:
        metadata = source.metadata or {}
        config = _config_from_capture(metadata, args) if metadata else resolve_config(args)
        out = config.get("log.path") if args.output is None else args.output
        if not out:
            raise ConfigError("no output: give -o OUT")
        make_adapter = make_adapter_factory(config, passive=True)
    except ConfigError as exc:
        warn(str(exc))
        return 2
    max_scans = args.scans if args.scans is not None else metadata.get("scans")
    deadline = None
    if metadata.get("duration") and metadata.get("start_ns"):
        deadline = metadata["start_ns"] / 1e9 + metadata["duration"]
    try:
        writer = open_writer(config, out, flush_lines=False)
    except (OSError, LogWriteError) as exc:
        warn(f"{out}: cannot write the log: {exc}")
        return 2
    assembly = config.assembly_settings()
    if source.format == "raw" and assembly.timestamps == "device":
        # a raw dump has no host times: stamps follow the device clock from --start-time
        assembly = dataclasses.replace(assembly, timestamps=DEVICE_ONLY)
    pipeline = ScanPipeline(
        ScanAssembler(assembly),
        writer,
        records=config.get("log.records", "plain"),
        max_scans=max_scans,
        deadline=deadline,
    )
    progress = _Progress(getattr(source, "total_bytes", 0) or 0, not args.quiet)
    t0 = time.monotonic()
    status = 0
    try:
        chunks = progress.wrap(source, pipeline)
        if source.format == "raw":
            chunks = _coalesce_raw(chunks)
        report = run_replay(chunks, make_adapter(), pipeline)
    except LogWriteError as exc:
        warn(f"cannot write the log: {exc}")
        report, status = pipeline.report, 1
    except (OSError, ValueError) as exc:
        warn(f"{args.capture}: {exc}")
        report, status = pipeline.report, 1
    finally:
        progress.close()
    for message in getattr(source, "warnings", []):
        warn(f"warning: {message}")
    if not finish_log(writer, report, summary=status == 0 and report.scans > 0):
        status = 1
    if not args.quiet:
        elapsed = time.monotonic() - t0
        rate = report.scans / elapsed if elapsed > 0 else 0.0
        warn(f"{report.summary()} ({elapsed:.2f} s, {rate:.0f} scans/s)")
    return status
