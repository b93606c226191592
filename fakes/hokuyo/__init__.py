"""A faithful fake Hokuyo scanner for tests and demos (``ranger-driver fake hokuyo``).

``model`` (the emulated entries of the shared model table), ``emulator``
(``HokuyoFake``, the sans-I/O device), ``truth`` (the truth file of what each
scan measured), ``cli`` (options, ``make_device``, ``start_fake``).
"""

from ranger_driver.fakes.hokuyo.cli import (
    QUERY_ALIASES,
    add_fake_arguments,
    make_device,
    start_fake,
)
from ranger_driver.fakes.hokuyo.emulator import HokuyoFake
from ranger_driver.fakes.hokuyo.model import MODELS, FakeModel, find_model
from ranger_driver.fakes.hokuyo.truth import ScanTruth, TruthWriter, read_truth

__all__ = [
    "MODELS",
    "QUERY_ALIASES",
    "FakeModel",
    "HokuyoFake",
    "ScanTruth",
    "TruthWriter",
    "add_fake_arguments",
    "find_model",
    "make_device",
    "read_truth",
    "start_fake",
]
