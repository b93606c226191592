"""Unplugging an in-process fake (``fakes.pty.PtyHost``) while a background ``log`` runs."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

from ranger_driver.fakes.pty import PtyHost

from .logs import count_scans
from .waiting import wait_for


def unplug_while_logging(
    host: PtyHost,
    proc: subprocess.Popen,
    err: Path,
    out: Path,
    cycles: int,
    outage: float,
    timeout: float = 20.0,
) -> None:
    """Unplug ``host`` ``cycles`` times for ``outage`` s while ``proc`` (``start_cli("log",
    ...)`` writing ``out``, its stderr in ``err``) logs: each unplug once 3 more scans are in
    ``out``, each followed by the log's "reconnected to"; then 3 more scans, SIGINT, and
    exit status 0. Every wait is on a condition (``timeout`` s each), never a sleep."""
    for cycle in range(cycles + 1):
        seen = count_scans(out)
        wait_for(
            lambda seen=seen: count_scans(out) >= seen + 3 or proc.poll() is not None,
            timeout,
            f"scans after reconnect {cycle}",
        )
        assert proc.poll() is None, err.read_text()
        if cycle == cycles:
            break
        host.disconnect(outage)
        wait_for(
            lambda c=cycle: err.read_text().count("reconnected to") > c or proc.poll() is not None,
            timeout,
            f"reconnect {cycle + 1}",
        )
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=15) == 0, err.read_text()
