"""Helpers for the fault, crash-safety and bad-input tests (issue 6): processes and checks.

``ranger-driver fake hokuyo`` and ``ranger-driver log`` run as subprocesses on
real ptys; waits poll a condition with a deadline (``wait_for``). Logged scans
are compared with the fake's scene through its truth file: a run with outages
or rejected replies logs a *subsequence* of the scans the fake sent, so
``match_scene`` finds each logged scan among the truth rows (in order) by
value, and returns which rows they were.
"""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from e2e_util import CLI, run_cli, wait_for  # noqa: F401 - re-exported for the fault tests

from ranger_driver.fakes.hokuyo import find_model, read_truth
from ranger_driver.fakes.scene import scene_scan
from ranger_driver.logreader import IntensitiesRecord, RangesRecord, iter_records

RANGES_LINE = b" ranger 00 001 001 "  # a plain ranges record (type 1, subtype 1)


class Fake:
    """``ranger-driver fake hokuyo ARGS`` in a subprocess; ``path`` is what clients open."""

    def __init__(self, workdir: Path, *args: str, truth: bool = True, timeout: float = 20.0):
        self.truth = workdir / f"truth-{os.getpid()}-{id(self)}.txt"
        self.stderr_path = workdir / f"fake-{id(self)}.err"
        argv = [*CLI, "fake", "hokuyo", *args] + (["--truth", str(self.truth)] if truth else [])
        with open(self.stderr_path, "wb") as err:
            self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err)
        fd = self.proc.stdout.fileno()
        line = b""
        deadline = time.monotonic() + timeout
        while not line.endswith(b"\n"):
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            chunk = os.read(fd, 256) if ready else b""
            if not chunk:
                self.kill()
                raise AssertionError(f"the fake printed no path: {self.stderr()}")
            line += chunk
        self.path = line.decode().strip()

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def stop(self) -> dict[str, int]:
        """SIGTERM; returns the counters the fake prints on stderr at exit."""
        self.proc.send_signal(signal.SIGTERM)
        assert self.proc.wait(timeout=10) == 0, self.stderr()
        return fake_counters(self.stderr())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def rows(self) -> list[dict]:
        return read_truth(str(self.truth))


def fake_counters(stderr: str) -> dict[str, int]:
    """``ranger-driver fake hokuyo: scans 190, replies 6, ... outages 0`` -> dict."""
    line = [ln for ln in stderr.splitlines() if "fake hokuyo: scans " in ln][-1]
    return {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", line.split(": ", 1)[1])}


def run_summary(log: Path) -> dict[str, object]:
    """The ``# end of run: ...`` comment of a log, parsed (counts, rejects by reason)."""
    text = log.read_text().splitlines()[-1]
    assert text.startswith("# end of run: "), text[:200]
    body = text[len("# end of run: ") :]
    rejected = {}
    m = re.search(r"bad replies \d+ \(([^)]*)\)", body)
    if m:
        rejected = {k: int(v) for k, v in (p.rsplit(" ", 1) for p in m.group(1).split(", "))}
    out: dict[str, object] = {
        k.replace(" ", "_"): int(v)
        for k, v in re.findall(
            r"(scans|lines|bad replies|reconnects|watchdog restarts) (\d+)", body
        )
    }
    out["rejected"] = rejected
    out["longest_gap"] = float(re.search(r"longest gap ([\d.]+) s", body).group(1))
    return out


def start_log(workdir: Path, *args: str, name: str = "log") -> tuple[subprocess.Popen, Path]:
    """``ranger-driver log ARGS`` in the background; stderr goes to a file (returned)."""
    err = workdir / f"{name}.err"
    with open(err, "wb") as fh:
        proc = subprocess.Popen([*CLI, "log", *args], stdout=subprocess.DEVNULL, stderr=fh)
    return proc, err


def count_scans(log: Path) -> int:
    try:
        return log.read_bytes().count(RANGES_LINE)
    except FileNotFoundError:
        return 0


def logged(log: Path) -> tuple[list[np.ndarray], list[np.ndarray], list[float]]:
    """Ranges, intensities and timestamps of the plain records of a log."""
    ranges, intensities, times = [], [], []
    for rec in iter_records(log):
        if isinstance(rec, RangesRecord):
            ranges.append(np.asarray(rec.ranges))
            times.append(rec.timestamp)
        elif isinstance(rec, IntensitiesRecord):
            intensities.append(np.asarray(rec.intensities))
    return ranges, intensities, times


def match_scene(model_name: str, rows: list[dict], ranges, intensities=None, seed: int = 0):
    """Indices into ``rows`` of the logged scans: each equals that row's scene, in order.

    Only rows no fault damaged are candidates. Every logged scan must be found,
    later than the one before it (no scan logged twice, none out of order).
    """
    model = find_model(model_name)
    by_value: dict[bytes, int] = {}
    expected = {}
    for k, row in enumerate(rows):
        if row["damaged"]:
            continue
        r, i = scene_scan(model, row["scan_index"], seed)
        sl = slice(row["first_step"], row["last_step"] + 1)
        exp_r = r[sl] / 1000.0
        by_value.setdefault(exp_r.tobytes(), k)
        expected[k] = (exp_r, i[sl].astype(float))
    found, last = [], -1
    for n, got in enumerate(ranges):
        k = by_value.get(np.asarray(got, dtype=float).tobytes())
        assert k is not None, f"logged scan {n} equals no scan the fake sent undamaged"
        assert k > last, f"logged scan {n} is out of order (row {k} after row {last})"
        if intensities is not None:
            np.testing.assert_array_equal(intensities[n], expected[k][1], err_msg=f"scan {n}")
        found.append(k)
        last = k
    return found


def check_log(log: Path) -> subprocess.CompletedProcess:
    return run_cli("check", str(log))
