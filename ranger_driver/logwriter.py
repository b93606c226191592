"""Player ranger log writer: turns Scan / Geometry / RangerConfig into log lines on a file.

Thin I/O layer over the pure formatting in ``ranger_driver.logformat``. A log starts with
writelog's ``##`` header block; the caller then writes 4:1 and 4:5 once and data lines
per scan. Every line (or every scan's group of lines) is handed to the OS in a single
write so a reader never sees half a line from us, and by default it is flushed at once.

Stamped records (1:2/1:4) are written the way the seed documents them: ``have_geom``,
the geometry only if that flag is 1, ``have_config``, the 7 config values only if that
flag is 1. A missing geometry or config is therefore a lone ``0`` token.
"""

from __future__ import annotations

import bisect
import math
import os
import stat
import struct
import sys
import time
import zlib
from collections.abc import Iterable, Iterator
from typing import BinaryIO, Literal

import numpy as np

from ranger_driver import logformat as fmt
from ranger_driver.model import Geometry, RangerConfig, Scan
from ranger_driver.safeoutput import PeriodicSync, fsync_fd

Records = Literal["plain", "stamped", "both"]

# With flush_lines=False, whole lines are gathered up to this size (and a group of lines
# more) and handed to the OS with writev, from the pieces the formatter made: no buffer to
# copy them into (a fresh multi-megabyte one per batch was memory to fault in each time).
_BUFFER_BYTES = 1 << 20
#: pieces one writev takes (IOV_MAX: 1024 on Linux and macOS)
_IOV_MAX = 1024

#: what ``_emit`` takes and ``hold`` gathers: whole lines, as bytes or as pieces
Lines = bytes | list[bytes]


class LogWriteError(Exception):
    """Writing the log failed (disk full, directory gone, closed pipe ...).

    Lines written before the failure stay intact; on a regular file a partly written
    group of lines is cut off again so the file still ends in a whole line.
    """

    def __init__(self, path: str, message: str, errno: int | None = None) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message
        self.errno = errno


class _FdSink:
    """A regular file written with os.write; knows the offset of the last whole line."""

    def __init__(self, path: str, buffered: bool) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        self._good = 0
        self._buffered = buffered
        # buffered: the pieces of whole lines gathered (no copy), ``_ends`` the number of
        # pieces after each group of lines (where a write may end), ``_pending`` their bytes
        self._parts: list[bytes] = []
        self._ends: list[int] = []
        self._pending = 0

    def write(self, data: bytes) -> None:
        if self._buffered:
            self.write_groups((data,))
        else:
            self._write_all(data)

    def write_parts(self, parts: list[bytes]) -> None:
        if self._buffered:
            self.write_groups((parts,))
        else:
            self._write_all(b"".join(parts))  # still one write: no torn line for a reader

    def write_groups(self, groups: Iterable[Lines]) -> None:
        """Groups of whole lines (each bytes or a list of pieces), in order. Unbuffered,
        all of them in one write; buffered, copied into the buffer, which is written out
        whenever the next group does not fit (so the OS sees whole lines only)."""
        if not self._buffered:
            self._write_all(b"".join(_pieces(groups)))
            return
        parts, ends, pending = self._parts, self._ends, self._pending
        for group in groups:
            if isinstance(group, bytes):
                parts.append(group)
                pending += len(group)
            else:
                parts += group
                pending += sum(map(len, group))
            ends.append(len(parts))
            if pending >= _BUFFER_BYTES:
                self._pending = pending
                self.flush()
                parts, ends, pending = self._parts, self._ends, 0
        self._pending = pending

    def _write_lines(self, parts: list[bytes], ends: list[int]) -> None:
        """Write ``parts`` (whole lines: a group of lines ends at each of ``ends``) with
        writev, straight from the pieces, each call ending at a group's end; on a failure
        the file is cut back to where these lines began."""
        start, done = 0, 0
        try:
            while start < len(parts):
                # the last group end within IOV_MAX pieces, else the next one
                stop = ends[bisect.bisect_right(ends, start + _IOV_MAX) - 1]
                if stop <= start:
                    stop = ends[bisect.bisect_right(ends, start)]
                chunk = parts[start:stop]
                size = sum(map(len, chunk))
                n = os.writev(self._fd, chunk) if len(chunk) <= _IOV_MAX else 0
                if n < size:  # the rest of it (rare: a short write, or one huge group)
                    rest = memoryview(b"".join(chunk))[n:]
                    while rest:
                        rest = rest[os.write(self._fd, rest) :]
                done += size
                start = stop
        except OSError:
            self._cut_back()
            raise
        self._good += done

    def _write_all(self, data: bytes | memoryview) -> None:
        try:
            n = os.write(self._fd, data)  # all of it, almost always
            if n < len(data):
                rest = memoryview(data)[n:]
                while rest:
                    n = os.write(self._fd, rest)
                    rest = rest[n:]
        except OSError:
            self._cut_back()
            raise
        self._good += len(data)

    def _cut_back(self) -> None:
        """Cut back to the last whole line we know of, so no torn line stays behind."""
        try:
            os.ftruncate(self._fd, self._good)
            os.lseek(self._fd, self._good, os.SEEK_SET)
        except OSError:
            pass

    def flush(self) -> None:
        if self._parts:
            # dropped even on failure, as the lines are cut off again then
            parts, ends = self._parts, self._ends
            self._parts, self._ends, self._pending = [], [], 0
            self._write_lines(parts, ends)

    def sync_fd(self) -> int:
        """Hand what is buffered to the OS; the descriptor to fsync."""
        self.flush()
        return self._fd

    def close(self) -> None:
        try:
            self.flush()
        finally:
            os.close(self._fd)


