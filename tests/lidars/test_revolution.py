"""The revolution assembler: SampleBatches of a rotating lidar -> fixed-size Player scans."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.assembler import AssemblySettings, ScanAssembler
from ranger_driver.devices.events import SampleBatch, SensorSpec
from ranger_driver.revolution import RevolutionAssembler, default_bins
from ranger_driver.session import NullWriter, ScanPipeline

SPEC = SensorSpec(
    model="TEST", unit=0.001, min_value=20, max_value=12000, scan_rate=10.0, samples_per_rev=360
)


def batch(angles, values, arrival=0.0, **kw) -> SampleBatch:
    angles = np.asarray(angles, dtype=np.float64)
    values = np.asarray(values, dtype=np.int64)
    return SampleBatch(
        angles, values, kw.pop("quality", None), kw.pop("valid", None), arrival, **kw
    )


def turns(n_turns: int, per_turn: int = 360, start: float = 0.0, value=1000) -> list[SampleBatch]:
    """Packets of 12 samples covering ``n_turns`` turns, angles from ``start``."""
    total = n_turns * per_turn
    angles = start + np.arange(total) * 360.0 / per_turn
    values = np.full(total, value) if np.isscalar(value) else np.asarray(value)
    return [
        batch(angles[i : i + 12], values[i : i + 12], arrival=i * 1e-4, sample_period=1e-4)
        for i in range(0, total, 12)
    ]


def run(batches, settings: AssemblySettings | None = None, spec: SensorSpec = SPEC):
    asm = RevolutionAssembler(settings or AssemblySettings())
    asm.set_spec(spec)
    scans = []
    for b in batches:
        for rev in asm.add(b):
            scans.append(asm.assemble(rev))
    return asm, scans


def test_default_bins_are_the_nominal_count_until_a_turn_is_seen():
    assert default_bins(450) == 450  # LD06 at 10 Hz: not 720 (3 bins in 8 would stay empty)
    assert default_bins(642.86) == 642  # even: an odd count puts device angle 0 on an edge
    assert default_bins(375) == 374
    assert default_bins(2160) == 2160
    assert default_bins(0) == 360


def stream(sample_rate: float, rate: float, seconds: float, *, drop=(), per=12, reported=True):
    """Packets of ``per`` samples of a head turning at ``rate`` Hz, sampling at
    ``sample_rate``/s (angles clockwise from 0), with the rate reported in each (LD06-like);
    the packets numbered in ``drop`` are lost."""
    n = int(sample_rate * seconds)
    t = np.arange(n) / sample_rate
    angles = np.mod(360.0 * rate * t, 360.0)
    out = []
    for k, i in enumerate(range(0, n, per)):
        if k in drop:
            continue
        out.append(
            batch(
                angles[i : i + per],
                np.full(min(per, n - i), 2000),
                arrival=t[min(i + per, n) - 1] + 0.001,
                sample_period=1.0 / sample_rate,
                rev_rate=rate if reported else None,
                contiguous=k - 1 not in drop and k > 0,
            )
        )
    return out


LD06 = SensorSpec(model="LD06", unit=0.001, min_value=20, max_value=12000, scan_rate=10.0,
                  samples_per_rev=450)  # fmt: skip


@pytest.mark.parametrize("rate", [5.0, 6.3, 7.0, 8.5, 10.0, 11.7, 13.0])
def test_default_bins_are_the_samples_a_turn_at_the_measured_rate(rate):
    """At every rate of the LD06's range (5-13 Hz, 4500 samples/s) the bins are the samples
    a turn gives at that rate, so a scene with returns everywhere leaves at most 1 % of the
    bins empty (a multiple of 360 above 4500/rate left up to 38 % empty)."""
    asm, scans = run(stream(4500.0, rate, 6.0 / rate), spec=LD06)
    assert abs(asm.bins - 4500.0 / rate) <= 1.5 and asm.bins % 2 == 0, asm.bins
    assert len(scans) >= 4 and {s.ranges.size for s in scans} == {asm.bins}
    for s in scans:
        assert (s.ranges == 0).mean() <= 0.01
    assert asm.config.angular_res == pytest.approx(2 * math.pi / asm.bins)


def test_a_first_turn_with_lost_packets_takes_its_count_from_its_steps():
    # packet 60 of the first whole turn (packets 38..75 at 10 Hz) is lost: its 438 samples
    # would be too few; its steps of 0.8 degree say 450
    asm, scans = run(stream(4500.0, 10.0, 0.6, drop={60}), spec=LD06)
    assert asm.bins == 450 and scans[0].ranges.size == 450
    assert asm.incomplete == 1


def test_a_first_turn_cut_short_unseen_takes_its_count_from_its_steps():
    # the link was lost in the first whole turn (packets 38..75) after packet 62 and the
    # batches after it say nothing of it (as after a replug): the turn that ends there has
    # 300 samples, a tenth short of what its steps of 0.8 degree say
    kept = [b for k, b in enumerate(stream(4500.0, 10.0, 0.6)) if not 62 < k < 76]
    asm, scans = run(kept, spec=LD06)
    assert asm.bins == 450


def test_bins_option_wins_over_the_measured_count():
    asm, scans = run(stream(4500.0, 7.0, 1.0), AssemblySettings(bins=360), spec=LD06)
    assert asm.bins == 360 and {s.ranges.size for s in scans} == {360}


def test_fixed_bin_count_and_half_open_turn():
    asm, scans = run(turns(4, start=5.0))
    assert len(scans) == 3  # the partial first turn (from 5 deg) is dropped, the last is open
    assert {s.ranges.size for s in scans} == {360}
    c = asm.config
    assert c.min_angle == -math.pi
    assert c.angular_res == 2 * math.pi / 360
    assert c.max_angle == pytest.approx(math.pi - 2 * math.pi / 360)
    assert (c.min_range, c.max_range) == (0.02, 12.0)
    assert all((s.ranges == 1.0).all() for s in scans)


def test_bins_override_and_nearest_return_wins():
    # 720 samples per turn into 360 bins: two per bin; the nearer one wins
    values = np.tile([3000, 1500], 360 * 3)
    asm, scans = run(turns(3, per_turn=720, start=0.25, value=values), AssemblySettings(bins=360))
    assert asm.bins == 360
    assert all((s.ranges == 1.5).all() for s in scans)


def test_device_right_is_player_minus_90_degrees():
    values = np.full(360 * 3, 4000)
    values[[90, 450, 810]] = 1234  # device 90 deg: the right side, clockwise from the front
    _, scans = run(turns(3, value=values))
    player_deg = -180 + np.flatnonzero(scans[0].ranges == 1.234)
    assert player_deg.tolist() == [-90]


def test_zero_offset_rotates_counter_clockwise():
    values = np.full(360 * 3, 4000)
    values[[0, 360, 720]] = 1234  # device front
    s = AssemblySettings(zero_offset=math.radians(30))
    _, scans = run(turns(3, value=values), s)
    assert (-180 + np.flatnonzero(scans[0].ranges == 1.234)).tolist() == [30]
    _, inverted = run(turns(3, value=values), AssemblySettings(invert=True))
    values[[0, 360, 720]] = 4000
    values[[90, 450, 810]] = 1234
    _, inverted = run(turns(3, value=values), AssemblySettings(invert=True))
    assert (-180 + np.flatnonzero(inverted[0].ranges == 1.234)).tolist() == [90]


@pytest.mark.parametrize(
    "policy, expected", [("raw", 0.0), ("zero", 0.0), ("max", 12.0), ("last-valid", 1.0)]
)
def test_invalid_returns_never_become_ranges(policy, expected):
    n = 360 * 3
    values = np.full(n, 1000)
    valid = np.ones(n, dtype=bool)
    values[[100, 460, 820]] = 53  # flagged invalid by the device (an XV-11 reading)
    valid[[100, 460, 820]] = False
    batches = [
        batch(
            np.arange(i, i + 12, dtype=float) % 360,
            values[i : i + 12],
            valid=valid[i : i + 12],
            arrival=i / 3600,
        )
        for i in range(0, n, 12)
    ]
    _, scans = run(batches, AssemblySettings(invalid=policy))
    bin_of_100 = 180 - 100  # Player -100 deg
    assert scans[0].ranges[bin_of_100] == expected
    assert 0.053 not in scans[0].ranges


def test_lost_packets_leave_empty_bins_and_are_counted():
    batches = turns(5)
    del batches[40]  # a packet of the second turn (the first one starting at 0 is dropped)
    asm, scans = run(batches)
    assert len(scans) == 3 and {s.ranges.size for s in scans} == {360}
    assert (scans[0].ranges == 0).sum() == 12
    assert asm.incomplete == 1


def test_lost_packets_across_angle_zero_still_end_the_turn():
    batches = turns(5)
    # from 300 deg of the second turn to 48 deg of the third: no step back of 180 deg
    del batches[55:64]
    asm, scans = run(batches)
    assert len(scans) == 3
    assert (scans[0].ranges == 0).sum() == 60  # 300..359 of the second turn
    assert (scans[1].ranges == 0).sum() == 48  # 0..47 of the third


def test_a_silence_longer_than_a_turn_ends_it():
    # 10 turns per second; a second and a half of nothing from 200 deg of the second turn
    # to 100 deg of a later one: the angles alone would show a step of -100 deg
    out = []
    t = 0.0
    for k in range(6):
        for i in range(0, 360, 12):
            lost = (k == 1 and i >= 200) or (k == 2 and i < 100)
            if not lost:
                out.append(
                    batch(
                        np.arange(i, i + 12.0),
                        np.full(12, 800),
                        arrival=t,
                        sample_period=1e-4,
                        rev_rate=10.0,
                    )
                )
            t += 0.1 / 30 + (1.5 if (k, i) == (1, 204) else 0.0)
    _, scans = run(out)
    assert len(scans) == 4  # turns 1 (cut short), 2 (begun late), 3, 4
    assert [int((s.ranges == 0).sum()) for s in scans] == [156, 108, 0, 0]


def test_small_steps_back_are_jitter():
    angles = np.arange(360 * 4) * 1.0
    angles[500] -= 1.5  # a sample measured out of order
    _, scans = run([batch(angles, np.full(angles.size, 700))])
    assert len(scans) == 2


@pytest.mark.parametrize("packet", [1, 7, 12, 1440])
def test_angles_scattered_back_and_forth_across_zero_start_one_turn(packet):
    # an LD08-style correction: each sample's angle moves back by 0..7 degrees with its
    # distance, so around angle 0 the samples cross it forward, back and forward again
    raw = np.arange(360 * 4) * 1.0 + 0.5
    shift = np.where(np.arange(raw.size) % 2 == 0, 6.5, 0.2)
    angles = np.mod(raw - shift, 360.0)
    out = [
        batch(angles[i : i + packet], np.full(angles[i : i + packet].size, 800), arrival=i * 1e-4)
        for i in range(0, angles.size, packet)
    ]
    _, scans = run(out)
    assert len(scans) == 3  # turns 2, 3 and 4 begin; the first, partial one is dropped
    assert all((s.ranges > 0).sum() >= 300 for s in scans)


def test_marked_revolutions_ignore_wraps():
    per = 360
    angles = (np.arange(per * 3) * 1.0 + 200.0) % 360  # marks at 200 deg, wraps at 0
    out = []
    for i in range(0, per * 3, 12):
        out.append(
            batch(
                angles[i : i + 12],
                np.full(12, 900),
                arrival=i / 3600,
                revolution_start=i % per == 0,
            )
        )
    _, scans = run(out)
    assert len(scans) == 2
    assert all((s.ranges == 0.9).all() for s in scans)


def test_intensities_from_quality():
    n = 360 * 3
    q = np.arange(n) % 256
    batches = [
        batch(
            np.arange(i, i + 12, dtype=float),
            np.full(12, 1000),
            quality=q[i : i + 12],
            arrival=i / 3600,
        )
        for i in range(0, n, 12)
    ]
    _, scans = run(batches)
    assert scans[0].intensities is not None
    # device angle 0 (quality 360 % 256 = 104 in the second turn) sits at Player 0: bin 180
    assert scans[0].intensities[180] == 104.0
    assert scans[0].exact[1][180] == 104


def test_rate_drift_issues_a_new_config():
    def at(rate: float, t0: float, turns_: int):
        out = []
        for _ in range(turns_):
            for i in range(0, 360, 12):
                out.append(
                    batch(np.arange(i, i + 12.0), np.full(12, 800), arrival=t0, rev_rate=rate)
                )
                t0 += 1 / rate / 30
        return out, t0

    first, t = at(10.0, 0.0, 3)
    second, t = at(10.3, t, 2)  # +3 %: no new config
    third, _ = at(12.0, t, 3)  # +20 %
    asm = RevolutionAssembler()
    asm.set_spec(SPEC)
    rates, versions = [], []
    for b in first + second + third:
        for rev in asm.add(b):
            asm.assemble(rev)
            rates.append(asm.config.frequency)
            versions.append(asm.config_version)
    assert rates[0] == 10.0 and versions[0] == 1
    assert 12.0 in rates and max(versions) == 2


def test_device_clock_wrapping_at_30000_gives_steady_stamps():
    spec = SensorSpec(
        model="LD06", scan_rate=10.0, samples_per_rev=360, clock_modulus=30000, min_value=20
    )
    batches = []
    t_dev = 29000  # the counter wraps during the run
    for k in range(40):
        for p in range(30):
            t = 1000.0 + (k * 30 + p) * (0.1 / 30)
            raw = int(t_dev + (k * 30 + p) * 100 / 30) % 30000
            jitter = 0.003 * ((k * 7 + p * 3) % 5) / 4
            batches.append(
                batch(
                    np.arange(p * 12, p * 12 + 12) * 1.0,
                    np.full(12, 1000),
                    arrival=t + 0.002 + jitter,
                    device_time=raw,
                    wire_delay=0.002,
                    sample_period=0.1 / 360,
                )
            )
    _, scans = run(batches, spec=spec)
    stamps = np.array([s.timestamp for s in scans])
    assert len(stamps) == 38  # the first turn (from angle 0, no wrap seen) and the open last
    periods = np.diff(stamps)
    assert np.allclose(periods, 0.1, atol=0.0015)
    assert stamps[-1] == pytest.approx(1000.0 + 38 * 0.1, abs=0.004)


def test_without_a_device_clock_the_earliest_packet_bounds_the_stamp():
    batches = []
    for k in range(5):
        for p in range(30):
            t = 50.0 + k * 0.1 + p * (0.1 / 30)  # first sample of packet p
            late = 0.0 if p == 17 else 0.004  # one packet came with the least latency
            batches.append(
                batch(
                    np.arange(p * 12, p * 12 + 12) * 1.0,
                    np.full(12, 1000),
                    arrival=t + 0.001 + late + 11 * (0.1 / 360),
                    wire_delay=0.001 + 11 * (0.1 / 360),
                    sample_period=0.1 / 360,
                )
            )
    _, scans = run(batches)
    assert [s.timestamp for s in scans] == pytest.approx([50.1, 50.2, 50.3])


class _Writer(NullWriter):
    def __init__(self):
        self.scans, self.configs = [], []

    def write_config(self, t, c):
        self.configs.append(c)

    def write_scan(self, scan, records, geometry, config):
        self.scans.append(scan)
        return 1


def test_pipeline_logs_revolutions_under_the_per_frame_rule():
    writer = _Writer()
    pipe = ScanPipeline(ScanAssembler(), writer, max_scans=2)
    pipe.handle([SPEC, *turns(6)])
    assert len(writer.scans) == 2 and pipe.report.scans == 2
    assert pipe.report.frames == 4  # 6 turns: the first (from 0, no wrap seen), the open last
    assert len(writer.configs) == 1
    writer = _Writer()
    pipe = ScanPipeline(ScanAssembler(), writer, deadline=turns(6)[70].arrival)
    pipe.handle([SPEC, *turns(6)])
    assert len(writer.scans) == 1  # only the turn completed before the deadline


@settings(max_examples=40, deadline=None)
@given(cuts=st.lists(st.integers(1, 360 * 4 - 1), max_size=20), seed=st.integers(0, 2**32 - 1))
def test_batching_does_not_change_the_bins(cuts, seed):
    angles = np.arange(360 * 4) * 1.0 + 0.4
    vals = np.random.default_rng(seed).integers(0, 12000, angles.size)
    whole = [batch(angles, vals)]
    edges = [0, *sorted(set(cuts)), angles.size]
    split = [batch(angles[a:b], vals[a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    _, a = run(whole)
    _, b = run(split)
    assert len(a) == len(b) == 2
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.ranges, y.ranges)


def test_a_raw_dump_without_any_clock_is_timed_by_the_sample_period():
    s = AssemblySettings(timestamps="device-only")
    batches = [
        batch(np.arange(i, i + 12) * 1.0, np.full(12, 900), arrival=7.0, sample_period=1e-3)
        for i in range(0, 360 * 4, 12)
    ]
    _, scans = run(batches, s)
    assert [x.timestamp for x in scans] == pytest.approx([7.36, 7.72])


def test_bins_and_zero_offset_from_the_config_file():
    from ranger_driver.config import parse_config

    config = parse_config({"scan": {"bins": 1080}, "geometry": {"zero_offset": 0.25}})
    settings = config.assembly_settings()
    assert (settings.bins, settings.zero_offset) == (1080, 0.25)
    asm = RevolutionAssembler(settings)
    asm.set_spec(SPEC)
    assert asm.bins == 1080


def _plain_wraps(last: float | None, lead: float, angles: np.ndarray) -> tuple[list[int], float]:
    """The revolution starts of one batch, written the plain way (np.diff over every
    sample): the reference for RevolutionAssembler._wraps and its early exit."""
    prev = np.concatenate([[angles[0] if last is None else last], angles[:-1]])
    step = np.mod(angles - prev, 360.0)
    step[step > 350.0] -= 360.0
    position = prev[0] + np.cumsum(step)
    ahead = prev[0] + lead
    furthest = np.maximum.accumulate(np.maximum(position, ahead))
    turns = np.floor(furthest / 360.0)
    starts = np.flatnonzero(np.diff(turns, prepend=np.floor(ahead / 360.0)) > 0).tolist()
    return starts, float(furthest[-1] - position[-1])


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.lists(st.floats(0.0, 360.0, exclude_max=True), min_size=1, max_size=30),
        min_size=1,
        max_size=12,
    )
)
def test_wrap_detection_equals_the_plain_computation(batches: list[list[float]]) -> None:
    asm = RevolutionAssembler()
    last, lead = None, 0.0
    for angles in batches:
        a = np.array(angles)
        want, lead = _plain_wraps(last, lead, a)
        assert asm._wraps(a) == want
        assert asm._lead == lead
        asm._last_angle = last = float(a[-1])
