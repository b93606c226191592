"""Player ranger log reader: streams typed records out of a log, strict by default.

One line is read, checked and turned into a record at a time, so memory stays constant
whatever the file size (a line is capped at readlog's own 8 MiB buffer). ``#``/``##``
lines and lines of other Player interfaces are skipped and counted. Anything else that
is not a well-formed ranger record raises ``LogFormatError`` naming file and line.

Strict mode accepts exactly what ``LogWriter`` writes (1:2/1:4 with the seed's
``have_config`` flag). ``lenient=True`` also accepts what Player's writelog really
writes: stamped records without the ``have_config`` flag (the 7 config values follow the
geometry directly, or nothing does), extra trailing tokens on 4:1/4:5 (readlog ignores
them), blank lines and ``#text`` comments (readlog warns and skips them), and header-only
lines of ranger messages writelog does not log (counted in ``unknown_records``).
"""

from __future__ import annotations

import gzip
import io
import os
import re
import sys
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, BinaryIO, ClassVar, TextIO, cast

import numpy as np

from ranger_driver import logformat as fmt
from ranger_driver.model import Geometry, Pose, RangerConfig, Size
from ranger_driver.process import keep_freed_heap
from ranger_driver.valuedecode import decode_fixed3, decode_tokens, plain_tokens


class LogFormatError(Exception):
    """A log line is not what the format allows; ``str`` is ``path:line: message``."""

    def __init__(self, path: str, line: int, message: str) -> None:
        super().__init__(f"{path}:{line}: {message}")
        self.path = path
        self.line = line
        self.message = message


@dataclass(frozen=True, slots=True, eq=False)
class RangesRecord:
    """1:1 PLAYER_RANGER_DATA_RANGE."""

    type: ClassVar[int] = fmt.TYPE_DATA
    subtype: ClassVar[int] = fmt.DATA_RANGE
    timestamp: float
    host: int
    robot: int
    index: int
    ranges: np.ndarray
    line: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class RangesStampedRecord:
    """1:2 PLAYER_RANGER_DATA_RANGESTAMPED; geometry/config are None when not present."""

    type: ClassVar[int] = fmt.TYPE_DATA
    subtype: ClassVar[int] = fmt.DATA_RANGESTAMPED
    timestamp: float
    host: int
    robot: int
    index: int
    ranges: np.ndarray
    geometry: Geometry | None
    config: RangerConfig | None
    line: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class IntensitiesRecord:
    """1:3 PLAYER_RANGER_DATA_INTNS."""

    type: ClassVar[int] = fmt.TYPE_DATA
    subtype: ClassVar[int] = fmt.DATA_INTNS
    timestamp: float
    host: int
    robot: int
    index: int
    intensities: np.ndarray
    line: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class IntensitiesStampedRecord:
    """1:4 PLAYER_RANGER_DATA_INTNSSTAMPED; geometry/config are None when not present."""

    type: ClassVar[int] = fmt.TYPE_DATA
    subtype: ClassVar[int] = fmt.DATA_INTNSSTAMPED
    timestamp: float
    host: int
    robot: int
    index: int
    intensities: np.ndarray
    geometry: Geometry | None
    config: RangerConfig | None
    line: int = 0


@dataclass(frozen=True, slots=True)
class GeometryRecord:
    """4:1 reply to PLAYER_RANGER_REQ_GET_GEOM."""

    type: ClassVar[int] = fmt.TYPE_RESP_ACK
    subtype: ClassVar[int] = fmt.REQ_GET_GEOM
    timestamp: float
    host: int
    robot: int
    index: int
    geometry: Geometry
    line: int = 0


@dataclass(frozen=True, slots=True)
class ConfigRecord:
    """4:5 reply to PLAYER_RANGER_REQ_GET_CONFIG."""

    type: ClassVar[int] = fmt.TYPE_RESP_ACK
    subtype: ClassVar[int] = fmt.REQ_GET_CONFIG
    timestamp: float
    host: int
    robot: int
    index: int
    config: RangerConfig
    line: int = 0


Record = (
    RangesRecord
    | RangesStampedRecord
    | IntensitiesRecord
    | IntensitiesStampedRecord
    | GeometryRecord
    | ConfigRecord
)

_NAMES = {
    (1, 1): "1:1 range",
    (1, 2): "1:2 stamped range",
    (1, 3): "1:3 intensity",
    (1, 4): "1:4 stamped intensity",
    (4, 1): "4:1 geometry",
    (4, 5): "4:5 config",
}


