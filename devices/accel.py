"""Which optional compiled accelerators are in use, chosen once when their module imports.

A module with a compiled kernel (a C file beside it, built by setup.py when a compiler is
there) asks :func:`load` for it at import and keeps its pure-Python path for when it gets
None: the kernel was not built, or ``RANGER_DRIVER_PURE`` is set (to anything but ``0``),
which selects the pure path everywhere (tests compare both; docs/performance.md).
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

#: the environment variable that selects the pure-Python path at import
PURE_ENV = "RANGER_DRIVER_PURE"

#: accelerator module -> "native", "pure (RANGER_DRIVER_PURE)", "pure (not built)" or
#: "pure (stale build ...)"
STATE: dict[str, str] = {}


def pure_requested() -> bool:
    return os.environ.get(PURE_ENV, "") not in ("", "0")


def load(name: str, *needs: str) -> ModuleType | None:
    """The compiled module ``name`` (absolute), or None when it is not to be used: not
    built, the pure path asked for, or a stale build that lacks one of the functions
    ``needs`` (an editable install whose C file changed since it was built)."""
    if pure_requested():
        STATE[name] = f"pure ({PURE_ENV})"
        return None
    try:
        module = importlib.import_module(name)
    except ImportError:
        STATE[name] = "pure (not built)"
        return None
    missing = [attr for attr in needs if not hasattr(module, attr)]
    if missing:
        STATE[name] = (
            f"pure (stale build without {', '.join(missing)}: pip install -e . rebuilds it)"
        )
        return None
    if not STATE.get(name, "").startswith("pure (stale"):  # another caller found it stale
        STATE[name] = "native"
    return module
