"""Timestamp accuracy against the fake's truth: device-clock stamps vs host arrival stamps.

Runs `ranger-driver fake hokuyo` (clock drift, random output latency, truth
side file) and `ranger-driver log` as separate processes on a real pty, then
compares every logged stamp with the true host wall time of that scan's first
returned step. Prints mean, p99 and max |error| in ms for device mode with the TM clock
calibration (the default) and without it (``--no-calibrate``), and for host mode.

    python bench/bench_timestamps.py [--seconds 130] [--warmup 10] [--ppm 100]
        [--motor-ppm 1200|0|locked] [--latency 0,8] [--model UTM-30LX] [--clock-start MS]
    python bench/bench_timestamps.py --table [--seconds 130] [--old-clock OLD/ranger_driver/clock]

``--table`` runs the same path sans-I/O in simulated time (``bench/stamp_sim.py``: the real
session, adapter, assembler and clock against the fake and its timing model) for every mirror
relation, TM1 read on the tick (the clock told so) or at once, the fake's hard latency floor
or its layered delays (``fakes/timing.py``: processing, firmware loop, transfer time by
size, host frames), with and without the logger stall patterns (six 0.3 s stops from 20 s;
a busy host): no machine load reaches those figures. It prints them on 6-digit logs
(``--time-digits 6``) and on default 3-digit ones, and the worst row against issue 25's
targets. ``--old-clock`` puts another clock's figures beside (its package folder, or an
older tree's clock.py),
and says whether the two gave every stamp bit for bit the same.

The log stores times as %.3f, so every logged stamp carries up to 0.5 ms of
rounding; the figures include it (that is what a user of the log gets).

Path floor. The logger also writes a capture; decoding its frames gives each scan's arrival
time, and the least (arrival - time the scan was complete) over the run is the path's own
minimum latency: the fake's random latency at its least where it coincides with a quick fake
host, pty and logger, 0.4-0.6 ms on a 2-core machine (a scan drawn with almost no latency
waits for the fake host to finish the revolution's work). A passive filter maps a device time to its earliest possible arrival, so that floor
is in every device stamp and no filter can see it; the bench prints the floor and the error
beyond it (|stamp - truth - floor|, still with the rounding) as well.

Motor: by default the mirror turns 1200 ppm fast, not locked to the clock crystal. That is
what real units do (a URG-04LX's polled scans are 100 or 99 device ms apart, scip.md
section 12.2; the fake reproduces that mix with motor_ppm 1200), and it makes the true scan
times sweep through every sub-millisecond fraction, so the log's rounding averages out as it
would for a user. ``locked`` (the fake's default: motor on the clock's crystal) also sweeps;
``0`` (a motor at exactly its nominal host-time speed) does not: every true time then has the
same sub-ms fraction, the rounding error is one constant for the whole run, and the figures
depend on where in a millisecond the fake happened to start.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ranger_driver.capture import CaptureReader
from ranger_driver.devices.events import DeviceFrame
from ranger_driver.devices.hokuyo.adapter import create as create_hokuyo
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


@dataclass
class StampRun:
    """One measured run: |stamp - truth| and signed errors (s, after warm-up), and the path's
    own minimum latency (s): the least delay, over the run, from the moment a scan was complete
    to the arrival time the logger gave its frame."""

    errors: np.ndarray
    signed: np.ndarray
    floor: float

    def beyond_floor(self) -> np.ndarray:
        """|stamp - truth - floor|: the error a passive filter can do anything about."""
        return np.abs(self.signed - self.floor)


def stamp_run(
    mode: str,
    seconds: float,
    warmup: float,
    *,
    model: str = "UTM-30LX",
    ppm: float = 100.0,
    motor_ppm: float | None = 1200.0,
    latency: str = "0,8",
    clock_start: int = 0,
    seed: int = 1,
    calibrate: bool = True,
    stall_at: float | None = None,
    fake_args: tuple[str, ...] = (),
) -> StampRun:
    """Run fake and logger (with a capture, for the path floor) and measure the stamps.

    ``calibrate`` False runs the logger with ``--no-calibrate`` (no TM calibration: the
    stamps then carry the path floor). ``stall_at``: that many seconds after the logger
    started, stop it six times for 0.3 s (SIGSTOP/SIGCONT, 0.3 s apart), as a loaded robot
    computer does to a process. ``fake_args`` go to the fake (its timing knobs)."""
    with tempfile.TemporaryDirectory() as tmp:
        truth, out = Path(tmp) / "truth.txt", Path(tmp) / "out.log"
        capture = Path(tmp) / "run.rdcap"
        motor = [] if motor_ppm is None else ["--motor-ppm", str(motor_ppm)]
        fake, path = _start_fake(
            [
                "--model",
                model,
                "--seed",
                str(seed),
                "--clock-ppm",
                str(ppm),
                *motor,
                "--latency-ms",
                latency,
                "--clock-start",
                str(clock_start),
                "--truth",
                str(truth),
                *fake_args,
            ]
        )
        try:
            logger = subprocess.Popen(
                [
                    *CLI,
                    "log",
                    path,
                    "--duration",
                    str(seconds),
                    "--timestamps",
                    mode,
                    "-o",
                    str(out),
                    "--capture",
                    str(capture),
                    "-q",
                    *([] if calibrate else ["--no-calibrate"]),
                ],
            )
            try:
                if stall_at is not None:
                    stall_logger(logger, stall_at)
                if logger.wait(timeout=seconds + 60) != 0:
                    raise RuntimeError(f"the logger failed (exit {logger.returncode})")
            finally:
                if logger.poll() is None:
                    logger.kill()
                    logger.wait()
        finally:
            fake.send_signal(signal.SIGTERM)
            fake.wait(timeout=10)
        signed = match_errors(out, truth, model, seed, warmup, signed=True)
        return StampRun(np.abs(signed), signed, path_floor(capture, truth, model, seed))


def stall_logger(
    logger: subprocess.Popen, after: float, count: int = 6, length: float = 0.3
) -> None:
    """The issue's stall pattern: ``after`` s from now, ``count`` stops of ``length`` s."""
    time.sleep(after)
    for _ in range(count):
        logger.send_signal(signal.SIGSTOP)
        time.sleep(length)
        logger.send_signal(signal.SIGCONT)
        time.sleep(length)