class _Bad(ValueError):
    """Internal: a line-level problem; turned into LogFormatError with path and line."""


# What a non-record line was, for the counters.
_COMMENT = "comment"
_OTHER = "other"
_UNKNOWN = "unknown"


def _uint(token: str, what: str, limit: int = 2**32 - 1) -> int:
    if not (token.isascii() and token.isdigit()):
        raise _Bad(f"expected {what} as an unsigned integer, found {token!r}")
    value = int(token)
    if value > limit:
        raise _Bad(f"{what} {value} is larger than {limit}")
    return value


def _float(token: str, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise _Bad(f"expected {what} as a number, found {token!r}") from None
    if not np.isfinite(value):
        raise _Bad(f"{what} must be finite, found {token!r}")
    return value


def _check_time_index(timestamp: float, index: int, lenient: bool) -> None:
    """The contract's bounds (docs/log-format.md): a time that fits ``%014.3f`` (seconds
    since the epoch, 0 <= t < 10**10: before the year 2286) and a two-digit index (not
    when lenient: Player's own index is a uint16_t, and writelog prints it ``%02u``)."""
    if not 0.0 <= timestamp < fmt.MAX_TIME:
        raise _Bad(
            f"time {timestamp:.17g} is outside 0..{fmt.MAX_TIME:.0f} s (seconds since the"
            " Unix epoch, written %014.3f)"
        )
    if index > fmt.MAX_INDEX and not lenient:
        raise _Bad(f"index {index} is larger than {fmt.MAX_INDEX} (two digits, written %02u)")


def _floats(tokens: list[str], start: int, stop: int, what: str) -> np.ndarray:
    chunk = tokens[start:stop]
    try:
        arr = np.array(chunk, dtype=np.float64)
    except ValueError:
        for i, token in enumerate(chunk):
            try:
                float(token)
            except ValueError:
                raise _Bad(f"expected {what} {i} as a number, found {token!r}") from None
        raise _Bad(f"expected {what}s as numbers") from None  # pragma: no cover - numpy-only
    if arr.size and not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise _Bad(f"{what} {i} must be finite, found {chunk[i]!r}")
    arr.flags.writeable = False
    return arr


def _need(tokens: list[str], pos: int, n: int, what: str) -> None:
    # Compared against the tokens actually present before anything of size n is built.
    have = len(tokens) - pos
    if n > have:
        raise _Bad(f"{what}: expected {n} tokens, only {max(have, 0)} left on the line")


def _pose(values: list[float]) -> Pose:
    return Pose(*values)


def _parse_geometry(tokens: list[str], pos: int) -> tuple[Geometry, int]:
    _need(tokens, pos, 10, "geometry (9 pose/size values and the element pose count)")
    head = [_float(t, "geometry value") for t in tokens[pos : pos + 9]]
    pos += 9
    n_poses = _uint(tokens[pos], "element pose count")
    pos += 1
    _need(tokens, pos, 6 * n_poses + 1, f"{n_poses} element poses and the element size count")
    poses = tuple(
        _pose([_float(t, "element pose value") for t in tokens[pos + 6 * i : pos + 6 * i + 6]])
        for i in range(n_poses)
    )
    pos += 6 * n_poses
    n_sizes = _uint(tokens[pos], "element size count")
    pos += 1
    _need(tokens, pos, 3 * n_sizes, f"{n_sizes} element sizes")
    sizes = tuple(
        Size(*[_float(t, "element size value") for t in tokens[pos + 3 * i : pos + 3 * i + 3]])
        for i in range(n_sizes)
    )
    pos += 3 * n_sizes
    geometry = Geometry(
        pose=_pose(head[:6]), size=Size(*head[6:9]), element_poses=poses, element_sizes=sizes
    )
    return geometry, pos


def _parse_config(tokens: list[str], pos: int) -> RangerConfig:
    return RangerConfig(*[_float(t, "config value") for t in tokens[pos : pos + 7]])


def _flag(tokens: list[str], pos: int, what: str) -> bool:
    if pos >= len(tokens):
        raise _Bad(f"expected the {what} flag, found the end of the line")
    return _uint(tokens[pos], f"{what} flag", 255) != 0


def _stamped_tail(
    tokens: list[str], pos: int, lenient: bool
) -> tuple[Geometry | None, RangerConfig | None]:
    geometry = None
    if _flag(tokens, pos, "have_geom"):
        geometry, pos = _parse_geometry(tokens, pos + 1)
    else:
        pos += 1
    left = len(tokens) - pos
    if lenient and left in (0, 7):
        # writelog's own output: no have_config flag, config values or nothing.
        return geometry, (_parse_config(tokens, pos) if left == 7 else None)
    if not _flag(tokens, pos, "have_config"):
        config = None
        pos += 1
    else:
        pos += 1
        _need(tokens, pos, 7, "config (7 values)")
        config = _parse_config(tokens, pos)
        pos += 7
    if pos != len(tokens):
        raise _Bad(f"{len(tokens) - pos} unexpected tokens after the config section")
    return geometry, config


# Python's str.split() and float() are more liberal than readlog's C: split() also breaks on
# \x1c-\x1f and Unicode spaces, float() takes '1_000'. One corrupted byte could then change a
# value unnoticed, so a strict read refuses what C would read differently.
_NOT_C = re.compile(r"[^\x09-\x0d\x20-\x7e]|_")


def _check_c_tokens(text: str) -> None:
    bad = _NOT_C.search(text)
    if bad is not None:
        raise _Bad(
            f"unexpected character {bad.group()!r} at column {bad.start() + 1}"
            " (ranger lines hold ASCII numbers separated by spaces)"
        )


def parse_line(text: str, *, lenient: bool = False, line: int = 0) -> Record | tuple[str, str]:
    """Parse one line (without path context); ``line`` is stored in the record.

    Returns a record, or ``(kind, detail)`` for a skipped line: kind is
    ``"comment"``, ``"other"`` (detail: the interface name) or ``"unknown"`` (lenient only;
    detail ``"type:subtype"``). Raises ``ValueError`` (internal subclass) on a bad line;
    use ``iter_records`` for errors with file and line.
    """
    tokens = text.split()
    if not tokens:
        if lenient:
            return (_COMMENT, "")
        raise _Bad("blank line (readlog reports it as an invalid line)")
    first = tokens[0]
    if first in ("#", "##"):
        return (_COMMENT, "")
    if first.startswith("#"):
        if lenient:
            return (_COMMENT, "")
        raise _Bad(f"comment must start with the token '#' and a space, found {first!r}")
    if len(tokens) < fmt.HEADER_TOKENS:
        raise _Bad(
            "expected a header of 7 tokens (time host robot interface index type subtype),"
            f" found {len(tokens)} tokens"
        )
    # The common header is checked for every interface, so a line of garbage with
    # enough tokens is not waved through as "some other interface".
    timestamp = _float(tokens[0], "timestamp")
    host = _uint(tokens[1], "host")
    robot = _uint(tokens[2], "robot")
    index = _uint(tokens[4], "index")
    _check_time_index(timestamp, index, lenient)
    mtype = _uint(tokens[5], "message type")
    subtype = _uint(tokens[6], "subtype")
    interface = tokens[3]
    if interface != fmt.INTERFACE:
        return (_OTHER, interface)
    key = (mtype, subtype)
    if key not in fmt.KNOWN_RECORDS:
        if lenient:
            return (_UNKNOWN, f"{mtype}:{subtype}")
        raise _Bad(
            f"unknown ranger record {mtype}:{subtype} (expected 1:1, 1:2, 1:3, 1:4, 4:1 or 4:5)"
        )
    if not lenient:
        _check_c_tokens(text)
    name = _NAMES[key]
    common = (timestamp, host, robot, index)
    try:
        if mtype == fmt.TYPE_RESP_ACK:
            if subtype == fmt.REQ_GET_GEOM:
                geometry, pos = _parse_geometry(tokens, 7)
                if pos != len(tokens) and not lenient:
                    raise _Bad(f"{len(tokens) - pos} unexpected tokens after the geometry")
                return GeometryRecord(*common, geometry, line=line)
            _need(tokens, 7, 7, "config (7 values)")
            if len(tokens) != 14 and not lenient:
                raise _Bad(f"expected 7 config values, found {len(tokens) - 7}")
            return ConfigRecord(*common, _parse_config(tokens, 7), line=line)
        if len(tokens) < 8:
            raise _Bad("expected the value count, found the end of the line")
        count = _uint(tokens[7], "value count")
        what = "range" if subtype in (fmt.DATA_RANGE, fmt.DATA_RANGESTAMPED) else "intensity"
        if subtype in (fmt.DATA_RANGE, fmt.DATA_INTNS):
            present = len(tokens) - 8
            if count != present:
                raise _Bad(f"count says {count} values, the line has {present}")
            values = _floats(tokens, 8, len(tokens), what)
            if subtype == fmt.DATA_RANGE:
                return RangesRecord(*common, values, line=line)
            return IntensitiesRecord(*common, values, line=line)
        _need(tokens, 8, count + 1, f"{count} values and the have_geom flag")
        values = _floats(tokens, 8, 8 + count, what)
        attached, config = _stamped_tail(tokens, 8 + count, lenient)
        if subtype == fmt.DATA_RANGESTAMPED:
            return RangesStampedRecord(*common, values, attached, config, line=line)
        return IntensitiesStampedRecord(*common, values, attached, config, line=line)
    except _Bad as exc:
        raise _Bad(f"{name}: {exc}") from None


_UINT_MAX = 2**32 - 1
# Bytes read at a time from a file; its whole lines are decoded together. Small enough
# for the decoding arrays to stay in the CPU caches (1 MiB blocks run 4x slower).
_BLOCK_BYTES = 1 << 16
# the decoded values of a block without a line in the writers' shape (none to index)
_NO_VALUES = np.empty(0)
_DATA_SUBTYPES = {
    b"001": fmt.DATA_RANGE,
    b"002": fmt.DATA_RANGESTAMPED,
    b"003": fmt.DATA_INTNS,
    b"004": fmt.DATA_INTNSSTAMPED,
}


def _fast_header(parts: list[bytes]) -> tuple[tuple[float, int, int, int], int, int] | None:
    """(time, host, robot, index), subtype, count of a data line split on single spaces
    when they are the plain digits writers print; None for anything else."""
    if parts[3] != b"ranger" or parts[5] != b"001":
        return None
    stamp, host, robot, _, index, _, subtype_token, count_token = parts[:8]
    subtype = _DATA_SUBTYPES.get(subtype_token)
    # bytes.isdigit() is ASCII-only, as _uint requires
    if subtype is None or not (
        host.isdigit() and robot.isdigit() and index.isdigit() and count_token.isdigit()
    ):
        return None
    if not stamp or stamp.translate(None, b"0123456789."):
        return None
    try:
        timestamp = float(stamp)
    except ValueError:
        return None
    common = (timestamp, int(host), int(robot), int(index))
    count = int(count_token)
    if (
        not timestamp < fmt.MAX_TIME
        or common[3] > fmt.MAX_INDEX
        or max(common[1], common[2], count) > _UINT_MAX
    ):
        return None  # the general parser names what is wrong (or, lenient, takes it)
    return common, subtype, count


def _fast_record(
    common: tuple[float, int, int, int],
    subtype: int,
    values: np.ndarray,
    tail: bytes,
    lenient: bool,
    line: int,
) -> Record | None:
    """The record of a fast-decoded data line; ``tail``: the bytes after its values."""
    values.flags.writeable = False
    if subtype == fmt.DATA_RANGE or subtype == fmt.DATA_INTNS:
        if tail != b"\n":
            return None
        if subtype == fmt.DATA_RANGE:
            return RangesRecord(*common, values, line=line)
        return IntensitiesRecord(*common, values, line=line)
    text = tail.decode("latin-1")
    if not lenient and _NOT_C.search(text) is not None:
        return None
    try:
        geometry, config = _stamped_tail(text.split(), 0, lenient)
    except _Bad:
        return None
    if subtype == fmt.DATA_RANGESTAMPED:
        return RangesStampedRecord(*common, values, geometry, config, line=line)
    return IntensitiesStampedRecord(*common, values, geometry, config, line=line)


def parse_data_line_fast(raw: bytes, *, lenient: bool = False, line: int = 0) -> Record | None:
    """A 1:1..1:4 line as writers print it (single spaces, ``'%.3f'`` values) read without
    a Python object per value; None for any other line, which ``parse_line`` then reads.

    When it returns a record, it is the one ``parse_line`` returns for the same line.
    """
    parts = raw.split(b" ", 8)
    if len(parts) != 9:
        return None
    head = _fast_header(parts)
    if head is None:
        return None
    common, subtype, count = head
    decoded = decode_fixed3(raw, len(raw) - len(parts[8]), count)
    if decoded is None:
        return None
    values, stop = decoded
    return _fast_record(common, subtype, values, raw[stop:], lenient, line)


def parse_raw_line(raw: bytes, *, lenient: bool = False, line: int = 0) -> Record | tuple[str, str]:
    """``parse_line`` for a line as bytes: the fast path when it applies, else the general one."""
    if raw[:1].isdigit():
        record = parse_data_line_fast(raw, lenient=lenient, line=line)
        if record is not None:
            return record
    # latin-1 maps every byte to a character, so undecodable bytes reach the
    # tokenizer and are reported as bad tokens with their line number.
    return parse_line(raw.decode("latin-1"), lenient=lenient, line=line)


#: what a log is read from: a path (``.gz``: compressed) or an open file, text or binary
LogSource = str | os.PathLike[str] | TextIO | BinaryIO | gzip.GzipFile
#: the first bytes of a gzip stream (RFC 1952)
GZIP_MAGIC = b"\x1f\x8b"


def stdin_log() -> io.BufferedReader | gzip.GzipFile:
    """The log on standard input (``-``), to be read once: uncompressed on the fly when it
    starts with gzip's magic bytes, as a ``.gz`` path would be."""
    stdin = cast(io.BufferedReader, sys.stdin.buffer)  # what Python gives a real stdin
    if stdin.peek(len(GZIP_MAGIC))[: len(GZIP_MAGIC)] == GZIP_MAGIC:
        return gzip.GzipFile(fileobj=stdin, mode="rb")
    return stdin


def _open(
    source: LogSource,
) -> tuple[IO[Any] | gzip.GzipFile, str, bool]:
    if isinstance(source, str | os.PathLike):
        path = os.fspath(source)
        if not isinstance(path, str):
            raise TypeError(f"a log's path must be text (str or os.PathLike[str]), got {path!r}")
        if path.endswith(".gz"):
            return gzip.open(path, "rb"), path, True
        return open(path, "rb", buffering=1 << 20), path, True
    if not callable(getattr(source, "readline", None)):
        raise TypeError(
            "expected a log's path (str or os.PathLike) or an open file,"
            f" got {type(source).__name__} {source!r:.60}"
        )
    return source, str(getattr(source, "name", "<stream>")), False


class LogReader:
    """Iterates records of one log and counts what it skipped.

    ``comments``: ``#``/``##`` lines (and, lenient, blank or ``#text`` lines);
    ``other_interfaces``: lines per non-ranger interface name; ``unknown_records``
    (lenient): header-only ranger lines per ``"type:subtype"``; ``lines``: lines read.
    I/O errors (missing file, unreadable device) propagate as ``OSError``.
    """

    def __init__(self, source: LogSource, *, lenient: bool = False) -> None:
        self.lenient = lenient
        self.comments = 0
        self.other_interfaces: Counter[str] = Counter()
        self.unknown_records: Counter[str] = Counter()
        self.lines = 0
        self._stream, self.path, self._owned = _open(source)

    def __iter__(self) -> Iterator[Record]:
        try:
            yield from self._records()
        finally:
            self.close()

    def _readline(self) -> str | bytes:
        try:
            return self._stream.readline(fmt.MAX_LINE_BYTES + 1)
        except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
            raise LogFormatError(
                self.path, self.lines + 1, f"compressed data is cut off or corrupt ({exc})"
            ) from None
        except UnicodeDecodeError as exc:  # only for text streams handed in by the caller
            raise LogFormatError(self.path, self.lines + 1, f"undecodable text: {exc}") from None

    def _records(self) -> Iterator[Record]:
        if not isinstance(self._stream, io.TextIOBase):
            yield from self._block_records()
            return
        while True:
            text = self._readline()
            if not text:
                return
            self.lines += 1
            if text[-1:] != "\n":
                self._bad_end(text)
            yield from self._line(text)

    def _bad_end(self, text: str | bytes) -> None:
        """The last line has no newline: too long, or cut off."""
        if len(text) > fmt.MAX_LINE_BYTES:
            raise LogFormatError(
                self.path, self.lines, f"line is longer than {fmt.MAX_LINE_BYTES} bytes"
            )
        raise LogFormatError(
            self.path,
            self.lines,
            "last line is cut off (no newline at the end of the file; torn write?)",
        )

    def _line(self, text: str | bytes) -> Iterator[Record]:
        """The record of one whole line (``self.lines`` is its number), or nothing."""
        lineno = self.lines
        try:
            if isinstance(text, bytes):
                result = parse_raw_line(text, lenient=self.lenient, line=lineno)
            else:
                result = parse_line(text, lenient=self.lenient, line=lineno)
        except _Bad as exc:
            raise LogFormatError(self.path, lineno, str(exc)) from None
        if isinstance(result, tuple):
            kind, detail = result
            if kind == _COMMENT:
                self.comments += 1
            elif kind == _OTHER:
                self.other_interfaces[detail] += 1
            else:
                self.unknown_records[detail] += 1
            return
        yield result

    def _block_records(self) -> Iterator[Record]:
        """Binary streams: blocks of whole lines, each decoded at once (``_block``)."""
        keep_freed_heap()  # a block's temporaries: not fresh pages every block (see there)
        read: Callable[[int], bytes] = getattr(self._stream, "read1", self._stream.read)
        carry = b""
        while True:
            # read1 pieces: a cut-off gzip stream still gives the data before the damage
            pieces = [carry]
            fresh = 0
            damage = None
            while fresh < _BLOCK_BYTES:
                try:
                    piece = read(_BLOCK_BYTES)
                except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
                    damage = exc
                    break
                if not piece:
                    break
                pieces.append(piece)
                fresh += len(piece)
            buf = b"".join(pieces)
            cut = buf.rfind(b"\n") + 1
            carry = buf[cut:]
            yield from self._block(buf[:cut])
            if damage is not None:
                raise LogFormatError(
                    self.path, self.lines + 1, f"compressed data is cut off or corrupt ({damage})"
                ) from None
            if len(carry) > fmt.MAX_LINE_BYTES:
                self.lines += 1
                self._bad_end(carry)
            if not fresh:  # the end of the stream
                break
        if carry:
            self.lines += 1
            self._bad_end(carry)

    def _block(self, buf: bytes) -> Iterator[Record]:
        """The records of ``buf`` (whole lines) in order. The values of every data line
        that has the writers' shape are decoded by one ``decode_tokens`` call for the
        block; any other line (or a block where that fails) goes line by line."""
        if not buf:
            return
        a = np.frombuffer(buf, dtype=np.uint8)
        ends = np.flatnonzero(a == 10).tolist()
        spaces = np.flatnonzero(a == 32)
        starts = [0, *[e + 1 for e in ends[:-1]]]
        first_np = np.searchsorted(spaces, starts)
        counts = (np.searchsorted(spaces, ends) - first_np).tolist()
        # where each line's header ends (the space after its 8th token), for the lines
        # that have enough spaces
        if spaces.size:
            head_end = spaces.take(np.minimum(first_np + 7, spaces.size - 1)).tolist()
        else:
            head_end = [0] * len(starts)
        first = first_np.tolist()
        fast: dict[int, tuple[tuple[float, int, int, int], int, int, int]] = {}
        runs: list[int] = []
        for i, start in enumerate(starts):
            k = first[i]
            if counts[i] < 9 or not 48 <= buf[start] <= 57:
                continue
            stop = ends[i]
            if stop - start > fmt.MAX_LINE_BYTES:
                continue
            head = _fast_header(buf[start : head_end[i]].split(b" "))
            if head is None:
                continue
            common, subtype, n = head
            # the line's spaces: 8 in the header, one after each value, then the tail's
            room = counts[i] - 8 - n
            if n == 0 or room < 0 or (room == 0 and subtype in (2, 4)):
                continue
            last = int(spaces[k + 7 + n])
            if not plain_tokens(buf[head_end[i] + 1 : last + 1], n):
                continue
            fast[i] = (common, subtype, n, last)
            runs.append(k + 8)
        values = _NO_VALUES
        if fast:
            token_ends = np.concatenate(
                [spaces[k : k + f[2]] for k, f in zip(runs, fast.values(), strict=True)]
            )
            before = np.concatenate(
                [spaces[k - 1 : k - 1 + f[2]] for k, f in zip(runs, fast.values(), strict=True)]
            )
            before += 1
            decoded = decode_tokens(a, token_ends, token_ends - before)
            if decoded is None:
                fast = {}  # not all in the fast shape after all: every line the general way
            else:
                values = decoded
        offset = 0
        for i, start in enumerate(starts):
            self.lines += 1
            entry = fast.get(i)
            if entry is not None:
                common, subtype, n, last = entry
                mine = values[offset : offset + n].copy()
                offset += n
                record = _fast_record(
                    common, subtype, mine, buf[last + 1 : ends[i] + 1], self.lenient, self.lines
                )
                if record is not None:
                    yield record
                    continue
            line = buf[start : ends[i] + 1]
            if len(line) > fmt.MAX_LINE_BYTES + 1:
                self._bad_end(line)
            yield from self._line(line)

    def position(self) -> int:
        """Bytes of the file read so far (of the compressed file for ``.gz``), for
        progress bars; 0 when the stream cannot tell."""
        stream = getattr(self._stream, "fileobj", None) or self._stream
        try:
            return int(stream.tell())
        except (OSError, ValueError, AttributeError):
            return 0

    def close(self) -> None:
        if self._owned:
            self._stream.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def iter_records(source: LogSource, *, lenient: bool = False) -> Iterator[Record]:
    """Stream the records of a log (``.gz`` by suffix); raises LogFormatError on bad lines."""
    return iter(LogReader(source, lenient=lenient))


def repaired_path(path: str | os.PathLike[str]) -> Path:
    """``NAME.log`` -> ``NAME.repaired.log`` (``NAME.log.gz`` -> ``NAME.repaired.log.gz``)."""
    p = Path(path)
    name = p.name
    gz = name.endswith(".gz")
    if gz:
        name = name[:-3]
    stem, dot, ext = name.rpartition(".")
    base = f"{stem}.repaired.{ext}" if dot and stem else f"{name}.repaired"
    return p.with_name(base + (".gz" if gz else ""))


class NotRepairable(Exception):
    """The log's damage is not confined to its tail, so cutting lines off would hide it."""


def repair_log(path: str | os.PathLike[str], *, lenient: bool = False) -> Path:
    """Write ``NAME.repaired.log`` beside ``path`` without its torn / invalid tail.

    Returns the repaired file's path; see ``repair_log_report`` for the exceptions.
    """
    return repair_log_report(path, lenient=lenient)[0]


def repair_log_report(
    path: str | os.PathLike[str], *, lenient: bool = False
) -> tuple[Path, int, int]:
    """Write a copy of ``path`` without its torn / invalid trailing lines.

    Returns (repaired path, first dropped line number, number of dropped lines).
    Raises ``NotRepairable`` (with the first error) when a valid record follows an
    invalid line, and ``ValueError`` when the log has nothing to repair.
    """
    src = os.fspath(path)
    first_error: LogFormatError | None = None
    try:
        for _ in iter_records(src, lenient=lenient):
            pass
    except LogFormatError as exc:
        first_error = exc
    if first_error is None:
        raise ValueError(f"{src}: the log is valid; nothing to repair")
    bad_from = first_error.line
    opener = gzip.open if src.endswith(".gz") else open
    out = repaired_path(src)
    dropped = 0
    try:
        with opener(src, "rb") as fin:
            data_iter = _raw_lines(fin)
            tmp = out.with_name(out.name + ".tmp")
            with opener(tmp, "wb") as fout:
                for lineno, raw in enumerate(data_iter, start=1):
                    if lineno < bad_from:
                        fout.write(raw)
                        continue
                    dropped += 1
                    if lineno == bad_from or not raw.endswith(b"\n"):
                        continue
                    text = raw.decode("latin-1")
                    try:
                        result = parse_line(text, lenient=lenient)
                    except ValueError:
                        continue
                    if not isinstance(result, tuple) or result[0] != _COMMENT:
                        raise NotRepairable(
                            f"{first_error}; line {lineno} after it is valid again,"
                            " so the damage is not only at the end of the file"
                        )
    except BaseException:
        tmp = out.with_name(out.name + ".tmp")
        if tmp.exists():
            tmp.unlink()
        raise
    os.replace(tmp, out)
    return out, bad_from, dropped


def _raw_lines(stream: io.BufferedIOBase) -> Iterator[bytes]:
    """Lines as bytes; a compressed stream that is cut off just ends."""
    while True:
        try:
            raw = stream.readline(fmt.MAX_LINE_BYTES + 1)
        except (EOFError, zlib.error):
            return
        if not raw:
            return
        yield raw
