"""Issue 6 acceptance, end to end: unplugs, noise and stalls while `ranger-driver log` runs.

`log` always runs as a subprocess on a real pty. The fake is a subprocess
with its fault knobs (``--corrupt``, ``--stall-every``, ``--disconnect-every``),
except in the CI-sized reconnect test: there the fake runs in this process
behind ``fakes.pty.PtyHost``, so the test can unplug it exactly when the log
has shown scans since the last reconnect (a deterministic 20 cycles, each
waited for, instead of outages at fixed times racing the log's start).
"""

from __future__ import annotations

import io
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    FakeProcess,
    FakeProcesses,
    count_scans,
    logged,
    match_scene,
    run_cli,
    run_summary,
    start_cli,
    stop_process,
    unplug_while_logging,
    wait_for,
)

from ranger_driver.assembler import AssemblySettings, ScanAssembler
from ranger_driver.capture import CaptureReader
from ranger_driver.devices.hokuyo.scip import BadReply, ScanReply, ScipParser
from ranger_driver.devices.registry import adapter_factory
from ranger_driver.fakes.faults import FaultConfig
from ranger_driver.fakes.hokuyo import HokuyoFake, TruthWriter, read_truth
from ranger_driver.fakes.pty import PtyHost
from ranger_driver.logwriter import LogWriter
from ranger_driver.session import LiveSession, ScanPipeline
from ranger_driver.transport import SerialTransport

MODEL = "UTM-30LX"  # 40 scans/s, intensities (ME)


def _hokuyo(fakes: FakeProcesses, *args: str) -> FakeProcess:
    return fakes.start("hokuyo", "--model", MODEL, *args, truth=True)


def _written(cap: Path) -> list[bytes]:
    return [c.data for c in CaptureReader(str(cap)) if c.direction == "w"]


def _assert_intact(log: Path) -> None:
    proc = run_cli("check", str(log))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert log.read_bytes().endswith(b"\n")  # no partial line


def _unplug_cycles(tmp_path: Path, cycles: int, outage: float) -> None:
    truth = tmp_path / "truth.txt"
    link = tmp_path / "tty"
    host = PtyHost(HokuyoFake(MODEL, truth=TruthWriter(str(truth))), str(link))
    host.start()
    out, cap = tmp_path / "out.log", tmp_path / "out.cap"
    try:
        proc, err = start_cli(
            "log", str(link), "--duration", "300", "--intensities",
            "-o", str(out), "--capture", str(cap), workdir=tmp_path,
        )  # fmt: skip
        try:
            unplug_while_logging(host, proc, err, out, cycles, outage)
        finally:
            stop_process(proc)
    finally:
        host.stop()
    assert host.outages == cycles
    _assert_intact(out)
    summary = run_summary(out)
    assert summary["reconnects"] == cycles
    assert err.read_text().count("reconnected to") == cycles
    ranges, intensities, times = logged(out)
    # capabilities kept: every connection asked for intensities again (ME), never MD
    sent = _written(cap)
    assert sum(d.startswith(b"ME") for d in sent) == cycles + 1
    assert not any(d.startswith(b"MD") for d in sent)
    assert len(intensities) == len(ranges) == summary["scans"]
    match_scene(MODEL, read_truth(str(truth)), ranges, intensities)
    # scans were logged between every two outages: one long gap per outage, no other
    gaps = np.diff(times)
    assert int((gaps > 0.3).sum()) == cycles, gaps[gaps > 0.3]
    # the only bad replies are the message torn by each unplug (at most one per outage)
    assert sum(summary["rejected"].values()) <= cycles, summary


def test_twenty_unplugs_in_one_run_keep_logging_the_scene(tmp_path):
    _unplug_cycles(tmp_path, cycles=20, outage=0.15)


