"""Types of the optional compiled SCIP kernel (``_scipfast.c``); see ``fast``."""

from typing_extensions import Buffer

def decode(buf: Buffer, at: int, end: int, width: int, pairs: bool, out: Buffer, /) -> bool: ...
def scan(buf: Buffer, eol: int, stop: int, width: int, pairs: bool, out: Buffer, /) -> int: ...
def decode_run(
    buf: Buffer,
    tmpl: int,
    at: int,
    size: int,
    count: int,
    head: int,
    width: int,
    pairs: bool,
    out: Buffer,
    /,
) -> list[int]: ...
