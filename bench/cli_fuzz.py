"""Argument fuzz of every subcommand, in process: exit 0/1/2 and never a traceback.

    python bench/cli_fuzz.py --cases 100000            # every subcommand
    python bench/cli_fuzz.py --cases 20000 --command log --seed 7

Each case is ``[COMMAND, token, token, ...]`` drawn from the command's own flags
(read from its parser) and a pool of awkward values: nan, inf, negatives, 0,
huge numbers, empty strings, unknown names, and paths to a few tiny files
(a log, a capture, garbage, an empty file, a binary "TOML" file, a directory,
a missing file). It runs through ``ranger_driver.cli.main`` with stdout and
stderr captured; a case passes when it exits 0, 1 or 2 and its stderr holds
neither "Traceback" nor "internal error".

No case may start a long run: no working port is in the pool (``loop://`` is
left out on purpose), fakes are stubbed to refuse serving (``fake KIND`` and
``fake://`` URLs get as far as building the device), and ``plot`` draws with
a stub figure (matplotlib's drawing costs ~50 ms; the argument handling around
it is what is tested). argparse skips its message catalogue and usage layout
(the error line itself is kept): they were most of a case's cost. The same code runs, bounded, in
``tests/test_cli_fuzz.py`` with hypothesis choosing the tokens.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import random
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from unittest import mock

from ranger_driver import cli

NUMBERS = (
    "0", "-1", "1", "2", "3", "99", "100", "999", "65536", "4294967296", "-4294967297",
    "nan", "NaN", "inf", "-inf", "1e309", "0.5", "-0", "1e-9", "0x10", "1,2", "0,0", "2,1",
    "nan,1", "1,inf", "180,0.5", "100x100", "0x0", "16x16", "-3.5",
)  # fmt: skip
WORDS = (
    "", "x", "hokuyo", "sick", "rangefinder", "rplidar", "tfmini", "nope", "UTM-30LX",
    "URG-04LX", "plain", "stamped", "both", "xy", "polar", "waterfall", "auto", "raw",
    "capture", "flexiport", "device", "host", "zero", "-", "--", "fake://nope",
    "fake://hokuyo?model=UTM-30LX", "fake://hokuyo?model=NOPE", "fake://rangefinder?preset=nope",
    "/nonexistent/ttyACM9", "socket://", "é", "\x00",
)  # fmt: skip


def make_fixtures(root: Path) -> dict[str, str]:
    """Tiny input files (and names for outputs) under ``root``."""
    from ranger_driver.capture import CaptureWriter
    from ranger_driver.logwriter import LogWriter
    from ranger_driver.model import Scan

    root.mkdir(parents=True, exist_ok=True)
    import numpy as np

    log = root / "tiny.log"
    with LogWriter(log) as w:
        w.write_scan(Scan(1.0, np.array([1.0, 2.0])))
        w.write_comment("end of run: scans 1")
    cap = root / "tiny.cap"
    with CaptureWriter(cap, {"url": "x", "config": {}}) as c:
        c.write_chunk("r", 1_000_000_000, b"garbage\n\n")
    (root / "garbage.bin").write_bytes(bytes(range(256)) * 4)
    (root / "empty.log").write_bytes(b"")
    (root / "bin.toml").write_bytes(b"\xff\xfe\x00\x01binary")
    (root / "bad.toml").write_text("[device]\nbaud = 'fast'\n")
    (root / "adir").mkdir(exist_ok=True)
    names = {
        "log": log,
        "cap": cap,
        "garbage": root / "garbage.bin",
        "empty": root / "empty.log",
        "bintoml": root / "bin.toml",
        "badtoml": root / "bad.toml",
        "dir": root / "adir",
        "missing": root / "missing.log",
        "out_log": root / "out.log",
        "out_png": root / "out.png",
        "out_jpg": root / "out.jpg",
        "out_cap": root / "out.cap",
        "out_txt": root / "out.txt",
        "out_csv": root / "out.csv",
        "out_npz": root / "out.npz",
        "out_mcap": root / "out.mcap",
        "in_missing_dir": root / "no" / "x.log",
    }
    return {k: str(v) for k, v in names.items()}


def _flags(parser: argparse.ArgumentParser) -> list[str]:
    out: list[str] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append(name)
                out += _flags(sub)
        else:
            out += [s for s in action.option_strings if s not in ("-h", "--help")]
    return sorted(set(out))


class Vocabulary:
    """The tokens of one subcommand's cases: ``heads`` (its first positional: a path, a URL
    or a fake's kind), ``flags`` (from its parser) and ``values`` (awkward numbers, names,
    paths). A case is a head, a few flags each with or without a value, and a few stray
    tokens: most cases get past argparse, so the commands' own checks are what is hit."""

    def __init__(self, command: str, fixtures: dict[str, str]) -> None:
        parser = cli.build_parser(command)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        this = sub.choices[command]
        self.flags = _flags(this)
        paths = list(fixtures.values())
        self.values = list(NUMBERS) + list(WORDS) + paths
        kinds = [
            n for a in this._actions if isinstance(a, argparse._SubParsersAction) for n in a.choices
        ]
        self.heads = kinds or (paths + [w for w in WORDS if "://" in w or "/" in w])
        self.outputs = [fixtures[k] for k in fixtures if k.startswith("out_")] + ["-"]
        self.all = self.flags + self.values

    def case(self, rng: random.Random) -> list[str]:
        argv = [rng.choice(self.heads)]
        if rng.random() < 0.7:
            argv += ["-o", rng.choice(self.outputs)]
        for _ in range(rng.randint(0, 4)):
            argv.append(rng.choice(self.flags))
            if rng.random() < 0.7:
                argv.append(rng.choice(self.values))
        argv += rng.choices(self.all, k=rng.choice((0, 0, 0, 1)))
        return argv


