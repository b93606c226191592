"""Replay speed against a C baseline (``bench/writelog_baseline.c``), side by side.

The baseline does what Player's writelog pipeline would: checks and decodes SCIP
MD/ME replies and writes each value with its own fprintf, flushing every line.
This script generates a raw UTM-30LX ME capture (device->host bytes only) with
the fake's encoder and scene, builds the baseline with the system ``cc -O2``,
then runs, alternating for several rounds,

    ranger-driver replay FILE --format raw --model UTM-30LX --records plain -o OUT -q
    writelog_baseline FILE OUT2

and prints scans/s and MB/s of each per round, the medians and the median ratio
(ours / C; also the ratio of their CPU times, which a busy machine disturbs less).
One untimed warm-up run of each comes first; ours runs with bytecode caching on
(in the work directory), as an installed program does. Both logs must hold the
same values: every 1:1 and 1:3 line's tokens after the 7 header fields (count,
ranges, intensities) are compared; timestamps differ by design (ours follow the
device clock, the baseline counts 25 ms steps) and are not compared.

With ``--baseline DIR`` the same replay from another source tree (run in DIR, so
``python -m ranger_driver`` imports DIR's copy: a worktree of an older commit) runs in the
same rounds, and its log must be byte for byte ours. Each run's minor page faults (fresh
memory touched) and CPU time are printed beside its rate: figures the machine's load
disturbs less than wall time.

    python bench/bench_vs_c.py [--scans 20000] [--rounds 5] [--keep DIR] [--baseline DIR]

Exit status 1 when the logs disagree or a run fails.
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ranger_driver.devices.hokuyo.scip import encode_interleaved, encode_scan_reply
from ranger_driver.fakes.hokuyo import find_model
from ranger_driver.fakes.scene import scene_scan

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_live import check_tree, print_our_kernels

C_SOURCE = Path(__file__).resolve().with_name("writelog_baseline.c")
ME_LIMIT = (1 << 18) - 1  # 3 characters of 6 bits
PERIOD_MS = 25  # UTM-30LX: 2400 rpm


def make_capture(path: Path, scans: int, distinct: int, seed: int = 7) -> int:
    """Write ``scans`` ME stream messages (steps 0..1080) to ``path``; returns its size.

    The first ``distinct`` scenes are computed and then cycled (the scene model costs
    ~0.35 ms per scan); every message gets its own device timestamp.
    """
    model = find_model("UTM-30LX")
    pool = []
    for k in range(min(distinct, scans)):
        ranges, intens = scene_scan(model, k, seed)
        ranges = np.clip(ranges[: model.amax + 1], 0, ME_LIMIT)
        intens = np.clip(intens[: model.amax + 1], 0, ME_LIMIT)
        pool.append(encode_interleaved(ranges, intens, 3))
    ts0 = 123_456
    with open(path, "wb") as f:
        for k in range(scans):
            remaining = 0  # count 00: an endless stream
            echo = b"ME%04d%04d%02d%01d%02d" % (model.amin, model.amax, 1, 0, remaining)
            ts = (ts0 + k * PERIOD_MS) & 0xFFFFFF
            f.write(encode_scan_reply(echo, b"99", ts, pool[k % len(pool)]))
    return path.stat().st_size


def build_baseline(build_dir: Path) -> Path:
    """Compile the C baseline with the system C compiler (``$CC``, else ``cc``)."""
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        sys.exit(f"bench_vs_c: no C compiler {compiler!r} on PATH (set CC); it builds {C_SOURCE}")
    exe = build_dir / "writelog_baseline"
    subprocess.run([compiler, "-O2", "-o", str(exe), str(C_SOURCE)], check=True)
    return exe


def run_timed(
    argv: list[str], env: dict[str, str] | None = None, cwd: Path | None = None
) -> tuple[float, float, str]:
    """Run to completion: (wall seconds, CPU seconds user+sys of the child, its stdout);
    the child's minor page faults are left in ``LAST_FAULTS[0]``."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=err, env=env, cwd=cwd)
        _, status, usage = os.wait4(proc.pid, 0)
        elapsed = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        LAST_FAULTS[0] = usage.ru_minflt
        out.seek(0)
        err.seek(0)
        if proc.returncode != 0:
            sys.exit(
                f"bench_vs_c: {argv[0]} ... failed ({proc.returncode}):\n{err.read().decode()}"
            )
        return elapsed, usage.ru_utime + usage.ru_stime, out.read().decode()


#: the minor page faults of run_timed's last child
LAST_FAULTS = [0]


def data_payloads(path: Path) -> Iterator[tuple[bytes, bytes]]:
    """(subtype, text after the 7 header fields) of every 1:1 / 1:3 line, in file order."""
    with open(path, "rb") as f:
        for line in f:
            head = line.split(b" ", 7)
            if len(head) == 8 and head[3] == b"ranger" and head[5] == b"001":
                if head[6] in (b"001", b"003"):
                    yield head[6], head[7]


