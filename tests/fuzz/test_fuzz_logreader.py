"""Fuzzing the Player log reader (ranger_driver/logreader.py) with logs from ``LogWriter``.

Oracles (bench/fuzzlib.py + the logreader target): strict and lenient reading
raise only ``LogFormatError`` (caught and recorded), from a file path and from
a text stream alike; a clean log reads back to exactly the values written
(ranges, intensities, geometry, config, header fields) in both modes; after
one mutation every record on a line wholly before the damage still reads back
exactly.
"""

from __future__ import annotations

import io

import pytest
from conftest import FUZZ, TARGETS, assert_no_findings, cuts, mutation, mutations, seeds
from fuzzlib import judge, raw_case, run_case
from hypothesis import given
from hypothesis import strategies as st

from ranger_driver.logreader import LogFormatError, iter_records

T = TARGETS["logreader"]

# Fixed finding, kept as regression tests below: the strict reader took tokens Player's
# readlog reads differently (Python float/split are more liberal than atof and C isspace).
KNOWN: tuple[str, ...] = ()
_LINE = "0001700000000.000 16777343 6665 ranger 00 001 001 0002 1.000 2.000 \n"

_TOKENS = st.sampled_from(
    ["ranger", "1", "2", "3", "4", "5", "0", "0001", "1.5", "-0.0", "nan", "inf", "1e400",
     "#", "##", "laser", "99999999999", "1_0", "0x10", "+1", "-1", "", "\t", "\x85", "\xa0"]
)  # fmt: skip


@FUZZ
@given(seed=seeds, cuts=cuts)
def test_clean_logs_read_back_exactly(seed, cuts):
    assert_no_findings(run_case(T, seed, "clean", cuts=cuts))


@FUZZ
@given(seed=seeds, op=mutation, cuts=cuts)
def test_one_mutation(seed, op, cuts):
    assert_no_findings(run_case(T, seed, "single", [op], cuts), KNOWN)


@FUZZ
@given(seed=seeds, ops=mutations)
def test_many_mutations(seed, ops):
    assert_no_findings(run_case(T, seed, "multi", ops), KNOWN)


@FUZZ
@given(data=st.binary(max_size=1500))
def test_random_bytes(data):
    assert_no_findings(judge(T, raw_case(data), "garbage", []), KNOWN)


@FUZZ
@given(lines=st.lists(st.lists(_TOKENS, max_size=30).map(" ".join), max_size=8))
def test_token_soup_only_raises_log_format_error(lines):
    text = "".join(line + "\n" for line in lines)
    for lenient in (False, True):
        try:
            for record in iter_records(io.StringIO(text, newline="\n"), lenient=lenient):
                assert record.line >= 1
        except LogFormatError as exc:
            assert 1 <= exc.line <= len(lines)


def test_underscore_in_a_value_is_rejected():
    # '.' -> '_' is one corrupted byte; strict mode reads 1000.0 where writelog wrote 1.000
    with pytest.raises(LogFormatError):
        list(iter_records(io.StringIO(_LINE.replace("1.000", "1_000"), newline="\n")))


def test_non_c_whitespace_is_rejected():
    with pytest.raises(LogFormatError):
        list(iter_records(io.StringIO(_LINE.replace("1.000 ", "1.000\xa0"), newline="\n")))
