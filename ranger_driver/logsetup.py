"""The log side of a run: the writer with the configured Player fields, and its ending."""

from __future__ import annotations

import sys
from typing import Any

from ranger_driver.config import RunConfig
from ranger_driver.console import warn
from ranger_driver.logformat import DEFAULT_HOST, DEFAULT_ROBOT


def open_writer(config: RunConfig, out: str, **options: Any) -> Any:
    """The log writer for ``out`` ('-' = stdout) with the configured host/robot/index."""
    from ranger_driver.logwriter import LogWriter

    return LogWriter(
        sys.stdout.buffer if out == "-" else out,
        host=config.get("log.host", DEFAULT_HOST),
        robot=config.get("log.robot", DEFAULT_ROBOT),
        index=config.get("log.index", 0),
        **options,
    )


def finish_log(writer: Any, report: Any, *, summary: bool) -> bool:
    """Append the end-of-run comment (when ``summary``) and close; False if that failed."""
    from ranger_driver.logwriter import LogWriteError

    try:
        if summary:
            writer.write_comment(f"end of run: {report.summary()}")
        writer.close()
    except (OSError, LogWriteError) as exc:
        warn(f"cannot finish the log: {exc}")
        return False
    return True
