"""Issue 30, end to end: ``log ... --foxglove`` and ``replay ... --foxglove`` seen by a viewer.

The viewer is ``helpers.foxglove_client``: written from the public Foxglove WebSocket
protocol (subscribe, binary Message Data frames, the advertised protobuf schemas), not
from the SDK that serves the stream. What it receives is compared with the log the same
run wrote, scan by scan: times, ranges, intensities, angles, frames and transforms. A
viewer that stops reading and one that vanishes leave the log whole, and the run ends.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from helpers import CLI, RUN_TIMEOUT, cli_env, count_scans, start_cli, stop_process, wait_for

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
from helpers.foxglove_client import FoxgloveClient, Received, rotation_of

from ranger_driver.foxglove_stream import STOP_WAIT, Endpoint, FoxgloveStream
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan
from ranger_driver.scans import LogScan, read_scans

TOPICS = {"/scan", "/scan_2", "/tf"}
POSES = {0: (0.2, 0.0, 0.3, 0.0, 0.0, 0.0), 2: (-0.2, 0.1, 0.3, 0.0, 0.1, 3.14159)}
TWO_DEVICES = f"""
[[device]]
url = "fake://hokuyo?model=UTM-30LX"
pose = {list(POSES[0])}

[[device]]
url = "fake://hokuyo?model=URG-04LX"
index = 2
pose = {list(POSES[2])}
"""
SCANS = 20  # of each device: the URG-04LX gives 10 a second


def _url(stderr: Path, proc: subprocess.Popen) -> str:
    def served() -> str | None:
        assert proc.poll() is None, stderr.read_text()
        m = re.search(r"foxglove: serving (ws://\S+)", stderr.read_text())
        return m.group(1) if m else None

    return wait_for(served, 30.0, "the stream's URL on stderr")


def _view(proc: subprocess.Popen, stderr: Path, topics: set[str]) -> FoxgloveClient:
    """Connect, subscribe to ``topics`` once they are advertised, and read until the
    server goes (the end of the run); the process's exit is waited for too."""
    url = _url(stderr, proc)
    assert url.startswith("ws://127.0.0.1:")  # bound to loopback unless a host is given
    viewer = FoxgloveClient(url)
    viewer.pump_until(lambda: topics <= viewer.topics(), 30.0, f"the topics {topics}")
    viewer.subscribe(topics)
    deadline = time.monotonic() + RUN_TIMEOUT
    while not viewer.closed:
        assert time.monotonic() < deadline, "the server did not close"
        viewer.pump(0.5)
    proc.wait(RUN_TIMEOUT)
    return viewer


def _summary(stderr: Path) -> dict[str, int]:
    m = re.search(
        r"(\d+) scans streamed, (\d+) dropped .*?, (\d+) not streamed while no viewer watched",
        stderr.read_text(),
    )
    assert m, stderr.read_text()
    return dict(zip(("streamed", "dropped", "unwatched"), map(int, m.groups()), strict=True))


def _index(topic: str) -> int:
    return 0 if topic == "/scan" else int(topic.removeprefix("/scan_"))


def _assert_scan(got: Received, want: LogScan) -> None:
    """One received LaserScan against the log's scan: the same values, as logged."""
    m = got.message
    text = Decimal(f"{want.time:.3f}")  # the line's own time
    assert Decimal(m.timestamp.seconds) + Decimal(m.timestamp.nanos) / 10**9 == text
    assert got.log_time == int(text * 10**9)
    assert m.frame_id == ("laser" if want.index == 0 else f"laser_{want.index}")
    assert np.array_equal(np.array(m.ranges), want.ranges)
    if want.intensities is None:
        assert len(m.intensities) == 0
    else:
        assert np.array_equal(np.array(m.intensities), want.intensities)
    cfg, n = want.config, want.ranges.size
    # the 4:5 line rounds the config to 6 decimals
    assert m.start_angle == pytest.approx(cfg.min_angle, abs=1e-6)
    assert m.end_angle == pytest.approx(cfg.max_angle, abs=1e-6)
    assert m.end_angle - m.start_angle == pytest.approx((n - 1) * cfg.angular_res, abs=n * 1e-6)
    p, q = m.pose.position, m.pose.orientation
    assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == (0, 0, 0, 0, 0, 0, 1)


