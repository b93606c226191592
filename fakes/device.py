"""The interface between a fake device emulator and whatever serves it (pty, TCP, in-process).

A ``FakeDevice`` is sans-I/O like the adapters: the host (``fakes.pty``)
feeds it the bytes the client wrote with ``receive(data, now)`` and asks for
the bytes due by ``now`` with ``output(now)``; ``next_deadline()`` says when
more output will be due so the host can sleep exactly that long. ``now`` is
``time.monotonic()`` seconds when served live; tests may drive it with any
clock.

Optional hooks a device may define:
- ``line_speed(baud: int) -> None``: the client changed the line's bit rate
  (read from the pty's termios); a device may garble output at a wrong rate.
- ``wants_disconnect(now) -> float | None``: the host should drop the link
  now and bring it back after that many seconds (unplug/reappear faults).
- ``link_down(now)`` / ``link_up(now)``: the host dropped or restored the link
  (a USB-powered unit may power-cycle).
- ``counters() -> dict``: what the fake did (scans, faults injected...),
  printed by ``ranger-driver fake`` at exit.
- ``close()``: release side files (truth files...) when the host stops.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class FakeDevice(Protocol):
    def receive(self, data: bytes, now: float) -> None:
        """Bytes the client sent."""

    def output(self, now: float) -> bytes:
        """Bytes due to the client by ``now`` (may be empty)."""

    def next_deadline(self) -> float | None:
        """The time at which ``output`` will next have bytes, or None when idle."""
