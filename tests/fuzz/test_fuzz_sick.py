"""Fuzzing the SICK LMS telegram framer and reply parser (devices/sick_lms.py).

Oracles (bench/fuzzlib.py): ``TelegramDecoder`` never raises and
``parse_reply`` raises only ``SickFormatError``; the same items however the
stream is chunked (``expire`` at the end); replies built with the module's
encoders decode exactly; every telegram emitted is re-checked against the
bytes with ``crc16_reference``; after one mutation every untouched telegram is
still found; a changed byte never passes the CRC at a telegram's own offset.
A lone ACK/NAK byte has no protection, so a corrupted telegram's payload bytes
0x06/0x15 surfacing as ControlBytes are counted, not failed.
"""

from __future__ import annotations

import pytest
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

NAMES = ["sick", "sick-requests"]  # LMS replies (the adapter), host requests (the fake)


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(seed=seeds, cuts=cuts)
def test_clean_telegrams_decode_exactly(name, seed, cuts):
    assert_no_findings(run_case(TARGETS[name], seed, "clean", cuts=cuts))


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(seed=seeds, op=mutation, cuts=cuts)
def test_one_mutation_keeps_every_other_telegram(name, seed, op, cuts):
    assert_no_findings(run_case(TARGETS[name], seed, "single", [op], cuts))


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(seed=seeds, op=substitution)
def test_one_changed_byte_fails_the_crc(name, seed, op):
    assert_no_findings(run_case(TARGETS[name], seed, "substitute", [op]))


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(seed=seeds, ops=mutations, cuts=cuts)
def test_many_mutations(name, seed, ops, cuts):
    assert_no_findings(run_case(TARGETS[name], seed, "multi", ops, cuts))


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(data=st.binary(max_size=3000), cuts=cuts)
def test_random_bytes(name, data, cuts):
    assert_no_findings(judge(TARGETS[name], raw_case(data), "garbage", cuts))


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(seed=seeds)
def test_fragments_of_telegrams_glued_together(name, seed):
    assert_no_findings(run_case(TARGETS[name], seed, "garbage"))
