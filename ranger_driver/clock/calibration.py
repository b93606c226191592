"""TM calibration: readings of the device clock bounded by their round trip
(:class:`Calibration`), which give the path's least latency."""

from __future__ import annotations

import math
from collections import deque

from .envelope import Envelope
from .params import ClockParams

# Calibration samples kept; start-up bursts are about ten.
_MAX_CALIBRATION = 64


class Calibration:
    """TM calibration: readings of the device clock bounded by their request's round trip.

    Each TM1 answer (:meth:`add`) says the clock read ``x`` between the request's sending
    and the answer's arrival: true host time, with no path latency in it. The readings map
    device times before the first scan (:meth:`map`) and give :meth:`envelope_latency` (the
    envelope against them, current segment only). The latest burst gives the host time of
    device time 0 (:meth:`zero`) and, measured against the envelope itself (:meth:`follow`),
    :attr:`path_latency`: the least delay from a device time to its arrival is the envelope's
    height above that zero. The envelope's intercept is the lowest point of its window, so
    the latency and the stamps rest on the one same minimum, and a stamp is then the burst's
    zero carried forward by the drift (``zero + (1 + s) t``). That holds while the burst is
    young (``calibration_span``); after it, or once the envelope starts a new segment, the
    latency stands (it belongs to the path, not to the clock epoch) and the envelope carries
    the stamps on its own. Nothing here moves the envelope.
    """

    def __init__(self, params: ClockParams) -> None:
        self.tick = float(params.tick)
        self._span = float(params.calibration_span)
        self.on_tick = bool(params.tm_on_tick)
        # readings: (segment, device seconds incl. phase, midpoint, half round trip)
        self._readings: deque[tuple[int, float, float, float]] = deque(maxlen=_MAX_CALIBRATION)
        self.path_latency: float | None = None
        #: the latest burst: (ticks read, sent, received), its segment and the device resets
        #: before it, and whether its unit answers on its tick
        self.burst: list[tuple[int, float, float]] = []
        self._burst_seg = -1
        self._burst_resets = 0
        self._burst_on_tick = self.on_tick
        self._scans_since = 0  # scans that followed the latest burst
        self._inputs: tuple | None = None  # what path_latency was last computed from

    def __bool__(self) -> bool:
        return bool(self._readings)

    def add(
        self,
        x: int,
        t_sent: float,
        t_received: float,
        seg: int,
        resets: int,
        on_tick: bool | None = None,
    ) -> bool:
        """A TM1 answer ``x`` (unwrapped ticks) of segment ``seg``, after ``resets`` device
        resets, requested at host time ``t_sent`` and received at ``t_received``;
        ``on_tick``: the unit answers on its tick (None: as configured, ``tm_on_tick``).
        True if scans came since the previous burst: this one starts a restarted stream."""
        t = x * self.tick
        mid = 0.5 * (t_sent + t_received)
        restarted = self._scans_since > 0
        if restarted or resets != self._burst_resets or seg != self._burst_seg:
            # the first answer of a new burst (scans came since the last one, or the device
            # clock was reset): measure after it afresh
            self.burst.clear()
            self._scans_since = 0
            self._inputs = None
        self._burst_seg = seg
        self._burst_resets = resets
        self._burst_on_tick = self.on_tick if on_tick is None else bool(on_tick)
        self.burst.append((x, t_sent, t_received))
        # A TM1 answer is not tied to any mirror position: its phase within the tick is unknown.
        self._readings.append((seg, t + 0.5 * self.tick, mid, 0.5 * (t_received - t_sent)))
        return restarted

    def map(self, t: float, seg: int, s: float) -> float:
        """Host time of device seconds ``t`` by the narrowest reading of segment ``seg`` at drift
        ``s``; ValueError if the segment has none."""
        usable = [c for c in self._readings if c[0] == seg]
        if not usable:
            raise ValueError(
                "no samples since the last reset: nothing to map the device clock with"
            )
        _, t_cal, mid, _ = min(usable, key=lambda c: c[3])
        return mid + (1.0 + s) * (t - t_cal)

    def envelope_latency(self, envelope: Envelope) -> float | None:
        """Median over the narrowest round trips of the envelope's current segment of
        (envelope - round-trip midpoint); None if the segment has no reading."""
        usable = [c for c in self._readings if c[0] == envelope.seg]
        if not usable:
            return None
        narrowest = min(c[3] for c in usable)
        diffs = sorted(
            envelope.at(t) - mid for _, t, mid, half in usable if half <= 1.5 * narrowest + 1e-4
        )
        return diffs[len(diffs) // 2]

    def follow(self, envelope: Envelope, resets: int, again: bool = False) -> None:
        """A scan went into ``envelope``: keep :attr:`path_latency` current while the latest
        burst is young and of the envelope's segment (else the value stands). ``again``: the
        same scan once more, after a block close that moved the envelope (not counted twice).
        """
        burst = self.burst
        if not burst or resets != self._burst_resets or envelope.seg != self._burst_seg:
            return  # no calibration, or the clock was renumbered since: the value stands
        if envelope.ref is None or not envelope.points:
            return
        if not again:
            self._scans_since += 1
        if envelope.last_t - burst[-1][0] * self.tick > self._span:
            return  # the burst is old: the envelope carries the stamps on its own
        inputs = (envelope.s, envelope.c)
        if inputs == self._inputs:
            return
        self._inputs = inputs
        value = envelope.ref + envelope.c - self.zero(1.0 + envelope.s)
        self.path_latency = value if math.isfinite(value) else None

    def zero(self, rate: float) -> float:
        """Host time of unwrapped device time 0 by the latest burst, at ``rate``.

        A reading ``x`` taken at host time ``h`` between the send and the answer says the
        counter was in tick ``x`` then: the zero lies in ``(sent - rate*(x+1)*tick,
        received - rate*x*tick]``. A unit that answers on its tick (when its counter has just
        become ``x``, as a model table may say: the readings cannot tell the two cases
        apart, a zero a tick later reading on the tick giving the same data) puts it a tick
        higher, in ``[sent - rate*x*tick, ...]``. The sends bound it closely (a request is
        read as it arrives, an answer waits behind the scans and the unit's loop): of ``n``
        reads at uniform phases the ``k``-th nearest lies ``k*tick/(n+1)`` from the bound,
        which is added (never beyond the answers' bound), with ``k`` one more than an eighth
        of them so that a few sends dated late (a busy host) do not move it. A send bound
        above the answers' bound is dropped (its send was dated late); with none left, the
        median midpoint of the narrowest round trips, read half a tick into ``x``.
        """
        tick = self.tick
        burst = self.burst
        hi = min(received - rate * x * tick for x, _, received in burst)
        below = 0.0 if self._burst_on_tick else rate * tick
        # a send bound above the answers' bound proves its send dated late (a host descheduled
        # between writing the request and reading its clock); an answer is never dated early
        lows = sorted(
            (b for b in (sent - rate * x * tick - below for x, sent, _ in burst) if b <= hi),
            reverse=True,
        )
        if lows:
            # the k-th nearest of n reads at uniform phases lies k*tick/(n+1) from the bound:
            # k > 1 leaves a few sends dated late by less than that proof needs out
            k = 1 + len(lows) // 8
            return min(lows[k - 1] + k * rate * tick / (len(lows) + 1), hi)
        narrowest = min(received - sent for _, sent, received in burst)
        zeros = sorted(
            0.5 * (sent + received) - rate * (x + 0.5) * tick
            for x, sent, received in burst
            if received - sent <= 1.5 * narrowest + 2e-4
        )
        return zeros[len(zeros) // 2]
