"""How punctual the fake Hokuyo on a pty is: client arrival time minus the fake's due time.

Serves a UTM-30LX (40 Hz MD stream, no added latency) on a real pty, reads it
with pyserial, and compares, per scan, the time the client saw the message's
last byte with ``t_sent`` from the truth record (when the fake meant to send
it). Prints mean / p50 / p99 / max in ms, plus the process CPU share.
This is the floor under any timestamp-accuracy figure measured with the fake.
Run once in-process (fake thread and client share the GIL, as with the
``fake://`` URL) and once with the fake in a ``ranger-driver fake`` subprocess.

    /work/venv/bin/python bench/bench_fake_timing.py [SECONDS]
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import serial

from ranger_driver.fakes.hokuyo import HokuyoFake, ScanTruth, read_truth
from ranger_driver.fakes.pty import PtyHost


def read_stream(path: str, seconds: float) -> list[tuple[int, float]]:
    """(device timestamp, monotonic arrival) of every scan of an MD stream on ``path``."""
    arrivals: list[tuple[int, float]] = []
    with serial.Serial(path, timeout=0.5) as port:
        port.write(b"MD0000108001000\n")
        buf = b""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            buf += port.read(max(1, port.in_waiting))
            now = time.monotonic()
            while b"\n\n" in buf:
                msg, buf = buf.split(b"\n\n", 1)
                if msg.split(b"\n")[1:2] == [b"99b"]:
                    ts_chars = msg.split(b"\n")[2][:4]
                    ts = 0
                    for c in ts_chars:
                        ts = (ts << 6) | (c - 0x30)
                    arrivals.append((ts, now))
        port.write(b"QT\n")
    return arrivals


def report(
    label: str,
    arrivals: list[tuple[int, float]],
    sent: dict[int, float],
    cpu: float,
    seconds: float,
) -> None:
    late = np.array([(now - sent[ts]) * 1000 for ts, now in arrivals if ts in sent])
    print(f"{label}: {late.size} scans in {seconds:.1f} s")
    print(
        f"arrival - due (ms): mean {late.mean():.3f}  p50 {np.percentile(late, 50):.3f}  "
        f"p99 {np.percentile(late, 99):.3f}  max {late.max():.3f}"
    )
    print(f"  CPU of this process: {100 * cpu / seconds:.1f} %")


def main(seconds: float = 5.0) -> None:
    truth: list[ScanTruth] = []
    cpu0 = time.process_time()
    with PtyHost(HokuyoFake("UTM-30LX", truth=truth.append)) as host:
        arrivals = read_stream(host.path, seconds)
    sent = {t.device_ts: t.t_sent for t in truth}
    report("in-process", arrivals, sent, time.process_time() - cpu0, seconds)

    with tempfile.TemporaryDirectory() as tmp:
        truth_path = Path(tmp) / "truth.txt"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "ranger_driver",
                "fake",
                "hokuyo",
                "--model",
                "UTM-30LX",
                "--truth",
                str(truth_path),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            path = proc.stdout.readline().strip()
            cpu0 = time.process_time()
            arrivals = read_stream(path, seconds)
            cpu = time.process_time() - cpu0
        finally:
            proc.terminate()
            proc.wait(timeout=5)
        # monotonic clocks are system-wide on Linux, so the subprocess's times compare
        sent = {int(r["device_ts"]): float(r["t_sent_mono"]) for r in read_truth(str(truth_path))}
    report("subprocess", arrivals, sent, cpu, seconds)


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0)
