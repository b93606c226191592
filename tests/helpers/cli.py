"""Running the real ``ranger-driver`` CLI as a subprocess, always with a deadline."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

CLI = (sys.executable, "-m", "ranger_driver")
RUN_TIMEOUT = 60.0  # s for one `log`/`check`/`replay` run
_background = itertools.count()


def cli_env() -> dict[str, str]:
    """The environment for CLI subprocesses (unbuffered, so output arrives as it is printed)."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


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
            env=cli_env(),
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


def start_cli(
    *args: str | os.PathLike[str], workdir: Path, name: str | None = None
) -> tuple[subprocess.Popen[bytes], Path]:
    """``ranger-driver ARGS...`` in the background; returns the process and its stderr file.

    stdout goes to ``workdir/NAME.stdout``, stderr to ``workdir/NAME.stderr`` (NAME: the
    command and a serial number unless given); the caller stops the process
    (``stop_process`` in a ``finally``).
    """
    argv = [*CLI, *map(os.fspath, args)]
    name = name or f"{os.fspath(args[0]) if args else 'cli'}-{next(_background)}"
    err_path = workdir / f"{name}.stderr"
    with open(workdir / f"{name}.stdout", "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(
            argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=cli_env()
        )
    return proc, err_path


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Kill ``proc`` if it still runs and reap it (for ``finally`` blocks)."""
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout)
