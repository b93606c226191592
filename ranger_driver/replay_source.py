"""Open any recorded session (our capture, a flexiport log, raw bytes) as one stream of Chunks.

``open_replay`` picks the reader (``fmt`` auto|capture|flexiport|raw) and
returns a ``ReplaySource``: chunks in time order, the capture's metadata,
reader warnings (torn tails, records cut short) and byte counts for a
progress bar. ``ReplayTransport`` puts a source behind the session runner's
Transport contract, so a replay goes through exactly the code a live port
does: reads return recorded device -> host chunks with their recorded times
and never wait; writes are swallowed.

A rotated capture (``log --capture cap.cap`` with rotation: ``cap-0001.cap``, ...) is
opened by the name given to ``--capture``: its parts are read one after another, as the
one session they recorded (the metadata is the first part's). Parts of several runs in one
place (runs that continued each other, ``--rotate-continue``) are never read as one: each
part's metadata names its run (``run``) and its place in it (``run_part``); ``run``
selects one, and without it parts of several runs are refused with the list of runs.

Timing: our captures carry absolute host times (``start_time`` is ignored);
flexiport times are relative to the log's start and get ``start_time``
added; raw bytes have no timing and all carry ``start_time``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path
from typing import Any

from ranger_driver.capture import CaptureReader, Chunk, is_capture
from ranger_driver.flexiport import FlexiportLog, companion_paths, looks_like_flexiport

FORMATS = ("auto", "capture", "flexiport", "raw")
#: raw bytes are read (and fed) in pieces this big: the parser decodes a feed's run of
#: replies together, and the pipeline formats them once the whole feed is parsed, so a
#: feed's arrays should still be in the CPU's caches then. For a 12,000-scan UTM-30LX ME
#: dump, 256 KiB feeds took 5-10 % less CPU than 1 MiB ones (7-9 alternating runs at load
#: 4.5-5: 613-619 ms against 648-684; 128 KiB 608-650, 64 KiB 747) and reading them at
#: this size instead of joining 64 KiB reads 3-7 % less again (593-704 ms against 610-755)
RAW_CHUNK = 1 << 18


def seconds_to_ns(seconds: float | int | str | Decimal) -> int:
    """Seconds (as given on a command line) to integer ns without binary rounding noise."""
    try:
        value = Decimal(repr(seconds)) if isinstance(seconds, float) else Decimal(seconds)
    except ArithmeticError:
        raise ValueError(f"not a time in seconds: {seconds!r}") from None
    if not value.is_finite():
        raise ValueError(f"not a finite time in seconds: {seconds!r}")
    return int(value * 1_000_000_000)


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format of a replay input: 'capture', 'flexiport' or 'raw'.

    Our magic wins; then a .logr/.logw name (or a stem with a .logr beside it),
    then content a flexiport layout walks cleanly; anything else is raw bytes.
    """
    p = Path(path)
    if p.is_file() and is_capture(p):
        return "capture"
    if p.suffix in (".logr", ".logw"):
        return "flexiport"
    if not p.exists() and Path(f"{p}.logr").exists():
        return "flexiport"
    if looks_like_flexiport(p):
        return "flexiport"
    return "raw"


