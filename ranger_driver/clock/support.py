"""The few stamps of a phase window that bound ``x - p*k`` for every slope ``p``: the hull
vertices of its closed chunks of rows (:class:`WindowSupport`), so that the phase line's fit
reads those instead of every stamp in the window."""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from typing import NamedTuple

import numpy as np

from .columns import _Rows

# Rows per chunk: a chunk's hull is built row by row as the rows come and kept once it closes.
_CHUNK = 64
# Fewest closed chunks in the window worth reducing (below, the window's rows are read as they are).
_MIN_CHUNKS = 3
# Up to where a dropped point's margin (at least 1 / the k-span of its chunk above the hull) stays
# far above the rounding of ``x - p*k``: the product of that span and the magnitudes (see points).
_EXACT_LIMIT = 2.0**44


class _Chunk(NamedTuple):
    number: int  # rows number * _CHUNK to (number + 1) * _CHUNK - 1 of the epoch
    span: int  # k of its last row - k of its first
    vertices: int  # how many vertices of its lower and upper hulls it added
    ties: int  # how many slopes of its hull edges that run through rows left out


class Support(NamedTuple):
    """A window's points for the fit: the hull vertices ``k``, ``x``, and the slopes ``ties``
    (sorted, distinct) within ``reach`` of which rows left out on a hull edge may round below
    (above) its vertices: at such a slope the fit reads every row. At a whole-number slope
    every ``x - p*k`` is exact, and the rows on an edge tie exactly with its vertices."""

    k: np.ndarray
    x: np.ndarray
    ties: list[float]
    reach: float

    def near(self, p: np.ndarray) -> np.ndarray:
        """Which slopes of ``p`` lie within :attr:`reach` of a tie (and are not whole)."""
        if not self.ties:
            return np.zeros(len(p), dtype=bool)
        ties = np.array(self.ties)
        i = np.searchsorted(ties, p)
        above = ties[np.minimum(i, len(ties) - 1)]
        below = ties[np.maximum(i - 1, 0)]
        gap = np.minimum(np.abs(above - p), np.abs(p - below))
        return (gap <= self.reach) & (p != np.round(p))

    def near_one(self, p: float) -> bool:
        """:meth:`near` of one slope."""
        ties = self.ties
        i = bisect_left(ties, p)
        gap = min(
            abs(ties[i] - p) if i < len(ties) else math.inf, p - ties[i - 1] if i else math.inf
        )
        return gap <= self.reach and not p.is_integer()


