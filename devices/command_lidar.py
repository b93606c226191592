"""What the adapters of command-driven spinning lidars (RPLIDAR, YDLIDAR) share (sans-I/O).

The open sequence both follow: STOP, wait ``SETTLE`` s dropping whatever
arrives (a stream left running by an earlier program is the top complaint
about these units), then identify, check health, set the motor going and
start the scan; on exit STOP and motor off.

Requests are tracked from ``sent()`` — the bytes the session wrote, live or
recorded in a capture — so a passive adapter replaying a capture follows
the same requests, drops the same settle-window bytes and decodes the same
replies as the live run did. Live, requests go through the shared
``Exchange`` (timeouts and tries); replies are matched by their answer type.

Health: status 1 (warning) becomes a ``DeviceWarning``; status 2 (error)
makes the adapter send RESET, wait ``RESET_WAIT`` s and ask again once; an
error then is a ``DeviceFailure`` naming the error code (``runtime``: the
unit answered, so it is not a set-up mistake).

Motor by DTR (RPLIDAR A1: asserted = stopped; YDLIDAR X4: asserted = run):
driving a modem line is I/O, so the adapter only publishes ``wanted_dtr``
and the session sets the port's line after writing ``data_to_send()``; a
port without modem lines (a pty) makes that a debug note, never an error.

Samples leave as ``SampleBatch`` events split where the protocol marks a
new revolution; ``wire_delay`` is the time from the first sample's
measurement to the chunk's arrival that the protocol implies: the samples
after it at the sample period, plus the last packet's bytes at the baud.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from ranger_driver.devices.adapter import Adapter
from ranger_driver.devices.events import (
    DeviceFailure,
    DeviceInfo,
    DeviceWarning,
    Rejected,
    SampleBatch,
    SensorSpec,
)
from ranger_driver.devices.exchange import Exchange, Request

SETTLE = 0.1  # s after STOP during which arriving bytes are dropped (SDK: >= 1 ms, then flush)
RESET_WAIT = 1.0  # s after RESET (the unit reboots and prints a banner)
REPLY_TIMEOUT = 0.5
#: reads shorter than this (a live read: 50 ms of data is a few kB at most) may be held
#: until a turn starts in them; a replay's blocks are decoded as they come
HOLD_BELOW = 8192
TRIES = 3
BITS_PER_BYTE = 10  # 8N1


#: the family's decoded reply (RPLIDAR ``SingleReply``, YDLIDAR ``Reply``)
ReplyT = TypeVar("ReplyT")


class FamilyDecoder(Protocol):
    """What the base uses of a family's stream decoder (RPLIDAR ``ReplyDecoder``, YDLIDAR
    ``PacketDecoder``)."""

    def feed(self, data: bytes) -> list[Any]: ...

    def hold(self, data: bytes) -> int | None: ...

    def copy(self) -> Any: ...


class CommandLidarAdapter(Adapter, Generic[ReplyT]):
    """Base of the RPLIDAR and YDLIDAR adapters: request tracking, health, batches, motor."""

    family = ""
    #: a streaming unit sends a packet every few ms; reading it in 50 ms batches costs a
    #: tenth of the CPU, and the stamps do not suffer: every batch's ``wire_delay`` dates
    #: its first sample from the arrival of the read
    read_interval = 0.05
    #: reads shorter than this may be held until a turn starts in them (0: never)
    hold_below = HOLD_BELOW
    decoder: FamilyDecoder
    #: the family decoder's report of dropped bytes
    skipped: type = object

    def __init__(self, baud: int, *, passive: bool = False) -> None:
        super().__init__(passive=passive)
        self.baud = baud
        self.wanted_baud = baud  # the runner sets the port to the model's rate
        self.wanted_dtr: bool | None = None
        self.exchange: Exchange[ReplyT] = Exchange(self._send)
        self._state = "opening"
        self._drop_until = -math.inf
        self._wait_until: float | None = None
        self._after_wait: Callable[[float], None] | None = None
        self._reset_done = False
        self.spec: SensorSpec | None = None
        self.rejects: Counter = Counter()
        self.dropped_bytes = 0
        self.sample_period = 0.0
        self.packet_bytes = 0
        self.lag_samples = 0  # samples a decoder holds back (capsule modes: one capsule)
        self.want_quality = False
        self._contiguous = False  # nothing lost since the last batch went out
        #: reads held undecoded (``_hold``): (host time, samples the read could have let out,
        #: its bytes)
        self._held: list[tuple[float, int, bytes]] = []

    # --- Adapter --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self._state

    def next_deadline(self) -> float | None:
        times = [t for t in (self._wait_until, self.exchange.next_deadline()) if t is not None]
        return min(times) if times else None

    def tick(self, now: float) -> None:
        if self.passive:
            return
        if self._wait_until is not None and now >= self._wait_until:
            self._wait_until = None
            then, self._after_wait = self._after_wait, None
            if then is not None:
                then(now)
        self.exchange.check(now)

    def receive_data(self, data: bytes, now: float) -> None:
        if now < self._drop_until:
            self.dropped_bytes += len(data)  # the settle window: a stream from before
        elif self._state == "streaming" and len(data) < self.hold_below and self._hold(data, now):
            pass
        elif self._held:
            self._decode_held(data, now)
        else:
            self._decode(data, now)
        self.tick(now)

    def flush(self, now: float) -> None:
        """Decode the reads the decoder holds (the stop does it too)."""
        if self._held:
            self._decode_held(b"", now)

    def _hold(self, data: bytes, now: float) -> bool:
        """Whether the decoder keeps ``data`` for later (no turn starts in it: the decoder's
        ``hold``); a held read's time, the samples it could have let out and its bytes are
        kept for the batch that takes them."""
        if not self._contiguous:
            return False  # the batch after a loss goes out at its own read, as it would
        if not self._held:
            self._decoder_copy()
        ready = self._decoder_hold(data)
        if ready is None:
            return False
        self._held.append((now, ready, data))
        return True

    def _decode_held(self, data: bytes, now: float) -> None:
        """Decode the held reads with ``data`` at once; when that drops bytes, the decoder as
        it was before them decodes each held read at its own time instead (the samples then
        lost break the count of what each read let out)."""
        items = self._held_feed(data)
        if items is not None:
            self._take(items, now)
        else:
            held, self._held = self._held, []
            for t, _, chunk in held:
                self._decode(chunk, t)
            self._decode(data, now)
        self._held.clear()

    # --- for subclasses -------------------------------------------------------------------
    def _decode(self, data: bytes, now: float) -> None:
        raise NotImplementedError

    def _take(self, items: list, now: float) -> None:
        """Handle what the family decoder gave for a read at ``now``."""
        raise NotImplementedError

    def _decoder_hold(self, data: bytes) -> int | None:
        """The family decoder's ``hold``: samples ready if it keeps ``data``, else None."""
        return self.decoder.hold(data)

    def _decoder_copy(self) -> None:
        """Keep a copy of the family decoder as it is (before a first held read)."""
        self._held_decoder = self.decoder.copy()

    def _held_feed(self, data: bytes) -> list | None:
        """The decoder's items for the held reads and ``data``, or None (and the decoder
        put back as it was before them) when they dropped bytes."""
        items = self.decoder.feed(data)
        if any(isinstance(item, self.skipped) for item in items):
            self.decoder = self._held_decoder
            return None
        return items

    def _wait(self, now: float, seconds: float, then: Callable[[float], None]) -> None:
        self._wait_until = now + seconds
        self._after_wait = then

    def _drop_for(self, t: float, seconds: float) -> None:
        """Bytes arriving before ``t + seconds`` are dropped (called from ``sent``)."""
        self._drop_until = t + seconds
        self._contiguous = False

    def _ask(
        self,
        now: float,
        data: bytes,
        what: str,
        matches: Callable[[ReplyT], bool],
        on_reply: Callable[[ReplyT, float], None],
        on_fail: Callable[[float], None] | None = None,
        *,
        tries: int = TRIES,
        timeout: float = REPLY_TIMEOUT,
    ) -> None:
        self.exchange.ask(
            Request(
                data,
                matches,
                on_reply,
                on_fail or (lambda t: self._no_reply(what, tries, t)),
                timeout,
                tries=tries,
                what=what,
            ),
            now,
        )

    def _offer(self, reply: ReplyT, now: float) -> None:
        if not self.passive:
            self.exchange.offer(reply, now)

    def _no_reply(self, what: str, tries: int, now: float) -> None:
        self._fail(
            f"no {self.family} reply to {what} at {self.baud} bit/s (sent {tries} times): "
            f"wrong bit rate (--baud) or not a {self.family} on this port?"
        )

    def _fail(self, message: str, *, runtime: bool = False) -> None:
        if self._state == "failed":
            return
        self._state = "failed"
        self.exchange.cancel()
        self._emit(DeviceFailure(message, runtime=runtime))

    def _reject(self, reason: str, detail: str, offset: int | None) -> None:
        self._contiguous = False
        self.rejects[reason] += 1
        self._emit(Rejected(reason, detail, offset))

    def _health(
        self, status: int, code: int, now: float, reset: Callable[[float], None],
        again: Callable[[float], None], go_on: Callable[[float], None],
    ) -> None:  # fmt: skip
        """Apply the health policy to a reply: go on, warn, or RESET and ask ``again`` once."""
        self._emit(DeviceInfo({"health": _health_text(status, code)}, kind="health"))
        if status == 0:
            go_on(now)
        elif status == 1:
            self._emit(DeviceWarning(f"{self.family} health warning, error code 0x{code:04X}"))
            go_on(now)
        elif not self._reset_done and not self.passive:
            self._reset_done = True
            self._emit(
                DeviceWarning(f"{self.family} health error, code 0x{code:04X}: resetting the unit")
            )
            reset(now)
            self._wait(now, RESET_WAIT, again)
        elif self.passive:
            go_on(now)
        else:
            self._fail(
                f"{self.family} reports a health error, error code 0x{code:04X}, "
                "even after RESET (protection stop: check the motor and the window)",
                runtime=True,
            )

    def _batches(
        self,
        angles: np.ndarray,
        values: np.ndarray,
        quality: np.ndarray | None,
        starts: np.ndarray,
        now: float,
        device_time: int | None = None,
        rates: dict[int, float] | None = None,
    ) -> None:
        """SampleBatches of consecutive samples, split at revolution starts; ``rates``: the
        revolution rate the device reports at some of those starts (YDLIDAR zero packets).

        Samples that held reads could have let out (nothing lost since) go out as the
        batches those reads would have made, each with its own arrival: the same events,
        later, so the stamps and rates downstream are the same to the bit."""
        n = values.size
        if n == 0:
            return
        reads = [(now, n)]
        if self._held and self._contiguous:
            ready = [(t, k) for t, k, _ in self._held if 0 < k <= n]
            reads = [
                *(r for i, r in enumerate(ready) if i == 0 or r[1] > ready[i - 1][1]),
                (now, n),
            ]
        self._held.clear()
        marked = set(int(s) for s in starts)
        period = self.sample_period
        tail = self.packet_bytes * BITS_PER_BYTE / self.baud if self.baud else 0.0
        if not self.want_quality:
            quality = None
        lo = 0
        for t, hi in reads:
            cuts = [lo, *[int(s) for s in starts if lo < s < hi], hi]
            for a, b in zip(cuts, cuts[1:], strict=False):
                if a == b:
                    continue
                self._emit(
                    SampleBatch(
                        angles=angles[a:b],
                        values=values[a:b],
                        quality=None if quality is None else quality[a:b],
                        valid=None,
                        arrival=t,
                        device_time=device_time if a == 0 else None,
                        wire_delay=(hi - 1 - a + self.lag_samples) * period + tail,
                        revolution_start=a in marked,
                        sample_period=period,
                        rev_rate=(rates or {}).get(a) or None,
                        contiguous=self._contiguous or a > lo,
                    )
                )
            self._contiguous = True
            lo = hi


def _health_text(status: int, code: int) -> str:
    name = {0: "good", 1: "warning", 2: "error"}.get(status, f"status {status}")
    return name if status == 0 else f"{name} (error code 0x{code:04X})"
