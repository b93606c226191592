"""The request/reply core every command-driven adapter shares (sans-I/O, no clock inside).

An adapter talks to its device one request at a time. ``Exchange`` holds
the request in flight: ``ask`` sends it, ``offer`` hands it each decoded
reply (the request's ``matches`` says whether the reply answers it),
``check(now)`` resends it when its timeout passed and gives up after its
last try (``answer`` when the adapter matched a reply itself). Its callbacks move the adapter on: ``on_reply(reply, now)`` or
``on_fail(now)``; ``on_resend(request, now)`` runs before each resend (a
warning, say). ``next_deadline`` is the next time ``check`` has work.

``BaudHunt`` walks through the bit rates a device may be set to: the
configured rate first, then the others in ``SERIAL_RATES`` order, for a
number of passes. ``Once`` is a flag that says yes once (the ``Stopped``
event of an adapter goes out once, however it was reached).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

#: Every RS-232 bit rate an adapter or fake hunts over, slowest first. A device family
#: hunts over the subset its units support (``BaudHunt(first, rates)``).
SERIAL_RATES: tuple[int, ...] = (
    9600,
    19200,
    38400,
    57600,
    115200,
    128000,
    153600,
    230400,
    250000,
    256000,
    460800,
    500000,
    512000,
    750000,
    921600,
    1000000,
)

R = TypeVar("R")


def rates(*wanted: int) -> tuple[int, ...]:
    """The given rates in ``SERIAL_RATES`` order; ValueError for a rate not in it."""
    unknown = sorted(set(wanted) - set(SERIAL_RATES))
    if unknown:
        raise ValueError(f"not in SERIAL_RATES: {', '.join(map(str, unknown))}")
    return tuple(r for r in SERIAL_RATES if r in wanted)


@dataclass(eq=False)
class Request(Generic[R]):
    """One command in flight. ``tries`` is the number of sends in all (0: resend forever);
    ``left`` counts the sends still allowed and may be raised by the adapter (a NAK that
    should not use up a try)."""

    data: bytes
    matches: Callable[[R], bool]
    on_reply: Callable[[R, float], None]
    on_fail: Callable[[float], None]
    timeout: float
    tries: int = 1
    what: str = ""
    on_resend: Callable[[Request[R], float], None] | None = None
    #: free for the adapter (e.g. the phase a request belongs to)
    tag: Any = None
    sends: int = 0
    left: int = 0
    sent_at: float = -math.inf
    deadline: float = math.inf

    @property
    def forever(self) -> bool:
        return self.tries == 0


class Exchange(Generic[R]):
    """At most one request in flight; ``send`` queues bytes for the device."""

    def __init__(self, send: Callable[[bytes], None]) -> None:
        self._send = send
        self.pending: Request[R] | None = None

    def ask(self, request: Request[R], now: float) -> Request[R]:
        """Send ``request`` now (replacing any request in flight)."""
        request.sends = 0
        request.left = request.tries
        self.pending = request
        self.transmit(now)
        return request

    def transmit(self, now: float) -> None:
        """(Re)send the request in flight and restart its timeout."""
        req = self.pending
        if req is None:
            return
        req.sends += 1
        req.left -= 1
        req.sent_at = now
        req.deadline = now + req.timeout
        self._send(req.data)

    def offer(self, reply: R, now: float) -> bool:
        """Give ``reply`` to the request in flight; True when it answered it."""
        req = self.pending
        if req is None or not req.matches(reply):
            return False
        self.pending = None
        req.on_reply(reply, now)
        return True

    def answer(self, reply: R, now: float) -> None:
        """The request in flight was answered by ``reply`` (for an adapter that matches
        replies itself, e.g. by a telegram code its parsed replies do not carry)."""
        req, self.pending = self.pending, None
        if req is not None:
            req.on_reply(reply, now)

    def due(self, now: float) -> bool:
        """True when the request in flight timed out."""
        return self.pending is not None and now >= self.pending.deadline

    def check(self, now: float) -> None:
        """Resend a request whose timeout passed, or give up on it after its last try."""
        req = self.pending
        if req is None or now < req.deadline:
            return
        if req.forever or req.left > 0:
            if req.on_resend is not None:
                req.on_resend(req, now)
            self.transmit(now)
            return
        self.fail(now)

    def fail(self, now: float) -> None:
        """Give up on the request in flight now (its ``on_fail`` runs)."""
        req, self.pending = self.pending, None
        if req is not None:
            req.on_fail(now)

    def cancel(self) -> None:
        """Forget the request in flight (no callback)."""
        self.pending = None

    def next_deadline(self) -> float | None:
        return None if self.pending is None else self.pending.deadline


class BaudHunt:
    """The order in which rates are tried: ``first`` (when given), then the rest of ``rates``;
    ``passes`` times over. ``current`` is the rate being tried."""

    def __init__(self, first: int | None, rates: Iterable[int], *, passes: int = 1) -> None:
        others = [r for r in rates if r != first]
        self.order: list[int] = ([first] if first is not None else []) + others
        if not self.order:
            raise ValueError("BaudHunt: no rate to try")
        self.passes = passes
        self.index = 0
        self.pass_no = 0

    @property
    def current(self) -> int:
        return self.order[self.index]

    @property
    def hunting(self) -> bool:
        """True once a rate other than the first one is being tried."""
        return self.index > 0 or self.pass_no > 0

    def advance(self) -> int | None:
        """The next rate to try, or None when every pass is used up."""
        if self.index + 1 < len(self.order):
            self.index += 1
            return self.current
        if self.pass_no + 1 < self.passes:
            self.pass_no += 1
            self.index = 0
            return self.current
        return None

    def tried(self) -> list[int]:
        """The rates tried so far in this pass, in order."""
        return self.order[: self.index + 1]


class Once:
    """True the first time it is asked, False ever after."""

    __slots__ = ("done",)

    def __init__(self) -> None:
        self.done = False

    def __call__(self) -> bool:
        if self.done:
            return False
        self.done = True
        return True
