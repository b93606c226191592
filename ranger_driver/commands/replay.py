"""`ranger-driver replay CAPTURE -o OUT`: a recorded serial stream through the live decoding path.

Reads our capture format, flexiport ``.logr`` (+ ``.logw``) logs or raw
device->host bytes, feeds the device->host chunks with their recorded times
to the same adapter (in passive mode: it sends nothing), assembler and log
writer that live logging uses. The same capture gives the same log, byte for
byte; a capture made by ``log --capture`` replays to the log that run wrote.
A rotated capture (``cap-0001.cap``, ...; give the ``--capture`` name) replays
from its first part to the live parts joined into one log; with the live run's
``--rotate-size``/``--rotate-time`` it writes the live parts themselves (a
SIGHUP's cut is not recorded: those parts are only equal joined). Parts of several runs
(``log --rotate-continue``) are replayed one run at a time: ``--run RUN`` names it, and
without it such a capture exits 2 listing its runs; each run replays to its own log, equal
to that run's log parts joined.

A capture of several devices (version 2) routes each chunk to its device's adapter and
pipeline, in file order, through the same merged writer as the live run (its recorded
release ticks included), so the merged log comes out byte for byte.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Iterable, Iterator

from ranger_driver.assembler import DEVICE_ONLY, ScanAssembler
from ranger_driver.capture import MAGIC, RUN_DEVICE, CaptureFormatError, Chunk
from ranger_driver.commands.argtypes import finite_float, fsync_seconds, positive_int
from ranger_driver.config import TABLES, ConfigError, parse_config
from ranger_driver.console import warn
from ranger_driver.devicesetup import make_adapter_factory
from ranger_driver.foxglove_stream import FoxgloveStream, StreamError, add_stream_argument
from ranger_driver.logsetup import device_summary, finish_devices_log, finish_log, open_writer
from ranger_driver.merge import DeviceView, MergedLog
from ranger_driver.rotation import RotatingLog, add_rotation_arguments, policy_for
from ranger_driver.runsetup import add_run_arguments, resolve_config
from ranger_driver.safeoutput import OutputError, SafeOutput, check_distinct, stdin_refused
from ranger_driver.session import (
    ReplayEnd,
    ReplayFeed,
    ScanPipeline,
    ScanTee,
    ScanWriter,
    run_replay,
)

HELP = "replay a captured serial stream into a Player ranger log"
FORMATS = ("auto", "capture", "flexiport", "raw")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture", help="capture file (ours, flexiport .logr, or raw bytes)")
    parser.add_argument("--format", choices=FORMATS, default="auto", help="input format")
    parser.add_argument(
        "--skip-corrupt",
        action="store_true",
        help="step over damaged chunks of a capture (each one named) instead of stopping",
    )
    parser.add_argument(
        "--start-time",
        type=finite_float,
        default=0.0,
        metavar="T",
        help="epoch seconds added to relative times (flexiport, raw); default 0",
    )
    parser.add_argument(
        "--scans", type=positive_int, metavar="N", help="stop after N scans (of each device)"
    )
    parser.add_argument(
        "--run",
        metavar="RUN",
        help="of a rotated capture with parts of several runs (log --rotate-continue):"
        " replay the run with this id (the message without it lists them)",
    )
    parser.add_argument(
        "--fsync",
        type=fsync_seconds,
        metavar="S",
        help="fsync the log at the first write S seconds after the last fsync (0: after every"
        " write); default off: a replay can be made again",
    )
    add_rotation_arguments(parser, "scan stamps")
    add_stream_argument(parser, "the replayed scans (without -o: no log is written)")
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="replay at the recorded pace (each chunk as long after the first as it was"
        " recorded), e.g. for a --foxglove viewer; default: as fast as it decodes",
    )
    add_run_arguments(parser)


def _config_from_capture(metadata: dict, args: argparse.Namespace):
    """The recorded run's configuration, with this command's flags on top."""
    table: dict = {}
    for dotted, value in (metadata.get("config") or {}).items():
        section, key = dotted.split(".", 1)
        table.setdefault(section, {})[key] = value
    # a table the adapter takes ([rangefinder]: a custom sensor, start-up settings such as
    # an output format) is recorded with its settings, not among the dotted values
    for name, value in (metadata.get("settings") or {}).items():
        if isinstance(value, dict) and name in TABLES:
            table.setdefault(name, value)
    recorded = parse_config(table, f"{args.capture} (recorded configuration)")
    flagged = resolve_config(args)
    explicit = {k: v for k, v in flagged.values.items() if k != "device.adapter"}
    if getattr(args, "adapter", None):
        explicit["device.adapter"] = args.adapter
    recorded.values.update(explicit)
    recorded.values.setdefault("device.adapter", flagged.get("device.adapter"))
    recorded.tables.update(flagged.tables)
    return recorded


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


def _message(path: str, exc: BaseException) -> str:
    """``exc`` as a message that names ``path`` once (most of ours already start with it)."""
    text = str(exc.args[0] if isinstance(exc, OSError) and exc.args else exc)
    if isinstance(exc, OSError) and exc.strerror:
        text = exc.strerror
    return text if text.startswith(f"{path}:") else f"{path}: {text}"


#: the first device->host bytes looked at to say what an input that gave no scan holds
_SAMPLE = 4096


def _device_bytes(source) -> bytes:
    """The first device->host bytes of ``source`` (for the "what is this" message)."""
    out = bytearray()
    try:
        for chunk in source:
            if chunk.direction == "r":
                out += chunk.data
                if len(out) >= _SAMPLE:
                    break
    except (OSError, ValueError):
        pass
    return bytes(out[:_SAMPLE])


def describe_bytes(data: bytes) -> str:
    """What a sample of device bytes looks like, in words a user can act on."""
    if not data:
        return "no device bytes at all (the file is empty)"
    if data.startswith(MAGIC):
        return "a ranger-driver capture inside raw bytes"
    text = data.lstrip()
    if text.startswith(b"##") or b" ranger " in data[:400]:
        return "a Player ranger log, not a capture"
    if b"\x02\x02\x02\x02" in data or b"\x02sSN LMDscandata" in data or b"\x02sRA " in data:
        return "SICK CoLa telegrams (LMDscandata...): try --adapter sick-cola"
    printable = sum(32 <= b < 127 or b in (9, 10, 13) for b in data) / len(data)
    head = data[:16].hex(" ")
    if printable > 0.95:
        if b"\n\n" in data and data[:2].isalpha():
            return "Hokuyo SCIP text (commands and replies ending in a blank line): try --adapter hokuyo"
        return f"text lines (first bytes {head})"
    if b"\x02\x80" in data:
        return "SICK LMS telegrams (STX 0x02, address 0x80): try --adapter sick"
    return f"binary data the adapter does not decode (first bytes {head})"


def _nothing_replayed(args, source, adapter: str, pipeline: ScanPipeline | None = None) -> str:
    """Why a replay gave no scan: what replay reads and what this input is."""
    samples = pipeline.revolutions.samples if pipeline is not None else 0
    if pipeline is not None and samples:
        # a rotating lidar's packets decoded, but no turn was whole: the bytes are fine
        rejected = sum(pipeline.report.rejected.values())
        damage = f", {rejected} bad packets or bytes skipped" if rejected else ", none rejected"
        return (
            f"{args.capture}: no scan replayed ({source.format} input, {adapter} adapter):"
            f" {samples} samples decoded{damage}, but they complete no revolution (a turn"
            " is written when the next one begins: the recording is shorter than a turn"
            " from one revolution start to the next)"
        )
    sample = _device_bytes(source)
    if not sample:
        return f"{args.capture}: no scan replayed: the input holds no device bytes (empty?)"
    what = describe_bytes(sample)
    if what.startswith("a Player ranger log"):
        return (
            f"{args.capture}: no scan replayed: this is {what}. replay reads captures"
            " (log --capture), flexiport .logr logs and raw device bytes; a log is"
            " read by check, plot and export"
        )
    if what.endswith(f": try --adapter {adapter}"):
        # the right adapter, without what it learns at start-up (a Hokuyo's PP reply: in
        # the first part of a rotated capture, or before a capture began)
        what = what.removesuffix(f": try --adapter {adapter}")
        return (
            f"{args.capture}: no scan replayed ({source.format} input, {adapter} adapter):"
            f" the device bytes are {what}, but not the start-up replies that say the"
            f" model (a later part of a rotated capture?): give --model MODEL"
        )
    return (
        f"{args.capture}: no scan replayed ({source.format} input, {adapter} adapter):"
        f" the device bytes look like {what}"
    )


class _MultiReplay:
    """The devices of a version-2 capture: each device's passive adapter and pipeline,
    writing through one merged writer; chunks are routed by their device byte."""

    def __init__(self, configs: list, indexes: list[int], writer, pipeline_for) -> None:
        self.merged = MergedLog(writer, on_late=warn)
        self.indexes = indexes
        self.pipelines: list[ScanPipeline] = []
        self.feeds: list[ReplayFeed] = []
        for config, index in zip(configs, indexes, strict=True):
            view = self.merged.view(index)
            pipeline = pipeline_for(config, view)
            self.pipelines.append(pipeline)
            make_adapter = make_adapter_factory(config, passive=True)
            self.feeds.append(ReplayFeed(make_adapter(), pipeline, view.arrived))

    def run(self, chunks: Iterable[Chunk]) -> None:
        feeds, merged = self.feeds, self.merged
        end = ReplayEnd(self.pipelines) if self.pipelines[0].max_scans is not None else None
        for chunk in chunks:
            if end is not None and end.reached(chunk.time_ns):
                break
            if chunk.device < len(feeds):
                feeds[chunk.device].feed(chunk)
            elif chunk.device == RUN_DEVICE and chunk.direction == "e":
                merged.advance(chunk.time_ns / 1e9)  # a live tick's release
        merged.finish()

    @property
    def reports(self) -> list:
        return [(i, p.report) for i, p in zip(self.indexes, self.pipelines, strict=True)]


def _device_configs(metadata: dict, args: argparse.Namespace) -> tuple[list, list[int]]:
    """The recorded devices' configurations (this command's flags on top) and indexes."""
    devices = metadata.get("devices")
    if not isinstance(devices, list) or not all(isinstance(d, dict) for d in devices):
        raise ConfigError(f"{args.capture}: metadata 'devices' must be a list of objects")
    configs = [_config_from_capture(device, args) for device in devices]
    indexes = [d.get("index", i) for i, d in enumerate(devices)]
    return configs, indexes


def paced(chunks: Iterable[Chunk]) -> Iterator[Chunk]:
    """The chunks, each no earlier than its recorded time after the first one's (the
    recorded pace; a chunk recorded earlier than the one before it waits for nothing)."""
    origin: tuple[int, int] | None = None
    for chunk in chunks:
        if origin is None:
            origin = (chunk.time_ns, time.monotonic_ns())
        else:
            delay = origin[1] + (chunk.time_ns - origin[0]) - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay / 1e9)  # the recorded gap between the chunks
        yield chunk


def run(args: argparse.Namespace) -> int:
    streams: list[FoxgloveStream] = []  # the --foxglove stream, once it serves
    try:
        return _run(args, streams)
    finally:
        for stream in streams:
            stream.close()
            if stream.offered and not args.quiet:
                warn(stream.summary())


def _run(args: argparse.Namespace, streams: list) -> int:
    from ranger_driver.logwriter import LogWriteError
    from ranger_driver.replay_source import open_replay

    if os.path.isdir(args.capture):
        warn(f"{args.capture}: is a directory; give a capture file")
        return 2
    if args.capture == "-":
        warn(stdin_refused("capture", "its rotated parts and its format are found from it"))
        return 2
    try:
        source = open_replay(
            args.capture,
            args.format,
            start_time=args.start_time,
            skip_corrupt=args.skip_corrupt,
            run=args.run,
        )
    except FileNotFoundError:
        warn(f"{args.capture}: no such file")
        return 2
    except (OSError, ValueError) as exc:
        warn(_message(args.capture, exc))
        return 2
    output: SafeOutput | RotatingLog | None = None
    try:
        metadata = source.metadata or {}
        configs: list = []
        if "devices" in metadata:
            configs, indexes = _device_configs(metadata, args)
            config = configs[0]  # the run-wide log keys are the same in every device's
        else:
            config = _config_from_capture(metadata, args) if metadata else resolve_config(args)
        out = config.get("log.path") if args.output is None else args.output
        if not out and args.foxglove is not None:
            out = os.devnull  # the stream alone
        if not out:
            raise ConfigError("no output: give -o OUT")
        make_adapter = make_adapter_factory(config, passive=True)
        check_distinct(
            [("capture", str(p)) for p in source.paths] + [("config", args.config)],
            [("log", out)],
        )
        policy = policy_for(args.rotate_size, args.rotate_time, args.keep, out)
        # never by default, nor from the recorded run's log.fsync: only when asked
        fsync = None if args.fsync in (None, "off") else args.fsync
        if policy is None:
            output = SafeOutput(out, force=args.force, label="log")
        else:
            output = RotatingLog(
                out,
                policy,
                lambda path, name: open_writer(
                    config, path, flush_lines=False, fsync_interval=fsync, name=name
                ),
                force=args.force,
                **_live_parts(metadata),
            )
        if args.foxglove is not None:
            served = indexes if configs else [config.get("log.index", 0)]
            streams.append(FoxgloveStream(args.foxglove, served))
            if not args.quiet:
                warn(f"foxglove: serving {streams[0].url}")
    except (ConfigError, OutputError, StreamError) as exc:
        warn(str(exc))
        if output is not None:
            output.close()
        return 2
    except (OSError, LogWriteError) as exc:  # the first part's header
        warn(f"{out}: cannot write the log: {exc}")
        return 2
    assert output is not None  # made in the block above, or it returned
    max_scans = args.scans if args.scans is not None else metadata.get("scans")
    deadline = None
    if metadata.get("duration") and metadata.get("start_ns"):
        deadline = metadata["start_ns"] / 1e9 + metadata["duration"]
    try:
        if isinstance(output, RotatingLog):
            writer = output  # its first part is open: parts are committed at their first scan
        else:
            writer = open_writer(
                config, output.path, flush_lines=False, fsync_interval=fsync, name=out
            )
    except (OSError, LogWriteError) as exc:
        warn(f"{out}: cannot write the log: {exc}")
        output.close()
        return 2
    assembly = config.assembly_settings()
    if source.format == "raw" and assembly.timestamps == "device":
        # a raw dump has no host times: stamps follow the device clock from --start-time
        assembly = dataclasses.replace(assembly, timestamps=DEVICE_ONLY)

    def on_scan(scan) -> None:
        if not output.committed:
            writer.flush()  # the first scan is on disk: now it may replace the target
            output.commit()

    def pipeline_for(config, device_writer, assembly=assembly) -> ScanPipeline:
        return ScanPipeline(
            ScanAssembler(assembly),
            device_writer,
            records=config.get("log.records", "plain"),
            max_scans=max_scans,
            deadline=deadline,
            on_scan=on_scan,
            # a merged replay's view knows its device's index; one device: its config's
            index=device_writer.index
            if isinstance(device_writer, DeviceView)
            else config.get("log.index", 0),
        )

    # the stream: a second sink where the scans reach the log (after the merge: in its order)
    run_writer: ScanWriter = writer
    if streams:
        run_writer = ScanTee(writer, streams[0].offer, config.get("log.index", 0))
    multi = None
    if configs:
        multi = _MultiReplay(
            configs,
            indexes,
            run_writer,
            lambda config, view: pipeline_for(config, view, config.assembly_settings()),
        )
        pipeline = multi.pipelines[0]
    else:
        pipeline = pipeline_for(config, run_writer)
    progress = _Progress(getattr(source, "total_bytes", 0) or 0, not args.quiet)
    t0 = time.monotonic()
    status = 0
    try:
        chunks = progress.wrap(source, pipeline)
        if args.realtime:
            chunks = paced(chunks)
        if multi is None:
            report = run_replay(chunks, make_adapter(), pipeline)
        else:
            multi.run(chunks)
            report = _total(multi)
    except LogWriteError as exc:
        warn(f"cannot write the log: {exc}")
        report, status = (_total(multi) if multi else pipeline.report), 1
    except OutputError as exc:
        warn(str(exc))
        report, status = (_total(multi) if multi else pipeline.report), 1
    except CaptureFormatError as exc:
        hint = "" if args.skip_corrupt else " (--skip-corrupt steps over damaged chunks)"
        warn(_message(args.capture, exc) + hint)
        report, status = (_total(multi) if multi else pipeline.report), 1
    except (OSError, ValueError) as exc:
        warn(_message(args.capture, exc))
        report, status = (_total(multi) if multi else pipeline.report), 1
    finally:
        progress.close()
    for message in getattr(source, "warnings", []):
        warn(f"warning: {message}")
    if multi is None:
        ok = finish_log(writer, report, summary=status == 0 and report.scans > 0)
    else:
        ok = finish_devices_log(writer, multi.reports, summary=status == 0 and report.scans > 0)
    if not ok:
        status = 1
    output.close()  # no scan: the partial goes and the target stays as it was
    if report.scans == 0 and status == 0:
        warn(_nothing_replayed(args, source, config.get("device.adapter"), pipeline))
        status = 1
    if not args.quiet:
        elapsed = time.monotonic() - t0
        rate = report.scans / elapsed if elapsed > 0 else 0.0
        if multi is None:
            head = report.summary()
        else:  # each device's own counts, gaps and span, then the run's total
            for index, device_report in multi.reports:
                warn(device_summary(index, device_report))
            head = f"{len(multi.reports)} devices: scans {report.scans}, lines {report.lines}"
        warn(f"{head} (elapsed {elapsed:.2f} s, {rate:.0f} scans/s)")
    return status


def _live_parts(metadata: dict) -> dict:
    """The run id and first part number the live run's parts had (a replay into parts
    writes the same part comments, so the same bytes)."""
    run, part = metadata.get("run"), metadata.get("part")
    return {
        "run": run if isinstance(run, str) else "",
        "first_part": part
        if isinstance(part, int) and not isinstance(part, bool) and part > 0
        else 1,
    }


def _total(multi: _MultiReplay):
    """One report of every device's scans (the replay's own summary line)."""
    from ranger_driver.session import RunReport

    total = RunReport()
    for _, report in multi.reports:
        total.scans += report.scans
        total.lines += report.lines
        total.frames += report.frames
        total.rejected.update(report.rejected)
        total.bytes_in += report.bytes_in
    firsts = [r.first_time for _, r in multi.reports if r.first_time is not None]
    if firsts:
        total.first_time = min(firsts)
        total.last_time = max(r.last_time for _, r in multi.reports if r.last_time is not None)
    return total
