"""`ranger-driver replay`: placeholder until implemented."""

from __future__ import annotations

import argparse
import sys

HELP = "replay (not implemented yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    print("ranger-driver replay: not implemented yet", file=sys.stderr)
    return 2
