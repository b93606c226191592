"""The fake Hokuyo's truth file: what each scan really measured, and when, as text lines."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import IO


@dataclass(frozen=True)
class ScanTruth:
    """What the fake knows about one scan message it emitted."""

    scan_index: int  # revolution index since the fake started = scene index
    device_ts: int  # the 24-bit timestamp in the message
    t_step0: float  # monotonic s of step 0
    t_first: float  # monotonic s of the first returned step
    first_step: int
    last_step: int
    t_sent: float  # monotonic s at which the message is due on the link
    damaged: bool  # a fault changed or lost bytes of this message
    corrupted: bool  # the corrupt fault altered one payload character


class TruthWriter:
    """Writes ``ScanTruth`` records as text lines (format in ``TRUTH_HEADER``); flushed per line.

    Wall times are ``monotonic + (time.time() - time.monotonic())`` with the
    offset sampled once when the writer is created, so they are immune to
    wall-clock steps during the run.
    """

    TRUTH_HEADER = (
        "# ranger_driver fake truth v1\n"
        "# scan_index device_ts t_step0_wall t_first_wall t_step0_mono t_first_mono "
        "first_step last_step t_sent_mono damaged corrupted\n"
    )

    def __init__(self, path: str) -> None:
        self.path = path
        self.wall_offset = time.time() - time.monotonic()
        try:
            # never over a file that is there already: it may be a user's, not an old truth
            self._file: IO[str] | None = open(path, "x", encoding="ascii")
        except FileExistsError:
            size = os.path.getsize(path) if os.path.isfile(path) else 0
            raise ValueError(
                f"--truth {path}: exists ({size} bytes); the truth file is never overwritten:"
                " remove it or name another"
            ) from None
        self._file.write(self.TRUTH_HEADER)
        self._file.flush()

    def __call__(self, t: ScanTruth) -> None:
        if self._file is None:
            return
        w = self.wall_offset
        self._file.write(
            f"{t.scan_index} {t.device_ts} {t.t_step0 + w:.6f} {t.t_first + w:.6f} "
            f"{t.t_step0:.6f} {t.t_first:.6f} {t.first_step} {t.last_step} {t.t_sent:.6f} "
            f"{int(t.damaged)} {int(t.corrupted)}\n"
        )
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_truth(path: str) -> list[dict[str, float]]:
    """Parse a truth file back into dicts keyed by the header's field names."""
    names = TruthWriter.TRUTH_HEADER.splitlines()[1][2:].split()
    rows = []
    with open(path, encoding="ascii") as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            values = line.split()
            row = {}
            for name, value in zip(names, values, strict=True):
                row[name] = float(value) if "." in value else int(value)
            rows.append(row)
    return rows