def path_floor(capture: Path, truth: Path, model: str, seed: int) -> float:
    """Least (frame arrival - time the scan was complete) over a run, in seconds.

    That is the smallest latency the filter could have seen: the fake's random latency at its
    least where it coincides with a quick fake host, pty and logger. The frames are decoded
    from the logger's capture by the same adapter, passively.
    """
    fake_model = find_model(model)
    # the scan is complete (and could be sent) this long after its step 0
    finish = (fake_model.step_d + 1) / fake_model.ares * fake_model.period
    due = {}
    for row in read_truth(str(truth)):
        if row["damaged"]:
            continue
        r, _ = scene_scan(fake_model, row["scan_index"], seed)
        values = np.asarray(r[row["first_step"] : row["last_step"] + 1], dtype=np.int64)
        due[values.tobytes()] = row["t_step0_wall"] + finish
    adapter = create_hokuyo({"model": model}, passive=True)
    started = False
    floor = math.inf
    for chunk in CaptureReader(capture):
        if chunk.direction != "r":
            continue
        t = chunk.time_ns / 1e9
        if not started:
            adapter.start(t)
            started = True
        adapter.receive_data(chunk.data, t)
        for event in adapter.next_events():
            if isinstance(event, DeviceFrame):
                sent = due.get(np.asarray(event.values, dtype=np.int64).tobytes())
                if sent is not None:
                    floor = min(floor, event.arrival - sent)
    if not math.isfinite(floor):
        raise RuntimeError(f"{capture}: no captured frame matches the truth file")
    return floor