def _assert_same_scans(viewer: FoxgloveClient, log: Path, stderr: Path) -> None:
    """The viewer's scans are the log's, in the log's order, from the first it received;
    the ones it lacks after that are the ones the run counted as dropped."""
    logged = list(read_scans(log))
    got = [r for r in viewer.received if r.topic != "/tf"]
    # each received scan is the next logged scan of its index and time (two scans of a
    # device can carry the same millisecond)
    keys = [(s.index, f"{s.time:.3f}") for s in logged]
    at: list[int] = []
    for r in got:
        t = Decimal(r.message.timestamp.seconds) + Decimal(r.message.timestamp.nanos) / 10**9
        key, start = (_index(r.topic), f"{t:.3f}"), at[-1] + 1 if at else 0
        assert key in keys[start:], f"{key}: not in the log after scan {start} (order)"
        at.append(keys.index(key, start))
    for r, i in zip(got, at, strict=True):
        _assert_scan(r, logged[i])
    counts = _summary(stderr)
    assert counts["streamed"] == len(got)  # nothing lost between the SDK and the viewer
    assert (at[-1] - at[0] + 1) - len(got) == counts["dropped"]
    for index in {s.index for s in logged}:
        assert sum(_index(r.topic) == index for r in got) >= SCANS // 2, f"index {index}"
    _assert_transforms(viewer, logged, got)


def _assert_transforms(viewer: FoxgloveClient, logged: list[LogScan], got: list) -> None:
    """base_link -> laser_N from each device's 4:1 pose; sent before its first scan."""
    tfs = viewer.of("/tf")
    for index, pose in POSES.items():
        child = "laser" if index == 0 else f"laser_{index}"
        mine = [r.message for r in tfs if r.message.child_frame_id == child]
        assert mine, f"no transform of {child}"
        geometry = next(s.geometry for s in logged if s.index == index)
        g = geometry.pose
        assert (g.x, g.y, g.z, g.roll, g.pitch, g.yaw) == pytest.approx(pose, abs=5e-4)
        for tf in mine:
            assert tf.parent_frame_id == "base_link"
            t, r = tf.translation, tf.rotation
            assert (t.x, t.y, t.z) == pytest.approx((g.x, g.y, g.z), abs=5e-4)
            want = rotation_of(g.roll, g.pitch, g.yaw)
            assert (r.x, r.y, r.z, r.w) == pytest.approx(want, abs=1e-3)
    first_tf: dict[str, int] = {}
    for i, r in enumerate(viewer.received):
        if r.topic == "/tf":
            first_tf.setdefault(r.message.child_frame_id, i)
    for i, r in enumerate(viewer.received):
        if r.topic != "/tf":
            assert first_tf[r.message.frame_id] < i, "a scan before its frame's transform"


@pytest.fixture(scope="module")
def two_device_run(tmp_path_factory):
    """A two-device run on fakes with a viewer; its capture, for the replay test."""
    work = tmp_path_factory.mktemp("foxglove")
    config = work / "two.toml"
    config.write_text(TWO_DEVICES)
    log, cap = work / "two.log", work / "two.cap"
    args = ["--config", config, "-o", log, "--capture", cap, "--scans", str(SCANS)]
    proc, stderr = start_cli("log", *args, "--intensities", "--foxglove", "0", workdir=work)
    try:
        viewer = _view(proc, stderr, TOPICS)
    finally:
        stop_process(proc)
    assert proc.returncode == 0, stderr.read_text()
    return work, log, cap, viewer, stderr


def test_a_viewer_gets_the_scans_of_a_two_device_run_as_logged(two_device_run):
    _, log, _, viewer, stderr = two_device_run
    _assert_same_scans(viewer, log, stderr)
    # index 0 (UTM-30LX) sends intensities, the URG-04LX refuses ME: none on /scan_2
    assert len(viewer.of("/scan")[0].message.intensities) == 1081
    assert len(viewer.of("/scan_2")[0].message.intensities) == 0


