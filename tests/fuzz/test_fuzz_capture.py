"""Fuzzing our capture reader (ranger_driver/capture.py) with random and damaged files.

Oracles (bench/fuzzlib.py + the capture target): only ``CaptureFormatError``
(caught and recorded), never another exception, with whole reads and with a
file that returns short reads; a clean file gives back every chunk; every
chunk yielded is byte-for-byte a whole record (header, data, CRC32) in the
file at its offset; strict and ``skip_corrupt`` readers agree up to the damage;
after one mutation every chunk before it is yielded, and ``skip_corrupt``
finds every intact chunk after it too.
"""

from __future__ import annotations

import io

from conftest import (
    FUZZ,
    TARGETS,
    assert_no_findings,
    cuts,
    mutation,
    mutations,
    seeds,
    substitution,
)
from fuzzlib import judge, raw_case, run_case
from hypothesis import given
from hypothesis import strategies as st

from ranger_driver import capture as cap

T = TARGETS["capture"]


@FUZZ
@given(seed=seeds, cuts=cuts)
def test_clean_captures_read_back_exactly(seed, cuts):
    assert_no_findings(run_case(T, seed, "clean", cuts=cuts))


@FUZZ
@given(seed=seeds, op=mutation, cuts=cuts)
def test_one_mutation(seed, op, cuts):
    assert_no_findings(run_case(T, seed, "single", [op], cuts))


@FUZZ
@given(seed=seeds, op=substitution)
def test_one_changed_byte(seed, op):
    assert_no_findings(run_case(T, seed, "substitute", [op]))


@FUZZ
@given(seed=seeds, ops=mutations)
def test_many_mutations(seed, ops):
    assert_no_findings(run_case(T, seed, "multi", ops))


@FUZZ
@given(data=st.binary(max_size=2000))
def test_random_bytes(data):
    assert_no_findings(judge(T, raw_case(data), "garbage", []))


@FUZZ
@given(body=st.binary(max_size=600))
def test_valid_header_then_random_bytes(body):
    data = cap.encode_header({"format": "ranger-driver capture"}) + body
    assert_no_findings(judge(T, raw_case(data), "garbage", []))


def test_stop_event_after_a_corrupted_chunk_is_found():
    # Found by this suite: the resync scan looked for b"r"/b"w" only, so an "e" chunk
    # behind damage was lost and the damage taken for a torn tail.
    good = cap.encode_header({}) + cap.encode_chunk("r", 1, b"abc")
    bad = bytearray(cap.encode_chunk("r", 2, b"xyz"))
    bad[-1] ^= 1
    stop = cap.encode_chunk("e", 3, b'{"event":"stop"}')
    data = good + bytes(bad) + stop
    reader = cap.CaptureReader(io.BytesIO(data), skip_corrupt=True)
    assert [(c.direction, c.data) for c in reader] == [
        ("r", b"abc"),
        ("e", b'{"event":"stop"}'),
    ]
    assert reader.corrupt_at == [len(good)]
