"""Shared pieces of the fuzz suite: bench/ on the path, hypothesis strategies, settings.

The oracles and the mutation functions live in ``bench/fuzzlib.py`` and
``bench/fuzz_targets.py`` (plain modules, no hypothesis) so that
``bench/fuzz_long.py`` runs exactly the same checks for many more cases. Here
hypothesis chooses the seeds of the clean streams, the mutations (plain tuples,
so they shrink) and the chunk boundaries.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

BENCH = Path(__file__).resolve().parents[2] / "bench"
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import fuzz_targets  # noqa: E402
import fuzzlib  # noqa: E402

#: bounded for CI: the whole tests/fuzz directory stays well under a minute on 2 cores
FUZZ = settings(
    max_examples=120,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FUZZ_SMALL = settings(FUZZ, max_examples=60)

TARGETS = fuzz_targets.targets()

seeds = st.integers(0, 2**32 - 1)
positions = st.integers(0, 1 << 20)

#: one mutation: bit flip, byte overwrite, insertion, deletion, duplication, truncation,
#: or a splice onto a second clean stream
mutation = st.one_of(
    st.tuples(st.just("flip"), positions, st.integers(0, 7)),
    st.tuples(st.just("set"), positions, st.integers(0, 255)),
    st.tuples(st.just("insert"), positions, st.binary(min_size=1, max_size=40)),
    st.tuples(st.just("delete"), positions, st.integers(1, 60)),
    st.tuples(st.just("dup"), positions, st.integers(1, 60)),
    st.tuples(st.just("truncate"), positions),
    st.tuples(st.just("splice"), positions, positions),
)
substitution = st.one_of(
    st.tuples(st.just("flip"), positions, st.integers(0, 7)),
    st.tuples(st.just("set"), positions, st.integers(0, 255)),
)
mutations = st.lists(mutation, min_size=2, max_size=6)

#: chunk boundaries (positions are reduced modulo the stream length)
cuts = st.one_of(
    st.just([]),
    st.lists(st.integers(0, 1 << 16), min_size=1, max_size=40),
    st.integers(1, 7).map(lambda step: list(range(step, 4096, step))),
)


def assert_no_findings(res: fuzzlib.Result, known: tuple[str, ...] = ()) -> None:
    """Fail with every finding except those containing a ``known`` marker.

    Known findings are open bugs, each pinned by a strict-xfail reproducer in the
    same test file, so fixing one turns that reproducer into a failure that asks
    for its marker to be removed here.
    """
    left = [f for f in res.findings if not any(k in f for k in known)]
    assert not left, "\n".join(left)
