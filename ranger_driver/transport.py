"""Byte transports under the session runner: a pyserial port opened from any URL.

A transport reads and writes bytes and stamps each read with its arrival
time. Arrival times are monotonic-clock seconds plus the wall epoch read once per process
(``HostClock``), so they never jump when the host clock is stepped; the steps themselves are
measured at every reading (``HostClock.step_ns``) and added to the stamps only when the log
is written. ``last_read_ns`` keeps the exact integer nanoseconds that a capture records, so
a replay reproduces the very same float.

Contract shared with ``ranger_driver.replay_source.ReplayTransport``:
``read(timeout, need=None) -> (bytes, seconds)`` (empty bytes on timeout; EOFError at
the end of a recording; TransportError when the port vanishes; ``need(data)``: the bytes a
reply begun in ``data`` still needs, the adapter's ``bytes_needed``, read on for before
returning, within the same timeout),
``write(data) -> seconds``, ``close()``.
"""

from __future__ import annotations

import errno
import functools
import logging
import os
import re
import select
import time
from collections.abc import Callable

import serial

from ranger_driver.clock import HostSteps

_log = logging.getLogger(__name__)

#: bytes asked for per read (a pty hands over at most ~4 kB at a time, a socket all it holds)
READ_SIZE = 1 << 16

#: a tty read at least this long emptied a full line-discipline buffer (4 kB): the rest of
#: the burst is almost always there already and is taken in the same call (a UTM-30LX ME
#: reply is ~6.7 kB: one pass of the read loop and one select less per scan)
FULL_TTY_READ = 3584


class TransportError(Exception):
    """The port cannot be opened, or vanished while in use."""

    def __init__(self, url: str, message: str, *, usage: bool = False) -> None:
        super().__init__(f"{url}: {message}")
        self.url = url
        #: True when retrying cannot help (no such port, permission denied): exit 2
        self.usage = usage


