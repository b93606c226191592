"""Stream mutations and chunkings for fuzzing; a mutation is a plain tuple (hypothesis shrinks it).

- ``("flip", pos, bit)``   flip one bit
- ``("set", pos, byte)``   overwrite one byte
- ``("insert", pos, data)`` insert bytes
- ``("delete", pos, n)``   delete ``n`` bytes
- ``("dup", pos, n)``      duplicate ``n`` bytes in place
- ``("truncate", pos)``    cut the stream at ``pos``
- ``("splice", pos, q)``   the stream up to ``pos``, then a second stream from ``q``

Positions are taken modulo the stream length (+1 for insertion points), so any
integer is a valid position.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Sequence

Op = tuple
MUTATION_KINDS = ("flip", "set", "insert", "delete", "dup", "truncate", "splice")
SUBSTITUTIONS = ("flip", "set")


def apply_op(data: bytes, op: Op, other: bytes = b"") -> bytes:
    """``data`` with one mutation applied (see the module docstring)."""
    kind = op[0]
    n = len(data)
    if kind in ("flip", "set"):
        if not n:
            return data
        p = op[1] % n
        byte = data[p] ^ (1 << (op[2] % 8)) if kind == "flip" else op[2] & 0xFF
        return data[:p] + bytes([byte]) + data[p + 1 :]
    p = op[1] % (n + 1)
    if kind == "insert":
        return data[:p] + bytes(op[2]) + data[p:]
    if kind == "delete":
        return data[:p] + data[p + op[2] :]
    if kind == "dup":
        return data[: p + op[2]] + data[p : p + op[2]] + data[p + op[2] :]
    if kind == "truncate":
        return data[:p]
    if kind == "splice":
        return data[:p] + other[op[2] % (len(other) + 1) :]
    raise ValueError(f"unknown mutation {kind!r}")


def apply_ops(data: bytes, ops: Iterable[Op], other: bytes = b"") -> bytes:
    """All mutations in order."""
    for op in ops:
        data = apply_op(data, op, other)
    return data


def random_op(rng: random.Random, n: int, alphabet: bytes = b"") -> Op:
    """One random mutation for a stream of ``n`` bytes; ``alphabet`` biases inserted bytes."""
    kind = rng.choice(MUTATION_KINDS)
    p = rng.randrange(n + 1)
    if kind == "flip":
        return ("flip", p, rng.randrange(8))
    if kind == "set":
        pool = alphabet if alphabet and rng.random() < 0.5 else None
        return ("set", p, rng.choice(pool) if pool else rng.randrange(256))
    if kind == "insert":
        k = rng.choice((1, 1, 1, 2, 3, 8, 40))
        if alphabet and rng.random() < 0.5:
            return ("insert", p, bytes(rng.choice(alphabet) for _ in range(k)))
        return ("insert", p, rng.randbytes(k))
    if kind in ("delete", "dup"):
        return (kind, p, rng.choice((1, 1, 1, 2, 3, 7, 50)))
    if kind == "truncate":
        return ("truncate", p)
    return ("splice", p, rng.randrange(1 << 20))


def random_cuts(rng: random.Random, n: int) -> list[int]:
    """Chunk boundaries: none, a few, or many (down to single bytes)."""
    style = rng.randrange(4)
    if style == 0 or n < 2:
        return []
    if style == 1:
        return sorted(rng.randrange(n) for _ in range(rng.randint(1, 4)))
    if style == 2:
        return sorted(rng.sample(range(n), min(n, rng.randint(1, 64))))
    step = rng.choice((1, 2, 3, 7))
    return list(range(step, n, step)) if n < 4096 else list(range(step, 4096, step))


def pieces(data: bytes, cuts: Sequence[int]) -> list[bytes]:
    """``data`` split at the (sorted, deduplicated) positions ``cuts``."""
    out = []
    last = 0
    for c in sorted({c % (len(data) + 1) for c in cuts}):
        out.append(data[last:c])
        last = c
    out.append(data[last:])
    return out


def touched(op: Op, n: int) -> tuple[int, int, int]:
    """(lo, hi, delta) of one mutation on ``n`` bytes: original bytes [lo, hi) changed
    (lo == hi for a pure insertion point), and the length change after them."""
    kind = op[0]
    if kind in SUBSTITUTIONS:
        p = op[1] % n if n else 0
        return p, p + 1, 0
    p = op[1] % (n + 1)
    if kind == "insert":
        return p, p, len(op[2])
    if kind == "delete":
        k = min(op[2], n - p)
        return p, p + k, -k
    if kind == "dup":
        k = min(op[2], n - p)
        return p, p + k, k
    if kind == "truncate":
        return p, n, p - n
    raise ValueError(kind)
