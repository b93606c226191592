"""Player ranger log format: record codes, header text and byte-exact number formatting.

Shared by the writer (``logwriter``) and the reader (``logreader``) so both agree on the
codes and the format strings. Everything here is pure: values in, bytes out.

Format facts (Player's ``writelog``; the whole contract is docs/log-format.md):
each line is ``%014.3f %u %u ranger %02u %03u %03u `` followed by payload tokens, each
followed by one space, then ``\\n``. Counts ``%04d``, ranges and intensities ``%.3f``,
flags ``%d``, pose/size values ``%+07.3f``, config inside 1:2/1:4 ``%.4f``, the 4:5
config reply ``%f``.

Whole-millimetre ranges (what a Hokuyo reports) go through a precomputed table instead of
per-value float formatting; each table entry is byte for byte ``'%.3f'`` of its double
(built from digit strings at import; the tests compare every one), and a value only takes
the table path when it *is* the double that the table entry was made from, so the output
is byte-identical to ``'%.3f' % v``. Other ranges 0..65.535 m (a quarter-millimetre
lidar's k/4000) take the same table at the thousandths ``'%.3f'`` rounds them to, computed
exactly (:func:`nearest_thousandths`); only values outside the table are formatted one by one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np

from ranger_driver.devices.accel import load
from ranger_driver.model import Geometry, RangerConfig

_native = load("ranger_driver._logfast", "format_table")

INTERFACE: Final = "ranger"

# Message types (libplayerinterface/player.h) and ranger subtypes (062_ranger.def).
TYPE_DATA: Final = 1
TYPE_RESP_ACK: Final = 4
DATA_RANGE: Final = 1
DATA_RANGESTAMPED: Final = 2
DATA_INTNS: Final = 3
DATA_INTNSSTAMPED: Final = 4
REQ_GET_GEOM: Final = 1
REQ_GET_CONFIG: Final = 5

KNOWN_RECORDS: Final = frozenset(
    {
        (TYPE_DATA, DATA_RANGE),
        (TYPE_DATA, DATA_RANGESTAMPED),
        (TYPE_DATA, DATA_INTNS),
        (TYPE_DATA, DATA_INTNSSTAMPED),
        (TYPE_RESP_ACK, REQ_GET_GEOM),
        (TYPE_RESP_ACK, REQ_GET_CONFIG),
    }
)

DEFAULT_HOST: Final = 16777343  # 127.0.0.1 packed the way Player packs it
DEFAULT_ROBOT: Final = 6665  # Player's default port
DEFAULT_INDEX: Final = 0
# writelog prints the index as a 2-digit field (%02u): 0..99 keeps every line's columns
MAX_INDEX: Final = 99

# The Player release whose writelog output these files reproduce; readlog never reads it.
PLAYER_VERSION: Final = "3.0.2"
FILE_VERSION: Final = "0.3.0"

# Trailing spaces are part of writelog's header text and are kept on purpose.
HEADER_LINES: Final[tuple[str, ...]] = (
    f"## Player version {PLAYER_VERSION} ",
    f"## File version {FILE_VERSION} ",
    "## Format: ",
    "## - Messages are newline-separated",
    "## - Common header to each message is:",
    "##   time     host   robot  interface index  type   subtype",
    "##   (double) (uint) (uint) (string)  (uint) (uint) (uint)",
    "## - Following the common header is the message payload ",
)
HEADER: Final[bytes] = "".join(line + "\n" for line in HEADER_LINES).encode("ascii")

# The bound of the time field (docs/log-format.md): a time in seconds since the epoch that
# fits %014.3f (14 characters: below 10**10 s, the year 2286); the index's is MAX_INDEX above
# (the config's log.index has the same bound).
MAX_TIME: Final = 1e10

# Number of tokens in the common per-line header (time .. subtype).
HEADER_TOKENS: Final = 7
# readlog's line buffer (PLAYER_MAX_MESSAGE_SIZE); longer lines cannot be replayed.
MAX_LINE_BYTES: Final = 8 * 1024 * 1024

# readlog's limit on the whitespace tokens of a line (docs/player.md): a longer
# line aborts Player. Our reader, check and export take such lines; readlog cannot.
READLOG_MAX_TOKENS: Final = 4096


def scan_line_tokens(values: int, records: str = "plain", elements: int = 1) -> int:
    """Tokens of the longest line a scan of ``values`` values makes: the header, the count
    and the values, and for 1:2/1:4 (``records`` "stamped" or "both") the stamped tail
    (two flags, pose and size, ``elements`` element poses and sizes with their counts, the
    seven config values)."""
    tokens = HEADER_TOKENS + 1 + values
    if records != "plain":
        tokens += 1 + 9 + 1 + 6 * elements + 1 + 3 * elements + 1 + 7
    return tokens


def too_many_tokens(values: int, records: str = "plain", elements: int = 1) -> str | None:
    """None when a scan of ``values`` fits readlog's line limit, else what to tell the user
    (once a run)."""
    tokens = scan_line_tokens(values, records, elements)
    if tokens <= READLOG_MAX_TOKENS:
        return None
    room = values - (tokens - READLOG_MAX_TOKENS)
    return (
        f"scans of {values} values make lines of {tokens} tokens, more than the"
        f" {READLOG_MAX_TOKENS} Player's readlog takes (it aborts on such a line): check,"
        f" read_scans and export read this log, Player cannot; {room} values or fewer a"
        " scan keep it playable"
    )


TABLE_MAX: Final = 65535
# Bit pattern of 65535.0: for doubles, unsigned bit patterns of non-negative values sort
# like the values, and every negative value, -0.0 and NaN has a larger pattern. One max()
# over the patterns therefore checks "0 <= v <= 65535, not -0.0, not NaN" at once.
_TABLE_MAX_BITS: Final = int(np.array(float(TABLE_MAX)).view(np.uint64))


def _table(decimals: bool, width: int) -> np.ndarray:
    """Entry i is '%.3f ' of i/1000 (``decimals``) or of float(i), NUL padded to ``width``.

    Built from digit strings in 66 blocks of 1,000 (i = 1000 h + r): start-up pays for it
    on every run, and 131,072 float formats took about 50 ms (this: about 1 ms). They are
    the format's own digits: '%.3f' rounds correctly, and the double nearest i/1000 lies
    within 1e-16 of it, far from a rounding boundary, so it prints "h.rrr"; float(i) is
    exact and prints "hrrr.000" (below 1000, r without leading zeros). The tests compare
    every entry with '%'. Fixed-width entries: a gather plus one bytes.translate that
    deletes the padding gives the joined tokens without a Python object per value.
    """
    blocks = -(-(TABLE_MAX + 1) // 1000)
    out = np.zeros((blocks, 1000, width), np.uint8)
    three = np.frombuffer(b"".join([b"%03d" % r for r in range(1000)]), np.uint8).reshape(-1, 3)
    tail = np.frombuffer(b" " if decimals else b".000 ", np.uint8)
    for h in range(blocks):
        if h == 0 and not decimals:  # below 1000: r without its leading zeros
            first = b"".join([(b"%d.000 " % r).ljust(width, b"\0") for r in range(1000)])
            out[0] = np.frombuffer(first, np.uint8).reshape(1000, width)
            continue
        head = np.frombuffer(b"%d." % h if decimals else b"%d" % h, np.uint8)
        k = head.size
        out[h, :, :k] = head
        out[h, :, k : k + 3] = three
        out[h, :, k + 3 : k + 3 + tail.size] = tail
    return out.reshape(-1, width)[: TABLE_MAX + 1].view(f"V{width}").reshape(-1)


# Entry i is '%.3f ' of the double i/1000 (ranges, at most "65.535 ") or of float(i)
# (intensities, at most "65535.000 "). Entries are exactly as wide as the longest one:
# the padding the translate has to delete costs as much as the digits.
MM_TABLE: Final[np.ndarray] = _table(True, 7)
INT_TABLE: Final[np.ndarray] = _table(False, 10)
# |v| beyond this is never a table value; clipping to it first keeps v * 1000 finite.
_CLIP: Final = 1.0e12
# Below 10 m every range token is 6 bytes wide ("9.999 "): a table without padding needs no
# translate at all (indoor scans, most of a short-range unit's).
_NARROW_MAX: Final = 9999
_MM6_TABLE: Final[np.ndarray] = MM_TABLE[: _NARROW_MAX + 1].astype("V6")
_NARROW_BITS: Final = int(np.array(float(_NARROW_MAX)).view(np.uint64))


def table_entry(table: np.ndarray, i: int) -> bytes:
    """Entry ``i`` of a table without its padding (for tests and diagnostics)."""
    return table[i].tobytes().rstrip(b"\0")


def line_header(
    timestamp: float, host: int, robot: int, index: int, mtype: int, subtype: int
) -> bytes:
    """The common header of one line, with its trailing space."""
    return b"%014.3f %u %u ranger %02u %03u %03u " % (
        timestamp,
        host,
        robot,
        index,
        mtype,
        subtype,
    )


def format_count(n: int) -> bytes:
    return b"%04d " % n


def format_values_naive(values: np.ndarray) -> bytes:
    """Each value as ``'%.3f '``, one float formatting call per value (the reference)."""
    return b"".join([b"%.3f " % v for v in np.asarray(values, dtype=np.float64).tolist()])


# Up to this many values, formatting each in Python beats the table's dozen numpy calls
# (a single-beam rangefinder's line has one).
SMALL_LINE: Final = 8


def format_values_small(values: np.ndarray) -> bytes:
    """``'%.3f '`` per value, as the table formats them (a few values only); ValueError for
    NaN or infinite values."""
    if values.size == 1:  # a single-beam sensor's line
        v = float(values[0])
        if not math.isfinite(v):
            raise ValueError(f"value 0 is {v!r}; log values must be finite")
        return b"%.3f " % v
    items = values.tolist()
    for i, v in enumerate(items):
        if not math.isfinite(v):
            raise ValueError(f"value {i} is {v!r}; log values must be finite")
    return b"".join([b"%.3f " % v for v in items])


def _format_with_table(values: np.ndarray, scale: float, table: np.ndarray) -> bytes:
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size <= SMALL_LINE:
        return format_values_small(values)
    if scale != 1.0:
        # Clipped first so that huge values do not overflow (and warn); they miss the
        # table either way. Cheaper than an np.errstate block per line.
        scaled = np.minimum(values, _CLIP)  # (np.clip's Python wrapper costs more)
        np.maximum(scaled, -_CLIP, out=scaled)
        scaled *= scale
        np.rint(scaled, out=scaled)
        exact = scaled / scale == values
    else:
        scaled = np.rint(values)
        exact = scaled == values
    top = int(scaled.view(np.uint64).max())
    if top <= _TABLE_MAX_BITS and bool(exact.all()):
        if top <= _NARROW_BITS and table is MM_TABLE:
            return _MM6_TABLE.take(scaled.astype(np.intp)).tobytes()
        return table.take(scaled.astype(np.intp)).tobytes().translate(None, b"\0")
    # A log our own reader rejects is worse than an error at the source.
    finite = np.isfinite(values)
    if not bool(finite.all()):
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"value {bad} is {values[bad]!r}; log values must be finite")
    if table is MM_TABLE:
        # Not whole millimetres (a quarter-mm lidar's): '%.3f' still prints the table entry
        # of the integer nearest the value's exact thousandfold, for every value >= +0.0.
        clipped = np.minimum(values, _CLIP)
        scaled = nearest_thousandths(np.maximum(clipped, -_CLIP, out=clipped))
        ok = (scaled <= TABLE_MAX) & ~np.signbit(values)
        if bool(ok.all()):
            body = format_table_indexes(scaled.astype(np.int64), table)
            assert body is not None  # every index is in the table
            return body
    else:
        ok = exact & (scaled.view(np.uint64) <= _TABLE_MAX_BITS)
    # Mixed input: table where it is exact, '%.3f' for the rest, spliced in order.
    gathered = table.take(np.where(ok, scaled, 0.0).astype(np.intp))
    chunks = []
    start = 0
    for i in np.flatnonzero(~ok).tolist():
        chunks.append(gathered[start:i].tobytes())
        chunks.append(b"%.3f " % float(values[i]))
        start = i + 1
    chunks.append(gathered[start:].tobytes())
    return b"".join(chunks).translate(None, b"\0")


# 2**27 + 1: Veltkamp's constant, splitting a double into two halves of 26 bits each
_SPLIT: Final = 134217729.0


def nearest_thousandths(values: np.ndarray) -> np.ndarray:
    """The integer nearest to 1000 times each value's exact binary value, as float64: the
    digits ``'%.3f'`` prints (it rounds the exact value, ties to even). For values in
    [0, 1e12]; others give garbage.

    ``rint(v * 1000)`` is wrong where the product's rounding crosses a half: every
    quarter millimetre k/4000 with k = 2 mod 4 lies within an ulp of one. With ``p`` the
    rounded product and ``b = floor(p) + 0.5``, the answer is ``floor(p)`` plus whether the
    exact ``1000 v`` exceeds ``b``, decided exactly: v = hi + lo (Veltkamp, 26 bits each)
    makes ``1000 hi`` and ``1000 lo`` exact (36 bits), ``1000 hi - b`` is exact where they
    are within a factor 2 (Sterbenz; b >= 0.5) and far from 0 where not, and a correctly
    rounded sum has the sign of the exact one.
    """
    k = np.floor(values * 1000.0)
    c = values * _SPLIT
    hi = c - (c - values)
    lo = values - hi
    d = hi * 1000.0
    d -= k + 0.5
    d += lo * 1000.0
    up = d > 0.0
    # an exact tie (v a binary fraction, 0.1875 = 3/16): half to even, as '%.3f' rounds
    up |= (d == 0.0) & (np.fmod(k, 2.0) == 1.0)
    k += up
    return k


_MAX = np.maximum.reduce


def format_table_indexes(indexes: np.ndarray, table: np.ndarray) -> bytes | None:
    """Entries ``indexes`` (int64, exact table keys: whole millimetres for ``MM_TABLE``,
    integers for ``INT_TABLE``) joined; None when one is negative or past the table.

    The live path's formatter: the assembler knows the integers a scan was made from, so
    there is nothing to round or check but the range, and a woken process touches four
    numpy routines per line instead of a dozen (each costs ~10 us with cold caches). With
    the compiled kernel (``_logfast.c``, optional: ``devices.accel``) the same bytes are
    written from the integers in one pass, without the tables' 7-10 bytes a value.
    """
    if _native is not None and indexes.ndim == 1:
        if table is MM_TABLE:
            return _native.format_table(indexes, True)
        if table is INT_TABLE:
            return _native.format_table(indexes, False)
    if indexes.size == 0:
        return b""
    # as uint64, negative values are huge: one max checks both ends (the ufunc's own
    # reduce: ndarray.max goes through a Python wrapper first)
    top = int(_MAX(indexes.view(np.uint64)))
    if top > TABLE_MAX:
        return None
    if top <= _NARROW_MAX and table is MM_TABLE:
        return _MM6_TABLE.take(indexes).tobytes()
    return table.take(indexes).tobytes().translate(None, b"\0")


def format_ranges(values: np.ndarray) -> bytes:
    """Ranges (metres) as ``'%.3f '`` tokens; whole millimetres 0..65.535 m via the table.

    Raises ValueError for NaN or infinite values.
    """
    return _format_with_table(values, 1000.0, MM_TABLE)


def format_intensities(values: np.ndarray) -> bytes:
    """Intensities as ``'%.3f '`` tokens; integers 0..65535 via the table."""
    return _format_with_table(values, 1.0, INT_TABLE)


def _check_finite(values: Sequence[float], what: str) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{what} value {v!r} is not finite")


def _pose_size(values: Sequence[float]) -> bytes:
    _check_finite(values, "geometry")
    return b"".join([b"%+07.3f " % v for v in values])


def format_geometry(geometry: Geometry) -> bytes:
    """Payload of 4:1, also the geometry block inside 1:2/1:4 (after the flag)."""
    parts = [_pose_size(geometry.pose.as_tuple() + geometry.size.as_tuple())]
    parts.append(format_count(len(geometry.element_poses)))
    parts.extend(_pose_size(p.as_tuple()) for p in geometry.element_poses)
    parts.append(format_count(len(geometry.element_sizes)))
    parts.extend(_pose_size(s.as_tuple()) for s in geometry.element_sizes)
    return b"".join(parts)


def format_config_stamped(config: RangerConfig) -> bytes:
    """The 7 config values as they appear inside 1:2/1:4 (``%.4f``)."""
    _check_finite(config.as_tuple(), "config")
    return b"".join([b"%.4f " % v for v in config.as_tuple()])


def format_config_reply(config: RangerConfig) -> bytes:
    """Payload of the 4:5 GET_CONFIG reply (``%f``, 6 decimals)."""
    _check_finite(config.as_tuple(), "config")
    return b"".join([b"%f " % v for v in config.as_tuple()])


def format_stamped_tail(geometry: Geometry | None, config: RangerConfig | None) -> bytes:
    """What follows the values of a 1:2/1:4 record, as the seed documents it.

    ``have_geom`` then, only when it is 1, the geometry block; ``have_config`` then, only
    when it is 1, the 7 config values. A missing part is just its ``0`` flag: writelog
    prints the geometry only when the flag is set, and we treat config the same way.
    """
    parts = []
    if geometry is None:
        parts.append(b"0 ")
    else:
        parts.append(b"1 ")
        parts.append(format_geometry(geometry))
    if config is None:
        parts.append(b"0 ")
    else:
        parts.append(b"1 ")
        parts.append(format_config_stamped(config))
    return b"".join(parts)


def format_comment(text: str) -> bytes:
    """A free comment line: the token ``#``, a space, the text (readlog skips it)."""
    if "\n" in text or "\r" in text:
        raise ValueError("a log comment must be a single line")
    return b"# " + text.encode("utf-8") + b"\n"
