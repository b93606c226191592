"""Benchmark: Player ranger log lines per second, millimetre fast path vs naive '%.3f'.

Formats 1081-value scans (a UTM-30LX scan) of whole-millimetre ranges as 1:1 lines, and
as 1:2 lines with geometry and config, through ``LogWriter.format_scan`` (the same code
``write_scan`` uses, minus the write syscall), then once more with the values formatted
one by one with ``'%.3f'`` (only the range formatting differs; header, count and stamped
tail are built the same way in both). A last row times ``write_scan`` into a real file with the
default per-line flush. One process, medians over several rounds.

Run: /work/venv/bin/python bench/bench_writer.py [--rounds N] [--lines N]
Target: >= 25,000 1:1 lines/s on one core and >= 5x the naive path.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np

from ranger_driver import logformat
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan, Size

N_VALUES = 1081


def _scans(n: int, seed: int = 1) -> list[Scan]:
    rng = np.random.default_rng(seed)
    mm = rng.integers(20, 30000, size=(n, N_VALUES))
    return [Scan(timestamp=1.7e9 + i * 0.025, ranges=mm[i] / 1000.0, seq=i) for i in range(n)]


def _once(fn: Callable[[], int]) -> float:
    start = time.perf_counter()
    lines = fn()
    return lines / (time.perf_counter() - start)


def _rate(fn: Callable[[], int], rounds: int) -> float:
    fn()  # warm-up round, not counted: caches, allocator, CPU clock
    return statistics.median(_once(fn) for _ in range(rounds))


def _fast_vs_naive(fn: Callable[[], int], naive: Any, rounds: int) -> tuple[float, float]:
    """Rounds alternate fast and naive so drift in machine load hits both alike."""
    fn()
    fast, slow = [], []
    for _ in range(rounds):
        fast.append(_once(fn))
        with naive:
            slow.append(_once(fn))
    return statistics.median(fast), statistics.median(slow)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--lines", type=int, default=2000, help="scans per round")
    args = parser.parse_args()

    scans = _scans(args.lines)
    geometry = Geometry.single_element(Pose(0.1, 0.0, 0.2, 0.0, 0.0, 0.0), Size(0.06, 0.06, 0.09))
    config = RangerConfig(-2.3562, 2.3562, 0.004363, 0.023, 30.0, 0.001, 40.0)

    with tempfile.TemporaryDirectory() as tmp:
        writer = LogWriter(Path(tmp) / "fmt.log")

        def plain() -> int:
            for s in scans:
                writer.format_scan(s, "plain")
            return len(scans)

        def stamped() -> int:
            for s in scans:
                writer.format_scan(s, "stamped", geometry, config)
            return len(scans)

        # Same code path with the table formatting swapped for per-value '%.3f'.
        naive = mock.patch.object(logformat, "format_ranges", logformat.format_values_naive)

        rows = []
        for name, fn in (("1:1 plain", plain), ("1:2 stamped+geom+config", stamped)):
            fast, slow = _fast_vs_naive(fn, naive, args.rounds)
            rows.append((name, fast, slow))
        writer.close()

        with LogWriter(Path(tmp) / "write.log") as file_writer:

            def to_file() -> int:
                for s in scans:
                    file_writer.write_scan(s, "plain")
                return len(scans)

            file_rate = _rate(to_file, args.rounds)

    print(f"{N_VALUES}-value scans, {args.lines} per round, median of {args.rounds} rounds")
    print(f"{'record':<26}{'fast lines/s':>14}{'naive lines/s':>15}{'ratio':>8}")
    for name, fast, slow in rows:
        print(f"{name:<26}{fast:>14,.0f}{slow:>15,.0f}{fast / slow:>7.1f}x")
    print(f"{'1:1 write_scan to file':<26}{file_rate:>14,.0f}   (flush per line)")
    fast_plain, slow_plain = rows[0][1], rows[0][2]
    ok = fast_plain >= 25_000 and fast_plain >= 5 * slow_plain
    print(f"target >= 25,000 lines/s and >= 5x naive for 1:1: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
