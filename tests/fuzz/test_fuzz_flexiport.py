"""Fuzzing the flexiport log reader (ranger_driver/flexiport.py) with random and damaged files.

Oracles (bench/fuzzlib.py + the flexiport target): only
``FlexiportFormatError``/``CaptureFormatError``, never another exception;
clean files of either layout give back every record without warnings; every
chunk yielded holds exactly the bytes of a record in the file at its offset;
after one mutation, records before the damage are kept whenever the layout is
still recognised (the format has no checksums, so records after the damage
may be misframed: they are only required to be bytes of the file).
"""

from __future__ import annotations

from conftest import FUZZ, FUZZ_SMALL, TARGETS, assert_no_findings, mutation, mutations, seeds
from fuzzlib import judge, raw_case, run_case
from hypothesis import given
from hypothesis import strategies as st

from ranger_driver import flexiport as fx
from ranger_driver.capture import CaptureFormatError

T = TARGETS["flexiport"]


@FUZZ
@given(seed=seeds)
def test_clean_logs_read_back_exactly(seed):
    assert_no_findings(run_case(T, seed, "clean"))


@FUZZ
@given(seed=seeds, op=mutation)
def test_one_mutation(seed, op):
    assert_no_findings(run_case(T, seed, "single", [op]))


@FUZZ
@given(seed=seeds, ops=mutations)
def test_many_mutations(seed, ops):
    assert_no_findings(run_case(T, seed, "multi", ops))


@FUZZ
@given(data=st.binary(max_size=1500))
def test_random_bytes(data):
    assert_no_findings(judge(T, raw_case(data), "garbage", []))


@FUZZ_SMALL
@given(
    logr=st.binary(max_size=400),
    logw=st.binary(max_size=400),
    layout=st.sampled_from([None, "current", "old"]),
)
def test_merged_log_of_random_files(tmp_path_factory, logr, logw, layout):
    base = tmp_path_factory.mktemp("flex") / "x"
    files = {".logr": logr, ".logw": logw}
    for suffix, data in files.items():
        base.with_suffix(suffix).write_bytes(data)
    try:
        log = fx.FlexiportLog(base.with_suffix(".logr"), layout=layout)
        chunks = list(log)
    except CaptureFormatError:  # FlexiportFormatError is one
        return
    for c in chunks:
        data = files[".logr" if c.direction == "r" else ".logw"]
        hsize = log.files[0].record_header_size
        assert data[c.offset + hsize : c.offset + hsize + len(c.data)] == c.data
    times = [c.time_ns for c in chunks]
    assert len(chunks) == sum(f.records for f in log.files)
    assert times == sorted(times) or any("back" in w for w in log.warnings)
