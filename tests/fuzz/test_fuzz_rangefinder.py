"""Fuzzing the rangefinder frame engine (devices/frames.py) for every built-in preset.

Oracles (bench/fuzzlib.py): never an exception; the same frames and
rejections however the stream is chunked, and from the numpy path and the
plain-Python path alike; frames built with ``encode_frame`` decode exactly;
every decoded frame is re-derived from the bytes at its offset (header,
checksum recomputed bit by bit, fields; ASCII: the line, its pattern, and no
value read across a line break); after one mutation every untouched frame is
still decoded; with a checksum, a changed byte never yields a wrong value at
the frame's own offset.
"""

from __future__ import annotations

import pytest
from conftest import (
    FUZZ_SMALL,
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

from ranger_driver.devices.frames import make_decoder
from ranger_driver.devices.rangefinder import list_presets, load_preset

PRESETS = list_presets()

# Open finding, pinned by the strict-xfail reproducer below: with ``strip = [0x0D]``
# a line whose LF was lost merges with the next one into a different number.
KNOWN: dict[str, tuple[str, ...]] = {}


def _target(preset):
    return TARGETS[f"rangefinder:{preset}"]


@pytest.mark.parametrize("preset", PRESETS)
@FUZZ_SMALL
@given(seed=seeds, cuts=cuts)
def test_clean_frames_decode_exactly(preset, seed, cuts):
    assert_no_findings(run_case(_target(preset), seed, "clean", cuts=cuts))


@pytest.mark.parametrize("preset", PRESETS)
@FUZZ_SMALL
@given(seed=seeds, op=mutation, cuts=cuts)
def test_one_mutation_keeps_every_other_frame(preset, seed, op, cuts):
    res = run_case(_target(preset), seed, "single", [op], cuts)
    assert_no_findings(res, KNOWN.get(preset, ()))


@pytest.mark.parametrize("preset", PRESETS)
@FUZZ_SMALL
@given(seed=seeds, op=substitution)
def test_one_changed_byte(preset, seed, op):
    res = run_case(_target(preset), seed, "substitute", [op])
    assert_no_findings(res, KNOWN.get(preset, ()))


@pytest.mark.parametrize("preset", PRESETS)
@FUZZ_SMALL
@given(seed=seeds, ops=mutations)
def test_many_mutations(preset, seed, ops):
    assert_no_findings(run_case(_target(preset), seed, "multi", ops), KNOWN.get(preset, ()))


@pytest.mark.parametrize("preset", PRESETS)
@FUZZ_SMALL
@given(data=st.binary(max_size=3000), cuts=cuts)
def test_random_bytes(preset, data, cuts):
    res = judge(_target(preset), raw_case(data), "garbage", cuts)
    assert_no_findings(res, KNOWN.get(preset, ()))


def test_lightware_ascii_lost_lf_does_not_merge_two_readings():
    # "10.01\r\n" then "5.25\r\n" with the first LF lost: 15.25 m (in range) comes out.
    got = make_decoder(load_preset("lightware-ascii")).feed(b"10.01\r5.25\r\n")
    assert got.values.tolist() in ([], [525])