def test_replay_streams_a_capture_at_the_recorded_pace(two_device_run):
    work, log, cap, _, _ = two_device_run
    # no -o: the stream alone (the replay's scans are the live log's, byte for byte
    # otherwise; see test_multi_e2e)
    t0 = time.monotonic()
    proc, stderr = start_cli("replay", cap, "--foxglove", "0", "--realtime", workdir=work)
    try:
        viewer = _view(proc, stderr, TOPICS)
    finally:
        stop_process(proc)
    took = time.monotonic() - t0
    assert proc.returncode == 0, stderr.read_text()
    _assert_same_scans(viewer, log, stderr)
    times = [s.time for s in read_scans(log)]
    assert took >= max(times) - min(times)  # paced: not faster than it was recorded


VIEW_AND_VANISH = """
import sys, time
sys.path.insert(0, {tests!r})
from helpers.foxglove_client import FoxgloveClient
viewer = FoxgloveClient({url!r})
viewer.pump_until(lambda: "/scan" in viewer.topics(), 30, "/scan")
viewer.subscribe({{"/scan", "/tf"}})
viewer.pump_until(lambda: len(viewer.of("/scan")) >= 5, 30, "5 scans")
print("viewing", flush=True)
time.sleep(120)
"""


def _stuck_viewer(url: str) -> socket.socket:
    """A viewer that handshakes and subscribes to /scan (raw bytes: RFC 6455 and the
    protocol's subscribe), then never reads again: its socket's buffers fill up."""
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    sock = socket.create_connection((host, int(port)))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.sendall(
        b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    )
    seen = b""
    while b'"/scan"' not in seen:  # the 101 answer, serverInfo, the advertise of /scan
        chunk = sock.recv(65536)
        assert chunk, "the server closed the stuck viewer's connection"
        seen += chunk
    channel = re.search(rb'"id":(\d+),"topic":"/scan"', seen)
    assert channel, seen[-400:]
    text = b'{"op":"subscribe","subscriptions":[{"id":1,"channelId":%s}]}' % channel.group(1)
    mask = b"\x01\x02\x03\x04"  # a client's frames are masked (RFC 6455 5.3)
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(text))
    sock.sendall(bytes([0x81, 0x80 | len(text)]) + mask + body)
    return sock


def test_a_stuck_and_a_vanishing_viewer_neither_slow_nor_stop_the_log(tmp_path):
    log = tmp_path / "one.log"
    args = ["fake://hokuyo?model=UTM-30LX", "-o", log, "--intensities"]
    proc, stderr = start_cli("log", *args, "--foxglove", "0", workdir=tmp_path)
    vanishing = None
    stuck = None
    try:
        url = _url(stderr, proc)
        stuck = _stuck_viewer(url)
        code = VIEW_AND_VANISH.format(tests=str(Path(__file__).parent), url=url)
        vanishing = subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=cli_env()
        )
        assert vanishing.stdout.readline().strip() == "viewing"
        vanishing.send_signal(signal.SIGKILL)  # gone without a close frame
        vanishing.wait(10)
        after = count_scans(log) + 40  # 1 s more of the UTM-30LX's scans
        wait_for(lambda: count_scans(log) >= after, 30.0, "40 scans after the viewer vanished")
        proc.send_signal(signal.SIGINT)
        proc.wait(RUN_TIMEOUT)
    finally:
        stop_process(proc)
        if vanishing is not None:
            stop_process(vanishing)
        if stuck is not None:
            stuck.close()
    assert proc.returncode == 0, stderr.read_text()
    text = stderr.read_text()
    assert "watchdog restarts 0" in text and "reconnects 0" in text
    scans = len(list(read_scans(log)))
    assert f"scans {scans}," in text
    counts = _summary(stderr)
    assert counts["streamed"] + counts["dropped"] + counts["unwatched"] == scans
    assert counts["streamed"] >= 5


def _scan(i: int) -> Scan:
    return Scan(1_700_000_000.0 + i / 40, np.full(1081, 1.5), np.full(1081, 100.0))


