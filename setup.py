"""The optional compiled accelerators; everything else is in pyproject.toml.

Each accelerator is a small C file beside the Python module it speeds up, built with
``optional=True``: without a C compiler (or Python's headers) the build prints a warning
and the package installs without it, and the pure-Python path runs (docs/performance.md).
To add one, append its (module, source) pair to ``ACCELERATORS``; devices/ sources go under
``ranger_driver.devices`` (pyproject's package-dir maps devices/ there).
"""

from setuptools import Extension, setup

ACCELERATORS = [
    ("ranger_driver.devices.hokuyo.scip._scipfast", "devices/hokuyo/scip/_scipfast.c"),
    ("ranger_driver._logfast", "ranger_driver/_logfast.c"),
    ("ranger_driver.devices._lidarfast", "devices/_lidarfast.c"),
]

setup(ext_modules=[Extension(name, [source], optional=True) for name, source in ACCELERATORS])
