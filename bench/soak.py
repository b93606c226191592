"""Accelerated soak: does a days-long `log` run keep its memory flat?

Starts a fake Hokuyo whose clock (and so its mirror) runs ``--speed`` times too fast
(``ranger-driver fake hokuyo --clock-ppm``: 10x = a URG-04LX at 100 Hz, a UTM-30LX at
400 Hz) on a pty, and logs it with rotation, a rotated capture and the default fsync,

    ranger-driver log PTY --intensities --records both --rotate-size 20M --keep 3
        --capture cap.cap --duration D -o scans.log -q

sampling the logger's resident memory (VmRSS in /proc/PID/status) every ``--sample``
seconds. It prints the samples, the scans logged, and the growth after the warm-up:
the largest sample after ``--warmup`` seconds minus the first sample after it. Target:
under 5 MB over 30 minutes (``--minutes 30``, the default), so that a run of days at the
real rate, which sees the same buffers filled and emptied ten times more slowly, stays
flat. Run it on a quiet machine; a loaded one slows the logger, not its memory.

    python bench/soak.py [--minutes 30] [--model URG-04LX] [--speed 10] [--keep DIR]
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from logproc import CLI, stop, wait_for


def rss_bytes(pid: int) -> int | None:
    """VmRSS of ``pid`` (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="soak length (default 30)")
    ap.add_argument("--model", default="URG-04LX", help="the fake's model (default URG-04LX)")
    ap.add_argument("--speed", type=float, default=10.0, help="fake clock rate (default 10x)")
    ap.add_argument("--sample", type=float, default=10.0, help="RSS sample period, s")
    ap.add_argument(
        "--warmup", type=float, default=None, help="s before the baseline (default 10%% of the run)"
    )
    ap.add_argument("--keep", metavar="DIR", help="keep the parts in DIR (default: a temp dir)")
    args = ap.parse_args()
    duration = args.minutes * 60.0
    warmup = args.warmup if args.warmup is not None else max(0.1 * duration, 2 * args.sample)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="soak-"))
    work.mkdir(parents=True, exist_ok=True)
    link = work / "fake.pty"
    ppm = (args.speed - 1.0) * 1e6
    fake = subprocess.Popen(
        [*CLI, "fake", "hokuyo", "--model", args.model, "--clock-ppm", str(ppm), "--link", link],
        stdout=subprocess.PIPE,
        stderr=open(work / "fake.stderr", "wb"),
        stdin=subprocess.DEVNULL,
        text=True,
    )
    log = None
    try:
        fake.stdout.readline()
        wait_for(link.exists, 30.0, "the fake's pty")
        argv = [
            *CLI, "log", str(link), "--intensities", "--records", "both",
            "--rotate-size", "20M", "--keep", "3", "--capture", str(work / "cap.cap"),
            "--duration", str(duration), "-o", str(work / "scans.log"),
        ]  # fmt: skip
        err = open(work / "log.stderr", "wb")
        log = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stderr=err)
        t0 = time.monotonic()
        samples: list[tuple[float, int]] = []
        print(f"soak: {args.model} at {args.speed:g}x for {args.minutes:g} min, in {work}")
        print("   t/s    RSS/MB")
        while log.poll() is None:
            rss = rss_bytes(log.pid)
            if rss is not None:
                t = time.monotonic() - t0
                samples.append((t, rss))
                print(f"{t:6.0f}  {rss / 1e6:8.2f}", flush=True)
            time.sleep(args.sample)
        status = log.returncode
    finally:
        for proc in (log, fake):
            if proc is not None and proc.poll() is None:
                stop(proc, 15.0, signal.SIGINT)
    summary = (work / "log.stderr").read_text(errors="replace").strip().splitlines()
    print(f"logger exit {status}; {summary[-2] if len(summary) >= 2 else summary}")
    after = [rss for t, rss in samples if t >= warmup]
    if len(after) < 2:
        print(f"soak: too few samples after the {warmup:.0f} s warm-up")
        return 1
    growth = max(after) - after[0]
    print(
        f"RSS after warm-up ({warmup:.0f} s): {after[0] / 1e6:.2f} MB, peak {max(after) / 1e6:.2f}"
        f" MB, growth {growth / 1e6:.2f} MB over {samples[-1][0] - warmup:.0f} s"
        f" (target < 5 MB over 30 min)"
    )
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if status == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
