"""Degree arithmetic the lidar decoders share: ``wrap360``, exactly ``np.mod(a, 360.0)``.

``np.mod`` on floats is an ``fmod`` and a sign fix per element, the costliest step of a
bulk capsule decode. The decoders' angles lie in (-360, 1080) (a start angle below 512
degrees, a span below a turn, optical corrections of tens of degrees), where the remainder
is the angle less 0, 360 or 720, or plus 360: subtracting 360 from an angle of at least 360
is exact in binary floating point (the result is a multiple of the angle's own unit in the
last place, and smaller), and ``fmod`` is exact, so both give the same bits; below 0 both
round ``a + 360`` once. For small arrays one ``np.mod`` call is cheaper than the masks;
large ones go in blocks that fit the cache (twice to three times faster than ``np.mod``).
"""

from __future__ import annotations

import numpy as np

#: below this many angles one np.mod call costs less than the three masked steps
_MASKED_FROM = 1024
#: angles per block of the masked steps: their temporaries stay in the cache
_BLOCK = 8192


def wrap360(angles: np.ndarray) -> np.ndarray:
    """``np.mod(angles, 360.0)`` (same bits) for float64 angles in (-360, 1080); a new array."""
    if angles.size < _MASKED_FROM:
        return np.mod(angles, 360.0)
    flat = angles.reshape(-1)
    out = np.empty_like(flat)
    for lo in range(0, flat.size, _BLOCK):
        a, o = flat[lo : lo + _BLOCK], out[lo : lo + _BLOCK]
        np.subtract(a, 360.0 * (a >= 360.0), out=o)
        o -= 360.0 * (o >= 360.0)
        o += 360.0 * (o < 0.0)
    return out.reshape(angles.shape)