class WindowSupport:
    """The points of a window of rows (the latest ``n`` of those added since :meth:`clear`)
    whose ``min`` and ``max`` of ``x - p*k`` are those of all of them, bit for bit.

    The rows are split into chunks of ``_CHUNK`` by their index in the epoch. For any slope the
    least ``x - p*k`` over a chunk is at a vertex of its lower hull, the greatest at one of its
    upper hull. A row strictly inside is higher (lower) by at least 1 / the chunk's span of
    ``k`` (the stamps and event counts are whole numbers), far more than the rounding of
    ``x - p*k``; a row on a hull edge between two vertices, by ``|p - s|`` at least, ``s`` the
    edge's slope: such slopes are kept (``ties``) and a fit near one reads every row. The hulls
    are built as rows come (Andrew's monotone chains in exact integers: ``k`` only grows);
    the rows of the chunk the window's left edge cuts and of the open chunk are read as they
    are. The kept points' ``x - p*k`` are computed as before, so the extremes are the same numbers.
    """

    def __init__(self) -> None:
        self._chunks: deque[_Chunk] = deque()
        self._vertices = _Rows(2)  # (k, x) of the chunks' hulls, chunk after chunk
        self._tie_rows = _Rows(1)  # their ties, likewise
        self.clear()

    def clear(self) -> None:
        self._chunks.clear()
        self._vertices.clear()
        self._tie_rows.clear()
        self._live = [0, 0]  # vertices and ties of the chunks kept
        self._lower: list[tuple[int, int]] = []
        self._upper: list[tuple[int, int]] = []
        self._ties: list[float] = []
        self._rows = 0  # rows added since the epoch began

    def add(self, k: int, x: int) -> None:
        """The next row (``k`` greater than the last one's)."""
        lower = self._lower
        while len(lower) >= 2:
            k2, x2 = lower[-1]
            k1, x1 = lower[-2]
            turn = (k2 - k1) * (x - x1) - (x2 - x1) * (k - k1)
            if turn > 0:
                break
            if not turn:
                self._ties.append((x2 - x1) / (k2 - k1))
            lower.pop()
        upper = self._upper
        while len(upper) >= 2:
            k2, x2 = upper[-1]
            k1, x1 = upper[-2]
            turn = (k2 - k1) * (x - x1) - (x2 - x1) * (k - k1)
            if turn < 0:
                break
            if not turn:
                self._ties.append((x2 - x1) / (k2 - k1))
            upper.pop()
        row = (k, x)
        lower.append(row)
        upper.append(row)
        self._rows += 1
        if not self._rows % _CHUNK:
            self._close()

    def _close(self) -> None:
        lower, upper = self._lower, self._upper
        vertices = lower + upper[1:-1]  # both chains run from the first row to the last
        for row in vertices:
            self._vertices.append(row)
        ties = set(self._ties)
        for slope in ties:
            self._tie_rows.append((slope,))
        self._chunks.append(
            _Chunk(self._rows // _CHUNK - 1, lower[-1][0] - lower[0][0], len(vertices), len(ties))
        )
        self._live[0] += len(vertices)
        self._live[1] += len(ties)
        self._lower, self._upper, self._ties = [], [], []

    def evict(self, n: int) -> None:
        """The window is the latest ``n`` rows: forget the chunks it no longer holds whole."""
        first = -(-(self._rows - n) // _CHUNK)
        chunks = self._chunks
        while chunks and chunks[0].number < first:
            gone = chunks.popleft()
            self._live[0] -= gone.vertices
            self._live[1] -= gone.ties
        if not chunks:  # nothing kept: the hull rows not read yet go too
            self._vertices.clear()
            self._tie_rows.clear()

    def points(self, k: np.ndarray, x: np.ndarray) -> Support | None:
        """The points of the window ``k``, ``x`` (columns of its rows, the latest added) for
        slopes within two ticks over the window of the line from its first stamp to its last;
        None where reducing would not pay or not be exact (read every row)."""
        self.evict(len(k))
        chunks = self._chunks
        # read at every fit, as the window's rows are: the lists of new hull rows stay short
        vk, vx = self._vertices.latest(self._live[0])
        tie_rows = self._tie_rows.latest(self._live[1])[0]
        if len(chunks) < _MIN_CHUNKS:
            return None
        k0, k1, x0, x1 = float(k[0]), float(k[-1]), float(x[0]), float(x[-1])
        p_most = (abs(x1 - x0) + 2.0) / (k1 - k0)
        magnitude = p_most * max(abs(k0), abs(k1)) + max(abs(x0), abs(x1)) + 1.0
        # Rounding of x - p*k: half a unit in the last place of p*k and of the difference.
        if max(c.span for c in chunks) * magnitude >= _EXACT_LIMIT:
            return None
        start = self._rows - len(k)
        head, tail = chunks[0].number * _CHUNK - start, (chunks[-1].number + 1) * _CHUNK - start
        ties = np.unique(tie_rows).tolist()
        # a tie's rows round at most 2**-52 * magnitude off; its slope 2**-53 * p off
        reach = 2.0**-48 * (magnitude + p_most)
        return Support(
            np.concatenate((k[:head], vk, k[tail:])),
            np.concatenate((x[:head], vx, x[tail:])),
            ties,
            reach,
        )
