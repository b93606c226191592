"""Command-line entry point: parses arguments and dispatches to ``ranger_driver.commands``.

Exit status: 0 success; 1 runtime failure or invalid content; 2 usage,
configuration or unreadable-file errors.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ranger_driver import __version__

COMMANDS = ("log", "replay", "fake", "check", "info", "plot")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``only`` (a command name) the other commands' modules are not
    imported (their options are not needed to run this one: start-up is ~0.3 s shorter)."""
    parser = argparse.ArgumentParser(
        prog="ranger-driver",
        description="Serial laser scanners and rangefinders to Player ranger logs.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        if only is not None and name != only:
            sub.add_parser(name)
            continue
        module = importlib.import_module(f"ranger_driver.commands.{name}")
        module.add_arguments(sub.add_parser(name, help=module.HELP, description=module.HELP))
    return parser


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    first = next((w for w in words if not w.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(argv)
    module = importlib.import_module(f"ranger_driver.commands.{args.command}")
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