def compare_logs(ours: Path, theirs: Path) -> str | None:
    """None when both hold the same 1:1/1:3 values in the same order, else what differs.

    Text per line first; a line whose text differs is compared token by token as numbers.
    """
    pairs = itertools.zip_longest(data_payloads(ours), data_payloads(theirs))
    for i, (x, y) in enumerate(pairs):
        if x is None or y is None:
            return f"{ours if x is None else theirs} has fewer 1:1/1:3 lines (line {i})"
        if x == y:
            continue
        a, b = x[1].split(), y[1].split()
        if x[0] != y[0] or len(a) != len(b):
            return f"data line {i}: subtype or count differs ({x[0]!r} {a[:1]} vs {y[0]!r} {b[:1]})"
        for k, (p, q) in enumerate(zip(a, b, strict=True)):
            if p != q and float(p) != float(q):
                return f"data line {i} differs at token {k}: {p!r} vs {q!r}"
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=20000, help="ME messages in the capture")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds")
    ap.add_argument("--distinct", type=int, default=1000, help="distinct scenes, cycled")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the files")
    ap.add_argument("--baseline", metavar="DIR", type=Path, help="also replay with DIR's tree")
    args = ap.parse_args()
    print_our_kernels()
    if args.baseline:
        args.baseline = check_tree(args.baseline)  # its devices/ too, not the install's

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_vs_c."))
    work.mkdir(parents=True, exist_ok=True)
    try:
        baseline = build_baseline(work)
        raw = work / "utm.raw"
        t0 = time.perf_counter()
        size = make_capture(raw, args.scans, args.distinct)
        print(
            f"capture: {args.scans} UTM-30LX ME scans (1081 steps, range+intensity), "
            f"{size / 1e6:.1f} MB, made in {time.perf_counter() - t0:.1f} s"
        )
        ours_log, c_log = work / "ours.log", work / "c.log"
        ours_cmd = [
            sys.executable, "-m", "ranger_driver", "replay", str(raw), "--format", "raw",
            "--model", "UTM-30LX", "--records", "plain", "-o", str(ours_log), "-q", "--force",
        ]  # fmt: skip
        c_cmd = [str(baseline), str(raw), str(c_log)]
        # As an installed program runs: bytecode cached (here in the work directory, so the
        # tree stays clean) even where PYTHONDONTWRITEBYTECODE is set
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
        base_log = work / "base.log"
        base_cmd = [*ours_cmd[: ours_cmd.index("-o") + 1], str(base_log), "-q", "--force"]
        run_timed(ours_cmd, env)  # warm-up, not timed: bytecode, page cache of the input
        run_timed(c_cmd)
        if args.baseline:
            run_timed(base_cmd, env, args.baseline)
        ours_rates, c_rates, cpu_ratios, base_cpu, ours_cpu = [], [], [], [], []
        for r in range(1, args.rounds + 1):
            if args.baseline:
                _, cpu_base, _ = run_timed(base_cmd, env, args.baseline)
                base_cpu.append(cpu_base)
                print(f"round {r}: baseline tree cpu {cpu_base:5.2f} s, {LAST_FAULTS[0]} faults")
            t_ours, cpu_ours, _ = run_timed(ours_cmd, env)
            faults = LAST_FAULTS[0]
            ours_cpu.append(cpu_ours)
            t_c, cpu_c, out = run_timed(c_cmd)
            if out.split()[:2] != ["scans", str(args.scans)]:
                print(f"the C baseline did not decode every scan: {out.strip()}")
                return 1
            ours_rates.append(args.scans / t_ours)
            c_rates.append(args.scans / t_c)
            cpu_ratios.append(cpu_c / cpu_ours)
            print(
                f"round {r}: ours {ours_rates[-1]:6.0f} scans/s {size / t_ours / 1e6:5.1f} MB/s"
                f" (cpu {cpu_ours:5.2f} s, {faults} faults) | C {c_rates[-1]:6.0f} scans/s "
                f"{size / t_c / 1e6:5.1f} MB/s (cpu {cpu_c:5.2f} s)"
                f" | ratio {ours_rates[-1] / c_rates[-1]:.2f}"
            )
        print(
            f"log size: ours {os.path.getsize(ours_log) / 1e6:.1f} MB, C "
            f"{os.path.getsize(c_log) / 1e6:.1f} MB"
        )
        problem = compare_logs(ours_log, c_log)
        if args.baseline:
            same = base_log.read_bytes() == ours_log.read_bytes()
            print(
                f"baseline tree: median cpu {statistics.median(base_cpu):.2f} s, ours / baseline "
                f"{statistics.median(o / b for o, b in zip(ours_cpu, base_cpu, strict=True)):.2f}"
                f"; logs {'byte for byte the same' if same else 'DIFFER'}"
            )
            problem = problem or (None if same else "the baseline tree's log differs from ours")
        print(
            "logs: same values in every 1:1 and 1:3 line"
            if problem is None
            else f"logs DIFFER: {problem}"
        )
        mo, mc = statistics.median(ours_rates), statistics.median(c_rates)
        ratios = [o / c for o, c in zip(ours_rates, c_rates, strict=True)]
        mbo, mbc = mo * size / args.scans / 1e6, mc * size / args.scans / 1e6
        print(
            f"median: ours {mo:.0f} scans/s ({mbo:.1f} MB/s in), C {mc:.0f} scans/s "
            f"({mbc:.1f} MB/s in); median ratio {statistics.median(ratios):.2f}"
            f" (by CPU time: {statistics.median(cpu_ratios):.2f})"
        )
        out_mb = os.path.getsize(ours_log) / 1e6 / args.scans  # per scan
        print(f"log written: ours {mo * out_mb:.0f} MB/s, C {mc * out_mb:.0f} MB/s")
        print(f"(load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
        return 0 if problem is None else 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
