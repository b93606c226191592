"""What a live scan costs when the caches are cold, and the floor of any Python logger.

A live logger sleeps ~25 ms between scans. On some machines (virtual ones especially) the
caches do not survive that: the same work costs several times more after a gap than back
to back. Then a scan's cost is set by how much memory it touches (data bytes, and distinct
code: every numpy call goes through a lot of it) more than by its instructions, and warm
micro-benchmarks mislead. This prints both facts for the machine it runs on:

1. **Cold penalty.** Two fixed workloads, timed back to back, after a 5 ms busy wait and
   after a 25 ms sleep (medians of 200 runs each): ``calls`` is 40 small numpy calls on
   100-byte slices, ``data`` a few whole-array steps over an ME reply's 20 KB. If the
   busy wait costs as much as the sleep, it is not the CPU's idle states.
2. **The floor** (``--live``): against the fake UTM-30LX (40 Hz ME with intensities), in
   alternating rounds, the CPU share of the C logger (bench/live_logger.c), of
   bench/relay_logger.py (Python that polls, reads and writes each reply twice, decoding
   nothing) and of ``ranger-driver log``; their ratios to the C logger. Issue 29's live
   target (ours <= 0.8x C) can only be met if the relay is well below it.

    python bench/bench_cold.py [--live] [--rounds 3] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live import Fake, build_c, ours, theirs
from logproc import run_command

RELAY = Path(__file__).resolve().parent / "relay_logger.py"
REPLY_BYTES = 20_000  # a UTM-30LX ME reply with intensities, 1081 steps


def workloads() -> dict[str, Callable[[], object]]:
    rng = np.random.default_rng(1)
    reply = rng.integers(0x30, 0x70, REPLY_BYTES, dtype=np.uint8).tobytes()
    out = np.empty(REPLY_BYTES // 3, np.int64)
    same = bytes(range(256))

    def calls() -> int:
        return sum(int(np.frombuffer(reply, np.uint8, 100, 10 * i).sum()) for i in range(40))

    def data() -> bytes:
        np.copyto(out, np.frombuffer(reply, np.uint8, 3 * out.size).reshape(-1, 3)[:, 0])
        return reply.translate(same)

    return {"calls": calls, "data": data}


def timed(work: Callable[[], object], gap: float, busy: bool, runs: int = 200) -> float:
    """Median µs of ``work`` after each ``gap`` s (busy-waited or slept)."""
    clock = time.perf_counter_ns
    got = []
    for _ in range(runs):
        if gap and busy:
            end = time.perf_counter() + gap
            while time.perf_counter() < end:
                pass
        elif gap:
            time.sleep(gap)
        t0 = clock()
        work()
        got.append(clock() - t0)
    return statistics.median(got) / 1e3


def cold_penalty() -> None:
    print("cold penalty: median us of a fixed workload (200 runs each)")
    print(f"  {'workload':<8} {'back to back':>12} {'5 ms busy':>10} {'25 ms sleep':>12}")
    for name, work in workloads().items():
        hot = timed(work, 0.0, False)
        busy = timed(work, 0.005, True)
        slept = timed(work, 0.025, False)
        print(f"  {name:<8} {hot:12.1f} {busy:10.1f} {slept:12.1f}   "
              f"(x{busy / hot:.1f} busy, x{slept / hot:.1f} slept)")  # fmt: skip


def relay(exe: Path, port: str, work: Path, duration: float, tag: str):
    out, lat = work / f"relay-{tag}.log", work / f"relay-{tag}.lat"
    cmd = [sys.executable, str(RELAY), port, str(out), str(lat), str(duration)]
    return run_command(cmd, out)


def floor(work: Path, rounds: int, duration: float) -> None:
    exe = build_c(work)
    fake = Fake(work, "UTM-30LX")
    got: dict[str, list[float]] = {"C": [], "relay": [], "ours": []}
    try:
        for k in range(rounds):
            names = list(got)
            names = names[k % 3 :] + names[: k % 3]  # rotate which one goes first
            for name in names:
                if name == "C":
                    run, _ = theirs(exe, fake.path, work, duration, str(k))
                elif name == "relay":
                    run = relay(exe, fake.path, work, duration, str(k))
                else:
                    run, _ = ours(fake.path, work, duration, str(k))
                cpu = run.steady_percent if run.steady_percent is not None else float("nan")
                got[name].append(cpu)
                print(
                    f"  round {k + 1} {name:<5} CPU {cpu:6.2f} % of a core (exit {run.returncode})"
                )
    finally:
        fake.stop()
    med = {name: statistics.median(v) for name, v in got.items()}
    print(f"medians over {rounds} rounds of {duration:g} s (UTM-30LX, 40 Hz ME):")
    for name, cpu in med.items():
        print(f"  {name:<5} CPU {cpu:6.2f} %   {cpu / med['C']:.2f} x C")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--live", action="store_true", help="also the live floor against the fake")
    ap.add_argument("--rounds", type=int, default=3, help="alternating live rounds (default 3)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per live run")
    args = ap.parse_args()
    print(f"(load average at the start: {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)")
    cold_penalty()
    if args.live:
        work = Path(tempfile.mkdtemp(prefix="bench_cold."))
        try:
            floor(work, args.rounds, args.duration)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"(load average at the end: {load} (1, 5, 15 min))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
