"""What `--fsync` costs: the logger's CPU with fsync every second (the default), after
every write (0) and never (off), on the fake UTM-30LX at its real 40 Hz.

Rounds alternate the settings, each ``--duration`` seconds of

    ranger-driver log PTY --intensities --fsync S --duration D -o OUT -q

and report the logger process's steady-state CPU (% of one core, from
/proc/PID/task/*/schedstat once a second after its first scans; the fake's CPU is not
counted), the median per setting and each against ``off``. The disk under ``--dir``
decides what an fsync costs (default: a temp directory); a loaded machine spreads the
figures, which the alternation shares out over the settings alike.

    python bench/bench_fsync.py [--rounds 3] [--duration 20] [--dir DIR]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from logproc import CLI, run_log, stop, wait_for

SETTINGS = ("1", "0", "off")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dir", help="where the logs go (the disk being measured)")
    args = ap.parse_args()
    work = Path(args.dir or tempfile.mkdtemp(prefix="bench-fsync-"))
    work.mkdir(parents=True, exist_ok=True)
    link = work / "fake.pty"
    fake = subprocess.Popen(
        [*CLI, "fake", "hokuyo", "--model", "UTM-30LX", "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    cpu: dict[str, list[float]] = {s: [] for s in SETTINGS}
    try:
        fake.stdout.readline()
        wait_for(link.exists, 30.0, "the fake's pty")
        for r in range(args.rounds):
            for setting in SETTINGS if r % 2 == 0 else reversed(SETTINGS):
                out = work / f"fsync-{setting}.log"
                argv = [str(link), "--intensities", "--fsync", setting, "--force"]
                run = run_log([*argv, "--duration", str(args.duration), "-o", str(out), "-q"], out)
                if run.returncode != 0 or run.steady_percent is None:
                    sys.exit(f"benchmark: the --fsync {setting} run failed ({run.returncode})")
                cpu[setting].append(run.steady_percent)
                print(f"round {r + 1} --fsync {setting:>3}: {run.steady_percent:5.2f} % CPU")
    finally:
        stop(fake)
    base = statistics.median(cpu["off"])
    for setting in SETTINGS:
        med = statistics.median(cpu[setting])
        print(
            f"--fsync {setting:>3}: median {med:5.2f} % of one core"
            f" ({med - base:+.2f} points against off)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
