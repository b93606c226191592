"""Command-line entry point: parses arguments and dispatches to ``ranger_driver.commands``.

Exit status: 0 success; 1 runtime failure or invalid content; 2 usage,
configuration or unreadable-file errors.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import signal
import sys
import threading
import traceback

from ranger_driver import __version__, process

COMMANDS = ("log", "replay", "fake", "check", "info", "plot", "export", "import")


@functools.cache
def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``only`` (a command name) the other commands' modules are not
    imported (their options are not needed to run this one: start-up is ~0.3 s shorter).
    Built once per ``only``: parsing does not change it, and in-process callers (the
    argument fuzz) run many command lines."""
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


class _Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP in a command that has no handler of its own: it stops as Ctrl-C
    stops it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


#: the stop signals that came during the current command: a C extension that is being
#: imported when one comes (numpy) may put an ImportError in place of its _Stopped
_received: list[int] = []


def _stop(signum: int, frame: object) -> None:
    _received.append(signum)
    raise _Stopped(signum)


#: stopped by these as by Ctrl-C (``log`` and ``fake`` put their own handlers over them);
#: SIGINT too while it has Python's default handler (not when the shell ignores it)
_STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


def main(argv: list[str] | None = None) -> int:
    process.tune()  # before numpy's import (see there)
    if argv is None:  # the command is the process
        process.loading()
    words = sys.argv[1:] if argv is None else argv
    first = next((w for w in words if not w.startswith("-")), None)
    command = first if first in COMMANDS else None
    from ranger_driver.safeoutput import close_outputs, open_outputs

    before = open_outputs()  # an in-process caller's own: not this command's to close
    handled = threading.current_thread() is threading.main_thread()
    ours: tuple[signal.Signals, ...] = _STOP_SIGNALS
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        ours += (signal.SIGINT,)
    old = {s: signal.signal(s, _stop) for s in ours} if handled else {}
    _received.clear()
    try:
        return _main(argv, words, command)
    except Exception:
        if not (handled and _received):
            raise
        close_outputs(keep=before)  # the signal's exception was lost on the way: as below
        return _say_stopped(command, _received[0])
    except KeyboardInterrupt as exc:
        # Ctrl-C (or SIGTERM, SIGHUP) at any moment, the modules' import included: the
        # command's unfinished outputs are removed, one line says so, and the status is
        # the shell's for the signal (130 for SIGINT)
        close_outputs(keep=before)
        return _say_stopped(command, exc.signum if isinstance(exc, _Stopped) else signal.SIGINT)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _say_stopped(command: str | None, signum: int) -> int:
    name = signal.Signals(signum).name
    what = "interrupted" if signum == signal.SIGINT else f"stopped by {name}"
    print(f"ranger-driver{' ' + command if command else ''}: {what}", file=sys.stderr)
    return 128 + signum


def _main(argv: list[str] | None, words: list[str], command: str | None) -> int:
    parser = build_parser(command)
    if any("\0" in w for w in words):  # only an in-process caller can pass one
        parser.error("an argument contains a NUL byte")
    args = parser.parse_args(argv)
    args.own_process = argv is None  # the command is the process (not a caller's function)
    module = importlib.import_module(f"ranger_driver.commands.{args.command}")
    if args.own_process:
        process.loaded()
    try:
        return int(module.run(args) or 0)
    except BrokenPipeError:
        _quiet_stdout()  # `ranger-driver check LOG | head`: the reader left, say nothing
        return 1
    except Exception as exc:
        if _received:  # a stop signal's exception lost inside an import: main() says so
            raise
        _internal_error(args.command, exc)
        return 1


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so flushing it at exit does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


#: set to 1 to get the traceback of an internal error on stderr
DEBUG_ENV = "RANGER_DRIVER_DEBUG"


def _internal_error(command: str, exc: Exception) -> None:
    print(
        f"ranger-driver {command}: internal error: {type(exc).__name__}: {exc}"
        f" (please report it; {DEBUG_ENV}=1 shows where)",
        file=sys.stderr,
    )
    if os.environ.get(DEBUG_ENV):
        print(
            "".join(traceback.format_exception(exc)).replace("Traceback", "trace"), file=sys.stderr
        )


if __name__ == "__main__":
    sys.exit(main())
