"""Python calls per scan on the live path, counted: the figure that load does not move.

On a machine whose caches are cold at every scan, a scan costs about what it touches:
each distinct Python function, object and numpy call. This feeds a recorded UTM-30LX ME
run through the objects ``bench/bench_scan_path.py`` times (passive Hokuyo adapter ->
pipeline -> writer of 1:2 + 1:4 lines), unpaced, under cProfile, and counts per scan
(after a warm-up of ``WARMUP`` chunks: the first spec, the 4:1/4:5 lines, lazy imports):

- ``calls``: every call made from the project's own code (``ranger_driver``, ``devices``),
  to Python functions, builtins, numpy and the C kernels alike
- ``functions``: calls of the project's Python functions (each one's code is touched)
- ``distinct``: the project's Python functions that run at least once a scan

``--baseline DIR`` counts another source tree (a worktree of an older commit) the same
way and checks both wrote the same log (sha256); ``--pure`` counts the pure-Python paths
(``RANGER_DRIVER_PURE=1``). ``--top N`` lists the N most called functions of ours.

    python bench/bench_scan_calls.py [--seconds 10] [--capture CAP] [--baseline DIR]
                                     [--pure] [--top N]
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import os
import pstats
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from childstats import gather_json

#: chunks fed before counting starts
WARMUP = 200


def ours(filename: str) -> bool:
    """Whether code of ``filename`` is the project's (not the stdlib's, numpy's, the bench's)."""
    return "site-packages" not in filename and (
        "/ranger_driver/" in filename or "/devices/" in filename
    )


def child(capture: Path, out: Path, top: int) -> None:
    """Count the calls of one feed of ``capture`` (in the tree under test); prints JSON."""
    from bench_scan_path import scan_path

    chunks, adapter, pipeline, writer = scan_path(capture, out)
    profile = cProfile.Profile()
    adapter.start(chunks[0].time_ns / 1e9)
    first = 0
    for i, chunk in enumerate(chunks):
        if i == WARMUP:
            first = pipeline.report.scans
            profile.enable()
        t = chunk.time_ns / 1e9
        if chunk.direction == "w":
            adapter.sent(chunk.data, t)
            continue
        adapter.receive_data(chunk.data, t)
        pipeline.handle(adapter.next_events())
    profile.disable()
    writer.close()
    scans = pipeline.report.scans - first
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    calls = functions = distinct = 0
    mine = []
    for (filename, line, name), (_, ncalls, _, _, callers) in stats.items():
        calls += sum(c[0] for (f, _, _), c in callers.items() if ours(f))
        if ours(filename):
            functions += ncalls
            distinct += ncalls >= scans
            mine.append((ncalls / scans, f"{os.path.basename(filename)}:{line} {name}"))
    got = {"calls": calls / scans, "functions": functions / scans, "distinct": distinct}
    got["scans"] = scans
    got["top"] = sorted(mine, reverse=True)[:top]
    got["sha256"] = hashlib.sha256(out.read_bytes()).hexdigest()
    print(json.dumps(got))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="live run to record (s)")
    ap.add_argument("--capture", type=Path, help="feed this capture instead of recording one")
    ap.add_argument("--baseline", type=Path, metavar="DIR", help="also count DIR's tree")
    ap.add_argument("--pure", action="store_true", help="the pure-Python paths (no kernels)")
    ap.add_argument("--top", type=int, default=0, help="list our N most called functions")
    ap.add_argument("--child", nargs=2, type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], args.top)
        return 0
    from bench_live import check_tree
    from bench_scan_path import record

    with tempfile.TemporaryDirectory(prefix="bench_scan_calls.") as tmp:
        work = Path(tmp)
        capture = args.capture or record(work, args.seconds)
        trees: dict[str, Path | None] = {"ours": None}
        if args.baseline:
            trees["base"] = check_tree(args.baseline)  # its devices/ too (see bench_live)
        env = dict(os.environ)
        if args.pure:
            env["RANGER_DRIVER_PURE"] = "1"
        procs = {}
        for name, tree in trees.items():
            if tree is not None:
                env = {**env, "PYTHONPATH": str(tree)}  # before the editable install's path
            cmd = [sys.executable, __file__, "--child", str(capture), str(work / f"{name}.log")]
            procs[name] = subprocess.Popen(
                [*cmd, "--top", str(args.top)],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tree,
            )  # fmt: skip
        got = gather_json(procs, "count")
        kind = "pure Python" if args.pure else "with the kernels that are built"
        print(f"per scan, UTM-30LX ME + intensities, 1:2 + 1:4 lines ({kind}):")
        print(
            f"  {'':<10}" + "".join(f"{name:>9}" for name in got) + ("    ratio" * (len(got) > 1))
        )
        for key in ("calls", "functions", "distinct"):
            row = [run[key] for run in got.values()]
            ratio = f"{row[0] / row[1]:9.2f}" if len(row) > 1 and row[1] else ""
            print(f"  {key:<10}" + "".join(f"{v:9.1f}" for v in row) + ratio)
        for name, run in got.items():
            for per_scan, where in run["top"]:
                print(f"  {name:<5} {per_scan:6.2f}  {where}")
        shas = {run["sha256"] for run in got.values()}
        print("logs: " + ("identical (sha256 " + next(iter(shas))[:16] + "...)"
                          if len(shas) == 1 else f"DIFFER: {sorted(shas)}"))  # fmt: skip
        return 0 if len(shas) == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
