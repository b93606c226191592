"""Reads per scan on every transport: one call takes all that is waiting (issue 18 item 1).

pyserial's ``socket://`` port reports ``in_waiting`` as select's 0 or 1, so a driver that
reads "what is waiting" fetches one byte per call; the transport must instead take up to
``READ_SIZE`` bytes in one call over TCP as it does over a pty. The log session runs
in-process against the fake UST-10LX on loopback TCP (scip.md section 1: Ethernet units
speak SCIP 2.0 on a TCP port) and every ``SerialTransport.read`` is counted.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from ranger_driver import cli
from ranger_driver.fakes.hokuyo import HokuyoFake
from ranger_driver.fakes.pty import PtyHost, TcpHost
from ranger_driver.logreader import iter_records
from ranger_driver.transport import FULL_TTY_READ, SerialTransport, TransportError, _read_rest

SCANS = 10


@pytest.fixture
def counted_reads(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Sizes of every SerialTransport.read that returned data (empty timeouts counted as 0)."""
    sizes: list[int] = []
    real = SerialTransport.read

    def read(self: SerialTransport, timeout: float, need=None) -> tuple[bytes, float]:
        data, t = real(self, timeout, need)
        sizes.append(len(data))
        return data, t

    monkeypatch.setattr(SerialTransport, "read", read)
    return sizes


def _log(url: str, out: Path) -> None:
    assert cli.main(["log", url, "--scans", str(SCANS), "-o", str(out), "-q"]) == 0
    scans = [r for r in iter_records(out) if r.type == 1 and r.subtype == 1]
    assert len(scans) == SCANS


@pytest.mark.parametrize("host_kind", [TcpHost, PtyHost])
def test_fewer_than_10_reads_per_scan(host_kind, counted_reads, tmp_path: Path) -> None:
    with host_kind(HokuyoFake("UST-10LX")) as host:
        _log(host.path, tmp_path / "ust.log")
    with_data = [n for n in counted_reads if n]
    # start-up replies, ~3.3 kB per scan, the stop: a handful of reads per scan at most
    assert len(counted_reads) < 10 * SCANS, (len(counted_reads), with_data[:20])
    assert max(with_data) > 1000  # whole scans (or large parts) per call, not bytes


def test_socket_read_takes_everything_and_reports_a_closed_connection() -> None:
    with socket.create_server(("127.0.0.1", 0)) as server:
        transport = SerialTransport(f"socket://127.0.0.1:{server.getsockname()[1]}")
        conn, _ = server.accept()
        with conn:
            conn.sendall(bytes(range(256)) * 64)  # 16 KiB, sent at once
            got = b""
            calls = 0
            while len(got) < 1 << 14:
                got += transport.read(1.0)[0]
                calls += 1
            assert got == bytes(range(256)) * 64 and calls <= 4
        # the unit closed its socket (as an Ethernet Hokuyo does on RB)
        with pytest.raises(TransportError, match="closed the connection"):
            transport.read(1.0)
        transport.close()


def _pipe_with(data: bytes) -> tuple[int, int]:
    r, w = os.pipe()
    os.set_blocking(r, False)
    os.write(w, data)
    return r, w


def test_a_full_tty_read_takes_the_rest_of_the_burst_in_the_same_call() -> None:
    """After a read that emptied a full tty buffer, what is already there comes with it
    (a UTM-30LX reply, ~6.7 kB, in one pass of the read loop instead of two)."""
    burst = bytes(range(256)) * 40  # 10,240 bytes
    first = burst[:FULL_TTY_READ]
    r, w = _pipe_with(burst[FULL_TTY_READ:])
    try:
        assert _read_rest(r, first) == burst  # then nothing more: a refused read ends it
        os.write(w, b"x" * 100)
        assert _read_rest(r, b"short") == b"short"  # a short read: nothing is waiting
        assert os.read(r, 1000) == b"x" * 100
        os.write(w, b"tail")
        os.close(w)
        w = -1
        assert _read_rest(r, first) == first + b"tail"  # the end is left for the next read
    finally:
        os.close(r)
        if w >= 0:
            os.close(w)
