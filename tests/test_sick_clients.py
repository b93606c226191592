"""SICK LMS 2xx client sequences against the fake, on a real pty (issue 18 items 4 and 5).

Written from sick-lms200.md (the project's protocol notes on the LMS 2xx telegram
listing, sicktoolbox and Player's sicklms200 driver), no third-party code:

- section 3, command 0x10: a reset answers 0x91 at once and the 0x90 power-on message
  later; after a reset the unit is back at 9600 baud (0x20 baud-change semantics: "the
  change is session-only"). A client that reset the unit at 38400 switches its own port
  to 9600 and waits, writing nothing, for the power-on message.
"""

from __future__ import annotations

import time

import serial

from ranger_driver.devices import sick_lms as lms
from ranger_driver.fakes.pty import PtyHost
from ranger_driver.fakes.sick import FakeSickLms


def _telegrams(port: serial.Serial, codes: set[int], timeout: float) -> list[lms.Telegram]:
    """Read until a reply telegram with one of ``codes`` arrived (fail at the deadline)."""
    decoder = lms.TelegramDecoder()
    got: list[lms.Telegram] = []
    deadline = time.monotonic() + timeout
    while not any(t.code in codes for t in got):
        left = deadline - time.monotonic()
        assert left > 0, f"no reply {sorted(map(hex, codes))} within {timeout} s: {got}"
        port.timeout = min(left, 0.2)
        got += [
            t
            for t in decoder.feed(port.read(max(1, port.in_waiting)))
            if isinstance(t, lms.Telegram)
        ]
    return got


def test_reset_at_38400_then_the_power_on_message_at_9600() -> None:
    fake = FakeSickLms(baud=38400)
    with PtyHost(fake) as host, serial.Serial(host.path, 38400, timeout=1) as port:
        port.write(lms.request_type())
        assert _telegrams(port, {lms.REPLY_TYPE}, 5)[-1].data.startswith(b"LMS200")
        port.write(lms.encode_request(lms.CMD_RESET))
        assert _telegrams(port, {lms.REPLY_RESET}, 5)[-1].code == lms.REPLY_RESET
        port.baudrate = 9600  # and write nothing: the power-on message comes by itself
        power_on = _telegrams(port, {0x90}, 5)[-1]
        assert power_on.data.startswith(b"LMS200 power on")
        assert fake.faults["garbled_bytes"] == 0
        port.write(lms.request_type())  # talking at 9600 again
        assert _telegrams(port, {lms.REPLY_TYPE}, 5)[-1].data.startswith(b"LMS200")
