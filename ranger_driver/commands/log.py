"""`ranger-driver log`: placeholder until implemented."""

from __future__ import annotations

import argparse
import sys

HELP = "log (not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    print("ranger-driver log: not implemented yet", file=sys.stderr)
    return 2