class ReplaySource:
    """A recorded session: iterate for Chunks in time order (both directions).

    Attributes: ``format`` ('capture', 'flexiport' or 'raw'), ``path``,
    ``paths`` (every file read), ``metadata`` (our header's JSON; empty for
    the others), ``warnings`` (of the latest iteration), ``total_bytes`` (sum
    of the file sizes) and ``bytes_done`` (file bytes consumed so far; equal
    to ``total_bytes`` after a clean full pass). Each iteration starts from
    the beginning of the files again.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        fmt: str,
        start_time_ns: int = 0,
        *,
        skip_corrupt: bool = False,
        parts: list[Path] | None = None,
    ) -> None:
        self.path = Path(path)
        self.skip_corrupt = skip_corrupt
        self.format = fmt
        self.start_time_ns = start_time_ns
        self.warnings: list[str] = []
        self.bytes_done = 0
        self.metadata: dict[str, Any] = {}
        if fmt == "capture":
            self.paths = list(parts) if parts else [self.path]
            for i, part in enumerate(self.paths):
                with CaptureReader(part) as reader:  # header errors surface at open
                    if i == 0:
                        self.metadata = reader.metadata
        elif fmt == "flexiport":
            log = FlexiportLog(self.path, start_time_ns=start_time_ns)  # layout errors at open
            self.paths = [f.path for f in log.files]
            self.layouts = {str(f.path): f.layout.name for f in log.files}
        elif fmt == "raw":
            if not self.path.is_file():
                raise FileNotFoundError(f"{self.path}: no such file")
            self.paths = [self.path]
        else:
            raise ValueError(f"unknown capture format {fmt!r}; choose from {', '.join(FORMATS)}")
        self.total_bytes = sum(p.stat().st_size for p in self.paths)

    def __iter__(self) -> Iterator[Chunk]:
        self.warnings = []
        self.bytes_done = 0
        if self.format == "capture":
            return self._iter_capture()
        if self.format == "flexiport":
            return self._iter_flexiport()
        return self._iter_raw()

    def _iter_capture(self) -> Iterator[Chunk]:
        for path in self.paths:
            reader = CaptureReader(
                path, on_warning=self.warnings.append, skip_corrupt=self.skip_corrupt
            )
            with reader:
                self.bytes_done += reader.header_size
                for chunk in reader:
                    self.bytes_done += reader.chunk_overhead + len(chunk.data)
                    yield chunk

    def _iter_flexiport(self) -> Iterator[Chunk]:
        log = FlexiportLog(
            self.path, start_time_ns=self.start_time_ns, on_warning=self.warnings.append
        )
        overhead = {f.direction: f.record_header_size for f in log.files}
        for chunk in log:
            self.bytes_done += overhead[chunk.direction] + len(chunk.data)
            yield chunk

    def _iter_raw(self) -> Iterator[Chunk]:
        with open(self.path, "rb") as f:
            offset = 0
            while block := f.read(RAW_CHUNK):
                self.bytes_done += len(block)
                yield Chunk("r", self.start_time_ns, block, offset)
                offset += len(block)


def _run_of(metadata: dict[str, Any]) -> str | None:
    run = metadata.get("run")
    return run if isinstance(run, str) else None


def _runs_listed(runs: dict[str | None, list[tuple[int | None, Path]]]) -> str:
    listed = []
    for run, parts in runs.items():
        names = parts[0][1].name + (f" .. {parts[-1][1].name}" if parts[1:] else "")
        listed.append(f"{run or '(no run id)'} ({len(parts)} part(s): {names})")
    return "; ".join(listed)


def _one_run(target: Path, parts: list[Path], run: str | None) -> list[Path]:
    """The parts of one run among ``parts`` (ValueError: several runs and no ``run``, an
    unknown ``run``, or the run's first or a middle part missing)."""
    from ranger_driver.rotation import part_name

    runs: dict[str | None, list[tuple[int | None, Path]]] = {}
    for path in parts:
        with CaptureReader(path) as reader:
            metadata = reader.metadata
        place = metadata.get("run_part")
        place = place if isinstance(place, int) and not isinstance(place, bool) else None
        runs.setdefault(_run_of(metadata), []).append((place, path))
    key: str | None  # the chosen run (None: parts that name no run)
    if run is not None:
        if run not in runs:
            raise ValueError(
                f"{target}: no run {run} among its parts on disk: {_runs_listed(runs)}"
            )
        key = run
    elif len(runs) > 1:
        raise ValueError(
            f"{target}: parts of {len(runs)} runs on disk: {_runs_listed(runs)}; replay one"
            " run at a time, with --run RUN (each run replays to its own log)"
        )
    else:
        key = next(iter(runs))
    chosen = runs[key]
    places = [place for place, _ in chosen]
    oldest = chosen[0][1].name
    if None in places:  # written before runs had ids: its first part is part 1
        if oldest != Path(part_name(str(target), 1)).name:
            raise ValueError(
                f"{target}: the first part is missing (oldest on disk: {oldest}, deleted"
                " by --keep?); a rotated capture replays from its first part"
            )
        return [path for _, path in chosen]
    named = f" of run {key}"
    for expected, (place, path) in enumerate(chosen, 1):
        if place != expected:
            which = "the first part" if expected == 1 else f"part {expected}"
            raise ValueError(
                f"{target}: {which}{named} is missing ({path.name} is its part {place}"
                "; deleted by --keep?); a rotated capture replays from its first part on"
            )
    return [path for _, path in chosen]


def open_replay(
    path: str | os.PathLike[str],
    fmt: str = "auto",
    start_time: float = 0.0,
    *,
    skip_corrupt: bool = False,
    run: str | None = None,
) -> ReplaySource:
    """Open a recorded session. ``fmt`` is auto|capture|flexiport|raw.

    ``start_time`` (seconds since the epoch) is added to flexiport's relative
    times and given to raw bytes. ``skip_corrupt`` lets our capture reader
    step over a corrupted chunk in the middle (with a warning) instead of
    raising. ``run``: of a rotated capture with parts of several runs, the run
    to read (its id, as the capture's metadata has it).

    Raises ValueError for an unknown ``fmt``, FileNotFoundError for a missing
    file, and ``CaptureFormatError`` (with file and byte offset) for a bad
    capture header or a file no flexiport layout fits.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown capture format {fmt!r}; choose from {', '.join(FORMATS)}")
    p = Path(path)
    if fmt in ("auto", "capture") and not p.exists():
        from ranger_driver.rotation import find_parts

        parts = find_parts(p)
        if parts:
            parts = _one_run(p, parts, run)
            return ReplaySource(
                p, "capture", seconds_to_ns(start_time), skip_corrupt=skip_corrupt, parts=parts
            )
    if fmt == "flexiport":
        companion_paths(p)[0].stat()  # a clear FileNotFoundError before anything else
    elif not (fmt == "auto" and Path(f"{p}.logr").exists()) and not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if fmt == "auto":
        fmt = detect_format(p)
    source = ReplaySource(p, fmt, seconds_to_ns(start_time), skip_corrupt=skip_corrupt)
    if run is not None and _run_of(source.metadata) != run:
        found = _run_of(source.metadata) or "no run id"
        raise ValueError(f"{p}: is not of run {run} (its run: {found})")
    return source


class ReplayTransport:
    """The session runner's Transport, fed by a recorded session.

    ``read`` returns the next device -> host chunk and its recorded time in
    seconds without waiting (``timeout`` is ignored: recorded data is always
    due) and raises ``EOFError`` after the last one. ``write`` swallows the
    host's bytes and returns the current replay time. Host -> device chunks
    in the capture are skipped; they only move the replay clock. ``source``
    is a ``ReplaySource`` or a path (opened with ``fmt`` and ``start_time``).
    """

    def __init__(
        self,
        source: ReplaySource | str | os.PathLike[str],
        fmt: str = "auto",
        start_time: float = 0.0,
    ) -> None:
        if not isinstance(source, ReplaySource):
            source = open_replay(source, fmt, start_time)
        self.source = source
        self.url = str(source.path)
        self._chunks: Iterator[Chunk] | None = iter(source)
        if source.format == "capture":
            start = source.metadata.get("start_time_ns", 0)
            self._now_ns = start if isinstance(start, int) else 0
        else:
            self._now_ns = source.start_time_ns
        # As the live transport has them: the float times are always ns / 1e9.
        self.last_read_ns = self._now_ns
        self.last_write_ns = self._now_ns
        self.bytes_written = 0
        self.chunks_read = 0

    @property
    def now(self) -> float:
        """The time of the latest chunk replayed (seconds since the epoch)."""
        return self._now_ns / 1e9

    @property
    def bytes_done(self) -> int:
        return self.source.bytes_done

    @property
    def total_bytes(self) -> int:
        return self.source.total_bytes

    @property
    def warnings(self) -> list[str]:
        return self.source.warnings

    def read(self, timeout: float = 0.0, need: object = None) -> tuple[bytes, float]:
        """The next recorded device->host chunk (``timeout`` and ``need`` do not apply: the
        recording's chunks are what the live run read)."""
        if self._chunks is None:
            raise EOFError(f"{self.url}: replay closed")
        for chunk in self._chunks:
            self._now_ns = chunk.time_ns
            if chunk.direction == "r":
                self.chunks_read += 1
                self.last_read_ns = chunk.time_ns
                return chunk.data, chunk.time_ns / 1e9
        self._chunks = None
        raise EOFError(f"{self.url}: end of recorded session")

    @property
    def dtr(self) -> bool | None:
        return None

    def set_dtr(self, asserted: bool) -> None:
        """A recorded session has no modem lines."""

    def write(self, data: bytes) -> float:
        self.bytes_written += len(data)
        self.last_write_ns = self._now_ns
        return self._now_ns / 1e9

    def close(self) -> None:
        if self._chunks is not None:
            close = getattr(self._chunks, "close", None)
            if close is not None:
                close()
            self._chunks = None

    def __enter__(self) -> ReplayTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
