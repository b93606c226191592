"""The fast path of the SCIP parser: flawless scan replies in the standard layout.

A scan reply's length follows from its echo, so a complete one is checked and
decoded with whole-buffer numpy operations instead of line by line; a run of
replies with the same layout (a replay's multi-megabyte feed) is decoded in a
few whole-array operations. Anything that is not flawless returns None and the
generic path (``blocks``) decides, with the same events for a flawless reply.

When the compiled kernel (``_scipfast.c``, optional: ``devices.accel``) is there, it does
the checking and decoding of the data lines in one pass straight into the int64 values,
without the float32 digit array (about 4 bytes per character touched); the numpy path
below stays the reference it is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ...accel import load
from .encode import DATA_LINE, checksum
from .framing import MAX_BLOCK, SCAN_ECHO_RE, SCAN_WIDTH, expected_counts
from .replies import ReplyEvent, ScanReply
from .values import ENCODED_CHARS, WEIGHTS, ZERO, combine

_LINE = DATA_LINE + 2  # data chars + checksum + LF
_ONES = np.ones(DATA_LINE, np.float32)
_F32_63 = int(np.array(63.0, np.float32).view(np.uint32))
_F32_ZERO = np.float32(ZERO)
# checksum character for every possible sum of a line's 64 digits (0..64*63)
_CHECKSUM_OF_SUM = ((np.arange(DATA_LINE * 63 + 1) & 0x3F) + 0x30).astype(np.uint8)
_LFS = [b"\n" * i for i in range(MAX_BLOCK // _LINE + 2)]
_native = load(__package__ + "._scipfast", "scan", "decode", "decode_run")


#: replies decoded together at most (bounds the temporaries of a replay's multi-MB feed)
_RUN = 128
_TS_SHIFTS = np.array([18, 12, 6, 0], np.int64)


@dataclass(frozen=True, slots=True)
class _RunLayout:
    """Where the fixed bytes of a standard-layout scan reply of a given size lie."""

    fixed: np.ndarray  # columns that every reply of the run has in common with the first
    d0: int  # first data line
    full: int  # whole 64-character data lines
    rem: int  # bytes of the short last line (chars + checksum + LF), 0 when none


_RUN_LAYOUTS: dict[tuple[int, int], _RunLayout] = {}


def _run_layout(size: int, echo_len: int) -> _RunLayout:
    lay = _RUN_LAYOUTS.get((size, echo_len))
    if lay is None:
        d0 = echo_len + 11  # echo LF, status (3) LF, timestamp (5) LF
        full, rem = divmod(size - 1 - d0, _LINE)
        lfs = [d0 + _LINE * i + _LINE - 1 for i in range(full)] + ([size - 2] if rem else [])
        cols = [*range(echo_len + 5), echo_len + 10, *lfs, size - 1]
        lay = _RUN_LAYOUTS[(size, echo_len)] = _RunLayout(np.array(cols, np.intp), d0, full, rem)
    return lay


@dataclass(frozen=True, slots=True)
class _Echo:
    """What a scan echo line says, and the reply's layout that follows from it."""

    command: str
    start: int
    end: int
    cluster: int
    skip: int | None
    remaining: int | None
    tag: str | None
    width: int  # characters per value
    pairs: bool  # range + intensity per step
    steps: int  # values per kind (ranges; intensities too with pairs)
    stop: int  # the reply's last LF (before its empty line), counted from the echo's LF


#: the status lines (with their LF) of a scan reply that carries data, and their status
_SCAN_STATUS = {code + bytes([checksum(code)]) + b"\n": code.decode() for code in (b"00", b"99")}
#: the status of ``_scipfast.scan``'s bit 24 (it checks for exactly these two lines)
_NATIVE_STATUS = ("00", "99")

#: echo lines seen (a stream repeats its echo; a count-limited one counts down), bounded
_ECHOES: dict[bytes, _Echo] = {}
_MAX_ECHOES = 256


