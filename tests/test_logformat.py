"""Tests for ranger_driver.logformat: byte-exact number formatting and the header text."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ranger_driver import logformat as fmt
from ranger_driver.model import Geometry, Pose, RangerConfig, Size


def _reference(values: np.ndarray) -> bytes:
    # Independent of the module under test: Python's own %-formatting, value by value.
    return "".join("%.3f " % v for v in values.tolist()).encode()  # noqa: UP031 - the spec


def test_every_whole_millimetre_matches_percent_format() -> None:
    mm = np.arange(fmt.TABLE_MAX + 1) / 1000.0
    assert fmt.format_ranges(mm) == _reference(mm)


def test_every_table_entry_is_its_own_percent_format() -> None:
    for i in range(0, fmt.TABLE_MAX + 1, 997):
        assert fmt.table_entry(fmt.MM_TABLE, i) == ("%.3f " % (i / 1000)).encode()
        assert fmt.table_entry(fmt.INT_TABLE, i) == ("%.3f " % float(i)).encode()  # noqa: UP031


@pytest.mark.parametrize(("table", "scale", "width"), [("MM_TABLE", 1000, 7), ("INT_TABLE", 1, 10)])
def test_the_tables_are_percent_format_padded_with_nul(table: str, scale: int, width: int) -> None:
    """Every entry, byte for byte with its padding: the tables are built without formatting
    a value, so each one is checked against Python's own %-format of the double."""
    want = b"".join((b"%.3f " % (i / scale)).ljust(width, b"\0") for i in range(fmt.TABLE_MAX + 1))
    assert getattr(fmt, table).tobytes() == want


def test_every_integer_intensity_matches_percent_format() -> None:
    values = np.arange(fmt.TABLE_MAX + 1, dtype=np.float64)
    assert fmt.format_intensities(values) == _reference(values)


@pytest.mark.parametrize(
    "value",
    [-0.0, 0.0, -0.001, 0.0005, 0.0015, 65.535, 65.536, 65.5355, 1e-300, 123456.789, -12.0],
)
def test_edge_values_fall_back_correctly(value: float) -> None:
    values = np.array([1.0, value, 2.0])
    assert fmt.format_ranges(values) == _reference(values)
    assert fmt.format_intensities(values) == _reference(values)


def test_negative_zero_is_not_taken_from_the_table() -> None:
    assert fmt.format_ranges(np.array([-0.0])) == b"-0.000 "
    assert fmt.format_intensities(np.array([-0.0])) == b"-0.000 "


@settings(max_examples=150, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        st.integers(0, 300),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    )
)
def test_random_doubles_match_percent_format(values: np.ndarray) -> None:
    assert fmt.format_ranges(values) == _reference(values)
    assert fmt.format_intensities(values) == _reference(values)


@settings(max_examples=100, deadline=None)
@given(
    hnp.arrays(np.int64, st.integers(0, 300), elements=st.integers(-5, 70000)),
    st.data(),
)
def test_mixed_millimetre_and_other_values(mm: np.ndarray, data: st.DataObject) -> None:
    values = mm / 1000.0
    if values.size:
        i = data.draw(st.integers(0, values.size - 1))
        values[i] = data.draw(st.floats(-100, 100))
    assert fmt.format_ranges(values) == _reference(values)


def test_every_quarter_millimetre_matches_percent_format() -> None:
    """k / 4000 m for every k up to 65.535 m: a quarter of them (k = 2 mod 4) lie within an
    ulp of a decimal tie, and some (0.1875 = 3/16) are exact binary ties."""
    quarters = np.arange(4 * fmt.TABLE_MAX + 4) / 4000.0
    assert fmt.format_ranges(quarters) == _reference(quarters)
    ties = quarters[2::4]
    for near in (np.nextafter(ties, 0.0), np.nextafter(ties, 100.0)):
        assert fmt.format_ranges(near) == _reference(near)


def _near_tie(k: int, ulps: int) -> float:
    """A double ``ulps`` steps from the double nearest (k + 0.5) / 1000 m."""
    v = (k + 0.5) / 1000.0
    step = np.inf if ulps > 0 else -np.inf
    for _ in range(abs(ulps)):
        v = float(np.nextafter(v, step))
    return v


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(0.0, 70.0),
            st.floats(0.0, 1e12),
            st.builds(_near_tie, st.integers(0, 70000), st.integers(-3, 3)),
            st.integers(0, 70 * 2**16).map(lambda k: k / 2.0**16),  # binary fractions: ties
        ),
        min_size=1,
        max_size=40,
    )
)
def test_nearest_thousandths_are_the_digits_of_percent_format(values: list[float]) -> None:
    v = np.array(values)
    want = [int(("%.3f" % x).replace(".", "")) for x in values]  # noqa: UP031 - the spec
    assert fmt.nearest_thousandths(v).tolist() == want
    assert fmt.format_ranges(v) == _reference(v)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="finite"):
        fmt.format_ranges(np.array([1.0, bad]))
    with pytest.raises(ValueError, match="finite"):
        fmt.format_intensities(np.array([bad]))


def test_header_block_is_writelogs() -> None:
    lines = fmt.HEADER.decode().split("\n")
    assert lines[-1] == ""
    assert lines[0] == "## Player version 3.0.2 "
    assert lines[1] == "## File version 0.3.0 "
    assert lines[-2] == "## - Following the common header is the message payload "
    assert len(lines) - 1 == 8
    four_token = [line for line in lines if len(line.split()) == 4]
    assert four_token[-1] == "## File version 0.3.0 "
    assert all(line.split()[0] == "##" for line in lines[:-1])


def test_line_header_golden() -> None:
    assert fmt.line_header(12.5, 16777343, 6665, 3, 1, 2) == (
        b"0000000012.500 16777343 6665 ranger 03 001 002 "
    )


def test_geometry_and_config_golden() -> None:
    geometry = Geometry(
        pose=Pose(0.1, -0.25, 1.0, 0.0, 0.0, 3.14159),
        size=Size(0.05, 0.06, 0.07),
        element_poses=(Pose(x=-12.3456),),
        element_sizes=(),
    )
    assert fmt.format_geometry(geometry) == (
        b"+00.100 -00.250 +01.000 +00.000 +00.000 +03.142 +00.050 +00.060 +00.070 "
        b"0001 -12.346 +00.000 +00.000 +00.000 +00.000 +00.000 0000 "
    )
    config = RangerConfig(-2.35619, 2.35619, 0.0043633, 0.02, 30.0, 0.001, 40.0)
    assert fmt.format_config_stamped(config) == (
        b"-2.3562 2.3562 0.0044 0.0200 30.0000 0.0010 40.0000 "
    )
    assert fmt.format_config_reply(config) == (
        b"-2.356190 2.356190 0.004363 0.020000 30.000000 0.001000 40.000000 "
    )
    assert fmt.format_stamped_tail(None, None) == b"0 0 "


def test_comment_must_be_one_line() -> None:
    assert fmt.format_comment("started") == b"# started\n"
    with pytest.raises(ValueError):
        fmt.format_comment("two\nlines")
