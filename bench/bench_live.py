"""Live logging cost: CPU of the driver process and read-to-written latency per scan.

Starts the fake UTM-30LX (``ranger-driver fake hokuyo --model UTM-30LX --link PTY``,
real 40 Hz, ME with intensities) and, against it,

    ranger-driver log PTY --intensities --records stamped --duration 60 -o OUT

both as subprocesses. It reports the log process's CPU (not the fake's): over the whole
run from its rusage (start-up imports included) and in steady state from
/proc/PID/stat samples taken once a second after the first scan was written; and the
latency from the arrival of the read that completed a reply to the moment its lines
were written (p50, p99, max). The latency comes from the log process itself: with
``RANGER_DRIVER_LATENCY_LOG=FILE`` in its environment it appends "ARRIVAL WRITTEN" per
scan to FILE (off by default). Targets: < 2 % of one core, p99 < 2 ms.

    /work/venv/bin/python bench/bench_live.py [--duration 60]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CLI = [sys.executable, "-m", "ranger_driver"]
TICK = os.sysconf("SC_CLK_TCK")


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            sys.exit(f"bench_live: timed out waiting for {what}")
        time.sleep(0.05)  # polling a condition with a deadline


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of ``pid`` from /proc (None once it is gone)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return (int(fields[11]) + int(fields[12])) / TICK  # fields 14, 15 of the man page


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of logging")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the files")
    args = ap.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_live."))
    work.mkdir(parents=True, exist_ok=True)
    link, out, lat = work / "utm.pty", work / "live.log", work / "latency.txt"
    fake = subprocess.Popen(
        [*CLI, "fake", "hokuyo", "--model", "UTM-30LX", "--link", str(link)],
        stdout=subprocess.DEVNULL,
        stderr=open(work / "fake.stderr", "wb"),  # noqa: SIM115 - lives as long as the fake
        stdin=subprocess.DEVNULL,
    )
    try:
        wait_for(link.exists, 30.0, f"the fake's pty link {link}")
        env = dict(os.environ, RANGER_DRIVER_LATENCY_LOG=str(lat))
        argv = [*CLI, "log", str(link), "--intensities", "--records", "stamped"]
        argv += ["--duration", str(args.duration), "-o", str(out), "-q"]
        t0 = time.monotonic()
        log = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL)
        ended: list = []  # (status, rusage) once reaped; wait4 keeps the child's rusage

        def running() -> bool:
            if not ended:
                pid, status, usage = os.wait4(log.pid, os.WNOHANG)
                if pid:
                    ended.append((status, usage))
            return not ended

        wait_for(
            lambda: (out.exists() and out.stat().st_size > 4096) or not running(),
            30.0,
            "the first scan",
        )
        # steady state: from the first scan on, one sample a second while it runs
        samples: list[tuple[float, float]] = []
        while running():
            c = cpu_seconds(log.pid)
            if c is not None:
                samples.append((time.monotonic(), c))
            time.sleep(1.0)
        wall = time.monotonic() - t0
        status, usage = ended[0]
        log.returncode = os.waitstatus_to_exitcode(status)
    finally:
        fake.send_signal(signal.SIGTERM)
        try:
            fake.wait(10)
        except subprocess.TimeoutExpired:
            fake.kill()
            fake.wait()
    if log.returncode != 0:
        print(f"log exited with status {log.returncode}")
    pairs = np.loadtxt(lat, ndmin=2) if lat.exists() and lat.stat().st_size else np.zeros((0, 2))
    lines = sum(1 for _ in open(out, "rb")) if out.exists() else 0
    print(
        f"log: {len(pairs)} scans, {lines} lines, {out.stat().st_size / 1e6:.1f} MB in {wall:.1f} s"
    )
    cpu = usage.ru_utime + usage.ru_stime
    print(
        f"driver CPU, whole run: {cpu:.2f} s in {wall:.1f} s = {100 * cpu / wall:.2f} % of one"
        f" core (user {usage.ru_utime:.2f} s, sys {usage.ru_stime:.2f} s, start-up included)"
    )
    if len(samples) >= 2:
        (ta, ca), (tb, cb) = samples[0], samples[-1]
        print(
            f"driver CPU, steady state: {cb - ca:.2f} s in {tb - ta:.1f} s = "
            f"{100 * (cb - ca) / (tb - ta):.2f} % of one core (target < 2 %)"
        )
    if len(pairs):
        ms = (pairs[:, 1] - pairs[:, 0]) * 1e3
        p50, p99 = np.percentile(ms, [50, 99])
        print(
            f"latency, reply read -> lines written: p50 {p50:.3f} ms, p99 {p99:.3f} ms, "
            f"max {ms.max():.3f} ms (target p99 < 2 ms)"
        )
        rate = (len(pairs) - 1) / (pairs[-1, 0] - pairs[0, 0]) if len(pairs) > 1 else 0.0
        print(f"scan rate seen: {rate:.2f} Hz")
    print(f"(load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
