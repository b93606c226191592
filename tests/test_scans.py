"""The reading API: read_scans / read_log against the lines the writer wrote."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import ranger_driver
from ranger_driver.logreader import ConfigRecord, GeometryRecord, LogFormatError, RangesRecord
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan, Size

CONFIG = RangerConfig(
    -math.radians(135), math.radians(135), math.radians(0.25), 0.023, 30.0, 0.001, 40.0
)
GEOM = Geometry.single_element(Pose(0.1, 0, 0.2, 0, 0, 0.5), Size(0.06, 0.06, 0.087))


def _write(path: Path, scans: list[Scan], records: str = "plain", index: int = 0) -> None:
    with LogWriter(str(path), index=index) as w:
        w.write_geometry(1.0, GEOM)
        w.write_config(1.0, CONFIG)
        for scan in scans:
            w.write_scan(scan, records=records, geometry=GEOM, config=CONFIG)


def _scans(n: int, beams: int = 1081, intensities: bool = True) -> list[Scan]:
    rng = np.random.default_rng(n)
    out = []
    for i in range(n):
        mm = rng.integers(0, 30000, beams)
        out.append(Scan(1.7e9 + 0.025 * i, mm / 1000.0, mm % 5000 * 1.0 if intensities else None))
    return out


def _tokens_of(path: Path, subtype: str) -> list[list[float]]:
    out = []
    for line in path.read_text().splitlines():
        t = line.split()
        if len(t) > 7 and t[5] == "001" and t[6] == subtype:
            out.append([float(x) for x in t[8 : 8 + int(t[7])]])
    return out


@pytest.mark.parametrize("records", ["plain", "stamped", "both"])
@pytest.mark.parametrize("suffix", [".log", ".log.gz"])
def test_scans_equal_the_lines(tmp_path: Path, records: str, suffix: str) -> None:
    path = tmp_path / f"a{suffix}"
    written = _scans(20)
    _write(path, written, records)
    scans = list(ranger_driver.read_scans(path))
    assert len(scans) == 20
    if suffix == ".log":
        lines = _tokens_of(path, "001" if records != "stamped" else "002")
        intens = _tokens_of(path, "003" if records != "stamped" else "004")
        for scan, r, i in zip(scans, lines, intens, strict=True):
            assert scan.ranges.tolist() == r
            assert scan.intensities is not None and scan.intensities.tolist() == i
    for scan, w in zip(scans, written, strict=True):
        assert scan.time == pytest.approx(w.timestamp, abs=5e-4)
        assert scan.index == 0
        assert scan.ranges.dtype == np.float64 and not scan.ranges.flags.writeable
        assert np.array_equal(scan.ranges, w.ranges)
        assert np.array_equal(scan.intensities, w.intensities)
        assert scan.config is not None and scan.config.max_range == pytest.approx(30.0)
        assert scan.geometry is not None
        assert scan.geometry.pose.yaw == pytest.approx(0.5)


def test_angles_and_points(tmp_path: Path) -> None:
    path = tmp_path / "a.log"
    mm = np.full(1081, 1000)
    mm[0] = 5  # below min_range: masked
    mm[540] = 2000
    _write(path, [Scan(2.0, mm / 1000.0)])
    (scan,) = ranger_driver.read_scans(path)
    angles = scan.angles()
    assert angles[0] == pytest.approx(-math.radians(135), abs=1e-6)
    assert angles[-1] == pytest.approx(math.radians(135), abs=1e-6)
    assert angles[540] == pytest.approx(0.0, abs=1e-9)
    assert scan.angle_increment() == pytest.approx(math.radians(0.25), rel=1e-6)
    pts = scan.points()
    assert pts.shape == (1081, 2)
    assert pts.mask[0].all() and not pts.mask[1:].any()
    assert pts[540].tolist() == pytest.approx([2.0, 0.0], abs=1e-9)
    assert pts[-1].tolist() == pytest.approx([-math.sqrt(0.5), math.sqrt(0.5)], abs=1e-5)


def test_scan_without_config_says_so(tmp_path: Path) -> None:
    path = tmp_path / "a.log"
    with LogWriter(str(path)) as w:
        w.write_scan(Scan(2.0, [1.0, 2.0]))
    (scan,) = ranger_driver.read_scans(path)
    assert scan.config is None
    with pytest.raises(ValueError, match="line 9: scan of index 0 has no config"):
        scan.angles()


def test_several_devices_and_the_index_filter(tmp_path: Path) -> None:
    buf = io.BytesIO()
    a, b = _scans(3, 10), _scans(4, 20)
    w0, w1 = LogWriter(buf, index=0), LogWriter(io.BytesIO(), index=1)
    lines = [
        w0.format_config(1.0, CONFIG),
        w1.format_config(1.0, RangerConfig(0, 1, 0.1, 0, 8, 0.01, 10)),
    ]
    for i in range(4):
        if i < 3:
            lines.append(w0.format_scan(a[i]))
        lines.append(w1.format_scan(b[i]))
    path = tmp_path / "two.log"
    path.write_bytes(b"".join(lines))
    all_scans = list(ranger_driver.read_scans(path))
    assert [s.index for s in all_scans] == [0, 1, 0, 1, 0, 1, 1]
    ones = list(ranger_driver.read_scans(path, index=1))
    assert [s.ranges.size for s in ones] == [20] * 4
    assert all(s.config is not None and s.config.max_range == 8 for s in ones)
    assert all(np.array_equal(s.ranges, w.ranges) for s, w in zip(ones, b, strict=True))


def test_orphan_intensities_strict_and_lenient(tmp_path: Path) -> None:
    path = tmp_path / "a.log"
    with LogWriter(str(path)) as w:
        w.write_intensities(1.0, np.array([1.0, 2.0]))
        w.write_ranges(2.0, np.array([1.0, 2.0]))
        w.write_intensities(2.0, np.array([1.0, 2.0, 3.0]))
    with pytest.raises(
        LogFormatError, match=r"a\.log:9: 1:3 intensities .* follow no range record"
    ):
        list(ranger_driver.read_scans(path))
    (scan,) = ranger_driver.read_scans(path, lenient=True)
    assert scan.intensities is None and scan.ranges.tolist() == [1.0, 2.0]


def test_read_log_gives_the_raw_records(tmp_path: Path) -> None:
    path = tmp_path / "a.log"
    _write(path, _scans(2, intensities=False))
    recs = list(ranger_driver.read_log(path))
    assert [type(r) for r in recs] == [GeometryRecord, ConfigRecord, RangesRecord, RangesRecord]
    assert recs[2].line == 11


def test_package_is_typed() -> None:
    from importlib.resources import files

    assert files("ranger_driver").joinpath("py.typed").is_file()


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        hnp.arrays(np.int64, st.integers(1, 40), elements=st.integers(0, 70000)),
        min_size=1,
        max_size=5,
    ),
    st.sampled_from(["plain", "stamped", "both"]),
)
def test_round_trip_property(
    tmp_path_factory: pytest.TempPathFactory, mms: list[np.ndarray], records: str
) -> None:
    path = tmp_path_factory.mktemp("p") / "p.log"
    written = [Scan(10.0 + i, mm / 1000.0, mm.astype(float)) for i, mm in enumerate(mms)]
    _write(path, written, records)
    got = list(ranger_driver.read_scans(path))
    assert len(got) == len(written)
    for g, w in zip(got, written, strict=True):
        assert np.array_equal(g.ranges, w.ranges) and np.array_equal(g.intensities, w.intensities)
