"""Fuzz target: the flexiport log reader (layout detection and both layouts)."""

from __future__ import annotations

import os
import random
import tempfile
from collections.abc import Sequence
from pathlib import Path

from ranger_driver import capture as cap
from ranger_driver import flexiport as fx

from .mutations import touched
from .oracle import Case, Result, Target, Unit

#: temporary files live in memory where possible (fuzzing writes many small files)
SCRATCH_DIR = "/dev/shm" if os.path.isdir("/dev/shm") else None


class FlexiportTarget(Target):
    """``FlexiportFile`` (layout detection and both layouts) on random record files."""

    name = "flexiport"
    allowed = (cap.CaptureFormatError,)
    survivor_rule = "none"

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="fuzzflex", dir=SCRATCH_DIR)

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        layout = rng.choice((fx.CURRENT, fx.OLD))
        out = bytearray()
        units = []
        t = rng.randint(0, 10**7)
        for _ in range(rng.randint(0, 12)):
            t += rng.randint(0, 2 * 10**6)
            payload = rng.randbytes(rng.choice((0, 1, 7, rng.randint(0, 200))))
            at = len(out)
            out += layout.header.pack(t // 10**6, t % 10**6, len(payload)) + payload
            units.append(Unit(at, len(out), (at, "rec", t * 1000, payload, layout.name)))
        return bytes(out), units

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        path = Path(self._dir.name) / "case.logr"
        path.write_bytes(data)
        f = fx.FlexiportFile(path, "r")
        items = [(c.offset, "rec", c.time_ns, c.data, f.layout.name) for c in f]
        return items + [(-1, "warn", len(f.warnings))]

    def frames(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] == "rec"]

    def rejections(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] == "warn" and k[2]]

    def verify(self, data: bytes, key: tuple) -> str | None:
        o, _, t, payload, layout = key
        h = fx.LAYOUTS[layout].header
        sec, usec, n = h.unpack(data[o : o + h.size])
        if n != len(payload) or data[o + h.size : o + h.size + n] != payload:
            return f"record at {o} is not in the file"
        if sec * 10**9 + usec * 1000 != t:
            return f"record at {o} has time {sec}.{usec:06d}, chunk says {t} ns"
        return None

    def extra_checks(self, case: Case, items: list[tuple], res: Result) -> None:
        recs = self.frames(items)
        if len(case.ops) != 1 or not case.units:
            return
        true_layout = case.units[0].key[4]
        if recs and recs[0][4] != true_layout:
            res.stats["layout_changed"] += 1
            return
        op = case.ops[0]
        lo = op[1] % (case.clean_len + 1) if op[0] == "splice" else touched(op, case.clean_len)[0]
        got = set(recs)
        # No checksums: records after the damage may be misframed, but the ones before it
        # are whole whenever the layout is still recognised.
        lost = [u.key for u in case.units if u.end < lo and u.key not in got]
        if lost and recs:
            res.fail(f"flexiport: intact records before the damage lost after {op}: {lost[:2]}")
        elif lost:
            res.stats["no_records"] += 1
