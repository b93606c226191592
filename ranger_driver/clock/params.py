"""The device clock filter's settings (:class:`ClockParams`), checked once when made."""

from __future__ import annotations

import math
from dataclasses import dataclass


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


@dataclass(frozen=True, slots=True)
class ClockParams:
    """The device clock filter's settings (times in seconds), checked once when made.

    * ``tick``: seconds per counter tick; ``wrap_bits``: counter width.
    * ``expected_rate_ppm_max``: largest drift believed; the fitted drift is clamped to it.
    * ``window``: device time over which block minima feed the drift fit (the baseline grows
      to it: the longer, the smaller the drift's error times the time it is carried).
    * ``offset_window``: device time over which the lowest point pins the intercept; a
      rise of the path's least latency is followed after this long.
    * ``block``: device time per block minimum.
    * ``latency``: constant subtracted from every estimate (settable later on the clock).
    * ``tick_phase``: fraction of a tick added to a stamp; None tracks the sub-tick phase of
      periodic events over ``phase_window`` and, while no line fits, chooses 0.5, or 0 once
      the stamps are seen to be phase locked.
    * ``step_min``: smallest jump ahead of the device clock (seen as arrivals below the
      envelope) treated as one.
    * ``max_gap``: longest gap across a counter wrap still taken as a wrap (else a reset).
    * ``max_backward``: largest backward counter step taken as jitter (else a reset).
    * ``phase_window``: device time over which the event line is fitted.
    * ``calibration_span``: device seconds after the latest TM burst during which
      :attr:`DeviceClock.path_latency` is measured against the envelope (the stamps are then
      the burst's zero carried by the drift); after them it stands.
    * ``tm_on_tick``: the unit answers TM1 on its tick, when its counter has just
      incremented (a model table's word: the readings cannot show it); False takes each
      reading as made anywhere in its tick.
    """

    tick: float = 0.001
    wrap_bits: int = 24
    expected_rate_ppm_max: float = 2000.0
    window: float = 120.0
    offset_window: float = 30.0
    block: float = 1.0
    latency: float = 0.0
    tick_phase: float | None = None
    step_min: float = 0.002
    max_gap: float = 60.0
    max_backward: float = 1.0
    phase_window: float = 60.0
    calibration_span: float = 60.0
    tm_on_tick: bool = False

    def __post_init__(self) -> None:
        for name in (
            "tick", "expected_rate_ppm_max", "window", "offset_window", "block", "step_min",
            "max_gap", "max_backward", "phase_window", "calibration_span",
        ):  # fmt: skip
            _check_positive(name, getattr(self, name))
        if not (isinstance(self.wrap_bits, int) and 2 <= self.wrap_bits <= 64):
            raise ValueError(f"wrap_bits must be an int in 2..64, got {self.wrap_bits!r}")
        if self.tick_phase is not None and not 0.0 <= float(self.tick_phase) <= 1.0:
            raise ValueError(f"tick_phase must be None or in [0, 1], got {self.tick_phase}")
        if not math.isfinite(float(self.latency)):
            raise ValueError(f"latency must be finite, got {self.latency}")
        if not isinstance(self.tm_on_tick, bool):
            raise ValueError(f"tm_on_tick must be True or False, got {self.tm_on_tick!r}")
        half = 1 << (self.wrap_bits - 1)
        if self.max_gap / self.tick >= half or self.max_backward / self.tick >= half:
            raise ValueError("max_gap and max_backward must be below half the counter range")