def _parse_echo(echo: bytes) -> _Echo | None:
    """The layout of a standard scan reply with this echo line; None if it is not one."""
    m = SCAN_ECHO_RE.fullmatch(echo)
    if m is None:
        return None
    cmd_b, g_start, g_end, g_cluster, g_skip, g_rem, tag = m.groups()
    multi = cmd_b[0] == 0x4D  # 'M'
    if multi != (g_skip is not None):
        return None
    start, end, cluster = int(g_start), int(g_end), int(g_cluster)
    if end < start:
        return None
    cmd = cmd_b.decode()
    width = SCAN_WIDTH[cmd]
    per_step = width * 2 if cmd_b[1] == 0x45 else width  # 'E': range + intensity
    steps = expected_counts(start, end, cluster)[1]
    chars = steps * per_step
    # after "SSC\n" status and "TTTTC\n" timestamp lines: the data lines
    stop = 11 + chars + 2 * (-(-chars // DATA_LINE))
    return _Echo(
        cmd, start, end, cluster,
        int(g_skip) if multi else None, int(g_rem) if multi else None,
        None if tag is None else tag.decode(), width, per_step != width, steps, stop,
    )  # fmt: skip


def scan_reply_size(echo: bytes) -> int | None:
    """Bytes of the standard scan reply that starts with this echo line (without its LF),
    from the echo's first byte to the LF of its empty line; None if it is no scan echo."""
    lay = _ECHOES.get(echo)
    if lay is None:
        lay = _parse_echo(echo)
        if lay is None:
            return None
    return len(echo) + lay.stop + 1


def fast_scan(buf: bytes | bytearray, pos: int, n: int, base: int) -> tuple[ScanReply, int] | None:
    """The SCIP 2.0 scan reply at ``pos`` and the position after its empty line, when it
    is complete and flawless in the standard layout; None otherwise (then the generic
    path decides, with the same result for a flawless reply). ``base``: the stream offset
    of ``buf[0]``."""
    e = buf.find(b"\n", pos, pos + 64)
    if e < 0:
        return None
    echo = bytes(buf[pos:e])
    lay = _ECHOES.get(echo)
    if lay is None:
        lay = _parse_echo(echo)
        if lay is None:
            return None
        if len(_ECHOES) >= _MAX_ECHOES:
            _ECHOES.clear()
        _ECHOES[echo] = lay
    data_at = e + 11
    stop = e + lay.stop
    if stop >= n or stop - pos >= MAX_BLOCK:
        return None
    if _native is not None:
        # status, timestamp and data lines in one call: every Python step costs live
        steps = lay.steps
        values = np.empty(2 * steps if lay.pairs else steps, np.int64)
        got = _native.scan(buf, e, stop, lay.width, lay.pairs, values)
        if got < 0:
            return None
        status, stamp = _NATIVE_STATUS[got >> 24], got & 0xFFFFFF
        ranges, intensities = (values[:steps], values[steps:]) if lay.pairs else (values, None)
    else:
        if buf[stop - 1] != 10 or buf[stop] != 10:
            return None
        head = bytes(buf[e + 1 : data_at])
        code = _SCAN_STATUS.get(head[:4])
        # the timestamp line: 4 digits and their checksum (inline: each call costs a few
        # microseconds live, where every scan starts with cold caches)
        ts = head[4:8]
        if (
            code is None
            or head[9] != 10
            or (sum(ts) & 0x3F) + 0x30 != head[8]
            or ts.translate(None, ENCODED_CHARS)
        ):
            return None
        digits = data_fast(buf, data_at, stop)
        if digits is None:
            return None
        ranges, intensities = combine(digits, lay.width, lay.pairs)
        status = code
        a, b, c, d = ts
        stamp = ((a - ZERO) << 18) | ((b - ZERO) << 12) | ((c - ZERO) << 6) | (d - ZERO)
    reply = ScanReply(
        echo, lay.command, lay.start, lay.end, lay.cluster, lay.skip, lay.remaining,
        status, stamp, ranges, intensities, base + pos, lay.tag,
    )  # fmt: skip
    return reply, stop + 1


def fast_run(
    buf: bytes | bytearray,
    first: ScanReply,
    pos: int,
    nxt: int,
    n: int,
    base: int,
    out: list[ReplyEvent],
) -> int:
    """Replies after the flawless scan reply ``buf[pos:nxt]`` that repeat its layout byte
    for byte (same echo, status and line structure; only timestamp and data differ) and
    are flawless too, decoded together; returns the position after the last one.

    Each reply checked here passes exactly the checks ``fast_scan`` makes, so the events
    are the ones reply-by-reply parsing gives. Stops at the first reply that differs in
    any way (the caller then parses it on its own) and after ``_RUN`` replies, which
    keeps the temporaries cache-sized.
    """
    size = nxt - pos
    k = min((n - nxt) // size, _RUN)
    if _native is not None:
        return _native_run(_native, buf, first, pos, nxt, k, base, out)
    echo = first.echo
    le = len(echo)
    if k < 2 or buf[nxt : nxt + le + 5] != buf[pos : pos + le + 5]:
        return nxt
    lay = _run_layout(size, le)
    grid = np.frombuffer(buf, np.uint8, k * size, nxt).reshape(k, size)
    tmpl = np.frombuffer(buf, np.uint8, size, pos)
    fixed = lay.fixed
    ok = (grid[:, fixed] == tmpl[fixed]).all(axis=1)
    k = int(np.argmin(ok)) if not ok.all() else k
    if k < 2:
        return nxt
    grid = grid[:k]
    full, rem, d0 = lay.full, lay.rem, lay.d0
    nchars = full * DATA_LINE + max(rem - 2, 0)
    flat = np.empty((k, nchars), np.float32)
    ts = grid[:, le + 5 : le + 10]
    tsd = np.subtract(ts[:, :4], ZERO, dtype=np.int16)
    good = (tsd.view(np.uint16).max(axis=1) <= 63) & (
        ((tsd.sum(axis=1) + 4 * ZERO) & 0x3F) + 0x30 == ts[:, 4]
    )
    if full:
        lines = grid[:, d0 : d0 + full * _LINE].reshape(k, full, _LINE)
        digits = flat[:, : full * DATA_LINE].reshape(k, full, DATA_LINE)
        np.subtract(lines[:, :, :DATA_LINE], ZERO, out=digits, dtype=np.float32)
    if rem:
        tail = grid[:, size - 1 - rem : size - 1]
        np.subtract(tail[:, : rem - 2], ZERO, out=flat[:, full * DATA_LINE :], dtype=np.float32)
    good &= flat.view(np.uint32).max(axis=1) <= _F32_63
    if full:
        # stacked (3-D) products: numpy's own loop; one 2-D product this big would let
        # BLAS start threads, which costs far more than it saves here
        sums = (digits @ _ONES).astype(np.intp)
        good &= (_CHECKSUM_OF_SUM[sums].reshape(k, full) == lines[:, :, DATA_LINE]).all(axis=1)
    if rem:
        # digit sums; the checksum is over the characters, (rem - 2) * 0x30 more
        tail_sums = flat[:, full * DATA_LINE :].sum(axis=1, dtype=np.float64).astype(np.intp)
        good &= ((tail_sums + (rem - 2) * ZERO) & 0x3F) + 0x30 == tail[:, rem - 2]
    if not good.all():
        k = int(np.argmin(good))
        if k < 2:
            return nxt
        flat, tsd = flat[:k], tsd[:k]
    width = SCAN_WIDTH[first.command]
    values = flat.reshape(k, -1, width) @ WEIGHTS[width]
    stamps = ((tsd.astype(np.int64) << _TS_SHIFTS).sum(axis=1)).tolist()
    if first.intensities is not None:
        both = values.reshape(k, -1, 2).transpose(2, 0, 1).astype(np.int64, order="C")
        ranges, intens = both[0], both[1]
    else:
        ranges, intens = values.reshape(k, -1).astype(np.int64), None
    _append_run(first, stamps, ranges, intens, base + nxt, size, out)
    return nxt + k * size


def _native_run(
    kernel: ModuleType,
    buf: bytes | bytearray,
    first: ScanReply,
    pos: int,
    nxt: int,
    k: int,
    base: int,
    out: list[ReplyEvent],
) -> int:
    """``fast_run`` by the compiled kernel: the same checks, reply by reply."""
    size = nxt - pos
    steps = first.ranges.size
    pairs = first.intensities is not None
    values = np.empty((k, 2 * steps if pairs else steps), np.int64)
    head = len(first.echo) + 5  # echo and status lines
    width = SCAN_WIDTH[first.command]
    stamps = kernel.decode_run(buf, pos, nxt, size, k, head, width, pairs, values)
    k = len(stamps)
    if pairs:
        _append_run(first, stamps, values[:, :steps], values[:, steps:], base + nxt, size, out)
    else:
        _append_run(first, stamps, values, None, base + nxt, size, out)
    return nxt + k * size


def _append_run(
    first: ScanReply,
    stamps: list[int],
    ranges: np.ndarray,
    intens: np.ndarray | None,
    at: int,
    size: int,
    out: list[ReplyEvent],
) -> None:
    """The ScanReply events of a run: ``first``'s echo fields, row j's values and stamp."""
    echo, cmd, start, end = first.echo, first.command, first.start, first.end
    cluster, skip, remaining, status, tag = (
        first.cluster, first.skip, first.remaining, first.status, first.tag
    )  # fmt: skip
    for j, stamp in enumerate(stamps):
        out.append(
            ScanReply(
                echo, cmd, start, end, cluster, skip, remaining, status, stamp,
                ranges[j], None if intens is None else intens[j], at + j * size, tag,
            )
        )  # fmt: skip


def data_fast(block: bytes | bytearray, at: int, end: int = -1) -> np.ndarray | None:
    """Data lines in the standard layout (64 chars + sum + LF, short last line) -> 6-bit
    digits as float32 (exact: values stay below 2**24), every checksum and character
    verified; None when anything differs (the slow path then says what).

    Strided bytes slices check the line breaks, one ``bytes.translate`` every character
    (what it leaves must be exactly the line breaks), and float32 lets BLAS do the
    per-line sums (and, in ``combine``, the 6-bit recombination): a fixed dozen calls per
    reply instead of a per-value loop (bench/bench_decode.py: ~20 us against ~400 us for a
    1081-step ME reply). Few calls matter live, where the caches are cold at every scan.
    ``block[at:end]`` (``end`` -1: to the end) holds the data lines, last LF included.
    """
    if end < 0:
        end = len(block)
    size = end - at
    full, rem = divmod(size, _LINE)
    if rem == 1 or rem == 2 or size <= 0 or block[end - 1] != 10:
        return None
    if block[at + _LINE - 1 : end : _LINE] != _LFS[full]:
        return None
    # the line breaks are where they belong, so this leaves them alone iff every other
    # byte (data and checksum characters) is a 6-bit digit
    if block[at:end].translate(None, ENCODED_CHARS) != _LFS[full + (rem > 0)]:
        return None
    chars = b""
    if full:
        grid = np.frombuffer(block, np.uint8, full * _LINE, at).reshape(full, _LINE)
        chars = grid[:, :DATA_LINE].tobytes()
    if rem:
        tail = block[end - rem : end - 1]
        if (sum(tail[:-1]) & 0x3F) + 0x30 != tail[-1]:
            return None
        chars += tail[:-1]
    flat = np.frombuffer(chars, np.uint8).astype(np.float32)
    flat -= _F32_ZERO
    if full:
        sums = (flat[: full * DATA_LINE].reshape(full, DATA_LINE) @ _ONES).astype(np.intp)
        if _CHECKSUM_OF_SUM[sums].tobytes() != block[at + DATA_LINE : end : _LINE][:full]:
            return None
    return flat