class _NoServe:
    """Stands in for the fakes' pty/TCP hosts: builds nothing, serves nothing."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.path = "/nonexistent/fake-pty"
        self.error = None

    def start(self) -> _NoServe:
        raise OSError("fuzz: fakes do not serve here")

    def stop(self) -> None:
        pass


class _StubFigure:
    def savefig(self, path: str, **kwargs: object) -> None:
        Path(path).write_bytes(b"stub image")


@contextlib.contextmanager
def sandbox() -> Iterator[None]:
    """Fakes refuse to serve and plots skip drawing, for the duration of a fuzz run."""
    import ranger_driver.fakes.pty as pty
    import ranger_driver.plot as plot

    def draw(*args: object, **kwargs: object) -> _StubFigure:
        return _StubFigure()

    with contextlib.ExitStack() as stack:
        stack.enter_context(mock.patch.object(pty, "PtyHost", _NoServe))
        stack.enter_context(mock.patch.object(pty, "TcpHost", _NoServe))
        for name in ("draw_xy", "draw_polar", "draw_waterfall"):
            stack.enter_context(mock.patch.object(plot, name, draw))
        # argparse's cosmetics, the cost of most cases: a message catalogue looked up on disk
        # per message and the usage text laid out per error (the error line is kept)
        stack.enter_context(mock.patch.object(argparse, "_", lambda text: text))
        stack.enter_context(
            mock.patch.object(argparse.ArgumentParser, "format_usage", lambda self: "usage: …\n")
        )
        yield


def run_case(argv: list[str]) -> tuple[int, str]:
    """Run one command line in process: (exit status, stderr)."""
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="replace")
    err = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return code, err.getvalue()


def failure(argv: list[str], code: int, err: str) -> str | None:
    """Why a case failed, or None."""
    if code not in (0, 1, 2):
        return f"exit {code}"
    for bad in ("Traceback", "internal error"):
        if bad in err:
            return f"{bad!r} on stderr"
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=100_000, help="cases per subcommand")
    ap.add_argument("--command", action="append", help="only these subcommands")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dir", default=None, help="where the fixtures go (default: a temp dir)")
    opts = ap.parse_args()
    import tempfile

    root = Path(opts.dir or tempfile.mkdtemp(prefix="cli-fuzz-"))
    fixtures = make_fixtures(root)
    os.chdir(root)  # relative outputs of odd cases land here
    found = 0
    with sandbox():
        for command in opts.command or cli.COMMANDS:
            vocab = Vocabulary(command, fixtures)
            rng = random.Random(f"{opts.seed}:{command}")
            t0 = time.perf_counter()
            codes: dict[int, int] = {}
            for _ in range(opts.cases):
                argv = [command, *vocab.case(rng)]
                code, err = run_case(argv)
                codes[code] = codes.get(code, 0) + 1
                why = failure(argv, code, err)
                if why:
                    found += 1
                    print(f"{command}: {why}: {argv!r}\n{err}", file=sys.stderr)
            dt = time.perf_counter() - t0
            spread = ", ".join(f"exit {k}: {v}" for k, v in sorted(codes.items()))
            print(
                f"{command:8} {opts.cases} cases in {dt:6.1f} s ({opts.cases / dt:6.0f}/s)  {spread}"
            )
    print(f"findings: {found}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
