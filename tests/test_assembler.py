"""The scan assembler: units, angles, config, invert, invalid policies, timestamps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.assembler import (
    AssemblyError,
    AssemblySettings,
    ScanAssembler,
    fill_invalid,
    to_metres,
)
from ranger_driver.devices.events import DeviceFrame, SensorSpec

URG = SensorSpec(
    model="URG-04LX",
    unit=0.001,
    min_value=20,
    max_value=5600,
    steps_per_rev=1024,
    front_step=384,
    first_step=44,
    last_step=725,
    scan_rate=10.0,
)
UTM = SensorSpec(
    model="UTM-30LX",
    unit=0.001,
    min_value=23,
    max_value=60000,
    steps_per_rev=1440,
    front_step=540,
    first_step=0,
    last_step=1080,
    scan_rate=40.0,
)


def frame(values, *, first_step=0, cluster=1, skip=0, intensities=None, arrival=100.0, dt=None):
    return DeviceFrame(
        values=np.asarray(values, dtype=np.int64),
        intensities=None if intensities is None else np.asarray(intensities),
        arrival=arrival,
        device_time=dt,
        first_step=first_step,
        cluster=cluster,
        skip=skip,
    )


def assembler(spec=UTM, **kw) -> ScanAssembler:
    a = ScanAssembler(AssemblySettings(timestamps="host", **kw))
    a.set_spec(spec)
    return a


def test_config_follows_the_returned_steps_of_a_urg():
    a = assembler(URG)
    a.assemble(frame(np.full(682, 1000), first_step=44))
    c = a.config
    assert c.min_angle == pytest.approx((44 - 384) * 2 * math.pi / 1024)
    assert c.max_angle == pytest.approx((725 - 384) * 2 * math.pi / 1024)
    assert c.angular_res == pytest.approx(2 * math.pi / 1024)
    assert (c.min_range, c.max_range, c.range_res) == (0.02, 5.6, 0.001)
    assert c.frequency == 10.0


def test_cluster_and_skip_shape_the_config():
    a = assembler(UTM)
    a.assemble(frame(np.full(361, 500), first_step=0, cluster=3, skip=1))
    c = a.config
    assert c.max_angle == pytest.approx((1080 - 540) * 2 * math.pi / 1440)
    assert c.angular_res == pytest.approx(3 * 2 * math.pi / 1440)
    assert c.frequency == 20.0


def test_millimetres_become_the_nearest_double_to_metres():
    mm = np.arange(65536)
    assert np.array_equal(to_metres(mm, 0.001), mm / 1000)
    a = assembler(UTM)
    scan = a.assemble(frame([1234, 23, 60000]))
    assert scan.ranges.tolist() == [1.234, 0.023, 60.0]
    assert not scan.ranges.flags.writeable


def test_invert_reverses_and_mirrors():
    a = assembler(URG, invert=True)
    scan = a.assemble(frame([100, 200, 300], first_step=44, intensities=[1, 2, 3]))
    assert scan.ranges.tolist() == [0.3, 0.2, 0.1]
    assert scan.intensities.tolist() == [3.0, 2.0, 1.0]
    plain = assembler(URG)
    plain.assemble(frame([100, 200, 300], first_step=44))
    assert a.config.min_angle == pytest.approx(-plain.config.max_angle)
    assert a.config.max_angle == pytest.approx(-plain.config.min_angle)


@pytest.mark.parametrize(
    ("policy", "expected"),
    [
        ("raw", [0.007, 1.0, 0.0, 0.0, 2.0, 0.019]),
        ("zero", [0.0, 1.0, 0.0, 0.0, 2.0, 0.0]),
        ("max", [60.0, 1.0, 60.0, 60.0, 2.0, 60.0]),
        ("last-valid", [1.0, 1.0, 1.0, 1.0, 2.0, 2.0]),
    ],
)
def test_invalid_policies(policy, expected):
    a = assembler(UTM, invalid=policy)
    assert a.assemble(frame([7, 1000, 0, 0, 2000, 19])).ranges.tolist() == expected


def test_last_valid_with_no_valid_value_gives_zeros():
    a = assembler(UTM, invalid="last-valid")
    assert a.assemble(frame([1, 2, 3])).ranges.tolist() == [0.0, 0.0, 0.0]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 100), min_size=1, max_size=50))
def test_fill_invalid_takes_the_nearest_valid_before(values):
    arr = np.array(values, dtype=float)
    valid = arr >= 20
    out = fill_invalid(arr, valid)
    for i in range(len(values)):
        if valid[i]:
            assert out[i] == arr[i]
        elif valid[:i].any():
            assert out[i] == arr[np.flatnonzero(valid[:i])[-1]]
        elif valid.any():
            assert out[i] == arr[np.flatnonzero(valid)[0]]
        else:
            assert out[i] == 0.0


def test_single_beam_sensor_has_zero_angles():
    spec = SensorSpec(model="tfmini", unit=0.01, min_value=30, max_value=1200, scan_rate=100.0)
    a = assembler(spec)
    scan = a.assemble(frame([250], intensities=[900]))
    assert scan.ranges.tolist() == [2.5]
    c = a.config
    assert (c.min_angle, c.max_angle, c.angular_res) == (0.0, 0.0, 0.0)
    assert (c.min_range, c.max_range, c.frequency) == (0.3, 12.0, 100.0)


def test_overrides_replace_the_device_values():
    a = assembler(UTM, min_range=0.1, max_range=30.0, frequency=39.5)
    a.assemble(frame([1000]))
    assert (a.config.min_range, a.config.max_range, a.config.frequency) == (0.1, 30.0, 39.5)


def test_config_version_moves_only_when_the_layout_changes():
    a = assembler(UTM)
    a.assemble(frame([1, 2, 3]))
    a.assemble(frame([4, 5, 6]))
    assert a.config_version == 1
    a.assemble(frame([4, 5], first_step=10))
    assert a.config_version == 2


def test_sequence_numbers_count_scans():
    a = assembler(UTM)
    assert [a.assemble(frame([1])).seq for _ in range(3)] == [0, 1, 2]


def test_a_frame_before_any_spec_is_an_error():
    with pytest.raises(AssemblyError):
        ScanAssembler().assemble(frame([1]))


def test_host_mode_stamps_with_arrival_and_device_mode_with_the_clock():
    host = assembler(UTM)
    assert host.assemble(frame([1], arrival=123.5, dt=1000)).timestamp == 123.5
    dev = ScanAssembler(AssemblySettings(timestamps="device"))
    dev.set_spec(UTM)
    stamps = [
        dev.assemble(frame([1], arrival=1000.0 + 0.025 * k + 0.004, dt=5000 + 25 * k)).timestamp
        for k in range(200)
    ]
    # device clock is perfect here: the stamps are evenly spaced, and they are the arrival
    # less the time the device needed to finish the revolution (steps 0..1080 of 1440 at 40 Hz)
    assert np.allclose(np.diff(stamps), 0.025, atol=1e-3)
    finish = 1081 / (1440 * 40.0)
    assert abs(stamps[-1] - (1000.0 + 0.025 * 199 + 0.004 - finish)) < 1e-3


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="invalid policy"):
        AssemblySettings(invalid="nan")
    with pytest.raises(ValueError, match="timestamps"):
        AssemblySettings(timestamps="gps")
