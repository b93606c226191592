"""A wrapping device tick counter made monotonic (:class:`CounterUnwrap`)."""

from __future__ import annotations

import operator

from .params import ClockParams


class CounterUnwrap:
    """A wrapping tick counter made monotonic, with resets told apart from wraps.

    Half-range rule: a step of less than half the counter range forward is forward (across a
    wrap if the value fell). A step back of up to ``max_backward`` seconds is jitter and
    unwraps to a slightly smaller value. A bigger step back, or a wrap after more than
    ``max_gap`` seconds, is a reset (RS, power cycle): the count restarts at the raw value.
    """

    def __init__(self, params: ClockParams) -> None:
        self.wrap_bits = params.wrap_bits
        self.modulus = 1 << params.wrap_bits
        self._half = self.modulus >> 1
        # Counter deltas are judged in ticks; at least one tick of slack either way.
        self._max_gap = max(1, int(params.max_gap / params.tick))
        self._max_back = max(1, int(params.max_backward / params.tick))
        self.last_raw: int | None = None
        self.last_x = 0

    def check(self, raw: int) -> int:
        """``raw`` as an int in the counter's range, else ValueError."""
        try:
            value = operator.index(raw)
        except TypeError:
            raise ValueError(f"device time must be an integer tick count, got {raw!r}") from None
        if not 0 <= value < self.modulus:
            raise ValueError(
                f"device time {value} outside the {self.wrap_bits}-bit counter range "
                f"0..{self.modulus - 1}"
            )
        return value

    def peek(self, raw: int) -> tuple[int, bool]:
        """(unwrapped ticks, reset) for ``raw``, without changing state."""
        if self.last_raw is None:
            return raw, False
        delta = (raw - self.last_raw) % self.modulus
        if delta < self._half:
            # A counter that restarts from 0 looks like a wrap; only a short gap can be one.
            if raw < self.last_raw and delta > self._max_gap:
                return raw, True
            return self.last_x + delta, False
        back = self.modulus - delta
        if back <= self._max_back:
            return self.last_x - back, False
        return raw, True

    def commit(self, raw: int) -> tuple[int, bool]:
        """:meth:`peek`, and advance to ``raw``."""
        x, reset = self.peek(raw)
        self.last_raw, self.last_x = raw, x
        return x, reset

    def forget(self) -> None:
        """The counter was reset: the next value starts the count afresh."""
        self.last_raw, self.last_x = None, 0