def match_errors(
    log: Path, truth: Path, model: str, seed: int, warmup: float, *, signed: bool = False
) -> np.ndarray:
    """Pair each logged scan with the revolution it shows (by content); |errors| (or signed
    errors, stamp - truth) after warm-up."""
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
    err = (stamps - truths)[keep]
    return err if signed else np.abs(err)


def describe(errors: np.ndarray) -> str:
    ms = errors * 1000
    return (
        f"n {ms.size:5d}  mean {ms.mean():6.3f} ms  p99 {np.percentile(ms, 99):6.3f} ms"
        f"  max {ms.max():6.3f} ms"
    )


def _motor(text: str) -> float | None:
    if text == "locked":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ppm or 'locked'") from None


#: the table's mirror relations (fakes/timing.py), clock 100 ppm unless given
RELATIONS = (
    ("crystal-locked", {}, 100.0),
    ("host-locked 100 ppm", {"mirror": "host"}, 100.0),
    ("host-locked 2000 ppm", {"mirror": "host"}, 2000.0),
    ("free 1200 ppm, 50 us", {"mirror": "free", "motor_ppm": 1200.0, "jitter_us": 50.0}, 100.0),
)
#: TM1 read on the tick (the clock told so, as a model table entry would) or at once
TM_CASES = (("on tick", True), ("at once", False))
#: the fake's historic hard floor, or the layered delays of fakes/timing.py (LAYERED)
FLOORS = (("hard", False), ("layered", True))
#: the issue's targets from 10 s on: 6-digit logs mean, p99, max; default logs mean, p99 (ms)
TARGETS = {"6": (0.3, 1.0, 2.0), "3": (0.6, 1.5, None)}


def _figures(errors: np.ndarray) -> tuple[float, float, float]:
    ms = errors * 1000
    return float(ms.mean()), float(np.percentile(ms, 99)), float(ms.max())


def _cell(figures: tuple[float, float, float]) -> str:
    return "{:5.3f} {:5.3f} {:5.3f}".format(*figures)


