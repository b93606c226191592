"""Reader for GearBox flexiport log ports: ``X.logr`` (device -> host) and ``X.logw`` beside it.

Each file is a sequence of records ``seconds | microseconds | length | bytes``
with the time relative to the moment the log was opened. Two layouts exist:

- current (July 2008 on): big-endian u32, u32, u32 (12-byte header);
- old (before July 2008): little-endian i64, i64, u64 (24-byte header).

Nothing in the file says which, so ``detect_layout`` walks the first records
under both and keeps the one whose headers are plausible (microseconds below
one million, lengths that fit in the file and below ``MAX_RECORD``, times
that do not run far backwards) and that tiles the file best. Reading streams one
record at a time. A record running past the end of the file ends that file
with a warning naming the byte offset; everything before it is kept.
"""

from __future__ import annotations

import heapq
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from ranger_driver.capture import CaptureFormatError, Chunk

MAX_RECORD = 1 << 24  # flexiport records are single read()/write() calls: far smaller
MAX_SECONDS = 1 << 32  # relative times: anything beyond 136 years is the wrong layout
MAX_BACKSTEP_US = 3600 * 1_000_000
DETECT_RECORDS = 256  # headers walked per layout when detecting


class FlexiportFormatError(CaptureFormatError):
    """A flexiport log that cannot be read (neither layout fits), with file and offset."""


@dataclass(frozen=True, slots=True)
class Layout:
    """One on-disk record header layout."""

    name: str
    header: struct.Struct

    def decode(self, head: bytes) -> tuple[int, int, int]:
        return self.header.unpack(head)


CURRENT = Layout("current", struct.Struct(">III"))
OLD = Layout("old", struct.Struct("<qqQ"))
LAYOUTS = {layout.name: layout for layout in (CURRENT, OLD)}


def _read_exact(f: IO[bytes], n: int) -> bytes:
    data = f.read(n)
    while 0 < len(data) < n:
        more = f.read(n - len(data))
        if not more:
            break
        data += more
    return data


@dataclass(slots=True)
class _Walk:
    records: int = 0  # plausible records walked
    tiles: bool = False  # the walk ended exactly at the end of the file
    bad: bool = False  # a header was implausible (not just cut short)


def _walk(path: Path, layout: Layout, size: int, limit: int) -> _Walk:
    walk = _Walk()
    hsize = layout.header.size
    last = -1
    with open(path, "rb") as f:
        offset = 0
        while walk.records < limit:
            if offset == size:
                walk.tiles = True
                return walk
            head = _read_exact(f, hsize)
            if len(head) < hsize:
                return walk
            sec, usec, length = layout.decode(head)
            t = sec * 1_000_000 + usec
            plausible = 0 <= sec < MAX_SECONDS and 0 <= usec < 1_000_000 and length <= MAX_RECORD
            # A wall-clock step can move times back a little; far back means garbage.
            if not plausible or t < last - MAX_BACKSTEP_US:
                walk.bad = True
                return walk
            if offset + hsize + length > size:
                return walk
            last = t
            offset += hsize + length
            f.seek(offset)
            walk.records += 1
    return walk


def detect_layout(path: str | os.PathLike[str], limit: int = DETECT_RECORDS) -> Layout:
    """The layout of one flexiport file; ``FlexiportFormatError`` when neither fits.

    An empty file is read as the current layout (it has no records either way).
    """
    p = Path(path)
    size = p.stat().st_size
    if size == 0:
        return CURRENT
    scores = []
    for layout in (CURRENT, OLD):
        w = _walk(p, layout, size, limit)
        # A layout that walked `limit` plausible records or tiled the file fits;
        # one that hit an implausible header does not. Ties go to the one that
        # tiles, then to more records, then to the current layout.
        fits = not w.bad and w.records > 0
        scores.append((fits, w.tiles, w.records, layout is CURRENT, layout))
    best = max(scores, key=lambda s: s[:4])
    if not best[0]:
        raise FlexiportFormatError(
            p,
            0,
            "not a flexiport log: expected records of u32 BE seconds, microseconds, length "
            "(or the pre-2008 i64/i64/u64 LE layout) with microseconds < 1000000 and lengths "
            "inside the file",
        )
    return best[4]


