"""Types of the optional compiled lidar kernels (``_lidarfast.c``); see ``rplidar.protocol``
and ``ydlidar.protocol``."""

from typing_extensions import Buffer

def nodes(
    data: Buffer, n: int, angles: Buffer, values: Buffer, quality: Buffer | None, /
) -> None: ...
def capsule_check(data: Buffer, size: int, /) -> int: ...
def capsules(
    kind: int,
    rows: Buffer,
    nexts: Buffer,
    omega: Buffer,
    delta: Buffer,
    low: float,
    high: float,
    last: float,
    offsets: Buffer,
    angles: Buffer,
    dist: Buffer,
    quality: Buffer | None = None,
    /,
) -> tuple[list[int], float]: ...
def ydlidar_walk(
    buf: Buffer, pos: int, width: int, zeros: bool, /
) -> tuple[list[int], int, int]: ...
def ydlidar_decode(
    data: Buffer,
    starts: list[int],
    width: int,
    table: Buffer | None,
    angles: Buffer,
    values: Buffer,
    intensity: Buffer | None,
    /,
) -> tuple[int, bytes, bytes]: ...
def ldlidar_check(data: Buffer, /) -> bytes: ...
def ldlidar_decode(
    rows: Buffer,
    angles: Buffer,
    values: Buffer,
    quality: Buffer,
    steps: Buffer,
    shift: Buffer | None,
    range: Buffer | None,
    /,
) -> tuple[int, int]: ...
def fa_check(data: Buffer, size: int, /) -> bytes: ...
def wraps(
    angles: Buffer, first: float, lead: float, backward: float, /
) -> tuple[list[int], float]: ...
def bin_nearest(
    angles: Buffer,
    values: Buffer,
    keep: Buffer,
    quality: Buffer | None,
    zero_offset: float,
    sign: float,
    res: float,
    raw: Buffer,
    filled: Buffer,
    counts: Buffer | None,
    /,
) -> None: ...
