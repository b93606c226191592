"""``ranger-driver fake KIND ...`` subprocesses on real ptys, none outliving its test.

``FakeProcesses.start`` waits, with a deadline, for the path the fake prints;
``FakeProcess.stop_cleanly`` sends SIGTERM, asserts exit 0 and returns the
counters the fake printed; ``FakeProcesses.close`` (the ``fakes`` fixture's
teardown) kills whatever a failing test left running.
"""

from __future__ import annotations

import contextlib
import os
import re
import selectors
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from ranger_driver.fakes.hokuyo import read_truth

from .cli import CLI, cli_env

#: s for a fake to print its pty path: a cold interpreter imports numpy, and on a loaded
#: machine that alone has taken over 20 s (a wait on a condition: no cost when it is quick)
START_TIMEOUT = 60.0
STOP_TIMEOUT = 10.0  # s for a fake to exit after SIGTERM


def _tail(path: Path, limit: int = 4000) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")[-limit:]
    except OSError:
        return ""


@dataclass
class FakeProcess:
    """A running ``ranger-driver fake`` subprocess and the path clients open."""

    proc: subprocess.Popen[bytes]
    kind: str
    path: str
    stderr_path: Path
    argv: tuple[str, ...]
    truth: Path | None = None  # the Hokuyo fake's truth file (``start(..., truth=True)``)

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

    def stop_cleanly(self) -> dict[str, int]:
        """Stop with SIGTERM, assert exit status 0; returns ``counters()``."""
        code = self.stop()
        assert code == 0, f"fake exited {code} after SIGTERM; stderr:\n{self.stderr()}"
        return self.counters()

    def seconds_to_stop(self) -> float:
        """SIGTERM; the seconds until the process exited (asserting exit status 0)."""
        t0 = time.monotonic()
        code = self.stop()
        took = time.monotonic() - t0
        assert code == 0, f"fake exited {code} after SIGTERM; stderr:\n{self.stderr()}"
        return took

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(STOP_TIMEOUT)

    def counters(self) -> dict[str, int]:
        """``ranger-driver fake hokuyo: scans 190, replies 6, ...`` (printed at exit) -> dict."""
        marker = f"fake {self.kind}: "
        lines = [ln for ln in self.stderr().splitlines() if marker in ln]
        if not lines:
            return {}
        return {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", lines[-1].split(marker, 1)[1])}

    def rows(self) -> list[dict]:
        """The rows of the truth file (what the Hokuyo fake sent)."""
        assert self.truth is not None, "start the fake with truth=True"
        return read_truth(str(self.truth))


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

    def start(
        self, kind: str, *args: str, truth: bool = False, timeout: float = START_TIMEOUT
    ) -> FakeProcess:
        """``ranger-driver fake KIND ARGS...``; returns once it printed the path to open.

        ``truth``: the Hokuyo fake writes its truth file to ``fake.truth`` (``fake.rows()``).
        """
        return self._ready(self._spawn(kind, args, truth), timeout)

    def start_many(
        self, specs: list[tuple[str, ...]], timeout: float = START_TIMEOUT
    ) -> list[FakeProcess]:
        """Each spec ``(KIND, ARGS...)`` started at once (their start-ups overlap, which
        saves the suite time on two cores), returned once every one printed its path."""
        spawned = [self._spawn(kind, args, False) for kind, *args in specs]
        return [self._ready(fake, timeout) for fake in spawned]

    def _spawn(self, kind: str, args: tuple[str, ...] | list[str], truth: bool) -> FakeProcess:
        n = len(self.started)
        truth_path = self.workdir / f"truth-{kind}-{n}.txt" if truth else None
        argv = (*CLI, "fake", kind, *args)
        if truth_path is not None:
            argv += ("--truth", str(truth_path))
        stderr_path = self.workdir / f"fake-{kind}-{n}.stderr"
        with open(stderr_path, "wb") as err:
            proc = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, env=cli_env()
            )
        fake = FakeProcess(proc, kind, "", stderr_path, argv, truth_path)
        self.started.append(fake)
        return fake

    def _ready(self, fake: FakeProcess, timeout: float) -> FakeProcess:
        """``fake`` once it printed the path to open (its first stdout line)."""
        line = _read_first_line(fake.proc, timeout)
        argv = " ".join(fake.argv)
        if not line:
            code = fake.proc.poll()
            raise AssertionError(
                f"{argv} printed no path within {timeout} s "
                f"(exit status {code}); stderr:\n{fake.stderr()}"
            )
        fake.path = line.decode().strip()
        assert fake.path, f"{argv} printed an empty path"
        return fake

    def close(self) -> None:
        """Stop every fake still running (a failed test's leftovers)."""
        for fake in self.started:
            if fake.proc.poll() is None:
                fake.proc.send_signal(signal.SIGTERM)
                try:
                    fake.proc.wait(STOP_TIMEOUT)
                except subprocess.TimeoutExpired:
                    fake.kill()
            if fake.proc.stdout is not None:
                with contextlib.suppress(OSError):
                    fake.proc.stdout.close()
