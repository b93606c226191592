"""Live logging cost: CPU of the driver process and read-to-written latency per scan.

Starts the fake UTM-30LX (``ranger-driver fake hokuyo --model UTM-30LX --link PTY``,
real 40 Hz, ME with intensities) and, against it,

    ranger-driver log PTY --intensities --records stamped --duration 60 -o OUT

both as subprocesses. It reports the log process's CPU (not the fake's): over the whole
run from its rusage (start-up imports included) and in steady state from
/proc/PID/task/*/schedstat samples (ns) taken once a second after the first scan was written; and the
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
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from logproc import CLI, run_log, wait_for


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
        stderr=open(work / "fake.stderr", "wb"),
        stdin=subprocess.DEVNULL,
    )
    try:
        wait_for(link.exists, 30.0, f"the fake's pty link {link}")
        env = dict(os.environ, RANGER_DRIVER_LATENCY_LOG=str(lat))
        argv = [str(link), "--intensities", "--records", "stamped"]
        argv += ["--duration", str(args.duration), "-o", str(out), "-q"]
        run = run_log(argv, out, env=env)
    finally:
        fake.send_signal(signal.SIGTERM)
        try:
            fake.wait(10)
        except subprocess.TimeoutExpired:
            fake.kill()
            fake.wait()
    if run.returncode != 0:
        print(f"log exited with status {run.returncode}")
    pairs = np.loadtxt(lat, ndmin=2) if lat.exists() and lat.stat().st_size else np.zeros((0, 2))
    lines = sum(1 for _ in open(out, "rb")) if out.exists() else 0
    wall = run.wall
    print(
        f"log: {len(pairs)} scans, {lines} lines, {out.stat().st_size / 1e6:.1f} MB in {wall:.1f} s"
    )
    print(
        f"driver CPU, whole run: {run.cpu:.2f} s in {wall:.1f} s = {100 * run.cpu / wall:.2f} % of"
        f" one core (user {run.user:.2f} s, sys {run.sys:.2f} s, start-up included)"
    )
    if run.steady_percent is not None:
        print(
            f"driver CPU, steady state: {run.steady_percent:.2f} % of one core over"
            f" {run.steady_span:.1f} s (target < 2 %)"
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
