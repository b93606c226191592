"""Helpers for end-to-end tests that drive the real CLI as subprocesses on real ptys.

A test starts ``ranger-driver fake KIND ...`` (``FakeProcesses.start``: waits,
with a deadline, for the pty path the fake prints), runs ``ranger-driver log``
against it (``run_cli`` with a timeout), stops the fake with SIGTERM and
asserts it exited 0 (``FakeProcess.stop``), then reads the log back through
``ranger_driver.logreader``. ``FakeProcesses.close`` (a fixture finalizer)
kills whatever a failing test left running.

Values are compared as the log writes them: ranges and intensities are
``'%.3f'`` tokens, so an expected value in metres is formatted the same way
before it is compared (``as_logged``).
"""

from __future__ import annotations

import contextlib
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ranger_driver.logreader import (
    ConfigRecord,
    GeometryRecord,
    IntensitiesRecord,
    IntensitiesStampedRecord,
    RangesRecord,
    RangesStampedRecord,
    Record,
    iter_records,
)

CLI = (sys.executable, "-m", "ranger_driver")
START_TIMEOUT = 20.0  # s for a fake to print its pty path (a cold interpreter imports numpy)
STOP_TIMEOUT = 10.0  # s for a fake to exit after SIGTERM
RUN_TIMEOUT = 60.0  # s for one `log`/`check`/`replay` run


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _tail(path: Path, limit: int = 4000) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")[-limit:]
    except OSError:
        return ""


@dataclass
class FakeProcess:
    """A running ``ranger-driver fake`` subprocess and the path clients open."""

    proc: subprocess.Popen[bytes]
    path: str
    stderr_path: Path
    argv: tuple[str, ...]

    def stderr(self) -> str:
        return _tail(self.stderr_path)

    def stop(self, timeout: float = STOP_TIMEOUT) -> int:
        """SIGTERM, wait up to ``timeout`` s; returns the exit code (AssertionError on a hang)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(STOP_TIMEOUT)
            raise AssertionError(
                f"{' '.join(self.argv)} did not exit within {timeout} s of SIGTERM"
            ) from None

    def assert_stops_cleanly(self) -> None:
        """Stop with SIGTERM and assert exit status 0."""
        code = self.stop()
        assert code == 0, f"fake exited {code} after SIGTERM; stderr:\n{self.stderr()}"


def _read_first_line(proc: subprocess.Popen[bytes], timeout: float) -> bytes | None:
    """The first stdout line of ``proc`` (without newline), or None on EOF / deadline."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    buf = bytearray()
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(left):
                return None
            chunk = os.read(fd, 4096)
            if not chunk:
                return None
            buf += chunk
    return bytes(buf.split(b"\n", 1)[0])


@dataclass
class FakeProcesses:
    """Starts fakes in ``workdir`` and guarantees none outlives the test (``close``)."""

    workdir: Path
    started: list[FakeProcess] = field(default_factory=list)

    def start(self, kind: str, *args: str, timeout: float = START_TIMEOUT) -> FakeProcess:
        """``ranger-driver fake KIND ARGS...``; returns once it printed the path to open."""
        argv = (*CLI, "fake", kind, *args)
        stderr_path = self.workdir / f"fake-{kind}-{len(self.started)}.stderr"
        with open(stderr_path, "wb") as err:
            proc = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, env=_env()
            )
        fake = FakeProcess(proc, "", stderr_path, argv)
        self.started.append(fake)
        line = _read_first_line(proc, timeout)
        if not line:
            code = proc.poll()
            raise AssertionError(
                f"{' '.join(argv)} printed no path within {timeout} s "
                f"(exit status {code}); stderr:\n{fake.stderr()}"
            )
        fake.path = line.decode().strip()
        assert fake.path, f"{' '.join(argv)} printed an empty path"
        return fake

    def close(self) -> None:
        """Kill every fake still running (a failed test's leftovers)."""
        for fake in self.started:
            if fake.proc.poll() is None:
                fake.proc.send_signal(signal.SIGTERM)
                try:
                    fake.proc.wait(STOP_TIMEOUT)
                except subprocess.TimeoutExpired:
                    fake.proc.kill()
                    fake.proc.wait(STOP_TIMEOUT)
            if fake.proc.stdout is not None:
                with contextlib.suppress(OSError):
                    fake.proc.stdout.close()


