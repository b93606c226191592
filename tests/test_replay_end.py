"""``replay --scans N`` of a long capture stops reading it soon after the Nth scan
(``session.ReplayEnd``): the chunks recorded within the linger after it (a live run's stop)
are fed, the rest of the capture is not read at all. In-process, simulated time."""

from __future__ import annotations

from types import SimpleNamespace

from helpers.passive import Link

from ranger_driver.assembler import ScanAssembler
from ranger_driver.devices.registry import create_adapter
from ranger_driver.fakes.hokuyo.emulator import HokuyoFake
from ranger_driver.session import REPLAY_LINGER, NullWriter, ScanPipeline, run_replay

SECONDS = 12.0  # recorded: 480 scans of a UTM-30LX at 40 Hz


def _recording() -> list[SimpleNamespace]:
    link = Link(create_adapter("hokuyo", {"model": "UTM-30LX"}), HokuyoFake("UTM-30LX"))
    link.run(SECONDS)
    return [
        SimpleNamespace(direction=d, time_ns=round(t * 1e9), data=data)
        for d, t, data in link.chunks
    ]


def _replay(chunks: list[SimpleNamespace], max_scans: int | None) -> tuple[int, int]:
    """(scans written, chunks the replay took from the recording)."""
    taken = 0

    def source():
        nonlocal taken
        for chunk in chunks:
            taken += 1
            yield chunk

    pipeline = ScanPipeline(ScanAssembler(), NullWriter(), max_scans=max_scans, warn=print)
    report = run_replay(source(), create_adapter("hokuyo", {}, passive=True), pipeline)
    return report.scans, taken


def test_a_replay_of_the_first_scans_reads_only_their_part_of_the_capture():
    chunks = _recording()
    everything, taken_all = _replay(chunks, None)
    assert taken_all == len(chunks) and everything > 400
    scans, taken = _replay(chunks, 5)
    assert scans == 5
    # fed up to the linger after the 5th scan, not beyond: the rest is never read
    last = chunks[taken - 1].time_ns / 1e9 if taken < len(chunks) else None
    assert last is not None and taken < len(chunks) // 2
    fifth = chunks[0].time_ns / 1e9 + 5 / 40
    assert last <= fifth + REPLAY_LINGER + 1.0


def test_the_linger_feeds_what_a_live_stop_would_read():
    chunks = _recording()
    _, taken = _replay(chunks, 5)
    fed = chunks[: taken - 1]  # the last one taken ended the replay unfed
    span = (fed[-1].time_ns - chunks[0].time_ns) / 1e9
    assert span >= REPLAY_LINGER  # the linger's chunks were fed
