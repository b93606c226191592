"""The fake Hokuyo served on real ptys and loopback TCP, with pyserial as the client."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
import serial
from helpers import real_data, run_cli, wait_for
from helpers.scip_messages import Msg, info, parse, scan_of, split_messages

from ranger_driver.fakes.hokuyo import HokuyoFake, read_truth, start_fake
from ranger_driver.fakes.pty import PtyHost, TcpHost
from ranger_driver.fakes.scene import scene_ranges


def read_messages(port: serial.SerialBase, n: int, timeout: float = 3.0) -> list[Msg]:
    """Read until ``n`` whole messages arrived or the deadline passed (then fail)."""
    deadline = time.monotonic() + timeout
    buf = b""
    out: list[Msg] = []
    while len(out) < n:
        left = deadline - time.monotonic()
        assert left > 0, f"only {len(out)} of {n} messages within {timeout} s: {buf[:80]!r}"
        port.timeout = min(left, 0.2)
        chunk = port.read(max(1, port.in_waiting))
        buf += chunk
        done, buf = split_messages(buf)
        now = time.monotonic()
        for raw in done:
            m = parse(raw)
            m.t = now
            out.append(m)
    return out


def test_pty_vv_and_md_stream_cadence(tmp_path: Path) -> None:
    truth_path = tmp_path / "truth.txt"
    host = start_fake({"model": ["UTM-30LX"], "seed": ["4"], "truth": [str(truth_path)]})
    try:
        with serial.Serial(host.path, 115200, timeout=1) as port:
            port.write(b"VV\n")
            (vv,) = read_messages(port, 1)
            assert vv.checks_ok and info(vv)["PROD"] == "SOKUIKI Sensor TOP-URG UTM-30LX"
            port.write(b"MD0000108001010\n")
            msgs = read_messages(port, 11)
            assert msgs[0].status == b"00"
            scans = msgs[1:]
            assert [int(m.echo[-2:]) for m in scans] == list(range(9, -1, -1))
            assert all(m.checks_ok and m.status == b"99" for m in scans)
            stamps = [scan_of(m)[0] for m in scans]
            assert all(abs(b - a - 25) <= 1 for a, b in zip(stamps, stamps[1:], strict=False))
            span = scans[-1].t - scans[0].t  # host side: also about 25 ms per scan
            assert 0.15 < span < 2.0  # loose: a busy host delays the reads
    finally:
        host.stop()
    rows = read_truth(str(truth_path))
    assert [r["device_ts"] for r in rows] == stamps
    for m, r in zip(scans, rows, strict=True):
        assert scan_of(m)[1] == scene_ranges(host.device.model, r["scan_index"], 4).tolist()
        assert r["t_first_mono"] == pytest.approx(r["t_step0_mono"])  # first step is step 0
        assert r["t_step0_wall"] - r["t_step0_mono"] == pytest.approx(
            time.time() - time.monotonic(), abs=0.5
        )


def test_pty_urg_04lx_scip1_then_gd() -> None:
    with PtyHost(HokuyoFake("URG-04LX")) as host, serial.Serial(host.path, timeout=1) as port:
        port.write(b"QT\n")
        port.timeout = 1
        assert port.read_until(b"\n\n") == b"QT\nE\n\n"
        port.write(b"SCIP2.0\n")
        assert port.read_until(b"\n\n") == b"SCIP2.0\n0\n\n"
        port.write(b"GD0044072501\n")
        (gd,) = read_messages(port, 1)
        assert gd.status == b"10" and gd.checks_ok
        port.write(b"BM\nGD0044072501\n")
        bm, gd = read_messages(port, 2)
        assert bm.status == b"00" and gd.status == b"00" and gd.checks_ok
        assert len(scan_of(gd)[1]) == 682
        port.write(b"ME0044072501000\n")
        (me,) = read_messages(port, 1)
        assert me.status == b"0E"


def test_qt_stops_the_stream_on_a_pty() -> None:
    with PtyHost(HokuyoFake("UTM-30LX")) as host, serial.Serial(host.path, timeout=1) as port:
        port.write(b"MD0000108001000\n")
        read_messages(port, 3)
        port.write(b"QT\n")
        msgs = []
        while not msgs or msgs[-1].echo != b"QT":
            msgs += read_messages(port, 1)
            assert len(msgs) < 10
        assert msgs[-1].status == b"00"
        port.timeout = 0.2  # one scan period is 25 ms: 8 periods of silence
        assert port.read(100) == b""


def test_disconnect_and_reappear_at_the_same_link(tmp_path: Path) -> None:
    link = tmp_path / "ttyFAKE"
    with PtyHost(HokuyoFake("UTM-30LX"), link=str(link)) as host:
        assert host.path == str(link) and os.path.islink(link)
        port = serial.Serial(str(link), timeout=1)
        port.write(b"BM\n")
        assert read_messages(port, 1)[0].status == b"00"
        host.disconnect(0.3)
        with pytest.raises(serial.SerialException):
            port.timeout = 2
            port.read(1)
        port.close()
        wait_for(lambda: not host.up.is_set(), 2, "the outage")
        assert not os.path.lexists(link)
        assert host.wait_up(3.0)
        assert os.path.islink(link)
        with serial.Serial(str(link), timeout=1) as port2:
            port2.write(b"II\n")
            (ii,) = read_messages(port2, 1)
            assert ii.checks_ok and info(ii)["LASR"] == "ON"  # the UTM kept its state
        assert host.outages == 1 and host.error is None


def test_disconnect_fault_repeats_at_a_stable_path() -> None:
    host = start_fake({"model": "UTM-30LX", "disconnect_every": "0.3", "reappear_after": "0.2"})
    try:
        path = host.path
        assert os.path.islink(path)  # auto link: pts numbers need not come back
        wait_for(lambda: host.outages >= 2 and host.up.is_set(), 5, "two outages")
        assert host.path == path
        with serial.Serial(path, timeout=1) as port:
            port.write(b"VV\n")
            assert read_messages(port, 1)[0].checks_ok
        assert host.error is None
    finally:
        host.stop()
    assert not os.path.lexists(path) and not os.path.exists(os.path.dirname(path))


def test_client_can_close_and_reopen_the_pty() -> None:
    with PtyHost(HokuyoFake("UTM-30LX")) as host:
        for _ in range(3):
            with serial.Serial(host.path, timeout=1) as port:
                port.write(b"MD0000108001000\n")
                read_messages(port, 2)
        # the stream kept running into a closed port; a new client gets fresh replies
        with serial.Serial(host.path, timeout=1) as port:
            port.write(b"QT\n")
            msgs = read_messages(port, 1)
            while msgs[-1].echo != b"QT":
                msgs += read_messages(port, 1)
            assert msgs[-1].status == b"00"
        assert host.error is None and host._thread.is_alive()


def test_line_speed_mismatch_garbles_an_rs232_unit() -> None:
    dev = HokuyoFake("UTM-30LX", serial_baud=19200)
    with PtyHost(dev) as host:
        with serial.Serial(host.path, 115200, timeout=0.3) as port:
            port.write(b"VV\n")
            assert b"VEND" not in port.read(400)
        with serial.Serial(host.path, 19200, timeout=1) as port:
            port.write(b"VV\n")
            assert read_messages(port, 1)[0].checks_ok


def test_tcp_host_serves_ust_10lx() -> None:
    with TcpHost(HokuyoFake("UST-10LX"), 0) as host:
        assert host.port > 0 and host.path == f"socket://127.0.0.1:{host.port}"
        port = serial.serial_for_url(host.path, timeout=1)
        try:
            port.write(b"VV\nSS115200\nTM1\n")
            vv, ss, tm1 = read_messages(port, 3)
            assert vv.checks_ok and info(vv)["PROD"] == "UST-10LX"
            assert ss.status == b"0F"
            assert tm1.status == b"00" and tm1.checks_ok
            other = serial.serial_for_url(host.path, timeout=1)  # one client at a time
            with pytest.raises(serial.SerialException, match="disconnected"):
                other.read(10)
            other.close()
            port.write(b"II\n")
            assert read_messages(port, 1)[0].checks_ok  # the first client is unaffected
        finally:
            port.close()
        wait_for(lambda: host._client is None, 2, "the client drop")
        with serial.serial_for_url(host.path, timeout=1) as again:
            again.write(b"PP\n")
            assert info(read_messages(again, 1)[0])["AMAX"] == "1080"


def test_start_fake_rejects_unknown_keys() -> None:
    with pytest.raises(ValueError, match="unknown query key 'colour'"):
        start_fake({"model": "UTM-30LX", "colour": "red"})
    with pytest.raises(ValueError, match="unknown Hokuyo model"):
        start_fake({"model": "UTM-99"})


def test_cli_prints_the_path_and_exits_0_on_sigterm(fakes, tmp_path: Path) -> None:
    link = tmp_path / "hokuyo"
    fake = fakes.start("hokuyo", "--model", "UTM-30LX", "--link", str(link))
    assert fake.path == str(link), fake.stderr()
    with serial.Serial(fake.path, timeout=1) as port:
        port.write(b"VV\n")
        assert read_messages(port, 1)[0].checks_ok
    fake.stop_cleanly()
    assert not os.path.lexists(link)


def test_cli_tcp_prints_a_socket_url_and_exits_0_on_sigint(fakes) -> None:
    fake = fakes.start("hokuyo", "--model", "UST-10LX", "--tcp", "0", "--corrupt", "1")
    assert fake.path.startswith("socket://127.0.0.1:")
    with serial.serial_for_url(fake.path, timeout=1) as port:
        port.write(b"GD0000108001\nBM\nGD0000108001\n")
        gd_off, bm, gd = read_messages(port, 3)
        assert (gd_off.status, bm.status, gd.status) == (b"10", b"00", b"00")
        assert not gd.checks_ok  # --corrupt 1: every scan has one altered character
    fake.proc.send_signal(signal.SIGINT)
    assert fake.proc.wait(timeout=5) == 0
    assert "corrupted 1," in fake.stderr()


def test_cli_unknown_model_exits_2() -> None:
    proc = run_cli("fake", "hokuyo", "--model", "UTM-99", timeout=20)
    assert proc.returncode == 2 and "unknown Hokuyo model" in proc.stderr


def test_cli_from_capture_replays_through_the_replay_fake(fakes) -> None:
    capture = real_data("hokuyoaist-example_urg_04lx.logr")
    fake = fakes.start("hokuyo", "--from", str(capture))
    with serial.Serial(fake.path, timeout=1) as port:
        port.write(b"PP\n")
        (pp,) = read_messages(port, 1)
        assert pp.checks_ok and info(pp)["AMAX"] == "725"
    fake.stop_cleanly()


def test_cli_from_is_refused_for_kinds_that_cannot_replay() -> None:
    proc = run_cli("fake", "sick", "--from", "x.logr", timeout=20)
    assert proc.returncode == 2 and "--from is not supported" in proc.stderr
