"""``ScipParser``: a device -> host SCIP byte stream in, typed reply events out.

It buffers bytes until a reply's empty line has arrived (so events do not depend
on how the bytes were chunked), hands flawless scan replies to the fast path
(``fast``) and everything else to the generic one (``blocks``), and bounds what
it keeps (``MAX_BLOCK``).
"""

from __future__ import annotations

from .blocks import parse_block
from .fast import _ECHOES, fast_run, fast_scan, scan_reply_size
from .framing import MAX_BLOCK
from .replies import BadReply, InfoReply, Reply, ReplyEvent, ScanReply, SwitchReply

_KIND = {Reply: "reply", InfoReply: "info", ScanReply: "scan", SwitchReply: "switch"}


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
                fast = fast_scan(buf, pos, n, self._base)
                if fast is not None:
                    reply, nxt = fast
                    out.append(reply)
                    # replay hands over megabytes: decode the run of same-layout replies
                    # that follows in a few whole-array operations (a run is two or more)
                    if n - nxt >= 2 * (nxt - pos):
                        nxt = fast_run(buf, reply, pos, nxt, n, self._base, out)
                    pos = searched = nxt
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
                parse_block(bytes(buf[pos : idx + 1]), self._base + pos, out, self.lenient_ii)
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

    def still_needed(self, data: bytes) -> int:
        """Bytes still to come for the scan reply that the pending bytes and ``data`` (not
        fed yet) leave incomplete: its size follows from its echo line (MD/ME... give the
        steps, the cluster count and so the data lines). 0 when nothing is known to be
        missing: no reply begun, its echo line not whole yet, or not a scan echo. A reply
        that ends short of that (an error status) ends with its empty line, after which
        this says 0 again. It only looks: ``feed`` parses."""
        end = data.rfind(b"\n\n")
        pending = self._buf
        if end >= 0:
            head, start = data, end + 2
        elif pending and pending[-1] == 10 and data[:1] == b"\n":
            head, start = data, 1  # the empty line across the two
        elif pending:
            # the reply began in the pending bytes (its echo line may go on in ``data``)
            end = pending.rfind(b"\n\n")
            start = end + 2 if end >= 0 else 0
            head = bytes(pending[start : start + 64]) + data[:64]
            have = len(pending) - start + len(data)
            start = 0
        else:
            head, start = data, 0
        if head is data:
            have = len(data) - start
        if have <= 0:
            return 0
        eol = head.find(b"\n", start, start + 64)
        if eol < 0:
            return 0
        echo = head[start:eol]
        lay = _ECHOES.get(echo)  # (inline: asked once a read, live)
        size = len(echo) + lay.stop + 1 if lay is not None else scan_reply_size(echo)
        return 0 if size is None else max(size - have, 0)

    def _overflow(self, pos: int, out: list[ReplyEvent]) -> None:
        out.append(
            BadReply(
                "overflow",
                f"{MAX_BLOCK} bytes without an empty line (reply terminator); dropped",
                self._base + pos,
            )
        )
