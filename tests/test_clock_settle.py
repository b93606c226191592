"""The device clock's block close runs after the closing scan's stamp (``DeviceClock.settle``),
and the pipeline runs it once the scan's lines are written: off the path from a reply's
arrival to its lines, with the same stamps whether it runs then or at the next sample.

In simulated time: scan streams of ``helpers.clock_streams`` into clocks directly, and a
fake UTM-30LX's recorded chunks (``helpers.passive.Link``) through a replay pipeline.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from helpers.clock_streams import clock_report, simulate, tm_burst
from helpers.passive import Link

from ranger_driver.assembler import ScanAssembler
from ranger_driver.clock import DeviceClock
from ranger_driver.devices.registry import create_adapter
from ranger_driver.fakes.hokuyo.emulator import HokuyoFake
from ranger_driver.session import NullWriter, ScanPipeline, run_replay

#: answers that wait for a 2 ms firmware loop (as in test_clock_calibration)
SLOW = (0.002, 0.004)


def _eager() -> DeviceClock:
    """The reference: a clock whose envelope closes its blocks inside update()."""
    clock = DeviceClock()
    clock.envelope.defer_close = False
    return clock


def _stream(seconds: float = 12.0, seed: int = 3):
    run = simulate(seconds=seconds, latency=(0.004, 0.012), seed=seed)
    return list(zip(run.rel.tolist(), run.raw.tolist(), run.arrival.tolist(), strict=True))


@pytest.mark.parametrize("burst", [False, True], ids=["no-tm", "tm-burst"])
def test_a_settled_clock_is_the_eager_clock_and_only_closing_stamps_differ(burst: bool) -> None:
    deferred, eager = DeviceClock(), _eager()
    if burst:
        tm_burst(deferred, seed=7, answer=SLOW)
        tm_burst(eager, seed=7, answer=SLOW)
    closes = []
    for i, (rel, raw, arrival) in enumerate(_stream()):
        got, want = deferred.update(raw, arrival), eager.update(raw, arrival)
        if deferred.settle():
            closes.append(rel)
            # made with the envelope and the phase line before the close, as the scans
            # before it were: the refits move a stamp by less than a tick (the phase line's
            # by up to one: tracked or not; the drift's by tens of us after a few seconds)
            assert got == pytest.approx(want, abs=deferred.tick)
        else:
            assert got == want, f"scan {i} at {rel:.3f} s"
        assert not deferred.settle()  # nothing left: a second call does nothing
        assert clock_report(deferred) == clock_report(eager)
    # one close a block (1 device second), each after the scan that crossed its end
    assert len(closes) == 11
    assert all(
        b - a == pytest.approx(1.0, abs=0.03) for a, b in zip(closes, closes[1:], strict=False)
    )


READERS = (
    lambda clock, raw: clock.rate,
    lambda clock, raw: clock.offset,
    lambda clock, raw: clock.to_host(raw),
    lambda clock, raw: clock.calibrated_latency,
    lambda clock, raw: clock.current_phase,
    lambda clock, raw: clock.rate_known,
)


def test_the_close_waits_for_settle_and_every_other_call_runs_it_first() -> None:
    clock, never = DeviceClock(), DeviceClock()
    due = 0
    for _, raw, arrival in _stream(seconds=8.0):
        blocks = len(clock.envelope._blocks)
        stamp = clock.update(raw, arrival)
        assert stamp == never.update(raw, arrival)  # never settled but by its next update
        assert len(clock.envelope._blocks) == blocks  # update() closes nothing itself
        if clock.envelope.close_due is not None:
            READERS[due % len(READERS)](clock, raw)  # each reader runs the close first
            assert clock.envelope.close_due is None
            assert len(clock.envelope._blocks) == blocks + 1
            due += 1
    assert due == 7
    assert clock_report(clock) == clock_report(never)


def _recording(seconds: float) -> list[SimpleNamespace]:
    link = Link(create_adapter("hokuyo", {"model": "UTM-30LX"}), HokuyoFake("UTM-30LX"))
    link.run(seconds)
    return [
        SimpleNamespace(direction=d, time_ns=round(t * 1e9), data=data)
        for d, t, data in link.chunks
    ]


class _Recorder(NullWriter):
    """Notes each scan written (its stamp) in ``events``, beside the clocks' closes."""

    def __init__(self, events: list) -> None:
        self.events = events

    def write_scan(self, scan, records, geometry, config) -> int:
        self.events.append(("write", scan.timestamp))
        return 1


def _replay(chunks: list[SimpleNamespace], settle: bool) -> list:
    events: list = []

    class Noted(DeviceClock):
        def update(self, raw, arrival):
            events.append(("update",))
            return super().update(raw, arrival)

        def settle(self) -> bool:
            ran = super().settle()
            if ran:
                events.append(("close",))
            return ran

    pipeline = ScanPipeline(ScanAssembler(clock_factory=Noted), _Recorder(events), warn=print)
    if not settle:  # as a replay that leaves every close to the next sample
        pipeline._settle_clocks = lambda: None
    run_replay(chunks, create_adapter("hokuyo", {}, passive=True), pipeline)
    return events


def test_the_pipeline_closes_after_the_lines_are_written_with_the_same_stamps() -> None:
    chunks = _recording(3.5)
    events = _replay(chunks, settle=True)
    closes = [i for i, e in enumerate(events) if e[0] == "close"]
    assert len(closes) >= 2
    for i in closes:
        # the closing scan: its stamp, then its lines, then the close, then the next scan
        assert [e[0] for e in events[i - 2 : i]] == ["update", "write"]
        assert i + 1 == len(events) or events[i + 1][0] == "update"
    lazy = _replay(chunks, settle=False)
    stamps = [e[1] for e in events if e[0] == "write"]
    assert stamps == [e[1] for e in lazy if e[0] == "write"]  # bit for bit
    # there each close ran inside the next scan's update, before its stamp
    late = [i for i, e in enumerate(lazy) if e[0] == "close"]
    assert len(late) == len(closes) and all(lazy[i - 1][0] == "update" for i in late)
