"""Sans-I/O codec for Hokuyo SCIP 1.1 and SCIP 2.0.

Encoding side (commands for the adapter, replies for the fakes) and
decoding side: ``ScipParser`` turns a device->host byte stream into typed
reply events, ``CommandParser`` turns a host->device stream into commands.
Both are sans-I/O and give the same events however the bytes are chunked.
Facts: Hokuyo's SCIP 2.0 specification.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

LF = b"\n"
DATA_LINE = 64  # characters of encoded data per line, before the checksum


def checksum(text: bytes) -> int:
    """SCIP checksum character of ``text``: low 6 bits of the byte sum, plus 0x30."""
    return (sum(text) & 0x3F) + 0x30


def encode_values(values: np.ndarray | list[int], width: int) -> bytes:
    """Encode integers as ``width`` 6-bit characters each (big-endian, +0x30).

    ``width`` is 2, 3 or 4 (or any positive width). Values must fit in
    ``6*width`` bits.
    """
    arr = np.asarray(values, dtype=np.int64).reshape(-1)
    if arr.size and (arr.min() < 0 or arr.max() >= 1 << (6 * width)):
        raise ValueError(f"value out of range for {width}-character encoding")
    shifts = np.arange(width - 1, -1, -1, dtype=np.int64) * 6
    chars = ((arr[:, None] >> shifts[None, :]) & 0x3F) + 0x30
    return chars.astype(np.uint8).tobytes()


def encode_interleaved(ranges: np.ndarray, intensities: np.ndarray, width: int = 3) -> bytes:
    """Encode (range, intensity) pairs per step, as in GE/ME data."""
    pairs = np.stack(
        [np.asarray(ranges, dtype=np.int64), np.asarray(intensities, dtype=np.int64)], axis=1
    )
    return encode_values(pairs.reshape(-1), width)


def data_lines(chars: bytes, with_checksum: bool = True) -> bytes:
    """Cut an encoded character string into 64-char lines, each + checksum + LF."""
    out = bytearray()
    for i in range(0, len(chars), DATA_LINE):
        line = chars[i : i + DATA_LINE]
        out += line
        if with_checksum:
            out.append(checksum(line))
        out += LF
    return bytes(out)


def status_line(status: bytes) -> bytes:
    """``status`` (2 chars) + checksum + LF."""
    return status + bytes([checksum(status)]) + LF


def info_line(key: str, value: str) -> bytes:
    """A ``KEY:VALUE;C`` line of VV/PP/II; the checksum covers ``KEY:VALUE`` only."""
    text = f"{key}:{value}".encode("latin-1")
    return text + b";" + bytes([checksum(text)]) + LF


def encode_command(
    command: str, *params: int | str, widths: tuple[int, ...] = (), tag: str | None = None
) -> bytes:
    """Build a SCIP 2.0 request: command, zero-padded params, optional ``;tag``, LF."""
    out = command
    for value, width in zip(params, widths, strict=True):
        out += str(value).zfill(width) if isinstance(value, int) else value
    if tag is not None:
        out += ";" + tag
    return out.encode("ascii") + LF


def encode_reply(echo: bytes, status: bytes, body: bytes = b"") -> bytes:
    """A whole SCIP 2.0 reply: echo LF, status line, body lines, empty line."""
    return echo + LF + status_line(status) + body + LF


def encode_info_reply(echo: bytes, fields: list[tuple[str, str]], status: bytes = b"00") -> bytes:
    """A VV/PP/II reply from ordered (key, value) pairs."""
    return encode_reply(echo, status, b"".join(info_line(k, v) for k, v in fields))


def encode_scan_reply(echo: bytes, status: bytes, timestamp: int, data_chars: bytes) -> bytes:
    """A G*/M* data reply: echo, status, 4-char timestamp line, data lines, empty line."""
    ts = encode_values([timestamp & 0xFFFFFF], 4)
    return encode_reply(echo, status, ts + bytes([checksum(ts)]) + LF + data_lines(data_chars))


def encode_scip1_reply(echo: bytes, status: bytes, body_lines: list[bytes] = ()) -> bytes:
    """A SCIP 1.1 reply: echo, 1-char status, lines without checksums, empty line."""
    return echo + LF + status + LF + b"".join(line + LF for line in body_lines) + LF


def encode_scip1_scan_reply(
    echo: bytes, values: np.ndarray | list[int], status: bytes = b"0"
) -> bytes:
    """A SCIP 1.1 ``G`` reply: echo, 1-char status, 2-char data in 64-char lines, no checksums."""
    return echo + LF + status + LF + data_lines(encode_values(values, 2), with_checksum=False) + LF


def encode_timestamp_line(timestamp: int) -> bytes:
    """The 4-char timestamp line (+ checksum + LF) of scan and TM1 replies."""
    ts = encode_values([timestamp & 0xFFFFFF], 4)
    return ts + bytes([checksum(ts)]) + LF


# --- command encoders (host -> device) --------------------------------------

SCAN_KINDS_G = ("GD", "GS", "GE")
SCAN_KINDS_M = ("MD", "MS", "ME")


def cmd_simple(name: str, tag: str | None = None) -> bytes:
    """A parameterless SCIP 2.0 command: ``QT``, ``VV``, ``PP``, ``II``, ``BM``, ``RS``, ``RT``, ``RB``."""
    return encode_command(name, tag=tag)


def cmd_gd(
    start: int, end: int, cluster: int = 1, kind: str = "GD", tag: str | None = None
) -> bytes:
    """``GD``/``GS``/``GE`` + start(4) + end(4) + cluster(2): one scan on request."""
    if kind not in SCAN_KINDS_G:
        raise ValueError(f"single-scan kind must be one of {SCAN_KINDS_G}, got {kind!r}")
    return encode_command(kind, start, end, cluster, widths=(4, 4, 2), tag=tag)


def cmd_md(
    start: int,
    end: int,
    cluster: int = 1,
    skip: int = 0,
    count: int = 0,
    kind: str = "MD",
    tag: str | None = None,
) -> bytes:
    """``MD``/``MS``/``ME`` + start(4) + end(4) + cluster(2) + interval(1) + count(2)."""
    if kind not in SCAN_KINDS_M:
        raise ValueError(f"stream kind must be one of {SCAN_KINDS_M}, got {kind!r}")
    return encode_command(kind, start, end, cluster, skip, count, widths=(4, 4, 2, 1, 2), tag=tag)


def cmd_tm(code: int, tag: str | None = None) -> bytes:
    """``TM0`` (enter time adjust), ``TM1`` (read clock), ``TM2`` (leave)."""
    return encode_command("TM", code, widths=(1,), tag=tag)


def cmd_ss(baud: int) -> bytes:
    """``SS`` + bit rate (6 digits)."""
    return encode_command("SS", baud, widths=(6,))


def cmd_cr(speed: int) -> bytes:
    """``CR`` + motor speed code (2 digits: 00 default, 01..10 slower, 99 initial)."""
    return encode_command("CR", speed, widths=(2,))


def cmd_hs(mode: int) -> bytes:
    """``HS0`` normal / ``HS1`` high sensitivity."""
    return encode_command("HS", mode, widths=(1,))


def cmd_scip2() -> bytes:
    """The SCIP 1.1 -> 2.0 mode switch."""
    return b"SCIP2.0" + LF


def cmd_scip1_v() -> bytes:
    """SCIP 1.1 version request."""
    return b"V" + LF


def cmd_scip1_l(on: bool) -> bytes:
    """SCIP 1.1 laser switch: ``L1`` on, ``L0`` off."""
    return b"L1\n" if on else b"L0\n"


def cmd_scip1_g(start: int, end: int, cluster: int = 1) -> bytes:
    """SCIP 1.1 scan request: ``G`` + start(3) + end(3) + cluster(2)."""
    return encode_command("G", start, end, cluster, widths=(3, 3, 2))


# --- decoding -------------------------------------------------------------------

_ZERO = 0x30


def decode_values(chars: bytes, width: int) -> np.ndarray:
    """Decode a run of ``width``-character SCIP values into int64.

    ``chars`` must hold only characters 0x30..0x6F and a whole number of
    values; ValueError otherwise (the parser checks before it calls this).
    """
    if width < 1:
        raise ValueError(f"width must be positive, got {width}")
    digits = np.frombuffer(chars, dtype=np.uint8) - np.uint8(_ZERO)
    if digits.size % width:
        raise ValueError(f"{digits.size} characters is not a whole number of {width}-char values")
    if digits.size and int(digits.max()) > 63:
        raise ValueError("character outside 0x30..0x6F in encoded data")
    return _decode_digits(digits, width)


def _decode_digits(digits: np.ndarray, width: int) -> np.ndarray:
    """6-bit digits (uint8, already validated) -> int64 values, big-endian ``width`` digits each."""
    d = digits.reshape(-1, width).astype(np.int64)
    if width == 3:
        return (d[:, 0] << 12) | (d[:, 1] << 6) | d[:, 2]
    if width == 2:
        return (d[:, 0] << 6) | d[:, 1]
    values = d[:, 0].copy()
    for i in range(1, width):
        values <<= 6
        values |= d[:, i]
    return values


def _combine(digits: np.ndarray, width: int, pairs: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Validated float32 6-bit digits -> int64 ranges (and intensities for range+intensity
    pairs), each a contiguous array. One BLAS product does the shifts; exact below 2**24."""
    if pairs:
        # 2-D product (a stacked 3-D one would bypass BLAS), then one transposing cast
        values = digits.reshape(-1, width) @ _WEIGHTS[width]
        both = values.reshape(-1, 2).T.astype(np.int64, order="C")
        return both[0], both[1]
    return (digits.reshape(-1, width) @ _WEIGHTS[width]).astype(np.int64), None


