"""Per-scan CPU of the live path, stage by stage: a recorded UTM-30LX ME run fed through
adapter -> assembler -> writer, offline, in microseconds per scan.

First a short live run is recorded (the fake UTM-30LX at its real 40 Hz, ``ranger-driver
log --intensities --capture``), unless ``--capture FILE`` names one. Its device->host
chunks are then fed, as the live run read them and paced as it was (a sleep until each
chunk's recorded time: a process woken 40 times a second works with cold caches, which a
tight loop would hide), through the objects a replay builds: the passive Hokuyo adapter,
the scan assembler, and a log writer of ``--records stamped`` lines on a file with the
live run's default ``--fsync 1``. Each stage is timed around its own call, per scan:

- ``decode``: ``adapter.receive_data`` + ``next_events`` (SCIP framing, checksums, values)
- ``stamp``: the assembler's timestamp (the device clock filter)
- ``assemble``: the rest of ``ScanAssembler.assemble`` (units, policy, the Scan)
- ``format``: the writer's formatting of the scan's lines
- ``write``: handing them to the OS (and the periodic fsync's bookkeeping)
- ``pipeline``: what is left of the chunk's handling (dispatch, report, the timers above)
- ``total``: the whole feed of the scan's chunks; ``cpu``: the process's CPU time per scan
  (all threads, sleeps excluded), the figure closest to what the live bench measures

Medians over the scans. Then the tail: ``latency``, from the start of the feed of the chunk
that completed a reply to the end of the write of its lines (what the live bench's
read-to-written latency is, less the transport's read), p50 / p99 / max over the scans, and
what the slowest 1 % of scans spent in each stage (means), beside ``close``: the device
clock's block close (``Envelope._close_block``, once a device second), wherever it ran (in
``stamp`` before its write, or after it). ``--baseline DIR`` runs the same measurement on another source tree
(``DIR/ranger_driver``: a worktree of an older commit) at the same time, in its own process
(both are paced, so they hardly compete, and what else loads the machine loads both alike),
prints both side by side and checks that both wrote the same log, byte for byte (sha256).
``stamp`` is the device clock filter: unchanged code in both shows the pairing's noise. The
transport's reads (select, read) are not in these figures: ``bench/bench_live.py`` has them.

    python bench/bench_scan_path.py [--seconds 10] [--rounds 3] [--capture CAP]
                                    [--baseline DIR] [--speed 1.0]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from childstats import gather_json
from stagetable import print_medians, print_round

STAGES = ("decode", "stamp", "assemble", "format", "write", "pipeline", "total", "cpu")
#: per scan besides the stages: the block close (wherever it ran), the latency, and the
#: thread's CPU time in it (what other programs' load does not add to: preemption)
EXTRA = ("close", "sync", "latency", "latency_cpu")


def record(work: Path, seconds: float) -> Path:
    """A capture of ``seconds`` of the fake UTM-30LX, 40 Hz ME with intensities."""
    from bench_live import Fake
    from logproc import CLI

    fake = Fake(work, "UTM-30LX")
    cap = work / "live.cap"
    try:
        argv = [fake.path, "--intensities", "--records", "stamped", "--duration", str(seconds)]
        argv += ["-o", str(work / "live.log"), "--capture", str(cap), "-q"]
        subprocess.run([*CLI, "log", *argv], check=True, stdin=subprocess.DEVNULL)
    finally:
        fake.stop()
    return cap


class Stages:
    """Nanoseconds per stage, gathered per scan."""

    def __init__(self) -> None:
        self.current = dict.fromkeys(STAGES + EXTRA, 0)
        self.scans: list[dict[str, int]] = []
        self.written_ns = 0  # perf_counter_ns at the end of the latest write
        self.written_cpu_ns = 0  # and the thread's CPU time then

    def wrap(self, obj: object, attr: str, stage: str) -> None:
        """Time every call of ``obj.attr`` into ``stage`` (an instance attribute shadows
        the method, so the object's own calls go through it too)."""
        setattr(obj, attr, self.timed(getattr(obj, attr), stage))

    def timed(self, inner, stage: str):
        """``inner`` timed into ``stage`` (a ``write`` also marks when it ended)."""
        current = self.current
        clock = time.perf_counter_ns
        stages = self

        def timed(*args, **kwargs):
            t0 = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                end = clock()
                current[stage] += end - t0
                if stage == "write":
                    stages.written_ns = end
                    stages.written_cpu_ns = time.thread_time_ns()

        return timed

    def wrap_class(self, cls: type, attr: str, stage: str) -> None:
        """Time every call of the method ``cls.attr`` (of any instance) into ``stage``."""
        inner = getattr(cls, attr)
        timed = self.timed(inner, stage)
        setattr(cls, attr, lambda obj, *args, **kwargs: timed(obj, *args, **kwargs))

    def close_scan(self, cpu_ns: int) -> None:
        cur = self.current
        # exclusive times: the stamp is inside assemble, every stage inside total
        cur["assemble"] -= cur["stamp"]
        inner = sum(cur[k] for k in ("decode", "stamp", "assemble", "format", "write"))
        cur["pipeline"] = cur["total"] - inner
        cur["cpu"] = cpu_ns
        self.scans.append(dict(cur))
        for key in cur:
            cur[key] = 0


def scan_path(capture: Path, out: Path) -> tuple[list, Any, Any, Any]:
    """The chunks of ``capture`` (both directions) and the objects a replay of it feeds
    (in the tree under test): the passive Hokuyo adapter, the pipeline (assembler and a
    writer of ``--records stamped`` lines to ``out``, ``--fsync 1``) and its writer."""
    from ranger_driver.assembler import AssemblySettings, ScanAssembler
    from ranger_driver.capture import CaptureReader
    from ranger_driver.devices.hokuyo.adapter import create
    from ranger_driver.logwriter import LogWriter
    from ranger_driver.session import ScanPipeline

    chunks = [c for c in CaptureReader(str(capture)) if c.direction in "rw"]
    writer = LogWriter(str(out), fsync_interval=1.0)
    adapter = create({"intensities": True}, passive=True)
    pipeline = ScanPipeline(ScanAssembler(AssemblySettings()), writer, records="stamped")
    return chunks, adapter, pipeline, writer


def child(capture: Path, out: Path, speed: float, phase: float) -> None:
    """One measured feed of ``capture`` (run in the tree under test); prints JSON."""
    import gc

    from ranger_driver.clock import Envelope
    from ranger_driver.safeoutput import PeriodicSync

    chunks, adapter, pipeline, writer = scan_path(capture, out)
    stages = Stages()
    stages.wrap(adapter, "receive_data", "decode")
    stages.wrap(adapter, "next_events", "decode")
    stages.wrap(pipeline.assembler, "assemble", "assemble")
    stages.wrap(pipeline.assembler, "_timestamp", "stamp")
    stages.wrap(writer, "_scan_parts", "format")
    stages.wrap(writer, "_emit", "write")
    stages.wrap_class(Envelope, "_close_block", "close")
    stages.wrap_class(PeriodicSync, "start", "sync")  # the once-a-second fsync's hand-off
    current = stages.current
    clock = time.perf_counter_ns
    cpu = time.process_time_ns
    gc.freeze()  # as the live run does once it is set up
    t_first = chunks[0].time_ns - int(phase * 1e9)
    start = clock()
    adapter.start(t_first / 1e9)
    scans = 0
    cpu_mark = cpu()
    for chunk in chunks:
        t = chunk.time_ns / 1e9
        if chunk.direction == "w":
            adapter.sent(chunk.data, t)
            continue
        delay = (chunk.time_ns - t_first) / speed - (clock() - start)
        if delay > 0:
            time.sleep(delay / 1e9)
        t0, cpu0 = clock(), time.thread_time_ns()
        adapter.receive_data(chunk.data, t)
        pipeline.handle(adapter.next_events())
        current["total"] += clock() - t0
        if pipeline.report.scans != scans:
            scans = pipeline.report.scans
            current["latency"] = stages.written_ns - t0
            current["latency_cpu"] = stages.written_cpu_ns - cpu0
            now = cpu()
            stages.close_scan(now - cpu_mark)
            cpu_mark = now
    writer.close()
    steady = stages.scans[1:]
    got = {k: statistics.median(s[k] for s in steady) / 1e3 for k in STAGES}
    sha = hashlib.sha256(out.read_bytes()).hexdigest()
    print(json.dumps({"us": got, "scans": scans, "sha256": sha, "tail": tail(steady)}))


def tail(scans: list[dict[str, int]]) -> dict:
    """The latency's p50 / p99 / max (µs), and the slowest 1 % of scans' mean µs per stage
    (``close`` included: the block close, wherever it ran)."""
    lat = sorted(s["latency"] for s in scans)
    cpu = sorted(s["latency_cpu"] for s in scans)
    n = len(lat)
    cut = lat[min(n - 1, int(0.99 * n))]
    slow = [s for s in scans if s["latency"] >= cut]
    keys = STAGES + EXTRA
    closing = sorted(s["latency"] for s in scans if s["close"])
    closing_cpu = sorted(s["latency_cpu"] for s in scans if s["close"])
    return {
        "p50": lat[n // 2] / 1e3,
        "close_p50": closing[len(closing) // 2] / 1e3 if closing else 0.0,
        "p99": cut / 1e3,
        "max": lat[-1] / 1e3,
        "cpu_p50": cpu[n // 2] / 1e3,
        "cpu_p99": cpu[min(n - 1, int(0.99 * n))] / 1e3,
        "cpu_max": cpu[-1] / 1e3,
        "cpu_close_p50": closing_cpu[len(closing_cpu) // 2] / 1e3 if closing_cpu else 0.0,
        "slow": {k: sum(s[k] for s in slow) / len(slow) / 1e3 for k in keys},
        "closes": sum(1 for s in scans if s["close"]),
        "slow_closes": sum(1 for s in slow if s["close"]),
        "slow_syncs": sum(1 for s in slow if s["sync"]),
        # the slowest 1 % by CPU time: what preemption did not choose
        "cpu_slow": [
            [s["latency_cpu"] / 1e3, bool(s["close"]), bool(s["sync"])]
            for s in sorted(scans, key=lambda s: s["latency_cpu"])[-len(slow) :]
        ],
        "syncs": sum(1 for s in scans if s["sync"]),
        "slow_n": len(slow),
    }


def measure(
    trees: dict[str, Path | None], capture: Path, work: Path, speed: float, turn: int
) -> dict:
    """One measurement of every tree, all at once: each is idle most of the time (paced),
    so they hardly compete, and whatever else loads the machine loads them alike. Their
    phases rotate with ``turn`` (a phase can be unlucky: other periodic work on the host)."""
    procs = {}
    for j, (name, tree) in enumerate(trees.items()):
        k = (j + turn) % len(trees)
        env = dict(os.environ)
        if tree is not None:
            env["PYTHONPATH"] = str(tree)  # before the editable install's path
        out = work / f"{name}.log"
        cmd = [sys.executable, __file__, "--child", str(capture), str(out), "--speed", str(speed)]
        cmd += ["--phase", str(k * 0.0125)]  # half a scan apart: they never wake together
        procs[name] = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tree
        )
    return gather_json(procs, "measurement")


def print_tail(got: dict[str, list[dict]]) -> None:
    """Each tree's latency p50 / p99 / max (medians over the rounds), and where the slowest
    1 % of its scans spent their time (the round of median p99)."""
    print("latency, chunk fed to lines written, us (median of the rounds' p50 / p99 / max;"
          " closing: p50 of the scans that closed a clock block; cpu: the thread's CPU"
          " time in it, which preemption does not add to):")  # fmt: skip
    for what, pre in (("wall", ""), ("cpu ", "cpu_")):
        keys = [pre + k for k in ("p50", "p99", "max", "close_p50")]
        for name, runs in got.items():
            p = [statistics.median(r["tail"][k] for r in runs) for k in keys]
            print(f"  {name:<5} {what} p50 {p[0]:7.1f}  p99 {p[1]:7.1f}  max {p[2]:8.1f}"
                  f"  closing {p[3]:7.1f}")  # fmt: skip
    print("slowest 1 % of scans (round of median p99), mean us per stage:")
    for name, runs in got.items():
        run = sorted(runs, key=lambda r: r["tail"]["p99"])[len(runs) // 2]["tail"]
        cells = "  ".join(f"{k} {v:.1f}" for k, v in run["slow"].items())
        print(f"  {name:<5} {cells}  (block closes: {run['slow_closes']} of these"
              f" {run['slow_n']}, {run['closes']} in all; fsync hand-offs:"
              f" {run['slow_syncs']}, {run['syncs']} in all)")  # fmt: skip
        cells = ", ".join(f"{us:.0f}{' close' if c else ''}{' sync' if y else ''}"
                          for us, c, y in run["cpu_slow"])  # fmt: skip
        print(f"        slowest by CPU (us): {cells}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="live run to record (s)")
    ap.add_argument("--rounds", type=int, default=3, help="measurements of each tree")
    ap.add_argument("--capture", type=Path, help="feed this capture instead of recording one")
    ap.add_argument("--baseline", type=Path, metavar="DIR", help="also measure DIR's tree")
    ap.add_argument("--speed", type=float, default=1.0, help="pace: times real time")
    ap.add_argument("--child", nargs=2, type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--phase", type=float, default=0.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], args.speed, args.phase)
        return 0
    from bench_live import check_tree, print_our_kernels

    print_our_kernels()
    with tempfile.TemporaryDirectory(prefix="bench_scan_path.") as tmp:
        work = Path(tmp)
        capture = args.capture or record(work, args.seconds)
        trees: dict[str, Path | None] = {"ours": None}
        if args.baseline:
            # as bench_live does: the baseline must be what runs, devices/ included
            trees["base"] = check_tree(args.baseline)
        got: dict[str, list[dict]] = {name: [] for name in trees}
        for k in range(args.rounds):
            for name, run in measure(trees, capture, work, args.speed, k).items():
                got[name].append(run)
                print_round(k, name, run, STAGES)
        title = (f"median us per scan over {args.rounds} rounds (UTM-30LX ME + intensities, "
                 "1:2 + 1:4 lines):")  # fmt: skip
        print_medians(got, STAGES, 9, title)
        print_tail(got)
        shas = {r["sha256"] for runs in got.values() for r in runs}
        print("logs: " + ("identical (sha256 " + next(iter(shas))[:16] + "...)"
                          if len(shas) == 1 else f"DIFFER: {sorted(shas)}"))  # fmt: skip
        if len(shas) > 1 and len(trees) > 1:
            print("  " + differing_lines(work / "ours.log", work / "base.log"))
        return 0 if len(shas) == 1 else 1


def differing_lines(ours: Path, base: Path) -> str:
    """How many lines of the two logs differ (a stamp change shows in a few scans' lines)."""
    a, b = ours.read_bytes().splitlines(), base.read_bytes().splitlines()
    differ = sum(x != y for x, y in zip(a, b, strict=False)) + abs(len(a) - len(b))
    return f"{differ} of {max(len(a), len(b))} lines differ"


if __name__ == "__main__":
    sys.exit(main())
