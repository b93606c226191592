"""`ranger-driver fake`: placeholder until implemented."""

from __future__ import annotations

import argparse
import sys

HELP = "fake (not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    print("ranger-driver fake: not implemented yet", file=sys.stderr)
    return 2
