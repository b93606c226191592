"""`ranger-driver plot`: placeholder until implemented."""

from __future__ import annotations

import argparse
import sys

HELP = "plot (not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    print("ranger-driver plot: not implemented yet", file=sys.stderr)
    return 2