class FlexiportFile:
    """Stream the records of one ``.logr`` or ``.logw`` file as Chunks.

    ``direction`` is 'r' or 'w'; chunk times are ``start_time_ns`` plus the
    record's relative time. ``layout`` is detected unless given ('current' or
    'old'). ``warnings`` collects a record cut short at the end of the file
    and times running backwards.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        direction: str,
        *,
        start_time_ns: int = 0,
        layout: str | Layout | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.direction = direction
        self.start_time_ns = start_time_ns
        self.size = self.path.stat().st_size
        if layout is None:
            self.layout = detect_layout(self.path)
        elif isinstance(layout, Layout):
            self.layout = layout
        else:
            try:
                self.layout = LAYOUTS[layout]
            except KeyError:
                raise ValueError(
                    f"unknown flexiport layout {layout!r}; choose from {', '.join(LAYOUTS)}"
                ) from None
        self.warnings: list[str] = []
        self._on_warning = on_warning
        self.records = 0
        self.end_offset = 0

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        if self._on_warning is not None:
            self._on_warning(message)

    def __iter__(self) -> Iterator[Chunk]:
        hsize = self.layout.header.size
        decode = self.layout.decode
        size = self.size
        last = None
        with open(self.path, "rb", buffering=1 << 20) as f:
            offset = 0
            while offset < size:
                head = _read_exact(f, hsize)
                if len(head) < hsize:
                    self._warn(
                        f"{self.path}: record at byte {offset}: expected a {hsize}-byte header, "
                        f"file ends after {len(head)}; kept the {self.records} records before it"
                    )
                    return
                sec, usec, length = decode(head)
                if length > MAX_RECORD and offset + hsize + length <= size:
                    raise FlexiportFormatError(
                        self.path,
                        offset,
                        f"record length {length} exceeds the {MAX_RECORD}-byte maximum "
                        f"({self.layout.name} layout); the file is damaged here",
                    )
                if offset + hsize + length > size:
                    self._warn(
                        f"{self.path}: record at byte {offset}: length {length} runs past the end "
                        f"of the file ({size - offset - hsize} bytes left); kept the "
                        f"{self.records} records before it"
                    )
                    return
                data = _read_exact(f, length)
                t = self.start_time_ns + sec * 1_000_000_000 + usec * 1000
                if last is not None and t < last:
                    self._warn(
                        f"{self.path}: record at byte {offset}: time goes back "
                        f"{(last - t) / 1e6:.3f} ms; kept in file order"
                    )
                last = t
                yield Chunk(self.direction, t, data, offset)
                self.records += 1
                offset += hsize + length
                self.end_offset = offset

    @property
    def record_header_size(self) -> int:
        return self.layout.header.size


def companion_paths(path: str | os.PathLike[str]) -> tuple[Path, Path | None]:
    """The ``.logr`` and (when it exists) ``.logw`` for a path naming either or the stem."""
    p = Path(path)
    if p.suffix in (".logr", ".logw"):
        base = p.with_suffix("")
    elif p.exists():
        return p, None
    else:
        base = p
    logr = Path(f"{base}.logr")
    logw = Path(f"{base}.logw")
    if not logr.exists() and p.suffix == ".logw":
        raise FileNotFoundError(f"{logr}: no .logr beside {p}")
    return logr, logw if logw.exists() else None


class FlexiportLog:
    """Both halves of a flexiport log merged in time order.

    On equal times a 'w' chunk comes before an 'r' chunk (the command was
    written before its reply was read). ``files`` holds the per-file readers
    (``.logw`` first when present) with their layouts.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        start_time_ns: int = 0,
        layout: str | Layout | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        logr, logw = companion_paths(path)
        self.warnings: list[str] = []
        self._on_warning = on_warning
        self.files: list[FlexiportFile] = []
        if logw is not None:
            self.files.append(
                FlexiportFile(
                    logw, "w", start_time_ns=start_time_ns, layout=layout, on_warning=self._warn
                )
            )
        self.files.append(
            FlexiportFile(
                logr, "r", start_time_ns=start_time_ns, layout=layout, on_warning=self._warn
            )
        )
        self.logr = logr
        self.logw = logw

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        if self._on_warning is not None:
            self._on_warning(message)

    @property
    def total_bytes(self) -> int:
        return sum(f.size for f in self.files)

    def __iter__(self) -> Iterator[Chunk]:
        # heapq.merge is stable: on equal keys the earlier iterable (.logw) wins.
        return heapq.merge(*self.files, key=lambda c: c.time_ns)


def looks_like_flexiport(path: str | os.PathLike[str], limit: int = 64) -> bool:
    """True when a layout walks the file's first ``limit`` records (or all of them) cleanly.

    Stricter than ``detect_layout``: used to tell a flexiport file without its
    suffix from raw bytes, so a walk cut short by the end of the file fails.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size == 0:
            return False
        for layout in (CURRENT, OLD):
            w = _walk(p, layout, size, limit)
            if not w.bad and w.records > 0 and (w.tiles or w.records >= limit):
                return True
    except OSError:
        return False
    return False
