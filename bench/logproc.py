"""Run ``ranger-driver log`` as a subprocess and measure its CPU (for bench_live, bench_rangefinder).

The figure that matters for "live logging is nearly free" is the logging process's own
CPU, not the fake's and not the benchmark's: utime + stime of that process, over the
whole run from its rusage (start-up imports included) and in steady state from
/proc/PID/task/*/schedstat samples taken once a second once it has logged its first scans.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

CLI = [sys.executable, "-m", "ranger_driver"]


def wait_for(condition, timeout: float, what: str) -> None:
    """Poll ``condition`` until true; exit the benchmark naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            sys.exit(f"benchmark: timed out waiting for {what}")
        time.sleep(0.05)


def stop(proc: subprocess.Popen, timeout: float = 10.0, sig: int = signal.SIGTERM) -> None:
    """End a child with ``sig``; kill it if it has not gone within ``timeout`` s."""
    proc.send_signal(sig)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def cpu_seconds(pid: int) -> float | None:
    """CPU time of ``pid`` so far, all its threads (None once it is gone).

    From /proc/PID/task/*/schedstat (the scheduler's own ns count of time on a CPU): utime
    and stime in /proc/PID/stat come in clock ticks, too coarse for a process that runs a
    fraction of a millisecond at a time.
    """
    total = 0
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            total += int(Path(f"/proc/{pid}/task/{tid}/schedstat").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return total / 1e9


@dataclass
class LogRun:
    """What one measured ``ranger-driver log`` run gave."""

    returncode: int
    wall: float
    cpu: float  # whole run, from rusage
    user: float
    sys: float
    samples: list[tuple[float, float]] = field(default_factory=list)  # (monotonic, cpu s)
    reads: list[int] = field(default_factory=list)  # read() calls so far, at each sample

    @property
    def steady_percent(self) -> float | None:
        """CPU % of one core between the first and the last steady-state sample."""
        if len(self.samples) < 2:
            return None
        (ta, ca), (tb, cb) = self.samples[0], self.samples[-1]
        return 100.0 * (cb - ca) / (tb - ta)

    @property
    def steady_span(self) -> float:
        return self.samples[-1][0] - self.samples[0][0] if len(self.samples) >= 2 else 0.0


def read_calls(pid: int) -> int | None:
    """read() system calls of ``pid`` so far (/proc/PID/io ``syscr``; None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/io").read_text().splitlines():
            if line.startswith("syscr:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def run_log(argv: list[str], out: Path, *, env: dict | None = None, first: int = 4096) -> LogRun:
    """Run ``ranger-driver log ARGV`` (writing ``out``) to its end; sample its CPU once a
    second from the moment ``out`` holds more than ``first`` bytes."""
    return run_command([*CLI, "log", *argv], out, env=env, first=first)


def run_command(
    cmd: list[str],
    out: Path,
    *,
    env: dict | None = None,
    first: int = 4096,
    cwd: Path | None = None,
) -> LogRun:
    """As ``run_log`` for any logging program ``cmd`` that writes ``out`` (run in ``cwd``)."""
    out.unlink(missing_ok=True)  # a previous run's file would look like this run's first scans
    t0 = time.monotonic()
    log = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, cwd=cwd)
    ended: list = []  # (status, rusage) once reaped: wait4 keeps the child's rusage

    def running() -> bool:
        if not ended:
            pid, status, usage = os.wait4(log.pid, os.WNOHANG)
            if pid:
                ended.append((status, usage))
        return not ended

    wait_for(
        lambda: (out.exists() and out.stat().st_size > first) or not running(),
        30.0,
        "the first scans",
    )
    samples: list[tuple[float, float]] = []
    reads: list[int] = []
    while running():
        c, r = cpu_seconds(log.pid), read_calls(log.pid)
        if c is not None and r is not None:
            samples.append((time.monotonic(), c))
            reads.append(r)
        time.sleep(1.0)
    status, usage = ended[0]
    return LogRun(
        returncode=os.waitstatus_to_exitcode(status),
        wall=time.monotonic() - t0,
        cpu=usage.ru_utime + usage.ru_stime,
        user=usage.ru_utime,
        sys=usage.ru_stime,
        samples=samples,
        reads=reads,
    )