def table(seconds: float, warmup: float, old_clock: str | None) -> None:
    """Every mirror relation x TM1 on tick / at once x hard / layered floor x logger stall
    pattern, sans-I/O (stamp_sim): mean, p99, max |stamp - truth| in ms on 6-digit logs and
    on default (3-digit) logs, the largest move of any stamp by the pattern, and the worst
    row against the issue's targets; with ``old_clock`` (a clock package folder or clock.py) its figures beside,
    and whether the two gave every stamp bit for bit the same."""
    from stamp_sim import BUSY, STALLS, load_clock, sim_run, told_on_tick

    from ranger_driver.clock import DeviceClock
    from ranger_driver.fakes.timing import LAYERED, TimingConfig

    versions = [("new", DeviceClock)] + ([("old", load_clock(old_clock))] if old_clock else [])
    patterns = (("none", {}), ("SIGSTOP x6", {"stalls": STALLS}), ("busy 0.3s/2s", {"busy": BUSY}))
    print(
        f"sans-I/O, {seconds:g} s per run ({warmup:g} s warm-up), 0-8 ms extra latency;"
        " |error| ms mean p99 max on 6-digit and on default (3-digit) logs;"
        " 'moved': largest stamp change caused by the pattern"
    )
    head = "  ".join(f"{name + ' 6-digit':>17s}  {name + ' 3-digit':>17s}" for name, _ in versions)
    same_head = "  same stamps" if old_clock else ""
    print(f"{'relation':21s} {'TM1':7s} {'floor':7s} {'pattern':12s} {head}  moved(ms){same_head}")
    worst = {name: {"6": [0.0] * 3, "3": [0.0] * 3} for name, _ in versions}
    for label, knobs, ppm in RELATIONS:
        for tm, on_tick in TM_CASES:
            for floor, layered in FLOORS:
                timing = TimingConfig(tm_on_tick=on_tick, **knobs, **(LAYERED if layered else {}))
                base = {}
                for pattern, extra in patterns:
                    cells, moved, stamps = [], [], []
                    for name, cls in versions:
                        factory = told_on_tick(cls) if on_tick else cls
                        run = sim_run(
                            timing, seconds=seconds, warmup=warmup, clock_ppm=ppm,
                            clock_factory=factory, **extra,
                        )  # fmt: skip
                        for digits in ("6", "3"):
                            figures = _figures(run.errors(int(digits)))
                            cells.append(f"{_cell(figures):>17s}")
                            w = worst[name][digits]
                            w[:] = [max(a, b) for a, b in zip(w, figures, strict=True)]
                        stamps.append(run.stamps)
                        if not extra:
                            base[name] = run
                        else:
                            shift = np.abs(run.stamps - base[name].stamps).max() * 1000
                            moved.append(f"{name} {shift:.3f}")
                    same = ""
                    if len(stamps) == 2:
                        a, b = stamps
                        equal = a.shape == b.shape and bool((a == b).all())
                        same = "  yes" if equal else "  NO"
                    print(
                        f"{label:21s} {tm:7s} {floor:7s} {pattern:12s} {'  '.join(cells)}"
                        f"  {', '.join(moved)}{same}",
                        flush=True,
                    )
    for name, _ in versions:
        for digits, limits in TARGETS.items():
            got = worst[name][digits]
            verdict = ", ".join(
                f"{what} {g:.3f} ms ({'ok' if g <= lim else 'over'} {lim:g})"
                for what, g, lim in zip(("mean", "p99", "max"), got, limits, strict=True)
                if lim is not None
            )
            print(f"worst row, {name}, {digits}-digit logs: {verdict}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=130.0)
    parser.add_argument("--warmup", type=float, default=10.0)
    parser.add_argument("--ppm", type=float, default=100.0)
    parser.add_argument(
        "--motor-ppm",
        type=_motor,
        default=1200.0,
        help="motor rate error in ppm, or 'locked' to the clock (default 1200: see above)",
    )
    parser.add_argument("--latency", default="0,8")
    parser.add_argument("--model", default="UTM-30LX")
    parser.add_argument("--clock-start", type=int, default=0)
    parser.add_argument(
        "--table",
        action="store_true",
        help="the sans-I/O table over every mirror relation, with and without logger stalls",
    )
    parser.add_argument(
        "--old-clock",
        default=None,
        metavar="CLOCK_PY",
        help="with --table: compare this clock (folder or .py)",
    )
    args = parser.parse_args()
    if args.table:
        table(args.seconds, args.warmup, args.old_clock)
        return
    motor = "locked" if args.motor_ppm is None else f"{args.motor_ppm:g} ppm"
    print(
        f"{args.model}, clock {args.ppm:g} ppm, motor {motor}, latency {args.latency} ms,"
        f" {args.seconds:g} s ({args.warmup:g} s warm-up), clock start {args.clock_start}"
    )
    for mode, calibrate, label in (
        ("device", True, "device, TM calibration"),
        ("device", False, "device, --no-calibrate"),
        ("host", True, "host"),
    ):
        run = stamp_run(
            mode,
            args.seconds,
            args.warmup,
            model=args.model,
            ppm=args.ppm,
            motor_ppm=args.motor_ppm,
            latency=args.latency,
            clock_start=args.clock_start,
            calibrate=calibrate,
        )
        print(f"  {label:24s} {describe(run.errors)}", flush=True)
        if mode == "device":
            print(
                f"  {'':24s} signed mean {run.signed.mean() * 1000:+.3f} ms; path floor"
                f" {run.floor * 1000:.3f} ms (least arrival - scan complete); beyond it:"
                f" {describe(run.beyond_floor())}",
                flush=True,
            )


if __name__ == "__main__":
    main()
