"""Timestamp accuracy against the fake's truth: device-clock stamps vs host arrival stamps.

Runs `ranger-driver fake hokuyo` (clock drift, random output latency, truth
side file) and `ranger-driver log` as separate processes on a real pty, then
compares every logged stamp with the true host wall time of that scan's first
returned step. Prints mean, p99 and max |error| in ms for each mode.

    python bench/bench_timestamps.py [--seconds 130] [--warmup 10] [--ppm 100]
        [--latency 0,8] [--model UTM-30LX] [--clock-start MS]

The log stores times as %.3f, so every logged stamp carries up to 0.5 ms of
rounding; the figures include it (that is what a user of the log gets).
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ranger_driver.fakes.hokuyo import find_model, read_truth
from ranger_driver.fakes.scene import scene_scan
from ranger_driver.logreader import RangesRecord, iter_records

CLI = [sys.executable, "-m", "ranger_driver"]


def _start_fake(args: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([*CLI, "fake", "hokuyo", *args], stdout=subprocess.PIPE)
    line = b""
    deadline = time.monotonic() + 20
    while not line.endswith(b"\n"):
        ready, _, _ = select.select([proc.stdout], [], [], max(deadline - time.monotonic(), 0))
        if not ready:
            proc.kill()
            raise RuntimeError("fake gave no pty path")
        line += os.read(proc.stdout.fileno(), 1)
    return proc, line.decode().strip()


def stamp_errors(
    mode: str,
    seconds: float,
    warmup: float,
    *,
    model: str = "UTM-30LX",
    ppm: float = 100.0,
    motor_ppm: float = 0.0,
    latency: str = "0,8",
    clock_start: int = 0,
    seed: int = 1,
) -> np.ndarray:
    """|logged stamp - truth| in seconds for each scan logged after ``warmup`` seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        truth, out = Path(tmp) / "truth.txt", Path(tmp) / "out.log"
        fake, path = _start_fake(
            ["--model", model, "--seed", str(seed), "--clock-ppm", str(ppm),
             "--motor-ppm", str(motor_ppm),
             "--latency-ms", latency, "--clock-start", str(clock_start), "--truth", str(truth)]
        )
        try:
            subprocess.run(
                [*CLI, "log", path, "--duration", str(seconds), "--timestamps", mode,
                 "-o", str(out), "-q"],
                check=True, timeout=seconds + 60,
            )
        finally:
            fake.send_signal(signal.SIGTERM)
            fake.wait(timeout=10)
        return match_errors(out, truth, model, seed, warmup)


def match_errors(log: Path, truth: Path, model: str, seed: int, warmup: float) -> np.ndarray:
    """Pair each logged scan with the revolution it shows (by content); errors after warm-up."""
    fake_model = find_model(model)
    by_content = {}
    for row in read_truth(str(truth)):
        if row["damaged"]:
            continue
        r, _ = scene_scan(fake_model, row["scan_index"], seed)
        values = r[row["first_step"] : row["last_step"] + 1] / 1000.0
        by_content[values.tobytes()] = row["t_first_wall"]
    pairs = []
    for rec in iter_records(log):
        if isinstance(rec, RangesRecord):
            truth_time = by_content.get(np.asarray(rec.ranges).tobytes())
            if truth_time is None:
                raise RuntimeError(f"logged scan at line {rec.line} matches nothing the fake sent")
            pairs.append((rec.timestamp, truth_time))
    stamps, truths = np.array(pairs).T
    keep = stamps - stamps[0] >= warmup
    return np.abs(stamps - truths)[keep]


def describe(errors: np.ndarray) -> str:
    ms = errors * 1000
    return (
        f"n {ms.size:5d}  mean {ms.mean():6.3f} ms  p99 {np.percentile(ms, 99):6.3f} ms"
        f"  max {ms.max():6.3f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=130.0)
    parser.add_argument("--warmup", type=float, default=10.0)
    parser.add_argument("--ppm", type=float, default=100.0)
    parser.add_argument(
        "--motor-ppm", type=float, default=0.0,
        help="motor rate error; a real unit's motor is not locked to its clock (default 0)",
    )
    parser.add_argument("--latency", default="0,8")
    parser.add_argument("--model", default="UTM-30LX")
    parser.add_argument("--clock-start", type=int, default=0)
    args = parser.parse_args()
    print(
        f"{args.model}, clock {args.ppm:g} ppm, motor {args.motor_ppm:g} ppm, latency {args.latency} ms, {args.seconds:g} s"
        f" ({args.warmup:g} s warm-up), clock start {args.clock_start}"
    )
    for mode in ("device", "host"):
        errors = stamp_errors(
            mode, args.seconds, args.warmup, model=args.model, ppm=args.ppm,
            motor_ppm=args.motor_ppm,
            latency=args.latency, clock_start=args.clock_start,
        )
        print(f"  {mode:6s} {describe(errors)}")


if __name__ == "__main__":
    main()
