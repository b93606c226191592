"""open_device: live scans from the fakes through the same path as `ranger-driver log`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ranger_driver
from ranger_driver.cli import main
from ranger_driver.config import ConfigError

URL = "fake://hokuyo?model=UTM-30LX"


def test_scans_arrive_with_config_and_intensities() -> None:
    with ranger_driver.open_device(URL, scans=5, intensities=True) as dev:
        scans = list(dev)
    assert len(scans) == 5
    for scan in scans:
        assert scan.ranges.size == 1081 and scan.ranges.dtype == np.float64
        assert scan.intensities is not None and scan.intensities.size == 1081
        assert scan.config is not None
        assert scan.config.min_angle == pytest.approx(-math.radians(135), abs=1e-3)
        assert scan.geometry is not None
        assert scan.points().shape == (1081, 2)
    times = [s.time for s in scans]
    assert times == sorted(times) and times[-1] - times[0] > 0
    assert dev.report.scans == 5


def test_logging_at_the_same_time_gives_the_same_scans(tmp_path: Path) -> None:
    log = tmp_path / "live.log"
    with ranger_driver.open_device(URL, scans=4, log=log, records="both") as dev:
        live = list(dev)
    assert main(["check", str(log)]) == 0
    logged = list(ranger_driver.read_scans(log))
    assert len(logged) == len(live) == 4
    for a, b in zip(live, logged, strict=True):
        assert a.time == pytest.approx(b.time, abs=5e-4)
        assert np.array_equal(a.ranges, b.ranges)
        assert a.config is not None and b.config is not None
        assert a.config.max_range == pytest.approx(b.config.max_range, abs=1e-6)


def test_leaving_early_stops_the_device(tmp_path: Path) -> None:
    with ranger_driver.open_device("fake://rangefinder?preset=tfmini") as dev:
        for n, scan in enumerate(dev):
            assert scan.ranges.size == 1
            if n == 3:
                break
    assert dev.report.scans >= 4
    assert list(dev) == []  # the run has ended: iterating again ends at once


def _cli_error(capsys, *argv: str) -> str:  # type: ignore[no-untyped-def]
    capsys.readouterr()
    assert main(list(argv)) == 2
    return capsys.readouterr().err.strip().removeprefix("ranger-driver: ")


@pytest.mark.parametrize(
    ("url", "settings", "flags"),
    [
        ("fake://nosuch", {}, []),
        (URL, {"cluster": 0}, ["--cluster", "0"]),
        ("fake://rangefinder", {}, []),
        (URL, {"variant": "180,0.5"}, ["--variant", "180,0.5"]),
    ],
)
def test_bad_urls_and_settings_fail_as_the_cli_does(
    tmp_path: Path, capsys, url: str, settings: dict, flags: list[str]
) -> None:
    expected = _cli_error(capsys, "log", url, "-o", str(tmp_path / "x.log"), *flags)
    with pytest.raises(ConfigError) as info:
        ranger_driver.open_device(url, **settings)
    assert str(info.value) == expected


def test_unknown_setting_is_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown setting colour \(known: .*intensities"):
        ranger_driver.open_device(URL, colour="red")


def test_a_port_that_does_not_open_is_an_error(tmp_path: Path) -> None:
    with pytest.raises((ConfigError, ranger_driver.DeviceError), match="nope"):
        ranger_driver.open_device(str(tmp_path / "nope"))


class _FailingRun:
    """A run whose session fails after two scans (the device goes away for good)."""

    def __init__(self, push) -> None:  # type: ignore[no-untyped-def]
        self.push = push
        self.report = None
        self.stopped = False

    def run(self) -> None:
        self.push("scan 1")
        self.push("scan 2")
        raise RuntimeError("device gone: no reply for 5 s")

    def request_stop(self) -> None:
        self.stopped = True

    def close(self) -> None:
        pass


def test_a_failed_run_raises_from_the_iteration_after_its_scans() -> None:
    from ranger_driver.live import LiveDevice

    dev = LiveDevice(None, 8)
    dev._run = _FailingRun(dev._push)
    got = []
    with pytest.raises(ranger_driver.DeviceError, match="device gone"):
        with dev.start():
            for scan in dev:
                got.append(scan)
    assert got == ["scan 1", "scan 2"]
    assert dev._run.stopped


def test_a_slow_caller_misses_scans_not_the_run() -> None:
    from ranger_driver.live import LiveDevice

    dev = LiveDevice(None, 2)
    for i in range(5):
        dev._push(i)
    assert dev.dropped == 3
    assert [dev._queue.get_nowait() for _ in range(2)] == [3, 4]