_PRINTABLE = re.compile(rb"[\x20-\x7e]*")


def _is_encoded(chars: bytes) -> bool:
    """Every character is a SCIP 6-bit digit ('0'..'o')."""
    return all(0x30 <= c <= 0x6F for c in chars)


def _decode_int(chars: bytes) -> int:
    value = 0
    for c in chars:
        value = (value << 6) | (c - _ZERO)
    return value


@dataclass(frozen=True, slots=True)
class Reply:
    """A reply with no scan data: BM, QT, RS, SS, CR, HS, TM, an M* acknowledgement, an error.

    ``status`` is the 2-char status (``scip1`` False) or the 1-char SCIP 1.1
    status (``scip1`` True, e.g. ``E`` for a command a SCIP 1.1 unit does not
    know). ``lines`` are payload lines with their checksums verified and
    stripped (TM1: the 4-char clock; ``timestamp`` holds it decoded).
    """

    echo: bytes
    command: str
    params: str
    tag: str | None
    status: str
    lines: tuple[bytes, ...]
    offset: int
    scip1: bool = False
    timestamp: int | None = None


@dataclass(frozen=True, slots=True)
class InfoReply:
    """A VV/PP/II reply (or the SCIP 1.1 ``V`` reply, ``scip1`` True): KEY -> VALUE text."""

    echo: bytes
    command: str
    status: str
    fields: dict[str, str]
    offset: int
    scip1: bool = False


@dataclass(slots=True, eq=False)  # not frozen: frozen __init__ costs ~2 us per scan
class ScanReply:
    """One scan: GD/GS/GE, an MD/MS/ME stream message, or a SCIP 1.1 ``G`` reply.

    ``start``/``end``/``cluster``/``skip``/``remaining`` come from the echo
    (``skip``/``remaining`` are None for single-scan replies); ``timestamp``
    is the raw 24-bit device clock (None for SCIP 1.1). ``intensities`` is
    set for GE/ME only.
    """

    echo: bytes
    command: str
    start: int
    end: int
    cluster: int
    skip: int | None
    remaining: int | None
    status: str
    timestamp: int | None
    ranges: np.ndarray
    intensities: np.ndarray | None
    offset: int
    tag: str | None = None


@dataclass(frozen=True, slots=True)
class SwitchReply:
    """The answer to ``SCIP2.0``: ``0`` from a SCIP 1.1 unit that switched, ``0E`` from a unit
    already in SCIP 2.0 (both mean "now speaking SCIP 2.0"); anything else is a refusal."""

    status: str
    offset: int

    @property
    def ok(self) -> bool:
        return self.status in ("0", "00", "0E")