def run_cli(
    *args: str | os.PathLike[str], timeout: float = RUN_TIMEOUT, **popen: object
) -> subprocess.CompletedProcess[str]:
    """``ranger-driver ARGS...`` to completion (killed after ``timeout`` s: AssertionError).

    ``popen`` goes to ``subprocess.run`` (e.g. ``preexec_fn``).
    """
    argv = [*CLI, *map(os.fspath, args)]
    try:
        return subprocess.run(
            argv,
            capture_output=True,
            text=True,
            timeout=timeout,
            stdin=subprocess.DEVNULL,
            env=_env(),
            **popen,
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(
            f"{' '.join(argv)} did not finish within {timeout} s; stderr:\n{exc.stderr or ''}"
        ) from None


def run_ok(
    *args: str | os.PathLike[str], timeout: float = RUN_TIMEOUT
) -> subprocess.CompletedProcess[str]:
    """``run_cli`` and assert exit status 0 (the message shows stderr)."""
    proc = run_cli(*args, timeout=timeout)
    assert proc.returncode == 0, (
        f"ranger-driver {' '.join(map(os.fspath, args))} exited {proc.returncode}; "
        f"stderr:\n{proc.stderr[-4000:]}"
    )
    return proc


def log_from(
    port: str, out: Path, *args: str | os.PathLike[str], timeout: float = RUN_TIMEOUT
) -> subprocess.CompletedProcess[str]:
    """``ranger-driver log PORT -o OUT --quiet ARGS...``, asserting exit 0."""
    return run_ok("log", port, "-o", out, "--quiet", *args, timeout=timeout)


def check_valid(log: Path) -> None:
    """``ranger-driver check LOG`` exits 0."""
    run_ok("check", log)


def read_records(log: Path) -> list[Record]:
    return list(iter_records(log))


def ranges_records(records: Iterable[Record]) -> list[RangesRecord]:
    return [r for r in records if isinstance(r, RangesRecord)]


def stamped_ranges(records: Iterable[Record]) -> list[RangesStampedRecord]:
    return [r for r in records if isinstance(r, RangesStampedRecord)]


def intensities_records(records: Iterable[Record]) -> list[IntensitiesRecord]:
    return [r for r in records if isinstance(r, IntensitiesRecord)]


def stamped_intensities(records: Iterable[Record]) -> list[IntensitiesStampedRecord]:
    return [r for r in records if isinstance(r, IntensitiesStampedRecord)]


def config_records(records: Iterable[Record]) -> list[ConfigRecord]:
    return [r for r in records if isinstance(r, ConfigRecord)]


def geometry_records(records: Iterable[Record]) -> list[GeometryRecord]:
    return [r for r in records if isinstance(r, GeometryRecord)]


def as_logged(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """``values`` as the log writes and the reader reads them back (``'%.3f'`` tokens)."""
    return np.array([float(f"{v:.3f}") for v in np.asarray(values, dtype=np.float64).tolist()])


def record_key(record: Record) -> tuple:
    """Everything a record carries (arrays as tuples), for comparing two logs record by record."""
    out: list = [type(record).__name__, record.timestamp, record.host, record.robot, record.index]
    for name in ("ranges", "intensities"):
        value = getattr(record, name, None)
        if value is not None:
            out.append(tuple(np.asarray(value).tolist()))
    for name in ("geometry", "config"):
        if hasattr(record, name):
            out.append(getattr(record, name))
    return tuple(out)


def wait_for(condition: Callable[[], object], timeout: float, what: str, poll: float = 0.02):
    """Poll ``condition`` until it is truthy (returned); AssertionError naming ``what`` after
    ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


def start_cli(*args: str | os.PathLike[str], workdir: Path) -> subprocess.Popen[bytes]:
    """``ranger-driver ARGS...`` in the background (stdout/stderr to files in ``workdir``)."""
    argv = [*CLI, *map(os.fspath, args)]
    with open(workdir / "bg.stdout", "wb") as out, open(workdir / "bg.stderr", "wb") as err:
        return subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=_env())
