"""Types of the optional compiled log-format kernel (``_logfast.c``); see ``logformat``."""

from typing_extensions import Buffer

def format_table(values: Buffer, millimetres: bool, /) -> bytes | None: ...
