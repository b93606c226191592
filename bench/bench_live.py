"""Live logging cost beside a C logger: CPU and read-to-written latency per scan.

Starts the fake UTM-30LX (``ranger-driver fake hokuyo --model UTM-30LX --link PTY``,
real 40 Hz) and runs against it, alternately for ``--rounds`` rounds of ``--duration``
seconds each,

    ranger-driver log PTY --intensities --records stamped --duration D -o OUT -q
    live_logger PTY OUT2 LATENCY2 D      (bench/live_logger.c, built with gcc -O2)

The C logger is Player-style: poll() before every read, a reply is the lines up to an
empty line, every line's checksum checked, one fprintf per value, an fflush per line;
both ask for ME (ranges and intensities). For each run it reports the logger process's
steady-state CPU (/proc/PID/task/*/schedstat, sampled once a second after its first
scans; the fake's CPU is not counted) and the latency from the arrival of the read that
completed a reply to the moment its lines were written (p50, p99): ours from
``RANGER_DRIVER_LATENCY_LOG``, the C logger's from its own latency file. Then the medians
of both and the ratios. Targets: ours <= 1.0 x the C logger's CPU, our p99 within
0.5 ms of its.

What each does with the log: ours writes each scan's lines in one write() and, as by
default for a file, fsyncs it once a second (``--fsync 1``: on a background thread, so
the disk's milliseconds are not in a scan's latency); the C logger fflushes every line
and never fsyncs. ``--baseline DIR`` runs a third logger in the same rounds: ours from
another source tree (``DIR``: a worktree of an older commit, its ``ranger_driver``,
``devices`` and ``fakes`` all imported, see ``check_tree``), with the same command, and
prints its figures beside ours.

``--transport`` instead compares our logger on a UST-10LX (the fake, 40 Hz ME) over a
pty and over loopback TCP (``socket://``), alternately: the CPU of both, then, in one
more short run of each under ``strace -c`` (not timed: strace slows what it watches),
the read()/recvfrom() calls per scan.

    python bench/bench_live.py [--rounds 3] [--duration 30] [--transport] [--keep DIR]
                               [--baseline DIR]

Other programs on the machine disturb the figures: run it on a machine as quiet as you
can; alternating rounds and medians spread what remains over both loggers alike.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from logproc import CLI, LogRun, run_command, stop, wait_for

from ranger_driver.transport import READ_SIZE

C_SOURCE = Path(__file__).resolve().parent / "live_logger.c"


class Fake:
    """``ranger-driver fake KIND ...`` in the background (KIND ``hokuyo`` unless given);
    ``path`` is what loggers open."""

    def __init__(self, work: Path, model: str, tcp: bool = False, kind: str = "hokuyo") -> None:
        link = work / f"{model}.pty"
        host = ["--tcp", "0"] if tcp else ["--link", str(link)]
        self.proc = subprocess.Popen(
            [*CLI, "fake", kind, "--model", model, *host],
            stdout=subprocess.PIPE,
            stderr=open(work / f"fake-{model}-{tcp}.stderr", "wb"),
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.path = self.proc.stdout.readline().strip()
        if not self.path:
            sys.exit("benchmark: the fake printed no path")
        if not tcp:
            wait_for(link.exists, 30.0, f"the fake's pty link {link}")

    def stop(self) -> None:
        stop(self.proc)


#: issue 29's targets for ours against the C logger (CPU share ratio; p99 difference)
CPU_TARGET_QUIET = 0.8
CPU_TARGET_BUSY = 1.0
P99_TARGET_MS = 0.3


def build_c(work: Path) -> Path:
    exe = work / "live_logger"
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        sys.exit("benchmark: no C compiler (gcc or cc) for bench/live_logger.c")
    cmd = [cc, "-O2", "-D_GNU_SOURCE", "-o", str(exe), str(C_SOURCE)]
    subprocess.run(cmd, check=True)
    return exe


def latency_ms(path: Path) -> np.ndarray:
    if not path.exists() or not path.stat().st_size:
        return np.zeros(0)
    pairs = np.loadtxt(path, ndmin=2)
    return (pairs[:, 1] - pairs[:, 0]) * 1e3


def ours(
    port: str, work: Path, duration: float, tag: str, tree: Path | None = None
) -> tuple[LogRun, np.ndarray]:
    """Our logger (from the source tree ``tree`` when given: run there, it is imported)."""
    name = "base" if tree else "ours"
    out, lat = work / f"{name}-{tag}.log", work / f"{name}-{tag}.lat"
    lat.unlink(missing_ok=True)
    env = dict(os.environ, RANGER_DRIVER_LATENCY_LOG=str(lat))
    argv = [port, "--intensities", "--records", "stamped"]
    argv += ["--duration", str(duration), "-o", str(out), "-q"]
    run = run_command([*CLI, "log", *argv], out, env=env, cwd=tree)
    return run, latency_ms(lat)


#: where each part of the installed package lives in a source tree (pyproject's package-dir)
PARTS = (("ranger_driver", "ranger_driver"), ("ranger_driver/devices", "devices"),
         ("ranger_driver/fakes", "fakes"))  # fmt: skip
_PROBE = (
    "import json, ranger_driver as r, ranger_driver.devices as d, ranger_driver.fakes as f\n"
    "import ranger_driver.logformat, ranger_driver.devices.hokuyo.scip.fast\n"
    "try:\n    from ranger_driver.devices.accel import STATE\nexcept ImportError:\n    STATE = {}\n"
    "print(json.dumps({'files': [r.__file__, d.__file__, f.__file__], 'kernels': STATE}))"
)


def kernels(cwd: Path | None = None) -> dict:
    """What ``python -m ranger_driver`` run in ``cwd`` imports: its three parts' files and
    which compiled kernels it uses (``devices/accel.py``'s STATE; {} before there were any)."""
    got = subprocess.run([sys.executable, "-c", _PROBE], cwd=cwd, capture_output=True, text=True)
    try:
        return json.loads(got.stdout)
    except ValueError:
        sys.exit(f"benchmark: probing {cwd or 'this tree'}: {got.stderr or got.stdout!r}")


def check_tree(tree: Path) -> Path:
    """Where to run ``python -m ranger_driver`` so that it imports ``tree``'s code: a folder
    (temporary, removed at exit) where a symlink per source file lays the tree's
    ``ranger_driver``, ``devices`` and ``fakes`` out as the installed package does, and
    the tree's compiled kernels (its setup.py's, if it has one) are built from its own C
    sources (compiled files in the tree itself are left out: they may be stale, or
    another tree's). Run in ``tree`` itself, a baseline would import ``ranger_driver``
    from it but ``ranger_driver.devices`` and ``.fakes`` from the editable install's folders
    (its package-dir mapping), i.e. this tree's adapters and decoders. Exits unless all
    three come from ``tree``; prints which kernels it uses."""
    tree = tree.resolve()
    root = Path(tempfile.mkdtemp(prefix="bench_tree."))
    atexit.register(shutil.rmtree, root, True)
    for inside, src in PARTS:
        for path in sorted((tree / src).rglob("*")):
            if path.is_dir() or "__pycache__" in path.parts or path.suffix in (".so", ".pyd"):
                continue
            target = root / inside / path.relative_to(tree / src)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(path)
    if (tree / "setup.py").exists():
        cmd = [sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(root)]
        cmd += ["--build-temp", str(root / "build-temp")]
        built = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
        if built.returncode:
            sys.exit(f"benchmark: --baseline {tree}: building its kernels: {built.stderr}")
    got = kernels(root)
    if not all(Path(f).resolve().is_relative_to(tree) for f in got["files"]):
        sys.exit(f"benchmark: --baseline {tree}: imports {got['files']!r}")
    print(f"baseline {tree}: kernels {got['kernels'] or 'none (pure Python only)'}")
    return root


def print_our_kernels() -> None:
    """Which kernels the tree under test uses; a warning when a C source is newer than
    its in-place build (an editable install rebuilds only on ``pip install -e .``)."""
    got = kernels()
    print(f"ours: kernels {got['kernels'] or 'none (pure Python only)'}")
    here = Path(__file__).resolve().parents[1]
    for source in [*here.glob("ranger_driver/**/*.c"), *here.glob("devices/**/*.c")]:
        builds = list(source.parent.glob(source.stem + ".*.so"))
        if builds and max(b.stat().st_mtime for b in builds) < source.stat().st_mtime:
            print(f"ours: WARNING {source.relative_to(here)} is newer than its build: "
                  "run pip install -e . first")  # fmt: skip


def theirs(exe: Path, port: str, work: Path, duration: float, tag: str):
    out, lat = work / f"c-{tag}.log", work / f"c-{tag}.lat"
    lat.unlink(missing_ok=True)
    run = run_command([str(exe), port, str(out), str(lat), str(duration)], out)
    return run, latency_ms(lat)


def reads_per_scan(port: str, work: Path, duration: float, tag: str) -> float | None:
    """Reads of the port per logged scan: our logger's read()/recvfrom() calls that ask for
    the transport's READ_SIZE (64 KiB), as ``strace`` sees them (Python's own file reads
    at start-up ask for other sizes)."""
    strace = shutil.which("strace")
    if strace is None:
        return None
    out, lat, trace_file = work / f"st-{tag}.log", work / f"st-{tag}.lat", work / f"st-{tag}.txt"
    env = dict(os.environ, RANGER_DRIVER_LATENCY_LOG=str(lat))
    argv = [port, "--intensities", "--duration", str(duration), "-o", str(out), "-q"]
    trace = [strace, "-f", "-s", "0", "-e", "trace=read,recvfrom", "-o", str(trace_file)]
    run_command([*trace, *CLI, "log", *argv], out, env=env)
    port_read = re.compile(rf"\b(read|recvfrom)\(\d+, .*?, {READ_SIZE}\b")
    calls = sum(1 for line in trace_file.read_text().splitlines() if port_read.search(line))
    scans = latency_ms(lat).size
    return calls / scans if scans else None


def _row(name: str, run: LogRun, ms: np.ndarray) -> tuple[float, float, float]:
    cpu = run.steady_percent if run.steady_percent is not None else float("nan")
    p50, p99 = np.percentile(ms, [50, 99]) if ms.size else (float("nan"),) * 2
    print(f"  {name:<5} CPU {cpu:6.2f} % of a core   latency p50 {p50:.3f} ms  p99 {p99:.3f} ms"
          f"   ({ms.size} scans, exit {run.returncode})")  # fmt: skip
    return cpu, float(p50), float(p99)


WHAT = {
    "ours": "ranger-driver log: one write() per scan, fsync every 1 s (the default for a file)",
    "base": "ranger-driver log from the --baseline tree, the same command",
    "C": "bench/live_logger.c: fprintf per value, fflush per line, no fsync",
}


def side_by_side(work: Path, rounds: int, duration: float, tree: Path | None) -> None:
    exe = build_c(work)
    fake = Fake(work, "UTM-30LX")
    names = ["ours", "C"] + (["base"] if tree else [])
    for name in names:
        print(f"{name:<5} {WHAT[name]}")
    got: dict[str, list[tuple[float, float, float]]] = {n: [] for n in names}
    try:
        for k in range(rounds):
            print(f"round {k + 1}/{rounds}")
            shift = k % len(names)  # rotate which one goes first
            for name in names[shift:] + names[:shift]:
                if name == "C":
                    run, ms = theirs(exe, fake.path, work, duration, str(k))
                else:
                    run, ms = ours(
                        fake.path, work, duration, str(k), tree if name == "base" else None
                    )
                got[name].append(_row(name, run, ms))
    finally:
        fake.stop()
    med = {n: tuple(statistics.median(col) for col in zip(*v, strict=True)) for n, v in got.items()}
    print(f"medians over {rounds} rounds of {duration:g} s (UTM-30LX, 40 Hz ME):")
    for name, (cpu, p50, p99) in med.items():
        print(
            f"  {name:<5} CPU {cpu:6.2f} % of a core   latency p50 {p50:.3f} ms  p99 {p99:.3f} ms"
        )
    cc, _, pc = med["C"]
    for name in [n for n in names if n != "C"]:
        co, _, po = med[name]
        print(f"ratio {name} / C: CPU {co / cc:.2f} (target <= {CPU_TARGET_QUIET:.2f} on a quiet"
              f" machine, <= {CPU_TARGET_BUSY:.2f} beside two busy loops); p99 {name} - C:"
              f" {po - pc:+.3f} ms (target <= +{P99_TARGET_MS:g} ms)")  # fmt: skip


def transports(work: Path, rounds: int, duration: float) -> None:
    fakes = {"pty": Fake(work, "UST-10LX"), "tcp": Fake(work, "UST-10LX", tcp=True)}
    got: dict[str, list[tuple[float, float]]] = {"pty": [], "tcp": []}
    try:
        for k in range(rounds):
            print(f"round {k + 1}/{rounds}")
            order = ("pty", "tcp") if k % 2 == 0 else ("tcp", "pty")
            for name in order:
                run, ms = ours(fakes[name].path, work, duration, f"{name}{k}")
                cpu = run.steady_percent if run.steady_percent is not None else float("nan")
                print(f"  {name}: CPU {cpu:6.2f} % of a core ({ms.size} scans, exit "
                      f"{run.returncode})")  # fmt: skip
                got[name].append((cpu, float("nan")))
        for name, fake in fakes.items():
            per_scan = reads_per_scan(fake.path, work, min(duration, 5.0), name)
            got[name] = [(c, per_scan if per_scan is not None else float("nan"))
                         for c, _ in got[name]]  # fmt: skip
    finally:
        for fake in fakes.values():
            fake.stop()
    print(f"medians over {rounds} rounds of {duration:g} s (UST-10LX, 40 Hz ME, ours):")
    for name, rows in got.items():
        cpu = statistics.median(c for c, _ in rows)
        reads = statistics.median(r for _, r in rows)
        print(f"  {name}: CPU {cpu:6.2f} % of a core, read() calls per scan {reads:.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds per run")
    ap.add_argument("--transport", action="store_true", help="UST-10LX over pty vs TCP")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the files")
    ap.add_argument("--baseline", metavar="DIR", type=Path, help="also run ours from DIR")
    args = ap.parse_args()
    print_our_kernels()
    if args.baseline:
        args.baseline = check_tree(args.baseline)
    print(f"(load average at the start: {os.getloadavg()[0]:.2f})")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_live."))
    work.mkdir(parents=True, exist_ok=True)
    try:
        if args.transport:
            transports(work, args.rounds, args.duration)
        else:
            side_by_side(work, args.rounds, args.duration, args.baseline)
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
        print(f"(load average at the end: {load} (1, 5, 15 min) on {os.cpu_count()} cores)")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
