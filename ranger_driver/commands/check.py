"""`ranger-driver check`: placeholder until implemented."""

from __future__ import annotations

import argparse
import sys

HELP = "check (not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    print("ranger-driver check: not implemented yet", file=sys.stderr)
    return 2
