"""Byte transports under the session runner: a pyserial port opened from any URL.

A transport reads and writes bytes and stamps each read with its arrival
time. Arrival times are wall-clock seconds derived from the monotonic clock
(the epoch is read once, at open), so intervals never jump when the host
clock is stepped; ``last_read_ns`` keeps the exact integer nanoseconds that
a capture records, so a replay reproduces the very same float.

Contract shared with ``ranger_driver.replay_source.ReplayTransport``:
``read(timeout) -> (bytes, seconds)`` (empty bytes on timeout; EOFError at
the end of a recording; TransportError when the port vanishes),
``write(data) -> seconds``, ``close()``.
"""

from __future__ import annotations

import errno
import os
import select
import time

import serial

#: bytes asked for per read of a local port (a pty hands over at most ~4 kB at a time)
READ_SIZE = 1 << 16


class TransportError(Exception):
    """The port cannot be opened, or vanished while in use."""

    def __init__(self, url: str, message: str, *, usage: bool = False) -> None:
        super().__init__(f"{url}: {message}")
        self.url = url
        #: True when retrying cannot help (no such port, permission denied): exit 2
        self.usage = usage


class HostClock:
    """Wall time from the monotonic clock: epoch taken once, intervals monotonic."""

    def __init__(self) -> None:
        self._wall0 = time.time_ns()
        self._mono0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._wall0 + (time.monotonic_ns() - self._mono0)


def _describe_open_error(url: str, exc: Exception) -> TransportError:
    err = getattr(exc, "errno", None)
    text = str(exc)
    if (
        err == errno.ENOENT
        or "No such file" in text
        or "could not open port" in text
        and ("Errno 2]" in text)
    ):
        return TransportError(url, "no such port (is the device plugged in?)", usage=True)
    if err == errno.EACCES or "Permission denied" in text or "Errno 13]" in text:
        return TransportError(
            url, "permission denied (add yourself to the 'dialout' group?)", usage=True
        )
    if "exclusively lock" in text or err == errno.EBUSY or "Errno 11]" in text:
        return TransportError(url, "port already in use by another program", usage=True)
    return TransportError(url, f"cannot open: {text}")


class SerialTransport:
    """A pyserial port: device paths, ``socket://``, ``rfc2217://``, ``loop://``..."""

    def __init__(self, url: str, baud: int = 115200, *, clock: HostClock | None = None) -> None:
        self.url = url
        self.clock = clock or HostClock()
        self.last_read_ns = 0
        self.last_write_ns = 0
        try:
            port = serial.serial_for_url(url, baudrate=baud, timeout=0.05, do_not_open=True)
            if hasattr(port, "exclusive") and "://" not in url:
                port.exclusive = True
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise _describe_open_error(url, exc) from exc
        self.port = port
        # A local port (tty, pty) is read straight from its descriptor: pyserial's read costs
        # ~0.1 ms of CPU per call, which at 2-3 reads per scan was most of live logging's CPU
        self._fd: int | None = (
            port.fd if type(port).__module__ == "serial.serialposix" and "://" not in url else None
        )

    @property
    def baud(self) -> int:
        return self.port.baudrate

    def set_baud(self, baud: int) -> None:
        try:
            self.port.baudrate = baud
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(self.url, f"cannot set {baud} bit/s: {exc}") from exc

    def read(self, timeout: float) -> tuple[bytes, float]:
        if self._fd is not None:
            return self._read_fd(self._fd, timeout)
        try:
            if self.port.timeout != timeout:
                self.port.timeout = timeout
            data = self.port.read(self.port.in_waiting or 1)
            if data:
                more = self.port.in_waiting
                if more:
                    data += self.port.read(more)
        except (serial.SerialException, OSError, TypeError) as exc:
            # TypeError: pyserial's posix read on a port closed under it
            raise TransportError(self.url, f"read failed: {exc}") from exc
        self.last_read_ns = self.clock.now_ns()
        return data, self.last_read_ns / 1e9

    def _read_fd(self, fd: int, timeout: float) -> tuple[bytes, float]:
        """What pyserial's read does for a local port, minus its per-call overhead: wait up to
        ``timeout`` for data, then take everything there is in one read."""
        data = b""
        try:
            if select.select([fd], [], [], timeout)[0]:
                try:
                    data = os.read(fd, READ_SIZE)
                except BlockingIOError:
                    data = b""  # readable, then taken by someone else: nothing for us
                else:
                    if not data:  # as pyserial: readable but empty means the port is gone
                        raise OSError(errno.EIO, "the device reports data but returns none")
        except (OSError, ValueError) as exc:
            raise TransportError(self.url, f"read failed: {exc}") from exc
        self.last_read_ns = self.clock.now_ns()
        return data, self.last_read_ns / 1e9

    def write(self, data: bytes) -> float:
        try:
            self.port.write(data)
            self.port.flush()
        except (serial.SerialException, OSError) as exc:
            raise TransportError(self.url, f"write failed: {exc}") from exc
        self.last_write_ns = self.clock.now_ns()
        return self.last_write_ns / 1e9

    def close(self) -> None:
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass
