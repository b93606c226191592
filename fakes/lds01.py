"""Fake ROBOTIS LDS-01 (HLS-LFCD2): silent until ``b``, 60 packets of 42 bytes per turn at
300 rpm, silent again after ``e``. Check bytes: the sum-8 rule in both (devices/lds01.py)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from ranger_driver.devices.lds01 import MODELS, READINGS, START, STOP, encode_packet
from ranger_driver.fakes.streaming import DegreeGridFake, add_streaming_arguments, make_streaming


class Lds01Fake(DegreeGridFake):
    packet_size = 42
    check_span = (2, 40)
    per_packet = READINGS
    streams_at_power_up = False

    def encode(self, index: int, rpm: float, mm: np.ndarray, strength: np.ndarray) -> bytes:
        intensity = np.where(mm > 0, np.round(strength * 4000), 0).astype(np.int64)
        return encode_packet(index, round(rpm * 10), intensity.tolist(), mm.tolist())

    def on_command(self, data: bytes, now: float) -> None:
        start, stop = data.rfind(START), data.rfind(STOP)  # the later of b/e wins
        if start > stop:
            self.resume(now)
        elif stop > start:
            self.streaming = False
        self.rx.clear()


def add_fake_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ranger-driver fake lds01`` (also the ``fake://lds01?`` keys)."""
    add_streaming_arguments(parser, MODELS)


def make_device(args: argparse.Namespace | dict[str, Any]) -> Lds01Fake:
    return make_streaming(Lds01Fake, MODELS, "lds01", args)
