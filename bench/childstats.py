"""Run a benchmark's child process and measure it: wall time, CPU time, peak RSS.

The peak is the child's own VmHWM, sampled from /proc while it runs (it only grows);
wait4's ru_maxrss would also count the pages of the parent that the child had between
fork and exec. CPU time (user + system, from wait4) is the fairer figure on a loaded
machine, where wall time also counts the waits for a core.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class ChildRun:
    seconds: float
    cpu_seconds: float
    peak_rss: int  # bytes
    returncode: int
    stdout: str


def run_child(argv: list[str], *, capture: bool = False) -> ChildRun:
    """Run ``argv`` to its end; ``capture`` keeps its stdout (else it is inherited)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE if capture else None, text=True)
    hwm = 0
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        try:
            with open(f"/proc/{proc.pid}/status") as fh:
                for line in fh:
                    if line.startswith("VmHWM:"):
                        hwm = max(hwm, int(line.split()[1]) * 1024)
        except OSError:
            pass
        time.sleep(0.02)
    seconds = time.perf_counter() - t0
    out = proc.stdout.read() if proc.stdout else ""
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped by wait4 above
    return ChildRun(seconds, usage.ru_utime + usage.ru_stime, hwm, proc.returncode, out)


def gather_json(procs: dict[str, subprocess.Popen[str]], what: str) -> dict[str, dict]:
    """Each running child's last stdout line as JSON, by name; a child that failed ends the
    benchmark, naming it (``what``: the run's kind) with its stderr."""
    got = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate()
        if proc.returncode:
            sys.exit(f"benchmark: the {what} of {name} failed:\n{stderr}")
        got[name] = json.loads(stdout.splitlines()[-1])
    return got