@dataclass(frozen=True, slots=True)
class BadReply:
    """Bytes that were dropped: ``reason`` is a stable key (``checksum``, ``malformed``,
    ``length``, ``garbage``, ``overflow``), ``detail`` says what was expected, ``offset`` is
    the stream offset of the reply (or of the skipped bytes)."""

    reason: str
    detail: str
    offset: int


ReplyEvent = Reply | InfoReply | ScanReply | SwitchReply | BadReply

#: SCIP 2.0 command names the parser recognises in an echo line.
SCIP2_COMMANDS = (
    "VV PP II BM QT RS RT RB TM SS CR HS DB GD GS GE MD MS ME HD HE ND NE GF GG MF MG"
).split()
_INFO_COMMANDS = frozenset(("VV", "PP", "II"))
_SCAN_WIDTH = {"GD": 3, "GS": 2, "GE": 3, "MD": 3, "MS": 2, "ME": 3}
_INTENSITY = frozenset(("GE", "ME"))

_NAMES = b"|".join(n.encode() for n in SCIP2_COMMANDS)
_TAG = rb"(?:;([A-Za-z0-9 ._+@]{0,32}))?"
_ECHO_RE = re.compile(
    rb"(?:(SCIP2\.0)|(V)|G(\d{3})(\d{3})(\d{2})|(" + _NAMES + rb")(\d*)" + _TAG
    + rb"|([LS])(\d{1,13}))"
)  # fmt: skip
# An echo glued to preceding garbage on the same line (lost LF, noise): SCIP 2.0 names only,
# because a lone ``V`` or ``G...`` at the end of a line is far too common to mean anything.
_SCAN_ECHO_RE = re.compile(
    rb"([GM][DSE])(\d{4})(\d{4})(\d{2})(?:(\d)(\d{2}))?(?:;([A-Za-z0-9 ._+@]{0,32}))?"
)
_ECHO_TAIL_RE = re.compile(rb"(?:SCIP2\.0|(?:" + _NAMES + rb")\d*(?:;[A-Za-z0-9 ._+@]{0,32})?)\Z")
_STATUS_CHARS = frozenset(b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ")
_KEY_RE = re.compile(rb"([A-Za-z0-9_]{1,16}):(.*)", re.DOTALL)

#: Longest run of bytes without an empty line that the parser keeps; beyond this it drops
#: bytes (a BadReply "overflow") so that garbage cannot grow memory without bound. The
#: biggest real reply (multi-echo HE over 1081 steps) stays well below it.
MAX_BLOCK = 1 << 16

_LINE = DATA_LINE + 2  # data chars + checksum + LF
_VALID = bytes(range(0x30, 0x70))  # the 64 characters of the 6-bit encoding
_VALID_LF = _VALID + b"\n"
_ONES = np.ones(DATA_LINE, np.float32)
_F32_63 = int(np.array(63.0, np.float32).view(np.uint32))
# checksum character for every possible sum of a line's 64 digits (0..64*63)
_CHECKSUM_OF_SUM = ((np.arange(DATA_LINE * 63 + 1) & 0x3F) + 0x30).astype(np.uint8)
_LFS = [b"\n" * i for i in range(MAX_BLOCK // _LINE + 2)]
_WEIGHTS = {w: np.array([64.0**i for i in range(w - 1, -1, -1)], np.float32) for w in (2, 3, 4)}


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
    command: str
    params: str
    tag: str | None
    g1: tuple[int, int, int] | None = None  # SCIP 1.1 G start, end, cluster


def _parse_echo(line: bytes) -> _Echo | None:
    m = _ECHO_RE.fullmatch(line)
    if m is None:
        return None
    if m.group(1):
        return _Echo("SCIP2.0", "", None)
    if m.group(2):
        return _Echo("V", "", None)
    if m.group(3):
        g1 = (int(m.group(3)), int(m.group(4)), int(m.group(5)))
        return _Echo("G", line[1:].decode(), None, g1)
    if m.group(9):  # SCIP 1.1 laser (L0/L1) and bit rate (S...) commands
        return _Echo(m.group(9).decode(), m.group(10).decode(), None)
    tag = m.group(8)
    return _Echo(m.group(6).decode(), m.group(7).decode(), None if tag is None else tag.decode())


def _fits(echo: _Echo | None, status: tuple[str, bool] | None) -> bool:
    """An echo line followed by a status line that can answer it: SCIP 1.1 commands (``G``,
    ``L``, ``S``) only get 1-char statuses; SCIP 2.0 names get either (a SCIP 1.1 unit
    answers them with ``E``)."""
    if echo is None or status is None:
        return False
    return status[1] or echo.command not in ("G", "L", "S")


def _status_of(line: bytes) -> tuple[str, bool] | None:
    """(status, scip1) for a valid status line, None when it is not one."""
    if len(line) == 3:
        a, b, c = line
        if a in _STATUS_CHARS and b in _STATUS_CHARS and ((a + b) & 0x3F) + 0x30 == c:
            return line[:2].decode(), False
        return None
    if len(line) == 1 and line[0] in _STATUS_CHARS:
        return line.decode(), True
    return None


def _expected_counts(start: int, end: int, cluster: int) -> tuple[int, int]:
    """Value counts a device may send: floor and ceil of steps/cluster (sources disagree)."""
    c = max(cluster, 1)
    n = end - start + 1
    return n // c, -(-n // c)


class ScipParser:
    """Sans-I/O SCIP reply parser: ``feed(bytes) -> list[ReplyEvent]``.

    Every reply ends with an empty line, so the parser only looks at a
    block once its terminating LF LF has arrived; that is what makes the
    events independent of chunking. Inside a block it skips to the first
    line that is a known echo followed by a valid status line; whatever it
    skipped is reported once as ``BadReply("garbage")`` (lone NUL bytes and
    empty lines, which real units emit after a bit-rate change, are ignored).
    It never raises on any input.

    A flawless scan reply in the standard 64-char layout takes a fast path:
    its length follows from the echo, so the parser jumps to its end and
    checks and decodes it with whole-buffer operations; a multi-megabyte
    feed (replay) is decoded reply by reply without per-byte Python work.

    ``lenient_ii``: accept II lines whose checksum covers only the text
    before ``<-`` (an old UTM-30LX firmware bug). ``fast=False`` sends every
    reply through the generic path (same events, slower; for tests).
    ``counts`` tallies events by kind (``scan``, ``info``, ``reply``,
    ``switch`` and each BadReply reason).
    """

    def __init__(self, *, lenient_ii: bool = True, fast: bool = True) -> None:
        self._buf = bytearray()
        self._fast = fast  # False: every reply through the generic path (tests compare both)
        self._base = 0  # stream offset of self._buf[0]
        self._searched = 0  # see feed()
        self.lenient_ii = lenient_ii
        self.counts: dict[str, int] = {}

    @property
    def offset(self) -> int:
        """Total bytes fed so far."""
        return self._base + len(self._buf)

    def feed(self, data: bytes) -> list[ReplyEvent]:
        """Add bytes; return the events of every reply completed by them, oldest first."""
        out: list[ReplyEvent] = []
        pending = self._buf
        # Live, a reply comes in several reads. Every event needs an empty line (LF LF) to
        # end its block, or a block past MAX_BLOCK: with neither in the new bytes, there is
        # nothing to parse yet, so keep them without looking further.
        if (
            len(pending) + len(data) <= MAX_BLOCK
            and data.find(b"\n\n") < 0
            and not (pending and pending[-1] == 10 and data[:1] == b"\n")
        ):
            pending += data
            self._searched = max(len(pending) - 1, 0)
            return out
        if pending:
            pending += data
            buf: bytes | bytearray = pending
        else:  # nothing pending (the usual case): parse the caller's bytes without a copy
            buf = data if type(data) is bytes else bytes(data)
        n = len(buf)
        pos = 0  # buf[0] is always at a block boundary
        searched = self._searched  # no LF LF starts in buf[pos:searched]
        find = buf.find
        while pos < n:
            # Fast path: a scan reply's length follows from its echo, so jump straight to
            # its end instead of scanning 6 kB for LF LF. Only taken when the reply checks
            # out completely, which implies the block holds no earlier empty line, i.e. the
            # generic path below would have cut the same block and made the same event.
            if self._fast and buf[pos] != 10:
                fast = self._fast_scan(buf, pos, n)
                if fast is not None:
                    out.append(fast[0])
                    # replay hands over megabytes: decode the run of same-layout replies
                    # that follows in a few whole-array operations
                    pos = searched = self._fast_run(buf, fast[0], pos, fast[1], n, out)
                    continue
            idx = find(b"\n\n", max(pos, searched))
            if idx < 0:
                if n - pos > MAX_BLOCK:
                    self._overflow(pos, out)
                    pos += MAX_BLOCK
                    continue
                searched = max(pos, n - 1)
                break
            if idx - pos >= MAX_BLOCK:
                self._overflow(pos, out)
                pos += MAX_BLOCK
                searched = max(searched, pos)
                continue
            if idx > pos:
                self._block(bytes(buf[pos : idx + 1]), self._base + pos, out)
            pos = searched = idx + 2
        if buf is self._buf:
            del buf[:pos]
        else:
            self._buf = bytearray(buf[pos:])
        self._base += pos
        self._searched = max(searched - pos, 0)
        counts = self.counts
        for ev in out:
            key = ev.reason if type(ev) is BadReply else _KIND[type(ev)]
            counts[key] = counts.get(key, 0) + 1
        return out

    def _fast_scan(self, buf: bytes | bytearray, pos: int, n: int) -> tuple[ScanReply, int] | None:
        """The SCIP 2.0 scan reply at ``pos`` and the position after its empty line, when it
        is complete and flawless in the standard layout; None otherwise (then the generic
        path decides, with the same result for a flawless reply)."""
        e = buf.find(b"\n", pos, pos + 64)
        if e < 0:
            return None
        m = _SCAN_ECHO_RE.fullmatch(buf, pos, e)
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
        width = _SCAN_WIDTH[cmd]
        per_step = width * 2 if cmd_b[1] == 0x45 else width  # 'E': range + intensity
        chars = _expected_counts(start, end, cluster)[1] * per_step
        data_at = e + 11  # after "SSC\n" status and "TTTTC\n" timestamp lines
        stop = data_at + chars + 2 * (-(-chars // DATA_LINE))
        if stop >= n or stop - pos >= MAX_BLOCK or buf[stop - 1] != 10 or buf[stop] != 10:
            return None
        head = bytes(buf[e + 1 : data_at])
        status = _status_of(head[:3])
        if (
            status is None
            or status[0] not in ("00", "99")
            or head[3] != 10
            or head[9] != 10
            or checksum(head[4:8]) != head[8]
            or head[4:8].translate(None, _VALID)
        ):
            return None
        digits = self._data_fast(buf, data_at, stop)
        if digits is None:
            return None
        ranges, intensities = _combine(digits, width, per_step != width)
        reply = ScanReply(
            bytes(buf[pos:e]), cmd, start, end, cluster,
            int(g_skip) if multi else None, int(g_rem) if multi else None,
            status[0], _decode_int(head[4:8]), ranges, intensities, self._base + pos,
            None if tag is None else tag.decode(),
        )  # fmt: skip
        return reply, stop + 1

    def _fast_run(
        self,
        buf: bytes | bytearray,
        first: ScanReply,
        pos: int,
        nxt: int,
        n: int,
        out: list[ReplyEvent],
    ) -> int:
        """Replies after the flawless scan reply ``buf[pos:nxt]`` that repeat its layout byte
        for byte (same echo, status and line structure; only timestamp and data differ) and
        are flawless too, decoded together; returns the position after the last one.

        Each reply checked here passes exactly the checks ``_fast_scan`` makes, so the events
        are the ones reply-by-reply parsing gives. Stops at the first reply that differs in
        any way (the caller then parses it on its own) and after ``_RUN`` replies, which
        keeps the temporaries cache-sized.
        """
        size = nxt - pos
        k = min((n - nxt) // size, _RUN)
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
        tsd = np.subtract(ts[:, :4], _ZERO, dtype=np.int16)
        good = (tsd.view(np.uint16).max(axis=1) <= 63) & (
            ((tsd.sum(axis=1) + 4 * _ZERO) & 0x3F) + 0x30 == ts[:, 4]
        )
        if full:
            lines = grid[:, d0 : d0 + full * _LINE].reshape(k, full, _LINE)
            digits = flat[:, : full * DATA_LINE].reshape(k, full, DATA_LINE)
            np.subtract(lines[:, :, :DATA_LINE], _ZERO, out=digits, dtype=np.float32)
        if rem:
            tail = grid[:, size - 1 - rem : size - 1]
            np.subtract(
                tail[:, : rem - 2], _ZERO, out=flat[:, full * DATA_LINE :], dtype=np.float32
            )
        good &= flat.view(np.uint32).max(axis=1) <= _F32_63
        if full:
            # stacked (3-D) products: numpy's own loop; one 2-D product this big would let
            # BLAS start threads, which costs far more than it saves here
            sums = (digits @ _ONES).astype(np.intp)
            good &= (_CHECKSUM_OF_SUM[sums].reshape(k, full) == lines[:, :, DATA_LINE]).all(axis=1)
        if rem:
            # digit sums; the checksum is over the characters, (rem - 2) * 0x30 more
            tail_sums = flat[:, full * DATA_LINE :].sum(axis=1, dtype=np.float64).astype(np.intp)
            good &= ((tail_sums + (rem - 2) * _ZERO) & 0x3F) + 0x30 == tail[:, rem - 2]
        if not good.all():
            k = int(np.argmin(good))
            if k < 2:
                return nxt
            flat, tsd = flat[:k], tsd[:k]
        width = _SCAN_WIDTH[first.command]
        values = flat.reshape(k, -1, width) @ _WEIGHTS[width]
        stamps = ((tsd.astype(np.int64) << _TS_SHIFTS).sum(axis=1)).tolist()
        if first.intensities is not None:
            both = values.reshape(k, -1, 2).transpose(2, 0, 1).astype(np.int64, order="C")
            ranges, intens = both[0], both[1]
        else:
            ranges, intens = values.reshape(k, -1).astype(np.int64), None
        cmd, start, end, cluster = first.command, first.start, first.end, first.cluster
        skip, remaining, status, tag = first.skip, first.remaining, first.status, first.tag
        at = self._base + nxt
        for j in range(k):
            out.append(
                ScanReply(
                    echo, cmd, start, end, cluster, skip, remaining, status, stamps[j],
                    ranges[j], None if intens is None else intens[j], at + j * size, tag,
                )
            )  # fmt: skip
        return nxt + k * size

    def _overflow(self, pos: int, out: list[ReplyEvent]) -> None:
        out.append(
            BadReply(
                "overflow",
                f"{MAX_BLOCK} bytes without an empty line (reply terminator); dropped",
                self._base + pos,
            )
        )

    # --- one block: the bytes before an empty line, last line's LF included ----------
    def _block(self, block: bytes, base: int, out: list[ReplyEvent]) -> None:
        pos = 0
        n = len(block)
        while pos < n:
            start = self._find_reply(block, pos, base, out)
            if start < 0:
                return
            pos = self._reply(block, start, base, out)

    def _find_reply(self, block: bytes, pos: int, base: int, out: list[ReplyEvent]) -> int:
        """Position of the next echo line (with a valid status after it) at or after ``pos``.

        Bytes skipped on the way are reported as one garbage event; -1 when none.
        """
        n = len(block)
        skip_from = pos
        skipped = False
        while pos < n:
            e = block.find(b"\n", pos)
            line = block[pos:e]
            stripped = line.lstrip(b"\x00")
            if stripped:
                s_end = block.find(b"\n", e + 1)
                status_line = block[e + 1 : s_end] if s_end > 0 else b""
                status = _status_of(status_line)
                if status is not None:
                    if _fits(_parse_echo(stripped), status):
                        echo_pos = pos + len(line) - len(stripped)
                        self._garbage(block, skip_from, echo_pos, skipped, base, out)
                        return echo_pos
                    m = _ECHO_TAIL_RE.search(stripped)
                    if m is not None:
                        echo_pos = pos + len(line) - len(stripped) + m.start()
                        self._garbage(block, skip_from, echo_pos, True, base, out)
                        return echo_pos
                skipped = True
            pos = e + 1
        self._garbage(block, skip_from, n, skipped, base, out)
        return -1

    @staticmethod
    def _garbage(
        block: bytes, a: int, b: int, skipped: bool, base: int, out: list[ReplyEvent]
    ) -> None:
        if skipped and b > a:
            sample = block[a : min(b, a + 24)]
            out.append(
                BadReply(
                    "garbage",
                    f"{b - a} bytes that are not a SCIP reply (expected an echo line), "
                    f"starting {sample!r}",
                    base + a,
                )
            )

    def _reply(self, block: bytes, pos: int, base: int, out: list[ReplyEvent]) -> int:
        """Parse the reply whose echo starts at ``pos``; return where parsing should go on."""
        n = len(block)
        offset = base + pos
        e = block.find(b"\n", pos)
        echo_line = block[pos:e]
        echo = _parse_echo(echo_line)
        s_end = block.find(b"\n", e + 1)
        status = _status_of(block[e + 1 : s_end])
        if echo is None or status is None:  # _find_reply guarantees both; be safe anyway
            out.append(BadReply("malformed", f"expected echo and status at {offset}", offset))
            return n
        code, scip1 = status
        body = s_end + 1
        cmd = echo.command
        if cmd == "SCIP2.0":
            out.append(SwitchReply(code, offset))
            return body
        if cmd == "V" or (cmd in _INFO_COMMANDS and not scip1):
            return self._info(block, body, echo_line, cmd, code, scip1, offset, out)
        if cmd == "G":
            return self._scan1(block, body, echo_line, echo, code, scip1, offset, out)
        if cmd in _SCAN_WIDTH and code in ("00", "99") and body < n:
            return self._scan2(block, body, echo_line, echo, code, offset, out)
        return self._simple(block, body, echo_line, echo, code, scip1, offset, out)

    def _simple(
        self,
        block: bytes,
        body: int,
        echo_line: bytes,
        echo: _Echo,
        code: str,
        scip1: bool,
        offset: int,
        out: list[ReplyEvent],
    ) -> int:
        lines: list[bytes] = []
        pos = body
        n = len(block)
        while pos < n:
            e = block.find(b"\n", pos)
            line = block[pos:e]
            if scip1 or len(line) < 2 or checksum(line[:-1]) != line[-1]:
                if lines or self._starts_reply(block, pos):
                    break  # a reply whose terminator was lost; parse it separately
                out.append(
                    BadReply(
                        "checksum" if len(line) >= 2 else "malformed",
                        f"{echo.command} reply at {offset}: payload line {line[:24]!r} "
                        "has no valid checksum",
                        offset,
                    )
                )
                return self._resync_point(block, e + 1)
            lines.append(line[:-1])
            pos = e + 1
        ts = None
        if echo.command == "TM" and len(lines) == 1 and len(lines[0]) == 4:
            if not _is_encoded(lines[0]):  # the 6-bit checksum cannot see a flipped top bit
                out.append(
                    BadReply(
                        "malformed",
                        f"TM reply at {offset}: clock {lines[0]!r} is not SCIP-encoded",
                        offset,
                    )
                )
                return self._resync_point(block, pos)
            ts = _decode_int(lines[0])
        out.append(
            Reply(
                echo_line,
                echo.command,
                echo.params,
                echo.tag,
                code,
                tuple(lines),
                offset,
                scip1,
                ts,
            )
        )
        return pos

    def _starts_reply(self, block: bytes, pos: int) -> bool:
        e = block.find(b"\n", pos)
        if e < 0:
            return False
        s_end = block.find(b"\n", e + 1)
        return s_end > 0 and _fits(
            _parse_echo(block[pos:e].lstrip(b"\x00")), _status_of(block[e + 1 : s_end])
        )

    @staticmethod
    def _resync_point(block: bytes, pos: int) -> int:
        """After a broken reply: go on at the next line that starts a reply, else at the end."""
        n = len(block)
        while pos < n:
            e = block.find(b"\n", pos)
            line = block[pos:e].lstrip(b"\x00")
            s_end = block.find(b"\n", e + 1)
            if s_end > 0:
                status = _status_of(block[e + 1 : s_end])
                if status is not None and (
                    _fits(_parse_echo(line), status) or _ECHO_TAIL_RE.search(line) is not None
                ):
                    return pos
            pos = e + 1
        return n

    def _info(
        self,
        block: bytes,
        body: int,
        echo_line: bytes,
        cmd: str,
        code: str,
        scip1: bool,
        offset: int,
        out: list[ReplyEvent],
    ) -> int:
        fields: dict[str, str] = {}
        pos = body
        n = len(block)
        while pos < n:
            e = block.find(b"\n", pos)
            line = block[pos:e]
            if scip1:
                text = line
            else:
                if len(line) < 3 or line[-2] != 0x3B:  # ';'
                    if _KEY_RE.fullmatch(line) is None or self._starts_reply(block, pos):
                        break
                    out.append(
                        BadReply(
                            "malformed",
                            f"{cmd} reply at {offset}: info line {line[:32]!r} lacks ';' + checksum",
                            offset,
                        )
                    )
                    return self._resync_point(block, e + 1)
                text = line[:-2]
                if _PRINTABLE.fullmatch(text) is None:
                    # the checksum keeps 6 bits of the sum: a byte off by 64 or 128 passes it
                    out.append(
                        BadReply(
                            "malformed",
                            f"{cmd} reply at {offset}: info line {line[:32]!r} is not text",
                            offset,
                        )
                    )
                    return self._resync_point(block, e + 1)
                if checksum(text) != line[-1] and not (
                    self.lenient_ii
                    and b"<-" in text
                    and checksum(text[: text.find(b"<-")]) == line[-1]
                ):
                    out.append(
                        BadReply(
                            "checksum",
                            f"{cmd} reply at {offset}: bad checksum on info line {line[:32]!r}",
                            offset,
                        )
                    )
                    return self._resync_point(block, e + 1)
            m = _KEY_RE.fullmatch(text)
            if m is None or self._starts_reply(block, pos):
                break  # SCIP 1.1 V reply whose empty line was lost, or garbage: resync
            fields[m.group(1).decode("latin-1")] = m.group(2).decode("latin-1")
            pos = e + 1
        if cmd == "V" and not scip1:
            # ``V`` with a SCIP 2.0 status line: a SCIP 2.0 unit refusing it
            out.append(Reply(echo_line, cmd, "", None, code, (), offset, False))
            return pos
        out.append(InfoReply(echo_line, cmd, code, fields, offset, scip1))
        return pos

    def _scan2(
        self,
        block: bytes,
        body: int,
        echo_line: bytes,
        echo: _Echo,
        code: str,
        offset: int,
        out: list[ReplyEvent],
    ) -> int:
        cmd = echo.command
        p = echo.params
        multi = cmd[0] == "M"
        if len(p) != (13 if multi else 10):
            out.append(
                BadReply(
                    "malformed",
                    f"{cmd} reply at {offset}: echo {echo_line[:32]!r} does not have "
                    f"{'start(4) end(4) cluster(2) interval(1) count(2)' if multi else 'start(4) end(4) cluster(2)'}",
                    offset,
                )
            )
            return self._resync_point(block, body)
        start, end, cluster = int(p[0:4]), int(p[4:8]), int(p[8:10])
        skip = int(p[10]) if multi else None
        remaining = int(p[11:13]) if multi else None
        n = len(block)
        e = block.find(b"\n", body)
        ts_line = block[body:e]
        if len(ts_line) != 5 or checksum(ts_line[:4]) != ts_line[4]:
            out.append(
                BadReply(
                    "checksum" if len(ts_line) == 5 else "malformed",
                    f"{cmd} reply at {offset}: bad timestamp line {ts_line[:16]!r}",
                    offset,
                )
            )
            return self._resync_point(block, e + 1)
        if ts_line.translate(None, _VALID):
            out.append(
                BadReply("malformed", f"{cmd} reply at {offset}: bad timestamp chars", offset)
            )
            return self._resync_point(block, e + 1)
        timestamp = _decode_int(ts_line[:4])
        data_at = e + 1
        chars = self._data_fast(block, data_at)
        if chars is None:
            bad = self._data_slow(block, data_at)
            if isinstance(bad, tuple):
                reason, detail, resume = bad
                out.append(BadReply(reason, f"{cmd} reply at {offset}: {detail}", offset))
                return resume
            chars = bad
        width = _SCAN_WIDTH[cmd]
        per_step = width * (2 if cmd in _INTENSITY else 1)
        lo, hi = _expected_counts(start, end, cluster)
        count, rest = divmod(chars.size, per_step)
        if end < start or rest or not (lo <= count <= hi):
            out.append(
                BadReply(
                    "length",
                    f"{cmd} reply at {offset}: {chars.size} data characters, expected "
                    f"{lo * per_step} for steps {start}..{end} cluster {cluster}",
                    offset,
                )
            )
            return n
        ranges, intensities = _combine(chars, width, cmd in _INTENSITY)
        out.append(
            ScanReply(
                echo_line, cmd, start, end, cluster, skip, remaining, code, timestamp,
                ranges, intensities, offset, echo.tag,
            )
        )  # fmt: skip
        return n

    @staticmethod
    def _data_fast(block: bytes | bytearray, at: int, end: int = -1) -> np.ndarray | None:
        """Data lines in the standard layout (64 chars + sum + LF, short last line) -> 6-bit
        digits as float32 (exact: values stay below 2**24), every checksum and character
        verified; None when anything differs (the slow path then says what).

        A strided bytes slice checks the line breaks, one unsigned max the characters, and
        float32 lets BLAS do the per-line sums (and, in ``_combine``, the 6-bit
        recombination): a fixed dozen numpy calls per reply instead of a per-value loop
        (bench/bench_decode.py: ~20 us against ~400 us for a 1081-step ME reply).
        ``block[at:end]`` (``end`` -1: to the end) holds the data lines, last LF included.
        """
        if end < 0:
            end = len(block)
        size = end - at
        full, rem = divmod(size, _LINE)
        if rem == 1 or rem == 2 or size == 0:
            return None
        if block[at + _LINE - 1 : end : _LINE] != _LFS[full]:
            return None
        flat = np.empty(full * DATA_LINE + max(rem - 2, 0), np.float32)
        if full:
            grid = np.frombuffer(block, np.uint8, full * _LINE, at).reshape(full, _LINE)
            lines = flat[: full * DATA_LINE].reshape(full, DATA_LINE)
            np.subtract(grid[:, :DATA_LINE], _ZERO, out=lines, dtype=np.float32)
        if rem:
            tail = block[end - rem : end - 1]
            if (sum(tail[:-1]) & 0x3F) + 0x30 != tail[-1]:
                return None
            np.subtract(
                np.frombuffer(block, np.uint8, rem - 2, end - rem),
                _ZERO,
                out=flat[full * DATA_LINE :],
                dtype=np.float32,
            )
        # Every digit must be 0..63: as float32 bit patterns, negatives (LF, NUL, any byte
        # below '0') sort above every positive float, so one unsigned max checks both ends.
        if flat.view(np.uint32).max() > _F32_63:
            return None
        if full:
            expected = _CHECKSUM_OF_SUM[(lines @ _ONES).astype(np.intp)].tobytes()
            if expected != block[at + DATA_LINE : end : _LINE][:full]:
                return None
        return flat

    def _data_slow(self, block: bytes, at: int) -> np.ndarray | tuple[str, str, int]:
        """Line by line, for non-standard line lengths and to say what is wrong."""
        pieces: list[bytes] = []
        pos = at
        n = len(block)
        while pos < n:
            e = block.find(b"\n", pos)
            line = block[pos:e]
            if len(line) < 2 or checksum(line[:-1]) != line[-1]:
                nxt = self._resync_point(block, pos)
                kind = "checksum" if len(line) >= 2 else "malformed"
                return kind, f"bad data line {line[:24]!r} at +{pos - at}", nxt
            pieces.append(line[:-1])
            pos = e + 1
        data = b"".join(pieces)
        digits = np.frombuffer(data, np.uint8) - np.uint8(_ZERO)
        if digits.size == 0:
            return "length", "no data lines", n
        if int(digits.max()) > 63:
            return "malformed", "character outside 0x30..0x6F in data", n
        return digits.astype(np.float32)

    def _scan1(
        self,
        block: bytes,
        body: int,
        echo_line: bytes,
        echo: _Echo,
        code: str,
        scip1: bool,
        offset: int,
        out: list[ReplyEvent],
    ) -> int:
        n = len(block)
        if not scip1 or code != "0" or echo.g1 is None:
            return self._simple(block, body, echo_line, echo, code, scip1, offset, out)
        start, end, cluster = echo.g1
        data = block[body:].replace(b"\n", b"")
        digits = np.frombuffer(data, np.uint8) - np.uint8(_ZERO)
        lo, hi = _expected_counts(start, end, cluster)
        count, rest = divmod(digits.size, 2)
        # a G reply has no checksums: on bad data go on at the next line that starts a reply
        # (the empty line may have been lost and the next reply glued on)
        if digits.size and int(digits.max()) > 63:
            out.append(BadReply("malformed", f"G reply at {offset}: bad data character", offset))
            return self._resync_point(block, body)
        if end < start or rest or not (lo <= count <= hi):
            out.append(
                BadReply(
                    "length",
                    f"G reply at {offset}: {digits.size} data characters, expected {lo * 2} "
                    f"for steps {start}..{end} cluster {cluster}",
                    offset,
                )
            )
            return self._resync_point(block, body)
        ranges = _decode_digits(digits, 2)
        out.append(
            ScanReply(
                echo_line, "G", start, end, cluster, None, None, code, None, ranges, None, offset
            )
        )
        return n


_KIND = {Reply: "reply", InfoReply: "info", ScanReply: "scan", SwitchReply: "switch"}


# --- typed VV / PP / II / V records ---------------------------------------------------


@dataclass(frozen=True, slots=True)
class PPInfo:
    """The PP parameters (section 5.2); distances in mm, angles in steps, speed in rpm."""

    model: str
    dmin: int
    dmax: int
    ares: int
    amin: int
    amax: int
    afrt: int
    scan_rpm: int


@dataclass(frozen=True, slots=True)
class VVInfo:
    """VV (or SCIP 1.1 V) identification."""

    vendor: str
    product: str
    firmware: str
    protocol: str
    serial: str


@dataclass(frozen=True, slots=True)
class IIInfo:
    """II status. ``time`` is the clock in ms when given as 6 hex digits (URG/UTM/UXM), None else."""

    model: str
    laser_on: bool | None
    speed: str
    mode: str
    bitrate: str
    time: int | None
    status: str


_PP_KEYS = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")


def parse_pp(fields: dict[str, str]) -> PPInfo:
    """Typed PP record; ValueError naming the missing or non-numeric key."""
    nums = {}
    for key in _PP_KEYS:
        if key not in fields:
            raise ValueError(f"PP reply lacks {key}")
        text = fields[key].strip()
        if not text.isdigit():
            raise ValueError(f"PP {key} is not a decimal number: {text!r}")
        nums[key] = int(text)
    return PPInfo(
        model=fields.get("MODL", ""),
        dmin=nums["DMIN"],
        dmax=nums["DMAX"],
        ares=nums["ARES"],
        amin=nums["AMIN"],
        amax=nums["AMAX"],
        afrt=nums["AFRT"],
        scan_rpm=nums["SCAN"],
    )


def parse_vv(fields: dict[str, str]) -> VVInfo:
    """Typed VV record (missing keys become empty strings)."""
    return VVInfo(
        vendor=fields.get("VEND", ""),
        product=fields.get("PROD", ""),
        firmware=fields.get("FIRM", ""),
        protocol=fields.get("PROT", ""),
        serial=fields.get("SERI", ""),
    )


def parse_ii(fields: dict[str, str]) -> IIInfo:
    """Typed II record (missing keys become empty strings / None)."""
    laser = fields.get("LASR")
    time_text = fields.get("TIME", "")
    try:
        time = int(time_text, 16) if len(time_text) == 6 else None
    except ValueError:
        time = None
    return IIInfo(
        model=fields.get("MODL", ""),
        laser_on=None if laser is None else laser.strip().upper() == "ON",
        speed=fields.get("SCSP", ""),
        mode=fields.get("MESM", ""),
        bitrate=fields.get("SBPS", ""),
        time=time,
        status=fields.get("STAT", ""),
    )


_FIRM_RE = re.compile(r"(\d+)-(\d+)\[mm\],(\d+)\[deg\],(\d+)-(\d+)\[step\],(\d+)\[rpm\]")


def firmware_major(firmware: str) -> int | None:
    """Major version of a ``FIRM`` string (``3.1.04,...`` -> 3); None when not numeric."""
    m = re.match(r"\s*(\d+)\.", firmware)
    return int(m.group(1)) if m else None


def parse_v_params(fields: dict[str, str]) -> PPInfo | None:
    """Scan parameters embedded in a SCIP 1.1 ``FIRM`` line, e.g.
    ``3.1.04,07/08/02(20-4095[mm],240[deg],44-725[step],600[rpm])``; None when absent.

    The line has no resolution or front step: ARES 1024 / AFRT 384 is what every SCIP 1.1
    unit (URG-04LX family) uses.
    """
    m = _FIRM_RE.search(fields.get("FIRM", ""))
    if m is None:
        return None
    dmin, dmax, _deg, amin, amax, rpm = (int(g) for g in m.groups())
    product = fields.get("PROD", "")
    model = product.split()[-1] if product.split() else ""
    return PPInfo(model, dmin, dmax, 1024, amin, amax, 384, rpm)


# --- command parsing (host -> device), for the fakes ----------------------------------


@dataclass(frozen=True, slots=True)
class Command:
    """One request line: ``text`` without the terminator, ``name`` (``VV``, ``GD``, ``%ST``,
    ``SCIP2.0``, or a SCIP 1.1 letter such as ``V``/``G``), ``params`` (text between the name
    and ``;``), ``tag`` (text after ``;``, or None). ``truncated`` is True when the line was
    longer than ``CommandParser.MAX_LINE`` and only its start was kept."""

    text: str
    name: str
    params: str
    tag: str | None
    truncated: bool = False


class CommandParser:
    """Sans-I/O request splitter: ``feed(bytes) -> list[Command]``.

    LF, CR and CR LF all terminate a request; empty lines are ignored. Bytes are read as
    latin-1, so any input decodes. Lines longer than ``MAX_LINE`` keep only their start.
    """

    MAX_LINE = 256

    def __init__(self) -> None:
        self._pending = bytearray()
        self._overlong = False

    def feed(self, data: bytes) -> list[Command]:
        out: list[Command] = []
        pending = self._pending
        for piece in re.split(rb"(\r|\n)", data):
            if piece in (b"\r", b"\n"):
                if pending:
                    out.append(split_command(bytes(pending).decode("latin-1"), self._overlong))
                pending.clear()
                self._overlong = False
            elif piece:
                room = self.MAX_LINE - len(pending)
                if len(piece) > room:
                    self._overlong = True
                    piece = piece[: max(room, 0)]
                pending += piece
        return out


def split_command(text: str, truncated: bool = False) -> Command:
    """Split one request line into name, params and tag."""
    body, sep, tag = text.partition(";")
    if body.startswith("SCIP2.0"):
        name = "SCIP2.0"
    elif body.startswith("%") or body.startswith("$"):
        name = body[:3]
    elif len(body) >= 2 and body[0].isalpha() and body[1].isalpha():
        name = body[:2]
    else:
        name = body[:1]
    return Command(text, name, body[len(name) :], tag if sep else None, truncated)
