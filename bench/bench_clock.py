"""Accuracy and cost of the device-clock filter (ranger_driver.clock) on synthetic scans.

Simulates a scanner whose ms counter runs ``ppm`` fast, with uniform arrival latency, and compares
two ways of stamping each scan against the truth (host time of step 0 + minimum latency):

* device: ``DeviceClock.update(device_ts, arrival)`` (the ``--timestamps device`` mode);
* host:   the arrival time itself (``--timestamps host``).

Scenarios: the issue-7 acceptance run (100 ppm, 0-8 ms, 2 min at 40 Hz, 10 s warm-up), a
URG-04LX-like 1500 ppm at 10 Hz, a 24-bit wrap 5 s in, a +70 ms and a -70 ms host clock step at
half-way, a device reset (RS) half-way, and a mirror locked to the clock crystal (every revolution
exactly 25 device ms, so the sub-ms phase never changes), and motors without jitter whose
sub-ms phase crawls (100 ppm at 40 Hz: a tick in 10 s) or races (-1100 ppm). Step scenarios
also print how long after the event the error was last above 1.5 ms, and the figures from 3 s
after it. Then times ``update``: mean and p99 microseconds per call (target < 20 us).

``--old-clock CLOCK`` times another version of the clock (a clock/ folder or clock.py)
beside this one in the same run (alternate repeats, every call pooled): ``update()`` per call, and the block closes on its stamp path
(``Envelope._close_block``, once a device second, with the phase line's refit every fifth
one once its window is full, and every one before) and the fits in them (``PhaseLine.fit``), for the acceptance scenario and for the crystal-locked mirror (the fake's default) after
a start-up TM burst (as the logger calibrates: the path latency is then recomputed when a
block close moves the drift), and checks that both give the very same stamps and path
latencies. ``--speed-only`` skips the accuracy table.

    python bench/bench_clock.py [--seeds N] [--seconds S] [--old-clock CLOCK] [--speed-only]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from ranger_driver import clock as this_clock
from ranger_driver.clock import DeviceClock, HostSteps, WallMap

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp_sim import load_clock

WRAP = 1 << 24
T0 = 1_765_000_000.0
WARM_UP = 10.0
LIMIT_MS = 1.5


@dataclass
class Scenario:
    name: str
    hz: float = 40.0
    ppm: float = 100.0
    start_ms: float = 500_000.25
    step: float = 0.0
    reset: bool = False
    event: bool = False  # the step or reset happens half-way through the run
    locked: bool = False  # mirror on the clock's crystal: whole-ms revolutions, fixed sub-ms phase
    jitter: float = 50e-6  # motor: s.d. of each revolution's start (s)


SCENARIOS = [
    Scenario("acceptance 100 ppm 40 Hz"),
    Scenario("URG-04LX 1500 ppm 10 Hz", hz=10.0, ppm=1500.0),
    Scenario("24-bit wrap 5 s in", start_ms=WRAP - 5000.0),
    Scenario("host step +70 ms mid-run", step=0.07, event=True),
    Scenario("host step -70 ms mid-run", step=-0.07, event=True),
    Scenario("host step +70 ms, 10 Hz", hz=10.0, ppm=1500.0, step=0.07, event=True),
    Scenario("device reset mid-run", reset=True, event=True),
    Scenario("crystal-locked mirror", locked=True),
    # the sub-ms phase crawls through a tick in 10 s: the hardest case for the phase tracker
    Scenario("steady motor, slow phase", jitter=0.0),
    Scenario("steady motor, -1100 ppm", ppm=-1100.0, jitter=0.0),
]


def simulate(sc: Scenario, seconds: float, seed: int) -> tuple[np.ndarray, ...]:
    """(true seconds, raw device ts, arrival, truth) for one run."""
    event_at = seconds / 2
    rng = np.random.default_rng(seed)
    n = int(seconds * sc.hz)
    if sc.locked:
        rel = np.arange(n) / sc.hz / (1 + sc.ppm * 1e-6)
    else:
        rel = np.arange(n) / sc.hz + rng.normal(0.0, sc.jitter, n)
    dev_ms = sc.start_ms + rel * 1000.0 * (1 + sc.ppm * 1e-6)
    if sc.reset and sc.event:
        after = rel >= event_at
        dev_ms[after] = 30.0 + (rel[after] - event_at) * 1000.0 * (1 + sc.ppm * 1e-6)
    raw = np.floor(dev_ms).astype(np.int64) % WRAP
    # arrivals on the monotonic clock; the wall clock steps apart (seen by HostSteps)
    arrival = T0 + rel + rng.uniform(0.0, 0.008, n)
    wall_step = np.zeros(n)
    truth = T0 + rel
    if sc.step and sc.event:
        wall_step = np.where(arrival - T0 >= event_at, sc.step, 0.0)
        truth = truth + np.where(rel >= event_at, sc.step, 0.0)
    return rel, raw, arrival, truth, wall_step


def run_filter(raw: np.ndarray, arrival: np.ndarray, wall_step: np.ndarray) -> np.ndarray:
    """Wall-time stamps: the filter on monotonic arrivals plus the sampled host clock steps."""
    update = DeviceClock().update
    samples = np.round(wall_step * 1e9).astype(np.int64).tolist()
    steps, wall = HostSteps(samples[0]), WallMap()
    out = []
    for r, a, w in zip(raw.tolist(), arrival.tolist(), samples, strict=True):
        seen = steps.steps
        step = steps.observe(w, round(a * 1e9))
        if steps.steps != seen:
            wall.set(step / 1e9, steps.since_ns / 1e9)
        out.append(wall(update(r, a)))
    return np.array(out)


def figures(err_ms: np.ndarray) -> tuple[float, float, float]:
    a = np.abs(err_ms)
    return float(a.mean()), float(np.percentile(a, 99)), float(a.max())


def accuracy(seconds: float, seeds: int) -> None:
    print(f"accuracy: |stamp - truth| in ms after {WARM_UP:.0f} s warm-up, {seeds} seed(s) pooled")
    print(f"{'scenario':<28} {'mode':<7} {'mean':>7} {'p99':>7} {'max':>8}  notes")
    for sc in SCENARIOS:
        dev_err, host_err, tail_err, recoveries = [], [], [], []
        for seed in range(seeds):
            rel, raw, arrival, truth, wall_step = simulate(sc, seconds, seed)
            keep = rel >= WARM_UP
            err = (run_filter(raw, arrival, wall_step) - truth) * 1e3
            dev_err.append(err[keep])
            host_err.append(((arrival + wall_step - truth) * 1e3)[keep])
            if sc.event:
                event_at = seconds / 2
                bad = np.nonzero((np.abs(err) > LIMIT_MS) & (rel >= event_at))[0]
                recoveries.append(rel[bad[-1]] - event_at if len(bad) else 0.0)
                tail_err.append(err[rel >= event_at + 3.0])
        dev = figures(np.concatenate(dev_err))
        host = figures(np.concatenate(host_err))
        note = ""
        if recoveries:
            tail = figures(np.concatenate(tail_err))
            note = (
                f"last >{LIMIT_MS} ms at +{max(recoveries):.2f} s; from +3 s: "
                f"mean {tail[0]:.3f} p99 {tail[1]:.3f} max {tail[2]:.3f}"
            )
        print(f"{sc.name:<28} {'device':<7} {dev[0]:7.3f} {dev[1]:7.3f} {dev[2]:8.3f}  {note}")
        print(f"{'':<28} {'host':<7} {host[0]:7.3f} {host[1]:7.3f} {host[2]:8.3f}")


def speed(seconds: float, repeats: int = 5) -> None:
    """Per-call cost of update(): best of ``repeats`` runs, since other load only adds time."""
    _, raw, arrival, _, _ = simulate(SCENARIOS[0], seconds, 0)
    pairs = list(zip(raw.tolist(), arrival.tolist(), strict=True))
    clock_ns = time.perf_counter_ns
    best: np.ndarray | None = None
    loop_us = []
    for _ in range(repeats):
        update = DeviceClock().update
        per_call = np.empty(len(pairs))
        for i, (r, a) in enumerate(pairs):
            t = clock_ns()
            update(r, a)
            per_call[i] = clock_ns() - t
        per_call /= 1e3
        if best is None or per_call.mean() < best.mean():
            best = per_call
        update = DeviceClock().update
        start = time.perf_counter()
        for r, a in pairs:
            update(r, a)
        loop_us.append((time.perf_counter() - start) / len(pairs) * 1e6)
    assert best is not None
    print(
        f"\nupdate() cost, {len(pairs)} calls, best of {repeats}: mean {best.mean():.1f} us, "
        f"median {np.median(best):.1f} us, p99 {np.percentile(best, 99):.1f} us (the once-a-second"
        f" drift refit), max {best.max():.1f} us; plain loop {min(loop_us):.1f} us/update "
        "(target < 20)"
    )


def tm_burst(sc: Scenario, n: int = 10) -> list[tuple[int, float, float]]:
    """A start-up TM1 burst for ``sc``: (counter read, sent, received), 12 ms apart, 0.2 s
    before the first scan, each read 0.3 ms after its request."""
    burst = []
    for j in range(n):
        sent = T0 - 0.2 + 0.012 * j
        ms = sc.start_ms + (sent + 3e-4 - T0) * 1000.0 * (1 + sc.ppm * 1e-6)
        burst.append((int(ms) % WRAP, sent, sent + 6e-4 + 4e-4 * (j % 3)))
    return burst


def _timed_calls(
    module: ModuleType, pairs: list[tuple[int, float]], burst: list[tuple[int, float, float]]
) -> tuple[list, list, list, list]:
    """(stamps and path latencies, update() ns per call, block close ns per close, phase line
    fit ns per fit) of one run of ``module``, after the TM readings ``burst``."""
    closes: list[int] = []
    fits: list[int] = []
    envelope = module.Envelope
    close = envelope._close_block
    line = sys.modules[sys.modules[envelope.__module__].PhaseFit.__module__].PhaseLine
    fit = line.fit
    clock_ns = time.perf_counter_ns

    def timed_close(self: object, tau: float) -> None:
        t = clock_ns()
        close(self, tau)
        closes.append(clock_ns() - t)

    def timed_fit(self: object) -> None:
        t = clock_ns()
        fit(self)
        fits.append(clock_ns() - t)

    envelope._close_block = timed_close
    line.fit = timed_fit
    try:
        clock = module.DeviceClock()
        for reading in burst:
            clock.add_calibration(*reading)
        update = clock.update
        stamps, calls = [], []
        for r, a in pairs:
            t = clock_ns()
            stamp = update(r, a)
            calls.append(clock_ns() - t)
            stamps.append((stamp, clock.path_latency))
    finally:
        envelope._close_block = close
        line.fit = fit
    return stamps, calls, closes, fits


def _us(ns: list[int]) -> str:
    a = np.array(ns) / 1e3
    return (
        f"median {np.median(a):7.1f}  p99 {np.percentile(a, 99):7.1f}  "
        f"max {a.max():7.0f} us  ({len(a)})"
    )


def compare_speed(old_path: str, seconds: float, repeats: int = 3) -> None:
    """update() and its block closes, this clock.py against ``old_path``, in one run."""
    old = sys.modules[load_clock(old_path).__module__]
    versions = (("new", this_clock), ("old", old))
    print(f"\nthis clock.py (new) against {old_path} (old), {repeats} alternate repeats pooled")
    locked = next(s for s in SCENARIOS if s.locked)
    for sc, burst in ((SCENARIOS[0], []), (locked, tm_burst(locked))):
        _, raw, arrival, _, _ = simulate(sc, seconds, 0)
        pairs = list(zip(raw.tolist(), arrival.tolist(), strict=True))
        calls: dict[str, list[int]] = {name: [] for name, _ in versions}
        closes: dict[str, list[int]] = {name: [] for name, _ in versions}
        fits: dict[str, list[int]] = {name: [] for name, _ in versions}
        stamps: dict[str, list[float]] = {}
        for _ in range(repeats):
            for name, module in versions:
                got, per_call, per_close, per_fit = _timed_calls(module, pairs, burst)
                calls[name] += per_call
                closes[name] += per_close
                fits[name] += per_fit
                stamps[name] = got
        same = "identical" if stamps["new"] == stamps["old"] else "DIFFERENT"
        tm = f", after a TM burst (path latency {stamps['new'][-1][1]:.6f} s)" if burst else ""
        print(f"{sc.name}{tm}, {len(pairs)} stamps: new and old stamps {same}")
        for name, _ in versions:
            print(f"  {name}  update()       {_us(calls[name])}")
            print(f"  {name}  _close_block   {_us(closes[name])}")
            print(f"  {name}  PhaseLine.fit  {_us(fits[name])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="runs per scenario (default 5)")
    parser.add_argument("--seconds", type=float, default=120.0, help="run length (default 120)")
    parser.add_argument(
        "--old-clock", metavar="CLOCK", help="time this clock (folder or .py) beside"
    )
    parser.add_argument("--speed-only", action="store_true", help="no accuracy table")
    args = parser.parse_args()
    if args.seconds < 30.0 or args.seeds < 1:
        parser.error("need --seconds >= 30 (warm-up, then events half-way) and --seeds >= 1")
    if not args.speed_only:
        accuracy(args.seconds, args.seeds)
    speed(args.seconds)
    if args.old_clock:
        compare_speed(args.old_clock, args.seconds)


if __name__ == "__main__":
    main()
