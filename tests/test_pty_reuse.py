"""A reconnecting log never takes over a recycled pty number (issue 18 item 6).

The flaky "/dev/pts/N: port already in use" (tests/test_crash_safety.py, test_e2e_hokuyo.py)
was another log's reconnect: its fake gone, it retried the numbered path /dev/pts/N, the
kernel had given N to the next pty made (some other test's fake), and the retry opened
that pty with pyserial's exclusive lock, so the fake's own client was refused (and the
stray log talked to a device that was not its own). ``SerialTransport(same_as=...)``
reopens a numbered pty only while it is the same pty: it did not hang up under the old
transport, and it has the same device number and node creation time.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from helpers import count_scans, start_cli, stop_process, wait_for

from ranger_driver.fakes.hokuyo import HokuyoFake
from ranger_driver.fakes.pty import PtyHost
from ranger_driver.transport import SerialTransport, TransportError


class Listening(HokuyoFake):
    """A fake Hokuyo that keeps every byte a client sent it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.heard = bytearray()

    def receive(self, data: bytes, now: float) -> None:
        self.heard += data
        super().receive(data, now)


def _host_on(name: str, device: HokuyoFake) -> PtyHost:
    """A started PtyHost whose pty is ``name`` again (ptys get the lowest free number:
    hold the lower free ones meanwhile); skips if another program took the number."""
    held: list[int] = []
    try:
        for _ in range(256):
            master, slave = os.openpty()
            if os.ttyname(slave) == name:
                os.close(slave)
                os.close(master)
                host = PtyHost(device).start()
                if host.path == name:
                    return host
                host.stop()
                break
            held += (master, slave)
    finally:
        for fd in held:
            os.close(fd)
    pytest.skip(f"another program took {name} meanwhile")


def test_a_numbered_pty_is_reopened_while_it_is_the_same_pty() -> None:
    with PtyHost(HokuyoFake("UTM-30LX")) as host:
        first = SerialTransport(host.path)
        assert first.pty_instance is not None
        first.close()
        again = SerialTransport(host.path, same_as=first)  # e.g. a watchdog reopen
        again.write(b"VV\n")
        got = b""
        while b"\n\n" not in got:
            got += again.read(1.0)[0]
        assert got.startswith(b"VV\n00P\n")
        again.close()


def test_a_recycled_pty_number_is_refused_and_left_free() -> None:
    host = PtyHost(HokuyoFake("UTM-30LX")).start()
    name = host.path
    old = SerialTransport(name)
    host.stop()
    with pytest.raises(TransportError, match="disconnected"):
        while True:
            old.read(1.0)
    assert old.hung_up
    old.close()
    other = _host_on(name, Listening("UTM-30LX"))
    try:
        with pytest.raises(TransportError, match="belongs to a new pty"):
            SerialTransport(name, same_as=old)
        assert not other.device.heard
        owner = SerialTransport(name)  # its own client still gets the exclusive lock
        owner.close()
    finally:
        other.stop()


def test_a_reconnecting_log_leaves_the_next_fake_on_its_number_alone(tmp_path: Path) -> None:
    host = PtyHost(HokuyoFake("UTM-30LX")).start()
    name = host.path
    out = tmp_path / "stray.log"
    proc, err = start_cli("log", name, "--duration", "60", "-o", str(out), workdir=tmp_path)
    try:
        wait_for(lambda: count_scans(out) >= 3 or proc.poll() is not None, 30, "scans")
        assert proc.poll() is None, err.read_text()
        host.stop()  # the fake goes away for good
        wait_for(lambda: "reconnecting" in err.read_text(), 20, "the log's reconnect")
        other = _host_on(name, Listening("UTM-30LX"))
        try:
            # a bounded look over several of the log's retries (back-off 0.1 s .. 2 s)
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                owner = SerialTransport(name)  # would fail while the stray log held it
                owner.close()
                time.sleep(0.2)
            assert not other.device.heard, bytes(other.device.heard[:40])
        finally:
            other.stop()
        assert proc.poll() is None  # still retrying its own (gone) port
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=15)
            finally:
                stop_process(proc)
