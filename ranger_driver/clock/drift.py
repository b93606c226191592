"""The drift of the device clock from the envelope's block minima (:func:`fit_drift`).

The envelope closes a block minimum each ``block`` device seconds; the drift is the slope
under them. Each way of taking that slope lives here, apart from the envelope's bookkeeping.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

#: one closed block of the envelope: (its time, segment, device s of its least-latency scan,
#: that scan's offset above the reference, its arrival, its phase key, the scans in the block)
_Block = tuple[float, int, float, float, float, tuple | None, int]

# Fewest per-segment-demeaned block minima and least sum of squares (s^2) for a drift fit.
_MIN_FIT_BLOCKS = 3
_MIN_FIT_SXX = 1.5
# Blocks of the current segment from which the slopes between their own minima give the drift.
_PAIR_MIN_BLOCKS = 8
# Points a pool of consecutive blocks gathers before its lowest feeds the median slope.
_POOL_POINTS = 40
# How far above the pools' median (beyond 6 MADs) a pool counts as raised (s).
_RAISED = 0.002


def fit_drift(blocks: Iterable[_Block], seg: int, s: float) -> float | None:
    """The drift from the window's closed ``blocks`` (``seg``: the current segment, ``s``: the
    drift in use), unclamped; None while the blocks span too little device time.

    From 8 pools of the current segment the median slope between their own minima
    (:func:`_pair_slope`), over a baseline that grows to the window; before that the
    least-squares slope through the block minima, one intercept per segment.
    """
    blocks = list(blocks)
    mine = _unraised(pooled_minima(blocks, seg, s), s)
    if len(mine) >= _PAIR_MIN_BLOCKS:
        slope = _pair_slope(mine)
        if slope is not None:
            return slope
    groups: dict[int, list[tuple[float, float]]] = {}
    for _, b_seg, t, y, _, _, _ in blocks:
        groups.setdefault(b_seg, []).append((t, y))
    demeaned: list[tuple[float, float]] = []
    for pts in groups.values():
        if len(pts) < 2:
            continue
        mt = sum(p[0] for p in pts) / len(pts)
        my = sum(p[1] for p in pts) / len(pts)
        demeaned.extend((t - mt, y - my) for t, y in pts)
    if len(demeaned) < _MIN_FIT_BLOCKS:
        return None
    slope = _slope(demeaned)
    if slope is None:
        return None
    # A block whose every arrival was late (a stall) sits above the line: refit without it.
    resid = sorted(dy - slope * dx for dx, dy in demeaned)
    med = resid[len(resid) // 2]
    mad = sorted(abs(r - med) for r in resid)[len(resid) // 2]
    limit = med + 6.0 * mad + 1e-4
    kept = [(dx, dy) for dx, dy in demeaned if dy - slope * dx <= limit]
    if len(kept) < len(demeaned) and len(kept) >= _MIN_FIT_BLOCKS:
        slope = _slope(kept) or slope
    return slope


def _unraised(points: list[tuple[float, float]], s: float) -> list[tuple[float, float]]:
    """``points`` without the minima far above the rest (a pool whose every arrival was late:
    a stalled logger, a busy host), which would move the median slope by their ranks."""
    if len(points) < _PAIR_MIN_BLOCKS:
        return points
    v = [y - s * t for t, y in points]
    med = _median(v)
    limit = med + 6.0 * _median([abs(vi - med) for vi in v]) + _RAISED
    return [p for p, vi in zip(points, v, strict=True) if vi <= limit]


def _median(values: list[float]) -> float:
    """``np.median`` of a few finite values, bit for bit (the mean of the middle two is their
    sum halved, as numpy's), without numpy's cost per call (two at each block close)."""
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else (ordered[mid - 1] + ordered[mid]) / 2.0


def pooled_minima(blocks: Iterable[_Block], seg: int, s: float) -> list[tuple[float, float]]:
    """Segment ``seg``'s block minima, consecutive blocks pooled until each pool has
    ``_POOL_POINTS`` points (at 10 scans a second, four blocks): the lowest of so many
    arrivals comes nearer the floor, which the median slope needs more than pools. Never
    fewer pools than ``_PAIR_MIN_BLOCKS`` blocks make: a 10 Hz unit's median starts after 8
    blocks, not 32 (its least squares before that cost it p99 0.52 ms against 0.41)."""
    blocks = [b for b in blocks if b[1] == seg]
    # a slow unit's first blocks pooled more thinly, so that the median slope has its pools
    # as soon as it has its blocks
    size = _POOL_POINTS
    if blocks:
        size = max(1, min(size, min(b[6] for b in blocks) * (len(blocks) // _PAIR_MIN_BLOCKS)))
    pools: list[tuple[float, float]] = []
    best: tuple[float, float, float] | None = None
    count = 0
    for _, _, t, y, _, _, n in blocks:
        v = y - s * t
        if best is None or v < best[0]:
            best = (v, t, y)
        count += n
        if count >= size:
            pools.append((best[1], best[2]))
            best, count = None, 0
    return pools


def _support_slope(points: list[tuple[float, float]]) -> float | None:
    """Slope of the line under every block minimum that is closest to them on the whole: the
    edge of their lower convex hull above their mean device time (the linear programme of
    passive synchronisation), which rests on the lowest minima only."""
    hull: list[tuple[float, float]] = []
    for t, y in points:  # chronological: t increases
        while len(hull) >= 2:
            (t1, y1), (t2, y2) = hull[-2], hull[-1]
            if (t2 - t1) * (y - y1) - (y2 - y1) * (t - t1) <= 0.0:
                hull.pop()
            else:
                break
        hull.append((t, y))
    if len(hull) < 2:
        return None
    mean_t = sum(t for t, _ in points) / len(points)
    for (t1, y1), (t2, y2) in zip(hull, hull[1:], strict=False):
        if t2 >= mean_t and t2 > t1:
            s = (y2 - y1) / (t2 - t1)
            return s if math.isfinite(s) else None
    return None


def _pair_slope(points: list[tuple[float, float]]) -> float | None:
    """Median slope over the pairs of block minima at least a quarter of their span apart.

    Block minima lie above the line by how near their block came to the least latency: by
    tens of microseconds when that floor is hard, by up to a few milliseconds when it is
    layered (a firmware loop, bus frames, transfer time: the floor itself moves with the
    phase of those against the scans). The line under them (:func:`_support_slope`, the
    lower convex hull) rests on two minima and is exact for a hard floor; for a layered one
    its slope is off by their difference in height over their distance. The median slope of
    distant pairs uses every minimum, and a block whose every arrival was late (a stall, a
    busy host) moves it by one rank. Chosen by measurement (bench/bench_timestamps.py
    --table, 2-minute runs, every mirror relation, 6-digit logs): the hull's worst row was
    0.55 ms mean, this one's 0.22; the hull kept while inside this median's rank interval,
    0.28; the clock of issue 25's third round (phase window 60 s, the pooling below),
    0.23 against 0.25 with the hull kept inside the median's +-2 sigma rank interval, whose
    p99 rose to 0.95 ms. With a hard floor the hull does better (a URG-04LX at 10 Hz
    without TM calibration, bench_clock.py: p99 0.27 ms against 0.41).
    """
    n = len(points)
    if n < 2:
        return None
    arr = np.array(points)
    t, y = arr[:, 0], arr[:, 1]
    i, j = np.triu_indices(n, 1)
    dt = t[j] - t[i]
    far = dt >= 0.25 * (t[-1] - t[0])
    if not far.any() or not dt[far].min() > 0.0:
        return None
    s = float(np.median((y[j][far] - y[i][far]) / dt[far]))
    return s if math.isfinite(s) else None


def _slope(points: list[tuple[float, float]]) -> float | None:
    sxx = sum(dx * dx for dx, _ in points)
    if not sxx >= _MIN_FIT_SXX:
        return None
    s = sum(dx * dy for dx, dy in points) / sxx
    return s if math.isfinite(s) else None
