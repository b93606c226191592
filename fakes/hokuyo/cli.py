"""Command-line and ``fake://hokuyo?...`` glue for the fake Hokuyo: options -> a served fake."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

from ranger_driver.fakes.faults import add_fault_arguments, fault_config_from_args
from ranger_driver.fakes.hokuyo.emulator import HokuyoFake
from ranger_driver.fakes.hokuyo.model import MODELS, find_model
from ranger_driver.fakes.hokuyo.truth import TruthWriter
from ranger_driver.fakes.timing import add_timing_arguments, timing_from_args


def _latency(text: str) -> tuple[float, float]:
    parts = [p for p in str(text).split(",") if p.strip()]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"latency {text!r}: expected LO,HI in ms") from None
    if len(values) == 1:
        values = [values[0], values[0]]
    if len(values) != 2 or not 0 <= values[0] <= values[1]:
        raise argparse.ArgumentTypeError(f"latency {text!r}: expected LO,HI with 0 <= LO <= HI")
    return values[0], values[1]


def add_fake_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ranger-driver fake hokuyo`` (also the ``fake://hokuyo?`` query keys)."""
    parser.add_argument("--model", default="UTM-30LX", help=f"one of {', '.join(MODELS)}")
    parser.add_argument("--seed", type=int, default=0, help="scene, latency and fault seed")
    parser.add_argument(
        "--clock-ppm",
        type=float,
        default=0.0,
        metavar="X",
        help="device clock (and motor) rate error in ppm",
    )
    parser.add_argument(
        "--clock-start",
        type=int,
        default=0,
        metavar="MS",
        help="device clock at power-up, ms (e.g. 16772216 wraps after 5 s)",
    )
    parser.add_argument(
        "--latency-ms",
        type=_latency,
        default=(0.0, 0.0),
        metavar="LO,HI",
        help="uniform random output delay per message, ms",
    )
    parser.add_argument(
        "--motor-ppm",
        type=float,
        default=None,
        metavar="X",
        help="motor speed error in ppm when not locked to the clock (default: --clock-ppm)",
    )
    add_timing_arguments(parser)
    parser.add_argument(
        "--truth",
        default=None,
        metavar="FILE",
        help="write the true acquisition time of every scan to FILE",
    )
    parser.add_argument(
        "--baud",
        type=int,
        default=None,
        help="emulate an RS-232 unit at this bit rate (default: USB, any rate)",
    )
    add_fault_arguments(parser)


def make_device(args: argparse.Namespace) -> HokuyoFake:
    """A ``HokuyoFake`` from parsed ``add_fake_arguments`` options."""
    truth = TruthWriter(args.truth) if args.truth else None
    return HokuyoFake(
        find_model(args.model),
        seed=args.seed,
        clock_ppm=args.clock_ppm,
        clock_start=args.clock_start,
        latency_ms=args.latency_ms,
        truth=truth,
        faults=fault_config_from_args(args),
        serial_baud=args.baud,
        motor_ppm=args.motor_ppm,
        timing=timing_from_args(args),
    )


#: short names for options in ``fake://hokuyo?...`` URLs
QUERY_ALIASES = {"ppm": "clock_ppm", "start_clock": "clock_start", "latency": "latency_ms"}


def start_fake(url_query: Mapping[str, Any]) -> Any:
    """Start a fake Hokuyo in this process for ``fake://hokuyo?KEY=VALUE&...``.

    Keys are the ``ranger-driver fake hokuyo`` flags with dashes as
    underscores (aliases in ``QUERY_ALIASES``), plus the host keys ``link``
    and ``tcp`` (see ``fakes.serve``). Returns the started host (``.path``,
    ``.device``, ``.stop()``); a bad key or value raises ValueError naming it.
    """
    from ranger_driver.fakes import serve

    return serve.start("hokuyo", url_query)