def _knob_reconnects(fakes, tmp_path: Path, every: float, duration: float) -> None:
    fake = _hokuyo(fakes, "--disconnect-every", str(every), "--reappear-after", "0.1")
    out = tmp_path / "knob.log"
    proc, err = start_cli(
        "log", fake.path, "--duration", str(duration), "--intensities", "-o", str(out),
        workdir=tmp_path,
    )  # fmt: skip
    try:
        assert proc.wait(timeout=duration + 30) == 0, err.read_text()
    finally:
        stop_process(proc)
    counters = fake.stop_cleanly()
    _assert_intact(out)
    summary = run_summary(out)
    lost = err.read_text().count("; reconnecting")
    # each outage the log lived through is one "reconnecting"; each one it saw end, one reconnect
    assert summary["reconnects"] >= max(1, int(duration // (every + 0.1)) - 1), summary
    assert lost - 1 <= summary["reconnects"] <= lost <= counters["outages"]
    ranges, intensities, _ = logged(out)
    assert len(ranges) == len(intensities) == summary["scans"]
    match_scene(MODEL, fake.rows(), ranges, intensities)


def test_fake_disconnect_knob_in_a_duration_run(fakes, tmp_path):
    _knob_reconnects(fakes, tmp_path, every=1.5, duration=4.5)


@pytest.mark.slow
def test_fake_disconnect_knob_twenty_cycles(fakes, tmp_path):
    _knob_reconnects(fakes, tmp_path, every=1.0, duration=23.5)


def _message_at(data: bytes, offset: int) -> bytes:
    end = data.find(b"\n\n", offset)
    return data[offset : end + 2 if end >= 0 else len(data)]


def _bad_replies(cap: Path) -> tuple[int, int]:
    """(framed, torn): the rejected messages the log read, split by their framing.

    The corrupt fault changes one character and keeps every LF, so a message it
    corrupted is as long as a good scan message. A rejected message of another
    length lost bytes on the way (the fake's pty host drops output it cannot
    deliver while the reader is descheduled).
    """
    data = b"".join(c.data for c in CaptureReader(str(cap)) if c.direction == "r")
    events = list(ScipParser().feed(data))
    sizes = {len(_message_at(data, e.offset)) for e in events if isinstance(e, ScanReply)}
    assert len(sizes) == 1, sizes  # one window: every scan message has the same length
    bad = [len(_message_at(data, e.offset)) for e in events if isinstance(e, BadReply)]
    framed = sum(n in sizes for n in bad)
    return framed, len(bad) - framed


def test_five_percent_corrupted_replies_are_all_rejected_and_counted(fakes, tmp_path):
    fake = _hokuyo(fakes, "--corrupt", "0.05", "--seed", "3")
    out, cap = tmp_path / "noise.log", tmp_path / "noise.cap"
    # a 1 rad window keeps messages small (1.4 kB), so a busy host does not overflow the pty
    proc = run_cli(
        "log", fake.path, "--duration", "4", "--intensities", "--min-angle", "-0.5",
        "--max-angle", "0.5", "-o", str(out), "--capture", str(cap),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    counters = fake.stop_cleanly()
    rows = fake.rows()
    _assert_intact(out)
    summary = run_summary(out)
    corrupted = sum(r["corrupted"] for r in rows)
    assert corrupted >= 3 and corrupted == counters["corrupted"]
    rejected = sum(summary["rejected"].values())
    assert f"bad replies {rejected} (" in proc.stderr  # the stderr summary says the same
    framed, torn = _bad_replies(cap)
    assert framed + torn == rejected  # the log counted every bad reply it read
    # Every scan the fake sent came after our ME and before the echo of our QT, and the log
    # reads up to that echo: so it saw every corrupted reply and rejected exactly those.
    # Only bytes lost in transit (torn, expected 0) could add rejects, never hide one.
    assert framed == corrupted, (summary, torn)
    assert summary["rejected"].get("checksum", 0) >= corrupted
    ranges, intensities, _ = logged(out)
    found = match_scene(MODEL, rows, ranges, intensities, seed=3)
    # no clean scan was lost: the logged ones are the clean rows from the first, in order;
    # the few clean ones after them arrived after the deadline, before the QT echo
    clean = [k for k, r in enumerate(rows) if not r["corrupted"]]
    if torn == 0:
        assert found == clean[: len(found)]
    assert 0 <= len(clean) - len(found) <= 3 + torn


def test_a_stalled_stream_is_restarted_by_the_watchdog(fakes, tmp_path):
    # The fake goes silent for 0.6 s every 1.6 s. The run is stopped once two restarts have
    # brought scans back (not after a fixed time: on a loaded machine start-up alone can
    # take longer than the first stall-free stretch), while the stream is flowing.
    fake = _hokuyo(fakes, "--stall-every", "1.6", "--stall-for", "0.6")
    out, cap = tmp_path / "stall.log", tmp_path / "stall.cap"
    proc, err = start_cli(
        "log", fake.path, "--duration", "120", "--intensities", "-o", out,
        "--capture", cap, workdir=tmp_path,
    )  # fmt: skip
    try:
        wait_for(
            lambda: err.read_text().count("restarting the stream") >= 2 or proc.poll() is not None,
            90,
            "two watchdog restarts",
        )
        before = count_scans(out)
        wait_for(lambda: count_scans(out) > before or proc.poll() is not None, 30, "scans again")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0, err.read_text()
    finally:
        stop_process(proc)
    stderr = err.read_text()
    counters = fake.stop_cleanly()
    assert counters["stalled_messages"] > 0
    _assert_intact(out)
    summary = run_summary(out)
    restarts = summary["watchdog_restarts"]
    assert restarts >= 2 and stderr.count("restarting the stream") == restarts
    assert summary["reconnects"] == 0
    sent = _written(cap)
    # each restart re-ran the open sequence up to ME; on a loaded machine the stop may come
    # in a later stall, right after its restart began, before that restart's ME
    resumed = sum(d.startswith(b"ME") for d in sent) - 1
    assert resumed in (restarts, restarts - 1)
    ranges, intensities, times = logged(out)
    match_scene(MODEL, fake.rows(), ranges, intensities)
    assert int((np.diff(times) > 0.4).sum()) == resumed  # and scans came after each restart


@pytest.mark.slow
def test_a_long_stall_escalates_to_a_device_reset(fakes, tmp_path):
    # Silent 6..10 s: the first restart's QT goes unanswered (3 sends, 1 s apart), so the
    # watchdog escalates to a restart with RS, which the device answers once it wakes.
    fake = _hokuyo(fakes, "--stall-every", "6", "--stall-for", "4")
    out, cap = tmp_path / "long.log", tmp_path / "long.cap"
    proc = run_cli(
        "log", fake.path, "--duration", "11", "-o", str(out), "--capture", str(cap), timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    fake.stop_cleanly()
    summary = run_summary(out)
    assert summary["watchdog_restarts"] == 2, proc.stderr
    assert "with a device reset" in proc.stderr
    assert b"RS\n" in _written(cap)
    ranges, _, times = logged(out)
    after = np.flatnonzero(np.diff(times) > 3.0)
    assert after.size == 1 and len(times) - after[0] - 1 >= 5  # logging went on after it
    match_scene(MODEL, fake.rows(), ranges)


class _Recorder:
    """A capture sink that keeps what was sent to the device."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def write_chunk(self, direction: str, time_ns: int, data: bytes) -> None:
        if direction == "w":
            self.sent.append(bytes(data))


def test_watchdog_escalates_to_a_reset_when_the_restart_gets_no_reply(tmp_path):
    # In process, with 0.25 s reply timeouts (the CLI's are 1 s), so that it fits in CI.
    # The fake is silent 2.5..4.0 s: the watchdog restarts at ~3.0 s; that restart's QT
    # (sent at ~3.15, 3.4, 3.65) goes unanswered and fails at ~3.9 s; the restart with RS
    # that follows is answered (QT at ~4.05 s), and scans come again until the deadline.
    host = PtyHost(
        HokuyoFake(MODEL, faults=FaultConfig(stall_every=2.5, stall_for=1.5)),
        str(tmp_path / "tty"),
    )
    host.start()
    pipeline = ScanPipeline(
        ScanAssembler(AssemblySettings()), LogWriter(io.BytesIO()), deadline=time.time() + 4.9
    )
    times: list[float] = []
    pipeline.on_scan = lambda scan: times.append(scan.timestamp)
    warnings: list[str] = []
    recorder = _Recorder()
    session = LiveSession(
        lambda: SerialTransport(host.path),
        adapter_factory("hokuyo", {"timeout": 0.25}),
        pipeline,
        capture=recorder,
        warn=warnings.append,
    )
    try:
        report = session.run()
    finally:
        host.stop()
    assert report.watchdog_restarts == 2, warnings
    assert report.reconnects == 0
    assert warnings[0].endswith("restarting the stream")
    assert "no SCIP reply to QT" in warnings[1] and "with a device reset" in warnings[1]
    assert b"RS\n" in recorder.sent, recorder.sent
    gaps = np.diff(times)
    assert int((gaps > 1.0).sum()) == 1  # the stall, and nothing else
    assert len(times) - int(np.argmax(gaps)) - 1 >= 5  # logging went on after it
