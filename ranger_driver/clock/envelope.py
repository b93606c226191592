"""The lower envelope of (device time, arrival - device time) over segments of a device
clock without jumps (:class:`Envelope`): its drift, its intercept, and the jumps that start a
new segment."""

from __future__ import annotations

from collections import deque

import numpy as np

from .columns import _Rows
from .drift import _Block, fit_drift
from .params import ClockParams
from .phase import PhaseFit

# Block-residual medians that set the step threshold.
_RESIDUAL_MEDIANS = 15
# Points of a segment before an arrival below the envelope can count as a device clock jump.
_SETTLED_POINTS = 10
# How far behind its send a clock reading must map before the clock is taken to have
# restarted: a host descheduled between writing a request and reading its own clock dates
# the send late by that stall (tens of ms on a busy machine), while a restarted clock is
# behind by the unit's whole uptime (a unit takes longer than this to boot).
_RESTART_MARGIN = 0.2


class Envelope:
    """The lower envelope ``y = c + s*t`` of the points (device seconds ``t`` of an event,
    ``y`` = arrival - ``ref`` - ``t``), over segments of a device clock without jumps.

    The drift ``s`` comes from per-block minima (:meth:`_fit_drift`), the intercept ``c``
    from the lowest point of ``offset_window``. An arrival clearly below the envelope is a
    jump ahead of the device clock: the segment ends there (:meth:`add`). ``phase`` places
    each stamp in its tick; the envelope recomputes stored times when its line is refitted.
    """

    def __init__(self, params: ClockParams, phase: PhaseFit) -> None:
        self._phase = phase
        self.tick = float(params.tick)
        self._s_max = params.expected_rate_ppm_max * 1e-6
        self._window = float(params.window)
        self._offset_window = float(params.offset_window)
        self._block = float(params.block)
        self._step_min = float(params.step_min)
        #: host time that ``y`` is measured from: the first arrival
        self.ref: float | None = None
        self.s = 0.0
        self.rate_known = False
        self.c = 0.0
        #: the current segment's number, and its points so far
        self.seg = 0
        self.points = 0
        self._fresh = 0
        self._seg_tau = 0.0  # tau of the segment's first point
        self._tau = 0.0  # device seconds elapsed, summed over segments: never goes back
        #: device seconds of the latest sample (no phase)
        self.last_t = 0.0
        self._seg_last_x = 0
        # Points of the offset window: their tau (for the expiry), and as rows read as numpy
        # columns when the block closes: tau, t (with the phase), arrival, and the phase key's
        # epoch (-1: none) and event index.
        self._taus: deque[float] = deque()
        self._rows = _Rows(5)
        self._pin: deque[tuple[float, float]] = deque()  # (tau, v): ascending v, sliding minimum
        self._drop_tau: float | None = None  # start of the latest fall of the envelope, and
        self._drop_c = 0.0  # the intercept before it
        # Current block: start tau, best (v, t, arrival, key), residuals; closed blocks
        # (tau, seg, t, y, arrival, key, points).
        self._blk_start = 0.0
        self._blk_best: tuple[float, float, float, tuple | None] | None = None
        self._blk_resid: list[float] = []
        self._blocks: deque[_Block] = deque()
        self._blk_n = 0  # points of the current block
        self._resid_medians: deque[float] = deque(maxlen=_RESIDUAL_MEDIANS)
        self._thr = self._step_min  # "clearly" off the envelope; follows the latency spread
        #: leave a due block close to :meth:`settle` (a DeviceClock does: the close's fits
        #: then run after the closing scan's stamp, not before it)
        self.defer_close = False
        #: tau of a block close left to :meth:`settle` (None: none due; read it to skip the
        #: call, as a live loop settles after every scan)
        self.close_due: float | None = None

    def at(self, t: float) -> float:
        """Host time of the envelope at device seconds ``t`` (no phase, no latency)."""
        assert self.ref is not None
        return self.ref + self.c + (1.0 + self.s) * t

    def settle(self) -> bool:
        """Run a block close left due by :meth:`add` (``defer_close``); True if one ran.

        The close refits the phase line and the drift, so the state after it is the same
        whenever it runs before the next point: every other method runs it first, and
        only :meth:`at` (the closing point's own stamp, with the line before the close)
        reads the state without it.
        """
        tau = self.close_due
        if tau is None:
            return False
        self.close_due = None
        self._close_block(tau)
        return True

    def begin_segment(self) -> None:
        """Forget the intercept; the next point anchors a new segment."""
        self.settle()
        self.seg += 1
        self.points = 0
        self._fresh = 0  # points before the latest new path (new_path)
        self._taus.clear()
        self._rows.clear()
        self._pin.clear()
        self._drop_tau = None
        self._drop_c = 0.0
        self._blk_best = None
        self._blk_resid = []

    def new_path(self) -> None:
        """The stream restarted (a new TM burst after scans): its path may be slower or quicker
        than before, so the minima seen so far say nothing of it. The segment, its reference
        and its drift stay; the offset window and the blocks start afresh."""
        self.settle()
        self._taus.clear()
        self._rows.clear()
        self._pin.clear()
        self._drop_tau = None
        self._blocks.clear()
        self._blk_best = None
        self._blk_resid = []
        self._blk_n = 0
        # as in a new segment: no jump is judged before the new minima have settled
        self._fresh, self._seg_tau = self.points, self._tau

    def add(self, x: int, te: float, arrival: float, key: tuple | None) -> bool:
        """One sample: stamp ``x`` (unwrapped ticks), its event at device seconds ``te``,
        arrived at ``arrival``. True if it was earlier than the envelope allows (the device
        clock jumped ahead): a new segment starts at it."""
        if self.close_due is not None:
            self.settle()
        t = x * self.tick
        if self.ref is None:
            self.ref = arrival
        if self.points == 0:
            self.last_t = t
            self._seg_last_x = x
            self._add_point(self._tau, te, arrival, None, key)
            return False

        if t > self.last_t:
            self._tau += t - self.last_t
            self._phase.forward_step(x - self._seg_last_x)
        self.last_t = t
        self._seg_last_x = x
        self._expire()
        residual = arrival - self.ref - te - self.s * te - self.c
        # The jump rule needs a few points in the segment and a first idea of the latency spread.
        settled = self.points - self._fresh >= _SETTLED_POINTS and bool(self._resid_medians)
        mature = settled and self.rate_known and self._tau - self._seg_tau >= 2.0 * self._block

        if mature and residual < 0.0:
            # The envelope moving down by little steps adds up as well: a small jump ahead of the
            # device clock shows as a few new minima within a block.
            if self._drop_tau is None or self._tau - self._drop_tau > self._block:
                self._drop_tau, self._drop_c = self._tau, self.c
            drop = self._drop_c - (self.c + residual)
            drop_limit = self._step_min
        else:
            # A young minimum may sit up to the latency spread above the envelope, and an unknown
            # drift may have moved the envelope since the minimum was taken.
            drop = -residual
            drop_limit = self._thr
            if not self.rate_known and self._pin:
                drop_limit += self._s_max * (self._tau - self._pin[0][0])
        if settled and drop > drop_limit:
            # Earlier than the earliest possible arrival: on a monotonic host clock only a
            # device clock that jumped ahead does that. Anchor afresh on this point.
            self.begin_segment()
            self._add_point(self._tau, te, arrival, None, key)
            return True

        self._add_point(self._tau, te, arrival, residual, key)
        return False

    def behind(self, t: float, t_sent: float) -> bool:
        """True if a reading of the device clock at device seconds ``t`` (a TM1 answer), taken
        after host time ``t_sent``, is seconds later than the current segment allows.

        The envelope maps a device time to the earliest arrival of its event, never before
        the event itself; a reading the device took after ``t_sent`` therefore maps to no
        earlier than ``t_sent``, less a tick and what an unknown drift may have moved the
        envelope since its lowest point. A reading far below that means the device clock
        restarted behind the segment (a unit powered by its USB link, replugged) and the
        counter did not show it; late arrivals alone never could (they are only latency).
        """
        self.settle()
        if self.ref is None or not self.points or not self._pin:
            return False
        tau = self._tau + max(0.0, t - self.last_t)
        limit = self._thr + 2.0 * self.tick + self._s_max * (tau - self._pin[0][0])
        limit += _RESTART_MARGIN
        return self.at(t) < t_sent - limit

    def _add_point(
        self, tau: float, t: float, arrival: float, residual: float | None, key: tuple | None
    ) -> None:
        """Put one point of the current segment into the offset and drift state."""
        assert self.ref is not None
        v = arrival - self.ref - t - self.s * t
        if self.points == 0:
            self._seg_tau = tau
        self.points += 1
        self._taus.append(tau)
        if key is None:
            self._rows.append((tau, t, arrival, -1, 0))
        else:
            self._rows.append((tau, t, arrival, key[0], key[1]))
        pin = self._pin
        while pin and pin[-1][1] >= v:
            pin.pop()
        pin.append((tau, v))
        self.c = pin[0][1]

        self._blk_n += 1
        if self._blk_best is None:
            self._blk_start = tau
            self._blk_best = (v, t, arrival, key)
        elif v < self._blk_best[0]:
            self._blk_best = (v, t, arrival, key)
        if residual is not None:
            self._blk_resid.append(residual)
        if tau - self._blk_start >= self._block:
            if self.defer_close:
                self.close_due = tau
            else:
                self._close_block(tau)

    def _close_block(self, tau: float) -> None:
        assert self._blk_best is not None and self.ref is not None
        _, t, arrival, key = self._blk_best
        self._blocks.append((tau, self.seg, t, arrival - self.ref - t, arrival, key, self._blk_n))
        self._blk_n = 0
        if self._blk_resid:
            resid = sorted(self._blk_resid)
            self._resid_medians.append(resid[len(resid) // 2])
            meds = sorted(self._resid_medians)
            self._thr = max(self._step_min, 1.5 * meds[len(meds) // 2])
        self._blk_best = None
        self._blk_resid = []
        while self._blocks and self._blocks[0][0] < tau - self._window:
            self._blocks.popleft()
        refitted = self._phase.refit()
        if refitted:
            ref = self.ref
            retime = self._phase.retime
            blocks: deque[_Block] = deque()
            for tau_b, seg, t, _, arrival, key, n in self._blocks:
                t = retime(t, key)
                blocks.append((tau_b, seg, t, arrival - ref - t, arrival, key, n))
            self._blocks = blocks
        if self._fit_drift() or refitted:
            self._rebuild_pin()
        else:
            self._rows.latest(len(self._taus))  # read at every close: the new rows stay few

    def _fit_drift(self) -> bool:
        """The drift from the window's block minima (:func:`~.drift.fit_drift`), clamped to
        ``expected_rate_ppm_max``. Returns False (and keeps the slope) while the blocks span
        too little device time."""
        s = fit_drift(self._blocks, self.seg, self.s)
        if s is None:
            return False
        self.s = min(self._s_max, max(-self._s_max, s))
        self.rate_known = True
        return True

    def _rebuild_pin(self) -> None:
        """Recompute the sliding minimum after the slope or the phase line changed."""
        assert self.ref is not None
        self._drop_tau = None  # the intercept just moved: an earlier one is no reference
        pin = self._pin
        pin.clear()
        n = len(self._taus)
        if not n:
            return
        cols = self._rows.latest(n)
        tau, t, arrival = cols[0], cols[1], cols[2]
        retimed = self._phase.retime_columns(cols[3], cols[4], t)
        if retimed is not None:
            t[:] = retimed  # kept for the later rebuilds
        v = arrival - self.ref - t - self.s * t
        # the sliding minimum holds the points lower than every later one
        later = np.minimum.accumulate(v[::-1])[::-1]
        keep = np.nonzero(v <= later)[0]
        for i in keep.tolist():
            vi = float(v[i])
            while pin and pin[-1][1] >= vi:
                pin.pop()
            pin.append((float(tau[i]), vi))
        self.c = pin[0][1]

    def _expire(self) -> None:
        """Drop the points older than ``offset_window``: the intercept is the lowest point of
        it, which late arrivals cannot lower and nothing but time raises."""
        horizon = self._tau - self._offset_window
        taus = self._taus
        while len(taus) > 1 and taus[0] < horizon:
            taus.popleft()
        pin = self._pin
        while len(pin) > 1 and pin[0][0] < horizon:
            pin.popleft()
        if pin:
            self.c = pin[0][1]
