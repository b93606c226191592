"""The live terminal view: sector bars, and silence when stderr is not a terminal."""

from __future__ import annotations

import io

import numpy as np

from ranger_driver.liveview import LiveView, sector_bars
from ranger_driver.model import Scan
from ranger_driver.session import RunReport


def test_nearer_sectors_get_taller_blocks():
    ranges = np.array([10.0] * 10 + [1.0] * 10 + [0.0] * 10)
    bars = sector_bars(ranges, 3, 10.0)
    assert bars[0] == " " and bars[1] == "▇" and bars[2] == " "


def test_bars_never_exceed_the_columns():
    assert len(sector_bars(np.linspace(0.1, 5, 1081), 80, 5.0)) == 80
    assert len(sector_bars(np.array([1.0]), 80, 5.0)) == 1


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_view_draws_only_on_a_terminal():
    scan = Scan(timestamp=0.0, ranges=np.ones(100))
    quiet = io.StringIO()
    LiveView(quiet).update(scan, RunReport(scans=1))
    assert quiet.getvalue() == ""
    tty = _Tty()
    view = LiveView(tty, fps=1000.0)
    view.update(scan, RunReport(scans=1))
    assert "scans 1" in tty.getvalue()
