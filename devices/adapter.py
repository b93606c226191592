"""The interface every device adapter implements, in the sans-I/O style of h11.

A session runner owns the I/O. It calls ``start`` once, then repeatedly
writes ``data_to_send()`` to the port, feeds what it reads with
``receive_data(data, now)``, calls ``tick(now)`` when time passes without
data, and drains ``next_events()``. ``now`` is host time in seconds; the
adapter never reads a clock itself, so replay with recorded times gives the
same events as the live run did.

An adapter in ``passive`` mode (replay of a device->host stream) sends
nothing and decodes whatever replies arrive; decoding is reply-driven in
both modes, which is what makes live and replay agree.

Optional capabilities have working defaults here (as python-can's ``BusABC``
does), so the runner calls them on any adapter without probing:
``tick(now)`` (nothing), ``sent(data, t)`` (nothing), ``next_deadline()``
(None: only data matters), ``wanted_baud`` (None: leave the port's rate),
``wanted_dtr`` (None: leave the DTR line), ``bytes_needed(data)`` (0: no reply size known),
``read_interval`` (0: read as data arrives). Clock samples travel as
``ClockSample`` events; an adapter that pairs them with its requests' send
times does so in ``sent``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Self

from ranger_driver.devices.events import Event, Stopped
from ranger_driver.devices.exchange import Exchange, Once
from ranger_driver.devices.options import Check


@dataclass(frozen=True, slots=True)
class Restart:
    """How the runner restarts a stream on a link that worked: at the rate it is at
    (``baud``; no hunting), and with a device reset when ``reset``."""

    baud: int | None = None
    reset: bool = False


@dataclass(frozen=True, slots=True)
class AdapterSettings:
    """Base of each family's typed settings (a frozen dataclass, built once)."""

    @classmethod
    def build(cls, values: Mapping[str, Any], checks: Mapping[str, Check], label: str) -> Self:
        """The settings from ``values`` (short key names; None = not given). A key with a
        check is checked by it, named ``label 'key'`` in the error; keys that are not
        fields (meant for other layers) are left out."""
        names = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key in names and value is not None:
                check = checks.get(key)
                kwargs[key] = value if check is None else check(f"{label} {key!r}", value)
        return cls(**kwargs)

    def restarted(self, restart: Restart) -> Self:
        """The settings for a restart (a family with a rate hunt or a reset changes them)."""
        return self


class Adapter(ABC):
    """Base class: an outgoing byte buffer and an event queue; subclasses fill both."""

    #: short name used on the CLI (``--adapter NAME``)
    name: str = ""
    #: seconds a live session may let data collect between reads (0: read as it arrives).
    #: A fast single-beam sensor batches its frames this way; the adapter then estimates
    #: each frame's arrival itself.
    read_interval: float = 0.0
    #: the bit rate the host port must be set to (None: leave it). The runner sets the port
    #: to it after writing ``data_to_send()``; see devices/sick/adapter.py for the contract.
    wanted_baud: int | None = None
    #: the level the host port's DTR line must be driven to (None: leave it). Some spinning
    #: lidars gate their motor with it (RPLIDAR A1: asserted = stopped). The runner sets the
    #: line after writing ``data_to_send()``; a port without modem lines makes that a no-op.
    wanted_dtr: bool | None = None

    def __init__(self, *, passive: bool = False) -> None:
        self.passive = passive
        self._out = bytearray()
        self._events: list[Event] = []
        self._stopped = Once()

    # --- driven by the session runner -------------------------------------
    @abstractmethod
    def start(self, now: float) -> None:
        """Begin the open sequence (queue the first commands)."""

    @abstractmethod
    def receive_data(self, data: bytes, now: float) -> None:
        """Feed bytes read from the device; ``now`` is their arrival time."""

    def tick(self, now: float) -> None:  # noqa: B027 - optional hook
        """Time passed with no data: handle timeouts and retries."""

    def next_deadline(self) -> float | None:
        """When ``tick`` next has something to do (None: only data matters now)."""
        return None

    def bytes_needed(self, data: bytes) -> int:
        """Bytes still to come, after ``data`` (read, not fed yet), for the reply it leaves
        incomplete: the transport reads on for them before it returns, so a reply that
        arrives in two reads is fed once. 0: nothing known to be missing (the default)."""
        return 0

    def sent(self, data: bytes, t: float) -> None:  # noqa: B027 - optional hook
        """``data`` (taken from ``data_to_send``) was written at host time ``t``.

        Live, the runner calls it with the write time it records in its capture; a replay
        calls it for each recorded host->device chunk with the recorded time, passive or not,
        so an adapter that times its requests (Hokuyo TM1) does so identically in both.
        """

    @abstractmethod
    def stop(self, now: float) -> None:
        """Queue the command that stops the device (e.g. Hokuyo ``QT``)."""

    @property
    @abstractmethod
    def state(self) -> str:
        """One of ``opening``, ``streaming``, ``stopping``, ``stopped``, ``failed``."""

    def data_to_send(self) -> bytes:
        """Bytes the adapter wants written to the device (empty when passive)."""
        if not self._out:
            return b""  # (asked on every pass of the session's loop: most have nothing)
        data = bytes(self._out)
        self._out.clear()
        return b"" if self.passive else data

    def next_events(self) -> list[Event]:
        """All events produced since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    # --- for subclasses ------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if not self.passive:
            self._out += data

    def _emit(self, event: Event) -> None:
        self._events.append(event)

    def _emit_stopped(self) -> None:
        """``Stopped`` goes out once, whichever way the adapter got there."""
        if self._stopped():
            self._emit(Stopped())


class PhasedAdapter(Adapter):
    """An adapter whose open sequence is a table of phases, one request each (Hokuyo, SICK
    CoLa): ``_phase`` names where it is, ``_exchange`` holds the request in flight, and
    ``_send_stop`` enters its ``stopping`` phase with the family's stop request.

    ``stop`` is the same for all of them: a passive adapter only marks the end; a live one
    sends its stop once, and one that had failed sends it as a best effort and stays failed.
    """

    _phase: str
    _exchange: Exchange[Any]

    @abstractmethod
    def _send_stop(self, now: float) -> None:
        """Enter the ``stopping`` phase by sending the family's stop request."""

    def stop(self, now: float) -> None:
        if self.passive:
            if self._phase != "stopped":
                self._phase = "stopped"
                self._emit_stopped()
            return
        if self._phase in ("stopping", "stopped"):
            return
        failed = self._phase == "failed"
        self._send_stop(now)
        if failed:  # a best-effort stop; the adapter stays failed
            self._phase = "failed"
            self._exchange.cancel()
