"""Reading throughput and memory: ``read_scans`` vs a naive reader vs ``check``, one run.

Writes a UTM-30LX-like log with the project's writer (4:1, 4:5, then 1081-beam 1:1
scans of the fake's scene, 40 Hz; ``--intensities`` adds 1:3 lines), then reads it in
child processes, one after the other, each with its wall time, its CPU time (the fairer
figure on a loaded machine) and its own peak RSS (VmHWM):

- ``naive``: per line ``str.split()`` and one ``float()`` per token into a numpy array;
- ``check before``: ``check``'s summary over the general per-line parser (what ``check``
  did before the fast path: ``logreader.parse_line`` on every line);
- ``check``: ``ranger-driver check LOG``, as a user runs it;
- ``read_scans``: ``ranger_driver.read_scans`` over every scan, touching each array.

    python bench/bench_read.py [--mb 200] [--intensities] [--gz]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from childstats import run_child

from ranger_driver.fakes.hokuyo import find_model
from ranger_driver.fakes.scene import scene_scan
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, RangerConfig, Scan

CONFIG = RangerConfig(-2.356194, 2.356194, 0.004363, 0.023, 60.0, 0.001, 40.0)

NAIVE = """
import sys, numpy as np
n = 0
with open(sys.argv[1], encoding="latin-1") as f:
    for line in f:
        tokens = line.split()
        if not tokens or tokens[0].startswith("#") or tokens[5] != "001":
            continue
        values = np.array([float(t) for t in tokens[8:]])
        n += tokens[6] in ("001", "002")
print(n)
"""

CHECK_BEFORE = """
import sys
from ranger_driver.commands.check import Summary
from ranger_driver.logreader import LogReader
s = Summary()
# A text stream takes the general parser for every line, as check did before.
with open(sys.argv[1], encoding="latin-1", newline="\\n") as f:
    for rec in LogReader(f):
        s.add(rec)
print(s.scans())
"""

READ_SCANS = """
import sys
import ranger_driver
n = 0
total = 0.0
for scan in ranger_driver.read_scans(sys.argv[1]):
    total += scan.ranges[-1]
    n += 1
print(n)
"""


def make_log(path: Path, target_bytes: int, intensities: bool) -> int:
    """Write scans until the file reaches ``target_bytes``; returns the scan count."""
    model = find_model("UTM-30LX")
    scenes = []
    for k in range(50):  # 50 distinct scene scans, cycled
        r, i = scene_scan(model, k, 0)
        mm = np.clip(r[:1081], 23, 60000)
        scenes.append((mm / 1000.0, np.clip(i[:1081], 0, 65535).astype(float)))
    n = 0
    with LogWriter(str(path), flush_lines=False) as log:
        log.write_geometry(1.7e9, Geometry.single_element())
        log.write_config(1.7e9, CONFIG)
        while True:
            for _ in range(1000):
                ranges, intens = scenes[n % 50]
                scan = Scan(1.7e9 + n * 0.025, ranges, intens if intensities else None, seq=n)
                log.write_scan(scan)
                n += 1
            log.flush()
            if path.stat().st_size >= target_bytes:
                return n


def run(label: str, argv: list[str], size: int, scans: int) -> None:
    """One child process: its wall time, CPU time and own peak RSS."""
    child = run_child(argv, capture=True)
    if child.returncode != 0:
        raise SystemExit(f"{label} failed with status {child.returncode}")
    secs, cpu = child.seconds, child.cpu_seconds
    print(
        f"{label:14s} {secs:7.2f} s {size / 1e6 / secs:7.1f} MB/s {scans / secs:7.0f} scans/s"
        f" | CPU {cpu:6.2f} s {size / 1e6 / cpu:7.1f} MB/s"
        f" | peak RSS {child.peak_rss / 2**20:5.1f} MiB"
        f"  ({child.stdout.strip().splitlines()[-1][:30]})",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mb", type=float, default=200.0, help="log size in MB (default 200)")
    parser.add_argument("--intensities", action="store_true", help="add 1:3 lines")
    parser.add_argument("--gz", action="store_true", help="also time read_scans on a .gz copy")
    parser.add_argument("--skip-slow", action="store_true", help="only check and read_scans")
    args = parser.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "utm30lx.log"
        scans = make_log(log, int(args.mb * 1e6), args.intensities)
        size = log.stat().st_size
        print(f"log: {scans} scans, {size / 1e6:.1f} MB (1081 beams)", flush=True)
        if not args.skip_slow:
            run("naive float()", [py, "-c", NAIVE, str(log)], size, scans)
            run("check before", [py, "-c", CHECK_BEFORE, str(log)], size, scans)
        run("check", [py, "-m", "ranger_driver", "check", str(log)], size, scans)
        run("read_scans", [py, "-c", READ_SCANS, str(log)], size, scans)
        if args.gz:
            gz = log.with_suffix(".log.gz")
            subprocess.run(["gzip", "-k", "-1", str(log)], check=True)
            log.unlink()
            run("read_scans .gz", [py, "-c", READ_SCANS, str(gz)], size, scans)


if __name__ == "__main__":
    main()
