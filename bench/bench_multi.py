"""Live logging of two devices into one log, against one: the logger's CPU.

Starts two fake UTM-30LX (``ranger-driver fake hokuyo --model UTM-30LX``, real 40 Hz
each, on their own ptys) and runs, alternately for ``--rounds`` rounds of
``--duration`` seconds each,

    ranger-driver log PTY1      --intensities --records stamped --duration D -o ONE -q
    ranger-driver log PTY1 PTY2 --intensities --records stamped --duration D -o TWO -q

and reports the logger process's steady-state CPU of each (all its threads, from
/proc/PID/task/*/schedstat sampled once a second after its first scans, as
``bench_live.py`` does; the fakes' CPU is not counted), the scans each logged, then the
medians and their ratio. Target: two devices <= 2.2 x one. For the two-device runs it
also samples the logger's main thread alone: in a run of several devices that thread only
waits for the device threads and ticks the merge clock (20 Hz), so its CPU is what the
thread-per-device machinery costs beside the sessions themselves.

Why a thread per device and not one selector loop over all ports: the two-device run
costs two one-device sessions plus the merge; what a selector loop could save is at
most the part of the ratio above 2.0 (the threads' own cost: their wake-ups, the shared
lock, the merge clock's 20 Hz tick), which this benchmark prints as "above 2 x one".
A selector loop would also have to re-do in one place every session's timeouts,
reconnect back-off (sleeping) and watchdog, which the thread per device reuses as they
are; one unplugged device sleeping in its back-off never delays another.

    python bench/bench_multi.py [--rounds 3] [--duration 20] [--keep DIR]

Other programs on the machine disturb the figures: alternating rounds and medians
spread what remains over both runs alike.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live import Fake
from logproc import run_log

MODEL = "UTM-30LX"


def _scans(log: Path) -> int:
    try:
        return log.read_bytes().count(b" 001 002 ")  # stamped ranges records, any index
    except FileNotFoundError:
        return 0


def _logger_pid(out: Path) -> int | None:
    """The pid of the ``ranger-driver log ... -o OUT`` process (None while there is none)."""
    needle = str(out).encode()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if needle in argv and b"log" in argv:
                return int(entry)
    return None


class MainThread:
    """Samples the CPU of the logger's main thread (its pid's own task) once a second
    from the first scans on; ``percent`` over the samples taken."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.samples: list[tuple[float, float]] = []
        self.thread = threading.Thread(target=self._sample, daemon=True)
        self.thread.start()

    def _sample(self) -> None:
        pid = None
        while pid is None or not (self.out.exists() and self.out.stat().st_size > 4096):
            pid = _logger_pid(self.out)
            time.sleep(0.05)  # polling for the logger to start
        while True:
            try:
                ns = int(Path(f"/proc/{pid}/task/{pid}/schedstat").read_text().split()[0])
            except (OSError, ValueError, IndexError):
                return
            self.samples.append((time.monotonic(), ns / 1e9))
            time.sleep(1.0)  # one sample a second, as logproc samples the whole process

    @property
    def percent(self) -> float:
        self.thread.join(5.0)
        if len(self.samples) < 2:
            return float("nan")
        (ta, ca), (tb, cb) = self.samples[0], self.samples[-1]
        return 100.0 * (cb - ca) / (tb - ta)


def one_run(ports: list[str], out: Path, duration: float) -> tuple[float, int, int, float]:
    argv = [*ports, "--intensities", "--records", "stamped"]
    argv += ["--duration", str(duration), "-o", str(out), "-q"]
    main = MainThread(out) if len(ports) > 1 else None
    run = run_log(argv, out)
    cpu = run.steady_percent if run.steady_percent is not None else float("nan")
    return cpu, _scans(out), run.returncode, main.percent if main else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the files")
    args = ap.parse_args()
    print(f"(load average at the start: {os.getloadavg()[0]:.2f})")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_multi."))
    fakes = []
    got: dict[str, list[float]] = {"one": [], "two": []}
    mains: list[float] = []
    try:
        for k in range(2):
            folder = work / f"fake{k}"
            folder.mkdir(parents=True, exist_ok=True)
            fakes.append(Fake(folder, MODEL))
        ports = {"one": [fakes[0].path], "two": [f.path for f in fakes]}
        for k in range(args.rounds):
            print(f"round {k + 1}/{args.rounds}")
            for name in ("one", "two") if k % 2 == 0 else ("two", "one"):
                out = work / f"{name}-{k}.log"
                cpu, scans, code, main = one_run(ports[name], out, args.duration)
                extra = f", main thread {main:.2f} %" if name == "two" else ""
                print(f"  {name}: CPU {cpu:6.2f} % of a core ({scans} scans, exit {code}{extra})")
                got[name].append(cpu)
                if name == "two":
                    mains.append(main)
    finally:
        for fake in fakes:
            fake.stop()
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    one, two = (statistics.median(got[n]) for n in ("one", "two"))
    print(f"medians over {args.rounds} rounds of {args.duration:g} s ({MODEL}, 40 Hz ME each):")
    print(f"  one device  CPU {one:6.2f} % of a core")
    print(f"  two devices CPU {two:6.2f} % of a core"
          f" (its main thread, the merge tick: {statistics.median(mains):.2f} %)")  # fmt: skip
    print(f"ratio two / one: {two / one:.2f} (target <= 2.20);"
          f" above 2 x one: {two - 2 * one:+.2f} % of a core")  # fmt: skip
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"(load average at the end: {load} (1, 5, 15 min) on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
