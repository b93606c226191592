"""Process-wide settings: what the command line sets before a command runs, and the one
that reading a log sets too (:func:`keep_freed_heap`).

- **malloc thresholds** (glibc): a replay decodes and formats each 256 KiB feed, and the log
  reader each 64 KiB block, in whole-array steps whose temporaries are 0.1-2 MB together.
  With glibc's defaults such blocks are mapped fresh and unmapped again, or handed back
  when the heap's top is trimmed, so a feed can touch new pages every time; whether it
  does depends on what was freed before (glibc moves its thresholds with the blocks it
  frees). A 12,000-scan UTM-30LX ME replay took 12,000 minor page faults, or 130,000
  (0.3 s of system time) after a change to how the start-up builds its tables, and
  ``read_scans`` of its 195 MB log 8,000 or 965,000 (2 s). Fixed thresholds make it the
  same every run: blocks below 4 MiB come from the heap, and up to 32 MiB of freed heap
  is kept for the next block.
- **one BLAS thread**: our products are small (per-line checksums); OpenBLAS's worker
  threads only cost CPU time (about 30 ms at numpy's import on 2 cores). Set before numpy
  is imported, unless the caller set it.
- **no cyclic collection while the modules load**: loading numpy and ours makes some
  200,000 objects that live as long as the process; the collector ran about 50 times over
  them, finding almost nothing (16-22 ms of a 12,000-scan replay). ``gc.freeze`` then puts
  them out of its way for the rest of the run. Only for a command that is the process
  itself: an in-process caller's collector is its own.
"""

from __future__ import annotations

import gc
import os

#: mallopt parameters (glibc malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 4 << 20
TRIM_THRESHOLD = 32 << 20


_kept: list[bool] = []  # keep_freed_heap has run (once a process is enough)


def tune() -> None:
    """The command line's settings: one BLAS thread unless the caller chose, and the malloc
    thresholds (idempotent; silently nothing where they do not apply)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    keep_freed_heap()


def keep_freed_heap() -> None:
    """The fixed malloc thresholds (glibc's mallopt), once per process; nothing elsewhere."""
    if _kept:
        return
    _kept.append(True)
    try:
        import ctypes  # (numpy imports it anyway)

        mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    except (ImportError, OSError, TypeError):  # no ctypes, or no C library to load
        return
    if mallopt is not None:  # glibc; other C libraries have their own policies
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)


def loading() -> None:
    """Start-up begins: no cyclic collection until :func:`loaded`."""
    gc.disable()


def loaded() -> None:
    """The modules are loaded and the command starts: what start-up made goes to the
    permanent generation, and the collector runs again."""
    gc.freeze()
    gc.enable()
