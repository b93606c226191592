"""Rows appended one at a time and read as numpy columns now and then (the clock's stored
points, converted only when a block closes)."""

from __future__ import annotations

from itertools import chain

import numpy as np


class _Rows:
    """Rows appended one at a time and read now and then as numpy columns (float64).

    An append only keeps the row in a list; a read copies the rows that came since the last
    read into a reused array, so the block closes that read a window of points convert only
    the block's own points. The caller keeps the window's length (a deque of what its own
    logic needs) and names it at each read: the rows are the latest ``n`` appended. The
    caller reads now and then (each block's close), which keeps the list of new rows short.
    """

    def __init__(self, width: int) -> None:
        self._buf = np.empty((width, 256))
        self._lo = self._hi = 0  # the rows read last time are buf[:, lo:hi]
        self._new: list[tuple] = []

    def append(self, row: tuple) -> None:
        self._new.append(row)

    def clear(self) -> None:
        self._lo = self._hi = 0
        self._new.clear()

    def latest(self, n: int) -> np.ndarray:
        """The latest ``n`` rows as columns: a (width, n) view, valid until the next read
        (writes into it stay for later reads)."""
        new = self._new
        if len(new) > n:
            del new[: len(new) - n]
        old = min(n - len(new), self._hi - self._lo)
        lo, hi = self._hi - old, self._hi
        if new:
            buf = self._buf
            need = old + len(new)
            if hi + len(new) > buf.shape[1]:
                if need > buf.shape[1] // 2:
                    grown = np.empty((buf.shape[0], 2 * need))
                    grown[:, :old] = buf[:, lo:hi]
                    self._buf = buf = grown
                else:
                    buf[:, :old] = buf[:, lo:hi]
                lo, hi = 0, old
            flat = np.fromiter(chain.from_iterable(new), np.float64, len(new) * buf.shape[0])
            buf[:, hi : hi + len(new)] = flat.reshape(len(new), buf.shape[0]).T
            hi += len(new)
            new.clear()
        self._lo, self._hi = lo, hi
        return self._buf[:, lo:hi]