#: an empty final deflate block (fixed Huffman, end-of-block code only): after a sync
#: flush it ends the deflate stream (RFC 1951 3.2.3, 3.2.6)
_FINAL_BLOCK = b"\x03\x00"
#: what GzipFile writes (compresslevel 9) and the extra-flags byte for it (RFC 1952 2.3.1)
_GZIP_LEVEL = 9


class _GzipSink(_FdSink):
    """A gzip file that is one whole gzip member (RFC 1952) after every write.

    Each write of whole lines is compressed and sync-flushed (so it ends on a byte), then
    written together with the member's end: an empty final block and the trailer (CRC-32
    and length of every line so far). The next write goes over that end, so the file on
    disk always ends in a valid member; a write the disk refuses (full) puts the previous
    end back, in the bytes the file already held, and cuts what was written after it: the
    file is the member up to the last whole line, which every gzip reader and ``check``
    accept. A target that cannot be written at an offset (a FIFO) gets the end at close.
    """

    def __init__(self, path: str, buffered: bool) -> None:
        super().__init__(path, buffered)
        self._seekable = stat.S_ISREG(os.fstat(self._fd).st_mode)
        self._crc = 0
        self._size = 0
        self._zip = self._compressor()
        self._end = b""  # the member's end as it is on disk after _good
        header = b"\x1f\x8b\x08\x00" + struct.pack("<I", int(time.time()) & 0xFFFFFFFF)
        try:
            self._put(header + b"\x02\xff", 0, 0)  # XFL 2: level 9; OS unknown
        except OSError:
            os.close(self._fd)
            raise

    def _write_lines(self, parts: list[bytes], ends: list[int]) -> None:
        self._write_all(b"".join(parts))  # one compressed batch and the member's new end

    @staticmethod
    def _compressor() -> zlib._Compress:
        return zlib.compressobj(_GZIP_LEVEL, zlib.DEFLATED, -zlib.MAX_WBITS)

    def _member_end(self, crc: int, size: int) -> bytes:
        return _FINAL_BLOCK + struct.pack("<II", crc, size & 0xFFFFFFFF)

    def _write_all(self, data: bytes | memoryview) -> None:
        try:
            packed = self._zip.compress(data) + self._zip.flush(zlib.Z_SYNC_FLUSH)
        except zlib.error as exc:  # not expected: the compressor's own failure
            raise OSError(f"gzip: {exc}") from exc
        self._put(packed, zlib.crc32(data, self._crc), self._size + len(data))

    def _put(self, packed: bytes, crc: int, size: int) -> None:
        """Write ``packed`` (whole, byte-aligned deflate output) and the member's new end."""
        if not self._seekable:
            self._stream_out(packed)
            self._crc, self._size = crc, size
            return
        end = self._member_end(crc, size)
        data = packed + end
        offset = self._good
        try:
            done = 0
            while done < len(data):
                done += os.pwrite(self._fd, data[done:], offset + done)
        except OSError:
            self._restore_end()
            # the compressor saw the refused lines: a fresh one goes on from the restored
            # end (a raw deflate stream holds no header; the next blocks refer to nothing
            # before them, which is valid after the byte-aligned sync flush)
            self._zip = self._compressor()
            raise
        self._good = offset + len(packed)
        self._end = end
        self._crc, self._size = crc, size

    def _restore_end(self) -> None:
        """After a refused write: the previous end back at _good, the rest cut off."""
        try:
            if self._end:
                os.pwrite(self._fd, self._end, self._good)  # bytes the file already held
            os.ftruncate(self._fd, self._good + len(self._end))
        except OSError:
            pass  # the write's error is the one worth reporting

    def _stream_out(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        self._good += len(data)

    def close(self) -> None:
        try:
            self.flush()
            if not self._seekable:
                self._stream_out(self._member_end(self._crc, self._size))
        finally:
            os.close(self._fd)


class _StreamSink:
    """A binary file object (stdout or a caller's stream; it stays open at close)."""

    def __init__(self, stream: BinaryIO, path: str, flush_lines: bool) -> None:
        self.path = path
        self._stream = stream
        self._flush_lines = flush_lines

    def write(self, data: bytes) -> None:
        self._stream.write(data)
        if self._flush_lines:
            self._stream.flush()

    def write_parts(self, parts: list[bytes]) -> None:
        self.write(b"".join(parts))

    def write_groups(self, groups: Iterable[Lines]) -> None:
        self.write(b"".join(_pieces(groups)))

    def flush(self) -> None:
        self._stream.flush()

    def sync_fd(self) -> int | None:
        """Hand what is buffered to the OS; the descriptor to fsync (None: not a file)."""
        self._stream.flush()
        try:
            return self._stream.fileno()
        except (AttributeError, OSError, ValueError):
            return None  # not backed by a file descriptor: nothing to sync

    def close(self) -> None:
        self._stream.flush()


def _pieces(groups: Iterable[Lines]) -> Iterator[bytes]:
    """The pieces of groups of lines, in order (a group is bytes or a list of pieces)."""
    for group in groups:
        if isinstance(group, bytes):
            yield group
        else:
            yield from group


def _target_name(target: object) -> str:
    if isinstance(target, str | os.PathLike):
        return os.fspath(target) if target != "-" else "<stdout>"
    return str(getattr(target, "name", "<stream>"))


#: decimals of a line's time: writelog's (``%014.3f``, the default) up to microseconds
TIME_DIGITS = range(3, 7)


def _time_format(digits: int) -> bytes:
    """The ``%`` format of a line's time with ``digits`` decimals, as wide as writelog's
    ``%014.3f`` is beside its integer part (ValueError outside ``TIME_DIGITS``)."""
    if not (isinstance(digits, int) and digits in TIME_DIGITS):
        raise ValueError(f"time_digits must be an integer 3..6, got {digits!r}")
    return b"%%0%d.%df" % (11 + digits, digits)


def _time_field(timestamp: float, form: bytes = b"%014.3f") -> bytes:
    """A line's time, as ``fmt.line_header`` formats it with the default ``form``
    (ValueError unless finite)."""
    if not math.isfinite(timestamp):
        raise ValueError(f"timestamp must be finite, got {timestamp!r}")
    return form % timestamp


class LogWriter:
    """Writes a Player ranger log (header, 4:1, 4:5, 1:1..1:4, comments).

    ``target`` is a path (``.gz`` suffix of ``name`` or the path: gzip), ``"-"`` for stdout,
    or a binary stream.
    ``lines_written`` counts the lines written after the ``##`` header block;
    ``bytes_written`` every byte handed to the writer (before gzip), header included.
    ``time_digits``: decimals of each line's time, 3 (writelog's ``%014.3f``, 1 ms) to 6.
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | BinaryIO,
        *,
        host: int = fmt.DEFAULT_HOST,
        robot: int = fmt.DEFAULT_ROBOT,
        index: int = fmt.DEFAULT_INDEX,
        flush_lines: bool = True,
        fsync_interval: float | None = None,
        name: str | None = None,
        time_digits: int = 3,
    ) -> None:
        self._time_form = _time_format(time_digits)
        for field_name, value, limit in (("host", host, 2**32 - 1), ("robot", robot, 2**32 - 1)):
            if not isinstance(value, int) or not 0 <= value <= limit:
                raise ValueError(f"{field_name} must be an integer 0..{limit}, got {value!r}")
        if not isinstance(index, int) or not 0 <= index <= fmt.MAX_INDEX:
            raise ValueError(f"index must be an integer 0..{fmt.MAX_INDEX}, got {index!r}")
        if fsync_interval is not None and not fsync_interval >= 0:
            raise ValueError(f"fsync_interval must be >= 0 seconds, got {fsync_interval!r}")
        self.host = host
        self.robot = robot
        self.index = index
        #: the name in messages (``name``: the target a partial file will be renamed to)
        self.path = name or _target_name(target)
        self.lines_written = 0
        self.bytes_written = 0
        #: --fsync: a power cut loses at most the last ``fsync_interval`` seconds
        self._sync = PeriodicSync(fsync_interval) if fsync_interval is not None else None
        self._closed = False
        # (geometry, config, formatted tail) of the last stamped line. Matched by
        # identity, not equality: Pose(-0.0) == Pose(0.0) but they print differently.
        self._tail: tuple[object, object, bytes] = (None, None, fmt.format_stamped_tail(None, None))
        self._header_rest: dict[tuple[int, ...], bytes] = {}
        # a scan's four data line headers after the time (1:1, 1:3, 1:2, 1:4), per index
        self._data_rests: tuple[bytes, ...] | None = None
        self._header_rests = {index: self._header_rest}  # per index (see use_index)
        self._held: list[Lines] | None = None  # see hold(): the groups of lines emitted
        self._held_lines = 0
        self._sink: _FdSink | _StreamSink = self._open(target, flush_lines)
        try:
            self._emit(fmt.HEADER, 0)
        except LogWriteError:
            self._closed = True
            try:
                self._sink.close()
            except (OSError, ValueError):
                pass  # the header error is the one worth reporting
            raise

    def _open(self, target: object, flush_lines: bool) -> _FdSink | _StreamSink:
        if target == "-":
            return _StreamSink(sys.stdout.buffer, self.path, flush_lines)
        if not isinstance(target, str | os.PathLike):
            return _StreamSink(target, self.path, flush_lines)  # type: ignore[arg-type]
        path = os.fspath(target)
        try:
            if self.path.endswith(".gz"):
                return _GzipSink(path, buffered=not flush_lines)
            return _FdSink(path, buffered=not flush_lines)
        except OSError as exc:
            raise LogWriteError(
                self.path, f"cannot open for writing: {exc.strerror or exc}", exc.errno
            ) from exc

    def use_index(self, index: int) -> None:
        """Write the lines that follow as device ``index`` (one log of several devices)."""
        if index != self.index:
            if not isinstance(index, int) or not 0 <= index <= fmt.MAX_INDEX:
                raise ValueError(f"index must be an integer 0..{fmt.MAX_INDEX}, got {index!r}")
            self.index = index
            self._header_rest = self._header_rests.setdefault(index, {})
            self._data_rests = None

    # -- output -------------------------------------------------------------------------

    def hold(self) -> None:
        """Gather the lines of the writes that follow and hand them to the OS together, at
        :meth:`release` (a batch of a fast sensor's scans: one write instead of one each)."""
        if self._held is None:
            self._held = []
            self._held_lines = 0

    def release(self) -> None:
        """Write what was gathered since :meth:`hold` (whole lines, in one write)."""
        held, self._held = self._held, None
        if held:
            if self._closed:
                raise LogWriteError(self.path, "write to a closed log writer")
            self._write_out(b"", self._held_lines, held)

    def _emit(self, data: Lines, lines: int) -> None:
        """Hand whole lines (bytes, or a list of pieces that make them) to the sink."""
        if self._closed:
            raise LogWriteError(self.path, "write to a closed log writer")
        # counted as written, held or not: the same lines give the same count however
        # they were batched (rotation by size cuts a replay where it cut the live run)
        self.bytes_written += sum(map(len, data)) if isinstance(data, list) else len(data)
        held = self._held
        if held is not None:
            held.append(data)
            self._held_lines += lines
            return
        self._write_out(data, lines)

    def _write_out(self, data: Lines, lines: int, groups: list[Lines] | None = None) -> None:
        """Hand lines to the sink: ``data``, bytes or pieces of whole lines, or ``groups``
        (what ``hold`` gathered: a list of such) when given."""
        if self._sync is not None:
            try:
                self._sync.check()  # a failed background fsync: these lines are refused
            except OSError as exc:
                raise LogWriteError(
                    self.path, f"fsync failed: {exc.strerror or exc}", exc.errno
                ) from exc
        try:
            if groups is not None:
                self._sink.write_groups(groups)
            elif isinstance(data, list):
                self._sink.write_parts(data)
            else:
                self._sink.write(data)
        except OSError as exc:
            raise LogWriteError(
                self.path, f"write failed: {exc.strerror or exc}", exc.errno
            ) from exc
        except ValueError as exc:  # a stream closed under us
            raise LogWriteError(self.path, f"write failed: {exc}") from exc
        self.lines_written += lines
        sync = self._sync
        if sync is None:
            return
        # the periodic fsync, when it is due (it runs in the background: see PeriodicSync;
        # with interval 0 it is done here)
        try:
            if sync.due():
                sync.start(self._sink.sync_fd())
        except (OSError, ValueError) as exc:
            raise LogWriteError(
                self.path,
                f"fsync failed: {getattr(exc, 'strerror', None) or exc}",
                getattr(exc, "errno", None),
            ) from exc

    def _header(self, timestamp: float, mtype: int, subtype: int) -> bytes:
        return _time_field(timestamp, self._time_form) + self._header_after_time(mtype, subtype)

    def _header_after_time(self, mtype: int, subtype: int) -> bytes:
        # Only the time changes from line to line: the rest of the header is formatted once
        # per record type, the time alone as fmt.line_header formats it.
        rest = self._header_rest.get((mtype, subtype))
        if rest is None:
            rest = fmt.line_header(0.0, self.host, self.robot, self.index, mtype, subtype)
            rest = self._header_rest[(mtype, subtype)] = rest[rest.index(b" ") :]
        return rest

    def _values_line(
        self,
        timestamp: float,
        subtype: int,
        values: np.ndarray,
        intensities: bool,
        exact: np.ndarray | None = None,
    ) -> list[bytes]:
        """A data line's pieces up to the values: header, count, values (see :meth:`_values`)."""
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        return [
            self._header(timestamp, fmt.TYPE_DATA, subtype),
            fmt.format_count(values.size),
            self._values(values, intensities, exact),
        ]

    @staticmethod
    def _values(values: np.ndarray, intensities: bool, exact: np.ndarray | None) -> bytes:
        """A line's values: from ``exact``, the integers they were made from (``Scan.exact``),
        when it is given and every one is in the table; else formatted from the floats."""
        if exact is not None and exact.dtype == np.int64 and exact.size == values.size:
            body = fmt.format_table_indexes(exact, fmt.INT_TABLE if intensities else fmt.MM_TABLE)
            if body is not None:
                return body
        return fmt.format_intensities(values) if intensities else fmt.format_ranges(values)

    def format_geometry(self, timestamp: float, geometry: Geometry) -> bytes:
        """The 4:1 line (GET_GEOM reply), without writing it."""
        return (
            self._header(timestamp, fmt.TYPE_RESP_ACK, fmt.REQ_GET_GEOM)
            + fmt.format_geometry(geometry)
            + b"\n"
        )

    def format_config(self, timestamp: float, config: RangerConfig) -> bytes:
        """The 4:5 line (GET_CONFIG reply), without writing it."""
        return (
            self._header(timestamp, fmt.TYPE_RESP_ACK, fmt.REQ_GET_CONFIG)
            + fmt.format_config_reply(config)
            + b"\n"
        )

    def format_ranges(self, timestamp: float, ranges: np.ndarray) -> bytes:
        """The 1:1 line."""
        return b"".join([*self._values_line(timestamp, fmt.DATA_RANGE, ranges, False), b"\n"])

    def format_intensities(self, timestamp: float, intensities: np.ndarray) -> bytes:
        """The 1:3 line."""
        return b"".join([*self._values_line(timestamp, fmt.DATA_INTNS, intensities, True), b"\n"])

    def _stamped_tail(self, geometry: Geometry | None, config: RangerConfig | None) -> bytes:
        g, c, tail = self._tail
        if g is not geometry or c is not config:
            tail = fmt.format_stamped_tail(geometry, config)
            self._tail = (geometry, config, tail)
        return tail

    def format_ranges_stamped(
        self,
        timestamp: float,
        ranges: np.ndarray,
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> bytes:
        """The 1:2 line."""
        return b"".join(self._stamped_line(timestamp, ranges, False, geometry, config))

    def format_intensities_stamped(
        self,
        timestamp: float,
        intensities: np.ndarray,
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> bytes:
        """The 1:4 line."""
        return b"".join(self._stamped_line(timestamp, intensities, True, geometry, config))

    def _stamped_line(
        self,
        timestamp: float,
        values: np.ndarray,
        intensities: bool,
        geometry: Geometry | None,
        config: RangerConfig | None,
        exact: np.ndarray | None = None,
    ) -> list[bytes]:
        subtype = fmt.DATA_INTNSSTAMPED if intensities else fmt.DATA_RANGESTAMPED
        parts = self._values_line(timestamp, subtype, values, intensities, exact)
        parts += (self._stamped_tail(geometry, config), b"\n")
        return parts

    def format_scan(
        self,
        scan: Scan,
        records: Records = "plain",
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> bytes:
        """All lines for one scan (no I/O): plain 1:1(+1:3), stamped 1:2(+1:4), both = all."""
        return b"".join(self._scan_parts(scan, records, geometry, config)[0])

    def _scan_parts(
        self,
        scan: Scan,
        records: Records,
        geometry: Geometry | None,
        config: RangerConfig | None,
    ) -> tuple[list[bytes], int]:
        """The pieces of ``format_scan``'s lines, in order, and how many lines they make
        (pieces, so the buffered sink copies each byte once instead of joining first)."""
        if records not in ("plain", "stamped", "both"):
            raise ValueError(f"records must be plain, stamped or both, got {records!r}")
        tail = self._stamped_tail(geometry, config) if records != "plain" else None
        size = scan.size
        if size <= fmt.SMALL_LINE:
            return self._small_scan_parts(scan, records, tail)
        mm, counts = scan.exact or (None, None)
        # each value kind formatted once, for all the lines that carry it
        return self._lines(
            _time_field(scan.timestamp, self._time_form),
            fmt.format_count(size),
            self._scan_values(scan, False, mm, size),
            self._scan_values(scan, True, counts, size) if scan.has_intensities else None,
            records,
            tail,
        )

    def _scan_values(
        self, scan: Scan, intensities: bool, exact: np.ndarray | None, size: int
    ) -> bytes:
        """:meth:`_values` of a scan's ranges (or intensities): from ``exact`` without making
        the scan's floats (``Scan._from_exact`` makes them only when read) when every value
        is in the table, else from the floats."""
        if exact is not None and exact.dtype == np.int64 and exact.size == size:
            body = fmt.format_table_indexes(exact, fmt.INT_TABLE if intensities else fmt.MM_TABLE)
            if body is not None:
                return body
        values = scan.intensities if intensities else scan.ranges
        assert values is not None  # intensities: asked for only when the scan has them
        return self._values(values, intensities, None)

    def _small_scan_parts(
        self, scan: Scan, records: Records, stamped_tail: bytes | None
    ) -> tuple[list[bytes], int]:
        """``_scan_parts`` for a scan of a few values (a single-beam sensor's, hundreds a
        second): the same lines, with the time formatted once and each line one piece;
        ``stamped_tail`` is the geometry and config of 1:2/1:4 lines."""
        stamp = _time_field(scan.timestamp, self._time_form)
        count = fmt.format_count(scan.ranges.size)
        ranges = count + fmt.format_values_small(scan.ranges)
        intens = None
        if scan.intensities is not None:
            intens = count + fmt.format_values_small(scan.intensities)
        return self._lines(stamp, b"", ranges, intens, records, stamped_tail)

    def _make_data_rests(self) -> tuple[bytes, ...]:
        """The data lines' headers after the time, for ``_lines`` (kept: a scan's lines are
        written many times a second, and each lookup is a call more per scan)."""
        rest, data = self._header_after_time, fmt.TYPE_DATA
        subtypes = (fmt.DATA_RANGE, fmt.DATA_INTNS, fmt.DATA_RANGESTAMPED, fmt.DATA_INTNSSTAMPED)
        self._data_rests = tuple(rest(data, subtype) for subtype in subtypes)
        return self._data_rests

    def _lines(
        self,
        stamp: bytes,
        count: bytes,
        ranges: bytes,
        intens: bytes | None,
        records: Records,
        stamped_tail: bytes | None,
    ) -> tuple[list[bytes], int]:
        """A scan's lines from its formatted time, count and values (``intens`` None: no
        1:3/1:4 lines; ``stamped_tail`` None: no 1:2/1:4 lines), as pieces, and how many
        lines they make."""
        rests = self._data_rests or self._make_data_rests()
        parts: list[bytes] = []
        if records != "stamped":
            parts += (stamp, rests[0], count, ranges, b"\n")
            if intens is not None:
                parts += (stamp, rests[1], count, intens, b"\n")
        if stamped_tail is not None:
            parts += (stamp, rests[2], count, ranges, stamped_tail, b"\n")
            if intens is not None:
                parts += (stamp, rests[3], count, intens, stamped_tail, b"\n")
        lines = (1 + (intens is not None)) * (2 if records == "both" else 1)
        return parts, lines

    def write_geometry(self, timestamp: float, geometry: Geometry) -> None:
        self._emit(self.format_geometry(timestamp, geometry), 1)

    def write_config(self, timestamp: float, config: RangerConfig) -> None:
        self._emit(self.format_config(timestamp, config), 1)

    def write_ranges(self, timestamp: float, ranges: np.ndarray) -> None:
        self._emit(self.format_ranges(timestamp, ranges), 1)

    def write_ranges_stamped(
        self,
        timestamp: float,
        ranges: np.ndarray,
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> None:
        self._emit(self.format_ranges_stamped(timestamp, ranges, geometry, config), 1)

    def write_intensities(self, timestamp: float, intensities: np.ndarray) -> None:
        self._emit(self.format_intensities(timestamp, intensities), 1)

    def write_intensities_stamped(
        self,
        timestamp: float,
        intensities: np.ndarray,
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> None:
        self._emit(self.format_intensities_stamped(timestamp, intensities, geometry, config), 1)

    def write_scan(
        self,
        scan: Scan,
        records: Records = "plain",
        geometry: Geometry | None = None,
        config: RangerConfig | None = None,
    ) -> int:
        """Write one scan's lines in a single write; returns how many lines that was."""
        parts, lines = self._scan_parts(scan, records, geometry, config)
        self._emit(parts, lines)
        return lines

    def write_comment(self, text: str) -> None:
        """A ``# text`` line; readlog skips it."""
        self._emit(fmt.format_comment(text), 1)

    def write_block(self, data: bytes) -> None:
        """Pre-formatted whole lines (e.g. several ``format_scan`` results) in one write."""
        if data and not data.endswith(b"\n"):
            raise ValueError("write_block takes whole lines: data must end with a newline")
        self._emit(data, data.count(b"\n"))

    # -- lifecycle ----------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def flush(self) -> None:
        if self._closed:
            return
        self.release()
        try:
            self._sink.flush()
        except (OSError, ValueError) as exc:
            raise LogWriteError(
                self.path, f"flush failed: {exc}", getattr(exc, "errno", None)
            ) from exc

    def close(self) -> None:
        """Flush (and fsync when periodic fsync is on) and close; idempotent."""
        if self._closed:
            return
        failed: LogWriteError | None = None
        try:
            self.release()
        except LogWriteError as exc:
            failed = exc  # reported once the file is closed
        self._closed = True
        try:
            try:
                if self._sync is not None:
                    self._sync.close()  # the background fsync is done before the file closes
                    fd = self._sink.sync_fd()
                    if fd is not None:
                        fsync_fd(fd)
            finally:
                self._sink.close()
        except (OSError, ValueError) as exc:
            raise LogWriteError(
                self.path, f"close failed: {exc}", getattr(exc, "errno", None)
            ) from exc
        if failed is not None:
            raise failed

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