def _sample_clocks() -> tuple[int, int, int]:
    """(monotonic ns, wall - monotonic ns, width ns), read close together: a pair taken
    across a preemption is read again (the narrowest of three tries is kept)."""
    best: tuple[int, int, int] | None = None
    for _ in range(3):
        m1 = time.monotonic_ns()
        wall = time.time_ns()
        m2 = time.monotonic_ns()
        if best is None or m2 - m1 < best[0]:
            best = (m2 - m1, m2, wall - (m1 + m2) // 2)
        if m2 - m1 < 100_000:
            break
    assert best is not None  # the loop runs at least once
    return best[1], best[2], best[0]


class HostClock:
    """Host time for arrival stamps: the monotonic clock plus the wall epoch read at start
    (``now_ns``), and the steps of the wall clock since (``step_ns``, from (wall - monotonic)
    sampled at every reading: :class:`~ranger_driver.clock.HostSteps`). The filters see the
    monotonic times, which a host clock step never moves; the log adds ``step_ns``."""

    _shared: HostClock | None = None

    def __init__(self) -> None:
        _, diff, _ = _sample_clocks()
        self._steps = HostSteps(diff)

    @classmethod
    def shared(cls) -> HostClock:
        """The process's one host clock: every transport of a run (reconnects included)
        stamps on the same epoch."""
        if cls._shared is None:
            cls._shared = cls()
        return cls._shared

    def now_ns(self) -> int:
        mono, diff, width = _sample_clocks()
        self._steps.observe(diff, mono, width)
        return mono + self._steps.epoch_ns

    @property
    def step_ns(self) -> int:
        """Wall time minus ``now_ns`` time as of the latest host clock step (0 if none)."""
        return self._steps.step_ns

    @property
    def step_since_ns(self) -> int:
        """The ``now_ns`` time from which :attr:`step_ns` counts."""
        return self._steps.since_ns + self._steps.epoch_ns


def _read_rest(fd: int, data: bytes) -> bytes:
    """``data`` and what follows it on the (non-blocking) descriptor while each read fills
    the tty buffer again; stops at the first short or refused read, or at READ_SIZE. A
    hang-up is left for the next read to report (what came before it is returned now)."""
    parts = [data]
    got = len(data)
    chunk = data
    while len(chunk) >= FULL_TTY_READ and got < READ_SIZE:
        try:
            chunk = os.read(fd, READ_SIZE)
        except OSError:  # BlockingIOError: nothing more yet; EIO: the next read says so
            break
        if not chunk:
            break
        parts.append(chunk)
        got += len(chunk)
    return parts[0] if len(parts) == 1 else b"".join(parts)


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
    if err == errno.ENOTTY or "Errno 25]" in text or "Inappropriate ioctl" in text:
        return TransportError(url, "not a serial port (a regular file?)", usage=True)
    if "exclusively lock" in text or err == errno.EBUSY or "Errno 11]" in text:
        return TransportError(url, "port already in use by another program", usage=True)
    return TransportError(url, f"cannot open: {text}")


#: a pty named by its number, not through a symlink
_NUMBERED_PTY = re.compile(r"/dev/pts/\d+")


def _pty_instance(url: str, fd: int | None = None) -> tuple[int, int] | None:
    """(device number, creation time) of the numbered pty ``url`` (None for anything else).

    A pty's number is reused for the next pty made once it is gone; the kernel stamps
    each one's node with its creation time, which stays put while it is used.
    """
    if not _NUMBERED_PTY.fullmatch(url):
        return None
    try:
        st = os.fstat(fd) if fd is not None else os.stat(url)
    except OSError:
        return None
    return st.st_rdev, st.st_ctime_ns


_NOT_THE_SAME_PTY = "the pty vanished and its number now belongs to a new pty; not opening it"


class SerialTransport:
    """A pyserial port: device paths, ``socket://``, ``rfc2217://``, ``loop://``...

    ``same_as`` (a reconnect) names the transport this one replaces. A USB or serial
    device comes back under its name, but a pty named by number (``/dev/pts/N``) never
    does: once it is gone the kernel gives N to the next pty made, which is some other
    program's. Opening that one would take its port (flushing its input, changing its
    speed, holding its exclusive lock so that its own client fails with "port already in
    use"), so a numbered pty is reopened only while it is still the very same pty: one
    that never hung up under ``same_as``, with the same device number and node creation
    time (a coarse clock, so the hang-up is what decides in practice).
    """

    #: which pty this is, when it is one named by number (see ``same_as``)
    pty_instance: tuple[int, int] | None

    def __init__(
        self,
        url: str,
        baud: int = 115200,
        *,
        clock: HostClock | None = None,
        same_as: SerialTransport | None = None,
    ) -> None:
        self.url = url
        self.clock = clock or HostClock.shared()
        self.last_read_ns = 0
        self.last_write_ns = 0
        #: the port hung up under a read (a pty whose other side closed: gone for good)
        self.hung_up = False
        expected = same_as.pty_instance if same_as is not None else None
        if (
            same_as is not None
            and expected is not None
            and (same_as.hung_up or _pty_instance(url) != expected)
        ):
            raise TransportError(url, _NOT_THE_SAME_PTY)
        try:
            port = serial.serial_for_url(url, baudrate=baud, timeout=0.05, do_not_open=True)
            if hasattr(port, "exclusive") and "://" not in url:
                port.exclusive = True
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise _describe_open_error(url, exc) from exc
        self.port = port
        # the rate as pyserial holds it, kept here: the session compares it with the
        # adapter's wanted rate on every pass of its loop
        self._baud: int = port.baudrate
        self._dtr: bool | None = None
        self.pty_instance = _pty_instance(url, getattr(port, "fd", None))
        if expected is not None and self.pty_instance != expected:
            port.close()  # it changed between the check and the open
            raise TransportError(url, _NOT_THE_SAME_PTY)
        # A local port (tty, pty) is read straight from its descriptor: pyserial's read costs
        # ~0.1 ms of CPU per call, which at 2-3 reads per scan was most of live logging's CPU
        self._fd: int | None = (
            port.fd if type(port).__module__ == "serial.serialposix" and "://" not in url else None
        )
        # (pyserial's descriptor is non-blocking; were it not, reading on could hang)
        self._read_on = self._fd is not None and not os.get_blocking(self._fd)
        # registered once: a select() call builds and parses fd sets from lists every time
        self._poll = select.poll()
        if self._fd is not None:
            self._poll.register(self._fd, select.POLLIN)
            self._fd_chunk = functools.partial(os.read, self._fd, READ_SIZE)
        # socket:// likewise from its socket: pyserial's socket in_waiting is select's 0 or 1,
        # so "read what is waiting" fetched one byte per call (67,208 reads for 10 UST scans)
        self._sock = getattr(port, "_socket", None) if url.startswith("socket://") else None
        if self._sock is not None:
            self._sock_chunk = functools.partial(self._sock.recv, READ_SIZE)

    @property
    def baud(self) -> int:
        return self._baud

    def set_baud(self, baud: int) -> None:
        try:
            self.port.baudrate = baud
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(self.url, f"cannot set {baud} bit/s: {exc}") from exc
        self._baud = self.port.baudrate

    @property
    def dtr(self) -> bool | None:
        """The DTR level last asked for (None: never set by the adapter)."""
        return self._dtr

    def set_dtr(self, asserted: bool) -> None:
        """Drive DTR (a motor gate on some lidars). A port without modem lines (a pty, a
        socket) refuses with ENOTTY/EINVAL: noted at debug level, never an error."""
        self._dtr = asserted
        try:
            self.port.dtr = asserted
        except (serial.SerialException, OSError, ValueError) as exc:
            _log.debug("%s: cannot drive DTR (%s); a port without modem lines", self.url, exc)

    def read(
        self, timeout: float, need: Callable[[bytes], int] | None = None
    ) -> tuple[bytes, float]:
        """Wait up to ``timeout`` for data and take all there is; with ``need`` (the adapter's
        ``bytes_needed``), also the rest of a reply begun in it, as it comes, within the same
        timeout: a reply that arrives in two reads is handed over whole, in one call."""
        if self._fd is not None:
            return self._read_fd(self._fd, timeout, need)
        if self._sock is not None:
            return self._read_socket(self._sock, timeout, need)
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

    def _read_fd(
        self, fd: int, timeout: float, need: Callable[[bytes], int] | None
    ) -> tuple[bytes, float]:
        """What pyserial's read does for a local port, minus its per-call overhead: wait up to
        ``timeout`` for data, then take everything there is in one read (and what ``need``
        says a reply still lacks)."""
        data = b""
        try:
            # a hang-up or an error is an event too: the read then says what it is
            if self._poll.poll(timeout * 1000.0):
                try:
                    data = os.read(fd, READ_SIZE)
                except BlockingIOError:
                    data = b""  # readable, then taken by someone else: nothing for us
                else:
                    if not data:  # as pyserial: readable but empty means the port is gone
                        raise OSError(
                            errno.EIO, "disconnected (the port reports data but returns none)"
                        )
                    if self._read_on:
                        # a full tty buffer: the rest is almost always there already (the
                        # cheap way first; the hint is then asked of a reply mostly whole)
                        if len(data) >= FULL_TTY_READ:
                            data = _read_rest(fd, data)
                        more = need(data) if need is not None else 0
                        if need is not None and more > 0:
                            data = self._read_more(
                                self._fd_chunk, self._fd_wait, data, more, need, timeout
                            )
        except (OSError, ValueError) as exc:
            self.hung_up = getattr(exc, "errno", None) == errno.EIO
            raise TransportError(self.url, f"read failed: {exc}") from exc
        self.last_read_ns = self.clock.now_ns()
        return data, self.last_read_ns / 1e9

    def _fd_wait(self, seconds: float) -> bool:
        return bool(self._poll.poll(seconds * 1000.0))

    def _sock_wait(self, seconds: float) -> bool:
        assert self._sock is not None  # (a socket:// port)
        return bool(select.select([self._sock], [], [], seconds)[0])

    @staticmethod
    def _read_more(
        chunk_of: Callable[[], bytes],
        wait: Callable[[float], bool],
        data: bytes,
        more: int,
        need: Callable[[bytes], int],
        timeout: float,
    ) -> bytes:
        """``data`` and the ``more`` bytes its reply still needs, read (``chunk_of``) as they
        come (``wait``) for at most ``timeout``. A piece short of ``more`` asks ``need``
        again, of everything so far: a reply that ends early (an error status) ends the wait.
        A failed read ends it too, and so does a port that is readable but gives nothing (a
        hang-up), for the next read to report (what came is returned)."""
        parts = [data]
        deadline = time.monotonic() + timeout
        woken = False  # the last wait said readable
        while more > 0:
            try:
                chunk = chunk_of()
            except BlockingIOError:
                chunk = b""
            except OSError:
                break
            if not chunk:  # nothing yet (a tty without VMIN reads 0 bytes then, not EAGAIN)
                left = deadline - time.monotonic()
                if woken or left <= 0 or not wait(left):
                    break
                woken = True
                continue
            woken = False
            parts.append(chunk)
            if len(chunk) >= more:
                break
            parts = [b"".join(parts)]
            more = need(parts[0])
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def _read_socket(
        self, sock, timeout: float, need: Callable[[bytes], int] | None
    ) -> tuple[bytes, float]:
        """As ``_read_fd`` for a ``socket://`` port: wait, then one recv of all there is (and
        what ``need`` says a reply still lacks)."""
        data = b""
        try:
            if select.select([sock], [], [], timeout)[0]:
                try:
                    data = sock.recv(READ_SIZE)
                except BlockingIOError:
                    data = b""
                else:
                    if not data:  # readable but empty: the unit closed the connection
                        raise OSError(
                            errno.ECONNRESET, "disconnected (the device closed the connection)"
                        )
                    more = need(data) if need is not None else 0
                    if need is not None and more > 0:
                        data = self._read_more(
                            self._sock_chunk, self._sock_wait, data, more, need, timeout
                        )
        except (OSError, ValueError, TypeError) as exc:
            # TypeError/ValueError: the socket was closed under us (fileno -1)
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
