"""Where in its tick each stamp's event lies: the line through periodic events
(:class:`PhaseLine`) and the per-stamp phase built on it (:class:`PhaseFit`)."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .columns import _Rows
from .params import ClockParams
from .support import Support, WindowSupport

# Forward counter steps seen before a common period of >= 2 ticks counts as phase locking.
_LOCK_MIN_STEPS = 8
# Sub-tick phase tracking (see PhaseLine): events needed before a fit, fewest ticks per
# event, largest misfit of a step between events, largest misfit of the line (ticks), grid size
# and bisections of the slope search, how far below the best fit (ticks) a slope still fits,
# and blocks between refits once a model holds.
_PHASE_MIN_EVENTS = 40
_PHASE_MIN_PERIOD = 4.0
_PHASE_STEP_SLACK = 1.5
_PHASE_SLACK = 0.75
_PHASE_GRID = 65
_PHASE_BISECTIONS = 8
_PHASE_FIT_MARGIN = 0.05
_PHASE_REFIT_BLOCKS = 5


class PhaseLine:
    """Sub-tick device time of periodic events (revolutions) from their quantised stamps.

    A mirror turning at a steady rate starts revolution ``k`` at device time ``D + k*P`` ticks;
    the stamp is ``floor`` of that. Every stamp bounds the line from both sides
    (``x_k <= D + k*P < x_k + 1``), so over a window the line is pinned far more finely than a
    tick wherever the sub-tick phase moves (P not a whole number of ticks). For a slope ``P``
    the stamps leave ``D`` the band ``[max(x - kP), min(x - kP) + 1)``; its width is concave in
    ``P``, the slopes where it is not negative (or, with motor jitter, nearly the widest) form
    an interval, and the fit is the middle of that interval and of its band. Events are counted
    by rounding counter steps to whole periods; a step that does not round (a stall of the
    count, a motor that changed speed) starts a new window. A motor whose stamps do not fit a
    line within ``_PHASE_SLACK`` ticks (irregular, or events that are not periodic) gives no
    model. A mirror locked to the clock (P whole) fits too: its phase is then constant, which
    the envelope absorbs. Only the phase *differences* between events matter to the filter.
    """

    #: fit over the window's hull points (:class:`~.support.WindowSupport`); False reads every
    #: stamp (the plain fit the reduced one equals, kept for the tests to compare against)
    _reduce = True

    def __init__(self, window_ticks: float) -> None:
        self._window = window_ticks
        self.window_ticks = window_ticks
        self.epoch = 0
        self._items: deque[tuple[int, int]] = deque()  # (k, x - x0)
        self._rows = _Rows(2)  # the same, as numpy columns for the fit
        self._support = WindowSupport()  # the points the fit reads of the window
        self._fit_buf = np.empty(0)
        self.origin = 0
        self._period = 0.0  # ticks per event: rough from the stamps, then fitted
        self.model: tuple[float, float] | None = None  # (D relative to x0, P)

    def reset(self) -> None:
        self.epoch += 1
        self._items.clear()
        self._rows.clear()
        self._support.clear()
        self.model = None

    def add(self, x: int) -> int:
        """The event index of stamp ``x`` (unwrapped ticks) in the current epoch."""
        items = self._items
        if not items:
            self.origin = x
            items.append((0, 0))
            self._rows.append((0, 0))
            self._support.add(0, 0)
            return 0
        k_last, xr_last = items[-1]
        dx = x - self.origin - xr_last
        if len(items) == 1:
            self._period = float(dx)
        period = self._period
        if period < _PHASE_MIN_PERIOD:
            # too few ticks per event to count events by rounding: start again from here
            self.reset()
            return self.add(x)
        m = round(dx / period)
        if m < 1 or abs(dx - m * period) > _PHASE_STEP_SLACK:
            self.reset()
            return self.add(x)
        k = k_last + m
        row = (k, x - self.origin)
        items.append(row)
        self._rows.append(row)
        self._support.add(*row)
        while items[-1][1] - items[0][1] > self._window:
            items.popleft()
        k0, xr0 = items[0]
        if self.model is None and k > k0:
            self._period = (x - self.origin - xr0) / (k - k0)
        return k

    @property
    def full(self) -> bool:
        """The window spans (nearly) all it may."""
        items = self._items
        return bool(items) and items[-1][1] - items[0][1] >= 0.9 * self._window

    def phase(self, k: int, x: int) -> float | None:
        """Estimated fraction of a tick between stamp ``x`` and the event ``k``, or None."""
        if self.model is None:
            return None
        d, p = self.model
        return d + k * p - (x - self.origin)

    def fit(self) -> None:
        items = self._items
        self.model = None
        k, x = self._rows.latest(len(items))  # read at every fit: the list of new rows stays short
        self._support.evict(len(items))
        if len(items) < _PHASE_MIN_EVENTS:
            return
        span = k[-1] - k[0]
        if span <= 0:
            return
        # Any line through the window has a slope within about a tick over the span of this.
        centre = (x[-1] - x[0]) / span
        # the window's hull points give every band below, of a few hundred points
        support = self._support.points(k, x) if self._reduce else None
        self._fit_band(k, x, support, centre, span)

    def _fit_band(
        self,
        k_all: np.ndarray,
        x_all: np.ndarray,
        support: Support | None,
        centre: float,
        span: float,
    ) -> None:
        """The model from the band ``[max(x - pk), min(x - pk) + 1)`` over the window's rows
        (``k_all``, ``x_all``; read through ``support`` but near its ties), for slopes ``p``
        within two ticks over ``span`` events of ``centre``."""
        if len(self._fit_buf) < _PHASE_GRID * len(k_all):
            # reused: a fresh array this large costs more in page faults than the arithmetic
            self._fit_buf = np.empty(_PHASE_GRID * 2 * len(k_all))

        def band(p: np.ndarray, k: np.ndarray, x: np.ndarray) -> np.ndarray:
            # rows kept contiguous: the rows of a wider array are slower to reduce
            u = self._fit_buf[: len(p) * len(k)].reshape(len(p), len(k))
            np.multiply(p[:, None], k[None, :], out=u)
            np.subtract(x[None, :], u, out=u)
            return np.minimum.reduce(u, axis=1) + 1.0 - np.maximum.reduce(u, axis=1)

        def width(p: np.ndarray) -> np.ndarray:
            if support is None:
                return band(p, k_all, x_all)
            w = band(p, support.k, support.x)
            near = support.near(p)
            if near.any():
                w[near] = band(p[near], k_all, x_all)
            return w

        def rows(p: float) -> tuple[np.ndarray, np.ndarray]:
            if support is None or support.near_one(p):
                return k_all, x_all
            return support.k, support.x

        def widths(p: np.ndarray) -> np.ndarray:  # width() of a slope or two, less numpy around
            if support is None or any(support.near_one(q) for q in p.tolist()):
                return band(p, k_all, x_all)
            return band(p, support.k, support.x)

        grid = np.linspace(centre - 2.0 / span, centre + 2.0 / span, _PHASE_GRID)
        w = width(grid)
        w_max = float(w.max())
        if w_max < -_PHASE_SLACK:
            return
        # The band width is concave in the slope, so the slopes that fit (every stamp within
        # its tick, or as nearly as the motor's jitter allows) form one interval: take its
        # middle. The widest band alone would favour a whole-tick period whenever the phase has
        # wrapped only once in the window.
        floor = min(0.0, w_max) - _PHASE_FIT_MARGIN
        inside = np.nonzero(w >= floor)[0]
        ends = ((int(inside[0]), int(inside[0]) - 1), (int(inside[-1]), int(inside[-1]) + 1))
        edges = [float(grid[i]) for i, _ in ends]
        # Each end within the grid bisected between its last slope in and first out; both at
        # once, each slope's arithmetic as it would be alone (so the very same slopes).
        moving = [n for n, (_, j) in enumerate(ends) if 0 <= j < len(grid)]
        if moving:
            good = grid[[ends[n][0] for n in moving]]
            bad = grid[[ends[n][1] for n in moving]]
            for _ in range(_PHASE_BISECTIONS):
                mid = 0.5 * (good + bad)
                fits = widths(mid) >= floor
                good = np.where(fits, mid, good)
                bad = np.where(fits, bad, mid)
            for n, edge in zip(moving, good.tolist(), strict=True):
                edges[n] = edge
        p = 0.5 * (edges[0] + edges[1])
        k, x = rows(p)
        u = x - p * k
        self._period = p
        self.model = (0.5 * (float(u.max()) + float(u.min()) + 1.0), p)


class PhaseFit:
    """Where in its tick each stamp's event lies: a fraction of a tick per stamp.

    Configured (``tick_phase``), a constant. Otherwise the stamps are fitted with a line
    (:class:`PhaseLine`), refitted as the envelope closes its blocks; while no line fits, half
    a tick, or nothing when every forward counter step is a multiple of one period of two or
    more ticks (phase locked: the envelope absorbs the fixed fraction). Points stored before a
    refit are named by a key (line epoch, event index, ticks) so that their time can be
    recomputed with the new line.
    """

    def __init__(self, params: ClockParams) -> None:
        self.tick = float(params.tick)
        self.fixed = None if params.tick_phase is None else float(params.tick_phase)
        self.line = None if self.fixed is not None else PhaseLine(params.phase_window / self.tick)
        # greatest common divisor of forward counter steps between samples, and how many
        self._step_gcd = 0
        self._step_count = 0
        self._blocks_since_fit = 0
        #: the fitted phase of the latest stamp, None if no line fits
        self.latest: float | None = None

    def observe(self, x: int) -> tuple[tuple | None, float | None]:
        """(key, fitted phase) of the stamp ``x`` (unwrapped ticks); either may be None."""
        line = self.line
        if line is None:
            self.latest = None
            return None, None
        k = line.add(x)
        psi = line.phase(k, x)
        self.latest = psi
        return (line.epoch, k, x), psi

    def forward_step(self, ticks: int) -> None:
        """The counter moved forward by ``ticks`` between two samples of a segment."""
        self._step_gcd = math.gcd(self._step_gcd, ticks)
        self._step_count += 1

    def restart(self) -> None:
        """The counter restarted: events are counted afresh."""
        if self.line is not None:
            self.line.reset()

    @property
    def tick_phase(self) -> float:
        """The phase of a stamp no line places: configured, 0 if phase locked, else 0.5."""
        if self.fixed is not None:
            return self.fixed
        locked = self._step_gcd >= 2 and self._step_count >= _LOCK_MIN_STEPS
        return 0.0 if locked else 0.5

    @property
    def current(self) -> float:
        """The phase of the latest stamp: fitted, else :attr:`tick_phase`."""
        return self.tick_phase if self.latest is None else self.latest

    @property
    def tracked(self) -> bool:
        """True while a line fits the stamps."""
        return self.line is not None and self.line.model is not None

    @property
    def state(self) -> tuple | None:
        """What the fitted phases depend on (changes when the line is refitted or restarted)."""
        line = self.line
        return None if line is None else (line.epoch, line.model)

    @property
    def window(self) -> float:
        """Device seconds the line is fitted over (0 without one)."""
        return 0.0 if self.line is None else self.line.window_ticks * self.tick

    def refit(self) -> bool:
        """At a block's close: refit the line, every block while its window fills, then now
        and then. True when stored times are to be recomputed (:meth:`retime`)."""
        line = self.line
        if line is None:
            return False
        self._blocks_since_fit += 1
        if line.model is not None and line.full and self._blocks_since_fit < _PHASE_REFIT_BLOCKS:
            return False
        self._blocks_since_fit = 0
        had = line.model is not None
        line.fit()
        return line.model is not None or had

    def phase_of(self, key: tuple | None) -> float | None:
        """The fitted phase of an earlier stamp by its key; None if the line is not of its epoch
        or does not fit."""
        line = self.line
        if key is None or line is None or key[0] != line.epoch:
            return None
        return line.phase(key[1], key[2])

    def retime(self, t: float, key: tuple | None) -> float:
        """Device seconds ``t`` of a stored point with the current line (unchanged without)."""
        psi = self.phase_of(key)
        return t if psi is None or key is None else (key[2] + psi) * self.tick

    def retime_columns(self, epochs: np.ndarray, k: np.ndarray, t: np.ndarray) -> np.ndarray | None:
        """:meth:`retime` of stored points held as columns (``epochs``, event indices ``k``,
        device seconds ``t``); None when none is of the line."""
        line = self.line
        if line is None or line.model is None:
            return None
        mine = epochs == line.epoch
        if not mine.any():
            return None
        d, p = line.model
        return np.where(mine, (line.origin + d + k * p) * self.tick, t)
