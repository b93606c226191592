"""Messages for the user: one line on stderr, prefixed with the program's name."""

from __future__ import annotations

import sys


def warn(message: str) -> None:
    print(f"ranger-driver: {message}", file=sys.stderr, flush=True)
