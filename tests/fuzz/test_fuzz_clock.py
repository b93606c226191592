"""Fuzzing ``DeviceClock.update`` (ranger_driver/clock.py): garbage raises ValueError only.

Any pair of values, of any type, either gives a finite host time or raises
ValueError; wild but well-typed sequences (counter resets and wraps, host
clock steps both ways, bursts) never raise and always map to finite times.
"""

from __future__ import annotations

import math

from conftest import FUZZ, TARGETS, assert_no_findings, seeds
from hypothesis import given
from hypothesis import strategies as st

from ranger_driver.clock import DeviceClock

T = TARGETS["clock"]

anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.binary(max_size=8),
    st.complex_numbers(),
    st.lists(st.integers(), max_size=2),
)


@FUZZ
@given(pairs=st.lists(st.tuples(anything, anything), max_size=40))
def test_garbage_pairs_raise_value_error_only(pairs):
    clock = DeviceClock()
    for raw, arrival in pairs:
        try:
            out = clock.update(raw, arrival)
        except ValueError:
            continue
        assert isinstance(out, float) and math.isfinite(out)


@FUZZ
@given(
    steps=st.lists(
        st.tuples(st.integers(-(1 << 24), 1 << 25), st.floats(-1e4, 1e4, allow_nan=False)),
        max_size=200,
    ),
    bits=st.sampled_from([24, 32]),
)
def test_well_typed_wild_sequences_never_raise(steps, bits):
    clock = DeviceClock(wrap_bits=bits)
    raw, host = 0, 1.7e9
    for step, dt in steps:
        raw = (raw + step) % (1 << bits)
        host += dt
        out = clock.update(raw, host)
        assert math.isfinite(out)
        assert math.isfinite(clock.to_host(raw))


@FUZZ
@given(seed=seeds)
def test_seeded_mixed_sequences(seed):
    assert_no_findings(T.run(seed, "single"))
