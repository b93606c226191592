"""Long fuzz run over every parser: N seeded cases each, a table of rates and findings.

    python bench/fuzz_long.py --cases 100000                # every parser
    python bench/fuzz_long.py --cases 20000 --parser scip --parser 'rangefinder:*'
    python bench/fuzz_long.py --parser scip --replay 1234:single   # one case, in detail
    python bench/fuzz_long.py --list

Columns: cases/s (each case decodes its stream twice, whole and in pieces,
plus any cross-check), findings (cases with at least one oracle violation),
wrong (findings where a parser returned values its input does not hold),
exceptions by type (the allowed ones included, e.g. FlexiportFormatError),
notes (counters: ``undetected_*`` frames the format itself cannot tell from
real ones, ``blind_*`` checksum blind spots, ``moved_or_echo_changed`` ...).

Each parser gets ``--cases`` cases, cycling through the modes clean, single
(one mutation of any kind), substitute (one changed byte), multi (2-6
mutations) and garbage. The oracles are those of ``ranger_driver.fuzzing``; the
same code runs, bounded, in ``tests/test_fuzz.py``. Case ``i`` of a run with
``--seed S`` uses seed ``S * 2**32 + i``, printed with every finding so it can
be replayed. Exit status 1 when anything was found.
"""

from __future__ import annotations

import argparse
import fnmatch
import re
import sys
import time
from collections import Counter

from ranger_driver import fuzzing


def _select(names: list[str], patterns: list[str] | None) -> list[str]:
    if not patterns:
        return names
    chosen = [n for n in names if any(fnmatch.fnmatchcase(n, p) or n == p for p in patterns)]
    if not chosen:
        raise SystemExit(f"no parser matches {patterns}; known: {', '.join(names)}")
    return chosen


def _replay(target: fuzzing.Target, spec: str) -> int:
    seed_text, _, mode = spec.partition(":")
    seed = int(seed_text, 0)
    mode = mode or "single"
    if target.name != "clock":
        case = fuzzing.make_case(target, seed, mode)
        print(f"{target.name} seed {seed} mode {mode}: ops {case.ops}")
        print(f"clean stream ({case.clean_len} bytes): {case.clean[:400]!r}")
        print(f"fed stream ({len(case.stream)} bytes): {case.stream[:400]!r}")
    res = target.run(seed, mode)
    for f in res.findings:
        print("FINDING:", f)
    print("exceptions:", dict(res.exceptions), "stats:", dict(res.stats))
    return 1 if res.findings else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=20000, help="cases per parser (default 20000)")
    ap.add_argument("--parser", action="append", help="parser name or glob; repeatable")
    ap.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    ap.add_argument("--modes", default=",".join(fuzzing.MODES), help="comma-separated modes")
    ap.add_argument("--show", type=int, default=3, help="findings printed per parser")
    ap.add_argument("--replay", metavar="SEED:MODE", help="run one case of one parser verbosely")
    ap.add_argument("--list", action="store_true", help="list the parsers and exit")
    args = ap.parse_args(argv)

    targets = fuzzing.targets()
    names = _select(list(targets), args.parser)
    if args.list:
        print("\n".join(targets))
        return 0
    if args.replay:
        if len(names) != 1:
            raise SystemExit("--replay needs exactly one --parser")
        return _replay(targets[names[0]], args.replay)
    modes = [m for m in args.modes.split(",") if m]
    for m in modes:
        if m not in fuzzing.MODES:
            raise SystemExit(f"unknown mode {m!r}; choose from {', '.join(fuzzing.MODES)}")

    rows = []
    any_finding = False
    total_start = time.perf_counter()
    for name in names:
        target = targets[name]
        findings: Counter[str] = Counter()
        first: dict[str, str] = {}
        exceptions: Counter[str] = Counter()
        stats: Counter[str] = Counter()
        bad = wrong = 0
        start = time.perf_counter()
        for i in range(args.cases):
            seed = (args.seed << 32) + i
            mode = modes[i % len(modes)]
            res = target.run(seed, mode)
            exceptions.update(res.exceptions)
            stats.update(res.stats)
            if res.findings:
                bad += 1
            wrong += sum(1 for f in res.findings if _is_wrong_value(f))
            for f in res.findings:
                kind = _kind(f)
                findings[kind] += 1
                first.setdefault(kind, f"seed {seed}:{mode}: {f}")
        elapsed = time.perf_counter() - start
        any_finding |= bool(findings)
        rows.append((name, args.cases, args.cases / elapsed, exceptions, bad, wrong, stats))
        print(
            f"{name:30s} {args.cases:8d} cases {args.cases / elapsed:8.0f}/s  "
            f"cases with findings: {bad}",
            flush=True,
        )
        for kind, count in list(findings.items())[: args.show]:
            print(f"    [{count}x] {first[kind][:600]}", flush=True)

    print()
    print(
        f"{'parser':30s} {'cases':>8s} {'cases/s':>8s} {'findings':>8s} {'wrong':>6s}  "
        "exceptions (allowed ones too); notes"
    )
    for name, cases, rate, exceptions, bad, wrong, stats in rows:
        exc = ", ".join(f"{k} {v}" for k, v in sorted(exceptions.items())) or "-"
        notes = ", ".join(
            f"{k} {v}"
            for k, v in sorted(stats.items())
            if k.startswith(("undetected", "blind", "swallowed", "moved", "layout", "format"))
        )
        print(f"{name:30s} {cases:8d} {rate:8.0f} {bad:8d} {wrong:6d}  {exc}; {notes or '-'}")
    print(f"total {time.perf_counter() - total_start:.1f} s")
    return 1 if any_finding else 0


def _is_wrong_value(finding: str) -> bool:
    """Findings where a parser returned data the input does not hold (vs. crashes, losses)."""
    return any(
        marker in finding
        for marker in ("accepted as", "not in the input", "decoded wrongly", "accepted line")
    )


def _kind(finding: str) -> str:
    """Group findings: quoted text, bracketed details and numbers blanked out; the type of
    a wrongly accepted item kept (``accepted as (N, 'info', b'PP' ...`` -> ``info PP``)."""
    m = re.search(r"accepted as \(\d+, '(\w+)'(?:, b'(\w+)')?", finding)
    text = finding
    while True:
        shorter = re.sub(r"b?'[^']*'|\([^()]*\)|\[[^\[\]]*\]", "_", text)
        if shorter == text:
            break
        text = shorter
    text = re.sub(r"\d+", "N", text)[:160]
    return text + (f" [{m.group(1)} {m.group(2) or ''}]" if m else "")


if __name__ == "__main__":
    sys.exit(main())