GEOMETRY = Geometry.single_element(Pose())
CONFIG = RangerConfig(-2.35, 2.35, 4.35 / 1080, 0.02, 30.0, 0.001, 40.0)


def test_scans_the_stream_cannot_take_are_dropped_and_counted(monkeypatch):
    stream = FoxgloveStream(Endpoint("127.0.0.1", 0), [0], queue=4)
    gate = threading.Event()
    real = stream._publish

    def held(*item):  # the stream's thread, kept from publishing until the gate opens
        gate.wait(30)
        real(*item)

    monkeypatch.setattr(stream, "_publish", held)
    try:
        viewer = FoxgloveClient(stream.url)
        viewer.pump_until(lambda: "/scan" in viewer.topics(), 10, "/scan")
        viewer.subscribe({"/scan"})
        wait_for(lambda: stream._subscriptions, 10, "the subscription")
        stream.offer(0, _scan(0), GEOMETRY, CONFIG)
        wait_for(lambda: not stream._queue, 10, "the stream's thread to take scan 0")
        for i in range(1, 20):  # while it waits at the gate: room for four in the queue
            stream.offer(0, _scan(i), GEOMETRY, CONFIG)
        gate.set()
        viewer.pump_until(lambda: len(viewer.of("/scan")) == 5, 30, "the five scans kept")
        stream.close()
        assert stream.offered == 20
        assert stream.dropped == 19 - 4  # the oldest ones, 1 .. 15
        assert stream.published == 5
        got = viewer.of("/scan")
        assert [r.message.timestamp.nanos for r in got] == [
            int(round((_scan(i).timestamp % 1) * 1000)) * 1_000_000 for i in (0, 16, 17, 18, 19)
        ]
        viewer.close()
    finally:
        gate.set()
        stream.close()


def test_close_does_not_wait_for_a_viewer_that_stopped_reading():
    stream = FoxgloveStream(Endpoint("127.0.0.1", 0), [0])
    stuck = _stuck_viewer(stream.url)
    try:
        wait_for(lambda: stream._subscriptions, 10, "the subscription")
        for i in range(600):  # ~10 MB: more than the socket buffers and the SDK's backlog
            stream.offer(0, _scan(i), GEOMETRY, CONFIG)
            if i % 50 == 0:
                wait_for(lambda: not stream._queue, 30, "the queue to drain")
        wait_for(lambda: not stream._queue, 30, "the queue to drain")
        t0 = time.monotonic()
        stream.close()
        # the stream's thread has nothing left to do; the server's stop is given STOP_WAIT
        # (foxglove-sdk 0.30's stop waits for this viewer as long as it does not read)
        assert time.monotonic() - t0 < STOP_WAIT + 5.0
        assert stream.published > 0
    finally:
        stuck.close()


# --- flags and failures -----------------------------------------------------------------


def _run(tmp_path: Path, *args, env=None):
    return subprocess.run(
        [*CLI, *map(os.fspath, args)],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT,
        env=env or cli_env(),
        cwd=tmp_path,
    )


def test_a_port_in_use_is_exit_2_naming_it(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = tmp_path / "x.log"
        got = _run(
            tmp_path, "log", "fake://hokuyo", "-o", out, "--scans", "3", "--foxglove", str(port)
        )
    assert got.returncode == 2
    assert f"port {port} is in use" in got.stderr
    assert "Traceback" not in got.stderr
    assert not out.exists()


def test_without_the_sdk_the_flag_names_the_extra(tmp_path):
    hidden = tmp_path / "hide" / "foxglove"
    hidden.mkdir(parents=True)
    (hidden / "__init__.py").write_text("raise ImportError('hidden by the test')\n")
    env = dict(cli_env(), PYTHONPATH=str(tmp_path / "hide"))
    out = tmp_path / "x.log"
    got = _run(tmp_path, "log", "fake://hokuyo", "-o", out, "--foxglove", "0", env=env)
    assert got.returncode == 2
    assert "pip install '.[foxglove]' (in the ranger-driver source tree)" in got.stderr
    assert "Traceback" not in got.stderr
    assert not out.exists()
