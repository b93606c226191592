"""Where a live scan's CPU goes, stage by stage, transport included: the logging thread's
CPU per scan in ``read`` (the transport: poll, reads, arrival stamps), ``feed`` (the adapter:
SCIP framing and decoding), ``handle`` (the pipeline: stamp, assembly, formatting, the
write) and ``loop`` (the rest of the session's loop), in microseconds.

Each tree's ``ranger-driver log`` runs in-process against its own fake UTM-30LX (real 40 Hz,
ME with intensities, ``--records stamped``) for ``--duration`` seconds, with the three
calls wrapped in ``time.thread_time_ns`` (the wrappers' own cost is in the figures, alike
for both); the first 60 scans are left out. ``--baseline DIR`` runs DIR's tree at the same
time, beside ours (the load of the machine falls on both alike), and prints both with
their ratio. ``bench/bench_scan_path.py`` splits ``handle`` further, offline.

    python bench/bench_live_stages.py [--duration 15] [--rounds 3] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from childstats import gather_json
from stagetable import print_medians, print_round

STAGES = ("read", "feed", "handle", "loop", "total")
SKIP = 60  # scans left out at the start (imports done, caches and clock filter settled)


def child(port: str, out: Path, duration: float) -> None:
    """One measured live run (in the tree under test); prints JSON."""
    from ranger_driver import session, transport
    from ranger_driver.cli import main
    from ranger_driver.devices.hokuyo.adapter import HokuyoAdapter

    clock = time.thread_time_ns
    spent = dict.fromkeys(STAGES, 0)
    state = {"on": False, "scans": 0, "start": 0}

    def timed(cls: type, name: str, stage: str) -> None:
        inner = getattr(cls, name)

        def wrapper(*args, **kwargs):
            if not state["on"]:
                return inner(*args, **kwargs)
            t0 = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[stage] += clock() - t0

        setattr(cls, name, wrapper)

    timed(transport.SerialTransport, "read", "read")
    timed(HokuyoAdapter, "receive_data", "feed")
    timed(session.ScanPipeline, "handle", "handle")
    written = session.ScanPipeline._written

    def counted(self, frame, scan) -> None:
        written(self, frame, scan)
        state["scans"] += 1
        if state["scans"] == SKIP:
            state["on"], state["start"] = True, clock()

    session.ScanPipeline._written = counted  # type: ignore[method-assign]
    argv = [port, "--intensities", "--records", "stamped", "--duration", str(duration)]
    main(["log", *argv, "-o", str(out), "-q"])
    scans = state["scans"] - SKIP
    if scans <= 0:
        sys.exit("benchmark: too few scans")
    spent["total"] = clock() - state["start"]
    spent["loop"] = spent["total"] - spent["read"] - spent["feed"] - spent["handle"]
    print(json.dumps({"us": {k: v / scans / 1e3 for k, v in spent.items()}, "scans": scans}))


def measure(trees: dict[str, Path | None], work: Path, duration: float, turn: int) -> dict:
    """One run of every tree at once, each against its own fake."""
    from bench_live import Fake

    fakes, procs = [], {}
    try:
        for name, tree in trees.items():
            fake = Fake(work / name, "UTM-30LX")
            fakes.append(fake)
            env = dict(os.environ)
            if tree is not None:
                env["PYTHONPATH"] = str(tree)  # before the editable install's path
            log = work / f"{name}-{turn}.log"
            cmd = [sys.executable, __file__, "--child", fake.path, str(log)]
            cmd += ["--duration", str(duration)]
            procs[name] = subprocess.Popen(
                cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tree
            )
        return gather_json(procs, "run")
    finally:
        for fake in fakes:
            fake.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0, help="seconds per run")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each tree")
    ap.add_argument("--baseline", type=Path, metavar="DIR", help="also run DIR's tree, beside")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]), args.duration)
        return 0
    from bench_live import check_tree, print_our_kernels

    print_our_kernels()
    trees: dict[str, Path | None] = {"ours": None}
    if args.baseline:
        trees["base"] = check_tree(args.baseline)
    print(f"(load average at the start: {os.getloadavg()[0]:.2f})")
    got: dict[str, list[dict]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory(prefix="bench_live_stages.") as tmp:
        work = Path(tmp)
        for name in trees:
            (work / name).mkdir()
        for k in range(args.rounds):
            for name, run in measure(trees, work, args.duration, k).items():
                got[name].append(run)
                print_round(k, name, run, STAGES)
    title = (f"median us of the logging thread's CPU per scan over {args.rounds} runs of "
             f"{args.duration:g} s (UTM-30LX, 40 Hz ME + intensities, stamped):")  # fmt: skip
    print_medians(got, STAGES, 7, title)
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"(load average at the end: {load} (1, 5, 15 min) on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
