"""Vectorized decoding of the value tokens that Player's writelog and our writer print.

Both print ranges and intensities as ``'%.3f '``: digits, a dot, three decimals, one
space. Such a run of tokens is decoded with a dozen numpy operations per line instead of
one ``float()`` per token, and gives exactly what ``float()`` gives: the digits without
the dot form an integer below 2**53 (exact in a double), and one correctly rounded
division by 1000 yields the double nearest to the decimal, as ``float()`` does.

Anything of another shape (a sign, another number of decimals, exponents, tabs, double
spaces) is refused with ``None`` so that the caller takes its general path, which also
produces the error messages. Pure: bytes in, arrays out.
"""

from __future__ import annotations

from typing import Final

import numpy as np

_SPACE: Final = 32
_DOT: Final = 46
_TOKEN_BYTES: Final = b"0123456789. "
# Widest token taken: 12 integer digits + '.' + 3 decimals keeps the integer below 2**53.
_MAX_WIDTH: Final = 16
# Byte value -> digit value; the dot and the space count 0, so a column that falls on
# the space before a token adds nothing.
_DIGIT: Final = np.zeros(256)
_DIGIT[48:58] = np.arange(10)


def _weights(width: int) -> np.ndarray:
    # Row k of a token's byte block is the byte width - k places left of its closing
    # space: 3 decimals, the dot (any weight: it decodes to 0), then the integer digits.
    places = np.arange(width, 0, -1)
    return np.where(places <= 3, 10.0 ** (places - 1), 10.0 ** (places - 2))


_WEIGHTS: Final = {w: _weights(w) for w in range(5, _MAX_WIDTH + 1)}
_PLACES: Final = {w: np.arange(w, 0, -1)[:, None] for w in range(5, _MAX_WIDTH + 1)}


def decode_fixed3(buf: bytes, start: int, count: int) -> tuple[np.ndarray, int] | None:
    """``count`` tokens of ``buf`` from ``start`` as float64, and the offset just past them.

    Each token must be ``digits.ddd`` (at least one integer digit) followed by exactly
    one space, and the byte before ``start`` must be a space; None otherwise (also for
    ``count`` 0). The array is fresh and writeable.
    """
    if count <= 0 or start < _MAX_WIDTH or buf[start - 1] != _SPACE:
        return None
    a = np.frombuffer(buf, dtype=np.uint8)
    ends = np.flatnonzero(a[start:] == _SPACE)
    if ends.size < count:
        return None
    ends = ends[:count]
    ends += start
    stop = int(ends[-1]) + 1
    if not plain_tokens(buf[start:stop], count):
        return None
    lens = np.empty_like(ends)
    lens[0] = ends[0] - start
    np.subtract(ends[1:], ends[:-1], out=lens[1:])
    lens[1:] -= 1
    values = decode_tokens(a, ends, lens)
    return None if values is None else (values, stop)


def plain_tokens(region: bytes, count: int) -> bool:
    """Whether ``region`` holds only digits, spaces and exactly ``count`` dots (two C
    passes: the cheap half of the shape check, done per line)."""
    return not region.translate(None, _TOKEN_BYTES) and region.count(b".") == count


def decode_tokens(a: np.ndarray, ends: np.ndarray, lens: np.ndarray) -> np.ndarray | None:
    """Tokens of the byte array ``a`` that close at the spaces ``ends`` and are ``lens``
    bytes long, as float64; None unless every one is ``digits.ddd``.

    The caller has checked (``plain_tokens``) that the tokens hold only digits and one
    dot each; here each dot's place and each token's length are checked. The byte before
    each token must not be a digit (it is a space in a log line).
    """
    if ends.size == 0:
        return None
    shortest = int(lens.min())
    width = int(lens.max())
    if shortest < 5 or width > _MAX_WIDTH:
        return None
    places = _PLACES[width]
    # (width, count) blocks, long rows: numpy's inner loops run along the tokens.
    block = a.take(ends - places)
    if not bool((block[width - 4] == _DOT).all()):
        return None
    digits = _DIGIT.take(block)
    if width > shortest + 1:
        # Bytes left of the space before a short token belong to the token before it.
        digits *= lens >= places
    values = _WEIGHTS[width] @ digits
    values /= 1000.0
    return values
