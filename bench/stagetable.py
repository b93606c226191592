"""The per-stage tables the stage benchmarks print (``bench_scan_path``, ``bench_live_stages``):
one line a round and tree, then the medians of every stage side by side, with the ratio of
the first tree to the second."""

from __future__ import annotations

import statistics
from collections.abc import Sequence


def print_round(k: int, name: str, run: dict, stages: Sequence[str]) -> None:
    """Round ``k`` (from 0) of tree ``name``: µs a scan per stage, and its scans."""
    us = "  ".join(f"{s} {run['us'][s]:.1f}" for s in stages)
    print(f"round {k + 1} {name:<4} {us}  ({run['scans']} scans)", flush=True)


def print_medians(
    got: dict[str, list[dict]], stages: Sequence[str], width: int, title: str
) -> None:
    """``title``, then a row per stage: each tree's median over its runs, and the ratio."""
    trees = list(got)
    print(title)
    print(f"  {'stage':<{width}}" + "".join(f"{name:>9}" for name in trees)
          + ("    ratio" if len(trees) > 1 else ""))  # fmt: skip
    for stage in stages:
        med = [statistics.median(r["us"][stage] for r in got[n]) for n in trees]
        ratio = f"{med[0] / med[1]:9.2f}" if len(med) > 1 and med[1] else ""
        print(f"  {stage:<{width}}" + "".join(f"{m:9.1f}" for m in med) + ratio)
