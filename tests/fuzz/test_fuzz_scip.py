"""Fuzzing ``ScipParser`` (devices/scip.py) with clean, mutated and random reply streams.

Oracles (bench/fuzzlib.py): never an exception; the same events however the
bytes are chunked; clean replies built with the module's encoders decode
exactly; every emitted scan/info reply is re-derived from the raw bytes
(echo, status, timestamp and every data line's checksum); after one mutation
every untouched reply still decodes at its shifted offset; a one-byte
substitution never yields SCIP 2.0 data with a wrong value.
"""

from __future__ import annotations

import random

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
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.devices import scip

T = TARGETS["scip"]

# Fixed findings, kept as regression tests below: info lines and TM1 clocks with bytes the
# 6-bit checksum cannot see; a SCIP 1.1 G reply that lost its empty line.
KNOWN: tuple[str, ...] = ()


@FUZZ
@given(seed=seeds, cuts=cuts)
def test_clean_streams_decode_exactly(seed, cuts):
    assert_no_findings(run_case(T, seed, "clean", cuts=cuts))


@FUZZ
@given(seed=seeds, op=mutation, cuts=cuts)
def test_one_mutation_keeps_every_other_reply(seed, op, cuts):
    assert_no_findings(run_case(T, seed, "single", [op], cuts), KNOWN)


@FUZZ
@given(seed=seeds, op=substitution, cuts=cuts)
def test_one_changed_byte_never_gives_wrong_data(seed, op, cuts):
    assert_no_findings(run_case(T, seed, "substitute", [op], cuts), KNOWN)


@FUZZ
@given(seed=seeds, ops=mutations, cuts=cuts)
def test_many_mutations_never_crash_or_invent_replies(seed, ops, cuts):
    assert_no_findings(run_case(T, seed, "multi", ops, cuts))


@FUZZ
@given(data=st.binary(max_size=2000), cuts=cuts)
def test_random_bytes(data, cuts):
    assert_no_findings(judge(T, raw_case(data), "garbage", cuts))


@FUZZ
@given(seed=seeds)
def test_fragments_of_replies_glued_together(seed):
    assert_no_findings(run_case(T, seed, "garbage"))


@settings(FUZZ, max_examples=15)
@given(seed=seeds, size=st.integers(60_000, 150_000), cuts=cuts)
def test_overlong_garbage_is_dropped_and_parsing_resumes(seed, size, cuts):
    # Past MAX_BLOCK bytes without an empty line the parser drops bytes ("overflow");
    # the replies after the junk must still come out, whatever the chunking.
    rng = random.Random(seed)
    clean, units = T.clean(rng)
    junk = bytes(rng.choice(b"GD0123;\n") for _ in range(size)).replace(b"\n\n", b"\n")
    data = junk + b"\n\n" + clean
    res = judge(T, raw_case(data), "garbage", cuts)
    assert_no_findings(res)
    got = set(T.decode(data, cuts))
    shift = len(junk) + 2
    for u in units:
        assert (u.key[0] + shift,) + u.key[1:] in got


# --- reproducers of open findings -----------------------------------------------------


def test_info_line_with_a_control_byte_is_rejected():
    good = scip.encode_info_reply(b"PP", [("MODL", "UTM-30LX[x")])
    bad = good.replace(b"[x", b"\x1bx")  # '[' 0x5B -> ESC 0x1B: the checksum stays right
    (ev,) = scip.ScipParser().feed(bad)
    assert isinstance(ev, scip.BadReply)


def test_scip1_g_reply_without_empty_line_does_not_swallow_the_next_reply():
    g = scip.encode_scip1_scan_reply(b"G00000101", [100, 200])
    stream = g[:-1] + b"\x7f\n" + b"SCIP2.0\n0\n\n"  # G's empty line lost, a noise byte
    events = scip.ScipParser().feed(stream)
    assert any(isinstance(e, scip.SwitchReply) for e in events)


def test_tm1_clock_with_a_flipped_top_bit_is_rejected():
    line = scip.encode_timestamp_line(0)  # b"00000\n"
    bad = line[:3] + bytes([line[3] ^ 0x80]) + line[4:]  # same checksum modulo 64
    (ev,) = scip.ScipParser().feed(scip.encode_reply(b"TM1", b"00", bad))
    assert isinstance(ev, scip.BadReply) or ev.timestamp == 0  # it says 128
