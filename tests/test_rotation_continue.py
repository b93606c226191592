"""Issue 19: a run that continues after the parts of an earlier one (``--rotate-continue``).

A service restarted by systemd after a runtime failure (exit 1) must not refuse its own
earlier parts with exit 2 (which systemd does not restart): it numbers its parts after the
highest on disk (log and capture aligned), ``--keep`` counts every part on disk, a torn last
part of the earlier run stays as it is, the part comments name each part's run, and the
capture parts of the runs replay one run at a time, each to its own run's joined log parts.
"""

from __future__ import annotations

import errno
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import FakeProcesses, check_valid, run_cli, run_ok, start_cli, stop_process, wait_for

from ranger_driver.capture import CaptureReader
from ranger_driver.logwriter import LogWriteError, LogWriter
from ranger_driver.model import Geometry, RangerConfig, Scan
from ranger_driver.rotation import (
    END_OF_PART,
    RotatingCapture,
    RotatingLog,
    RotationPolicy,
    find_parts,
    join_parts,
    new_run_id,
    next_part_number,
)
from ranger_driver.safeoutput import OutputExists

FAKE = "fake://hokuyo?model=UTM-30LX"
CONFIG = RangerConfig(-1.0, 1.0, 0.01, 0.02, 30.0, 0.001, 40.0)
PART = re.compile(rb"^# part (\d+) of run (\S+)$", re.MULTILINE)


def _scan(i: int) -> Scan:
    return Scan(timestamp=1000.0 + i * 0.025, ranges=np.full(21, 1.0 + (i % 7) * 0.125))


def _run(tmp_path: Path, run: str, scans: int, first: int = 1, **policy) -> RotatingLog:
    """One run of 0.25 s parts (10 scans each), continuing after the parts on disk when
    ``first`` > 1."""
    log = RotatingLog(
        str(tmp_path / "scans.log"),
        RotationPolicy(seconds=0.25, resume=first > 1, **policy),
        lambda path, target: LogWriter(path, name=target),
        run=run,
        first_part=first,
    )
    log.write_geometry(1000.0, Geometry())
    log.write_config(1000.0, CONFIG)
    for i in range(scans):
        log.write_scan(_scan(i))
    log.write_comment("end of run: test")
    log.close()
    return log


def _owner(part: Path) -> tuple[int, str]:
    """(part number, run id) from the part's own ``# part N of run RUN`` comment."""
    found = PART.findall(part.read_bytes())
    assert len(found) == 1, (part, found)
    return int(found[0][0]), found[0][1].decode()


def test_a_continuing_run_numbers_its_parts_after_the_highest_on_disk(tmp_path: Path) -> None:
    _run(tmp_path, "run-a", 30)  # parts 1..3
    first = next_part_number(str(tmp_path / "scans.log"), str(tmp_path / "cap.cap"))
    assert first == 4
    log = _run(tmp_path, "run-b", 20, first)
    parts = find_parts(tmp_path / "scans.log")
    assert [p.name for p in parts] == [f"scans-000{k}.log" for k in range(1, 6)]
    assert [_owner(p) for p in parts] == [
        (1, "run-a"), (2, "run-a"), (3, "run-a"), (4, "run-b"), (5, "run-b"),
    ]  # fmt: skip
    last = parts[3].read_bytes().rstrip().rsplit(b"\n", 1)[-1]
    assert last == END_OF_PART + b"4 of run run-b: the run goes on in part 5"
    assert log.part_names == [str(p) for p in parts[3:]]  # this run's own
    # each run's parts join to that run's one log (one header, its own scans)
    for run in (parts[:3], parts[3:]):
        joined = join_parts(run)
        assert joined.count(b"## Player version") == 1
        assert END_OF_PART not in joined and b"# part " not in joined
        check_valid_bytes(tmp_path, joined)


def check_valid_bytes(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "joined.log"
    path.write_bytes(data)
    check_valid(path)


def test_keep_counts_the_parts_of_every_run_oldest_first(tmp_path: Path) -> None:
    _run(tmp_path, "run-a", 30, keep=4)  # parts 1..3
    _run(tmp_path, "run-b", 30, 4, keep=4)  # parts 4..6: 1 and 2 (run a's) go
    assert [_owner(p) for p in find_parts(tmp_path / "scans.log")] == [
        (3, "run-a"), (4, "run-b"), (5, "run-b"), (6, "run-b"),
    ]  # fmt: skip
    log = _run(tmp_path, "run-c", 10, 7, keep=2)
    assert log.part_names == [str(tmp_path / "scans-0007.log")]
    assert [_owner(p) for p in find_parts(tmp_path / "scans.log")] == [(6, "run-b"), (7, "run-c")]


def _resumed(tmp_path: Path, make_writer, keep: int) -> RotatingLog:
    target = str(tmp_path / "scans.log")
    policy = RotationPolicy(seconds=0.25, keep=keep, resume=True)
    return RotatingLog(target, policy, make_writer, run="run-b", first_part=4)


def test_restarts_that_fail_before_their_first_scan_cost_one_old_part(tmp_path: Path) -> None:
    _run(tmp_path, "run-a", 30)  # parts 1..3
    for _ in range(3):  # keep 3: the opened part 4 counts, part 1 goes; then it is removed
        _resumed(tmp_path, lambda path, target: LogWriter(path, name=target), 3).close()
        assert [p.name for p in find_parts(tmp_path / "scans.log")] == [
            "scans-0002.log",
            "scans-0003.log",
        ]
    assert not list(tmp_path.glob("*.partial"))


def test_a_full_disk_at_a_restart_gets_the_room_of_the_oldest_part(tmp_path: Path) -> None:
    """keep deletes before the new part's first byte: the run that found the disk full
    can write once the oldest part beyond keep is gone."""
    _run(tmp_path, "run-a", 30)
    seen: list[list[str]] = []

    def make(path: str, target: str) -> LogWriter:
        seen.append([p.name for p in find_parts(tmp_path / "scans.log")])
        return LogWriter(path, name=target)

    _resumed(tmp_path, make, 3).close()
    assert seen == [["scans-0002.log", "scans-0003.log"]]  # part 1 gone before part 4's header


def test_a_full_disk_at_the_start_of_a_run_exits_1_so_systemd_restarts_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ranger_driver.cli import main
    from ranger_driver.commands import log as log_command

    def full(config, path, **options):
        raise LogWriteError(path, "write failed: No space left on device", errno.ENOSPC)

    monkeypatch.setattr(log_command, "open_writer", full)
    out = tmp_path / "scans.log"
    argv = ["log", FAKE, "-o", str(out), "--rotate-time", "1", "--rotate-continue", "-q"]
    assert main(argv) == 1
    monkeypatch.undo()
    # a directory that is not there is the configuration's fault: exit 2, not restarted
    argv[3] = str(tmp_path / "missing" / "scans.log")
    assert main(argv) == 2
    assert not list(tmp_path.iterdir())


def test_a_torn_last_part_is_left_as_it_is(tmp_path: Path) -> None:
    _run(tmp_path, "run-a", 30)
    # a power cut in part 3: no end-of-run comment, half a line at the end
    torn = tmp_path / "scans-0003.log"
    data = torn.read_bytes()
    cut = data[: data.rindex(b"\n", 0, len(data) - 200) + 40]
    torn.write_bytes(cut)
    _run(tmp_path, "run-b", 20, next_part_number(str(tmp_path / "scans.log")))
    assert torn.read_bytes() == cut
    assert [_owner(p)[0] for p in find_parts(tmp_path / "scans.log")] == [1, 2, 3, 4, 5]
    proc = run_cli("check", torn)
    said = proc.stdout + proc.stderr
    assert proc.returncode == 1 and "scans-0003.log:20: last line is cut off" in said, said
    later = run_ok("check", tmp_path / "scans-0004.log").stdout
    assert "part: 4 of run run-b" in later and "end of a part" in later


def _two_runs_of_captures(folder: Path, keep: int | None = None) -> str:
    """Capture parts 1..3 of run a, then 4..5 of run b continuing (each chunk: its run)."""
    folder.mkdir(exist_ok=True)
    target = str(folder / "cap.cap")
    for run, first, parts in (("run-a", 1, 3), ("run-b", 4, 2)):
        cap = RotatingCapture(target, {"run": run}, keep=keep, first_part=first, resume=first > 1)
        cap.commit()
        for k in range(parts):
            cap.write_chunk("r", k, run.encode())
            if k < parts - 1:
                cap.rotate()
        cap.close()
    return target


def test_a_continuing_capture_is_aligned_and_says_its_run_and_place(tmp_path: Path) -> None:
    target = _two_runs_of_captures(tmp_path, keep=4)
    metas = []
    for part in find_parts(target):
        with CaptureReader(part) as reader:
            metas.append((part.name, reader.metadata["run"], reader.metadata["part"]))
            metas[-1] += (reader.metadata["run_part"],)
    assert metas == [
        ("cap-0002.cap", "run-a", 2, 2),
        ("cap-0003.cap", "run-a", 3, 3),
        ("cap-0004.cap", "run-b", 4, 1),
        ("cap-0005.cap", "run-b", 5, 2),
    ]


def test_parts_on_disk_are_still_refused_without_continue(tmp_path: Path) -> None:
    _run(tmp_path, "run-a", 10)
    with pytest.raises(OutputExists, match="--rotate-continue goes on after them"):
        RotatingLog(str(tmp_path / "scans.log"), RotationPolicy(seconds=1), LogWriter)


def test_run_ids_differ_by_time_and_process() -> None:
    t = 1_797_550_000_123_456_789
    assert new_run_id(t, 42) == "20261217T232640Z-42"
    assert len({new_run_id(t, 1), new_run_id(t, 2), new_run_id(t + 10**9, 1)}) == 3


# -- the commands --------------------------------------------------------------------------


def test_continue_needs_rotation(tmp_path: Path) -> None:
    proc = run_cli("log", FAKE, "-o", tmp_path / "s.log", "--rotate-continue", "--scans", "2")
    assert proc.returncode == 2, proc.stderr
    assert "--rotate-continue: needs --rotate-size or --rotate-time" in proc.stderr
    assert not list(tmp_path.iterdir())


def _runs_of(parts: list[Path]) -> dict[str, list[Path]]:
    runs: dict[str, list[Path]] = {}
    for part in parts:
        runs.setdefault(_owner(part)[1], []).append(part)
    return runs


def _assert_each_run_replays_to_its_parts(
    tmp_path: Path, out: Path, cap: Path, rotate: tuple[str, ...]
) -> None:
    """Replay of the mixed capture exits 2 naming the runs; with --run, each run gives
    its own joined log parts, byte for byte, and with the live ``rotate`` flags the run's
    parts themselves (numbered as live); the capture parts are aligned with the log's."""
    logs = find_parts(out)
    runs = _runs_of(logs)
    assert len(runs) == 2, runs
    caps = find_parts(cap)
    assert len(caps) == len(logs)
    for log_part, cap_part in zip(logs, caps, strict=True):
        with CaptureReader(cap_part) as reader:  # capture part N: the bytes of log part N
            assert (reader.metadata["part"], reader.metadata["run"]) == _owner(log_part)
    proc = run_cli("replay", cap, "-o", tmp_path / "mixed.log")
    assert proc.returncode == 2, proc.stderr
    assert "parts of 2 runs on disk" in proc.stderr and "--run RUN" in proc.stderr
    for run in runs:
        assert run in proc.stderr
    assert not (tmp_path / "mixed.log").exists()
    for k, (run, parts) in enumerate(runs.items()):
        replayed = tmp_path / f"replayed-{k}.log"
        run_ok("replay", cap, "--run", run, "-o", replayed, "--quiet")
        assert replayed.read_bytes() == join_parts(parts), run
        check_valid(replayed)
        again = tmp_path / f"again-{k}" / out.name
        again.parent.mkdir()
        run_ok("replay", cap, "--run", run, "-o", again, *rotate, "--quiet")
        assert [p.name for p in find_parts(again)] == [p.name for p in parts]
        assert [p.read_bytes() for p in find_parts(again)] == [p.read_bytes() for p in parts]


def test_the_systemd_cycle_a_failed_run_then_the_same_command_continues(
    fakes: FakeProcesses, tmp_path: Path
) -> None:
    """Restart=on-failure: the run loses its device (exit 1); the same command line run
    again (the device back) continues after its parts and ends with exit 0."""
    link = tmp_path / "ttyFAKE"
    out, cap = tmp_path / "scans.log", tmp_path / "cap.cap"
    argv = (
        "log", link, "-o", out, "--capture", cap, "--rotate-time", "0.5", "--keep", "50",
        "--rotate-continue", "--no-reconnect", "--scans", "60", "--quiet",
    )  # fmt: skip
    fake = fakes.start("hokuyo", "--model", "UTM-30LX", "--link", str(link))
    proc, err = start_cli(*argv, workdir=tmp_path)
    try:
        wait_for(lambda: len(find_parts(out)) >= 2, 60, "two parts of the first run")
        fake.kill()  # the device is lost for good
        assert proc.wait(timeout=60) == 1, err.read_text()
    finally:
        stop_process(proc)
    first_run = find_parts(out)
    assert first_run and find_parts(cap), err.read_text()
    before = {p: p.read_bytes() for p in first_run}
    fakes.start("hokuyo", "--model", "UTM-30LX", "--link", str(link))
    again = run_cli(*argv)
    assert again.returncode == 0, again.stderr
    assert {p: p.read_bytes() for p in first_run} == before  # left as they were
    logs = find_parts(out)
    numbers = [_owner(p)[0] for p in logs]
    assert numbers == list(range(1, len(logs) + 1)) and len(logs) > len(first_run)
    for part in logs:
        check_valid(part)
    _assert_each_run_replays_to_its_parts(tmp_path, out, cap, ("--rotate-time", "0.5"))


def test_two_devices_continue_and_replay_per_run(tmp_path: Path) -> None:
    out, cap = tmp_path / "scans.log", tmp_path / "cap.cap"
    config = tmp_path / "run.toml"
    config.write_text(
        f'[[device]]\nurl = "{FAKE}"\n'
        '[[device]]\nurl = "fake://hokuyo?model=URG-04LX"\n'
        f'[log]\npath = "{out}"\nrotate_time = 0.5\nrotate_continue = true\n'
    )
    for _ in range(2):
        run_ok("log", "--config", config, "--capture", cap, "--scans", "25", "--quiet")
    for part in find_parts(cap):
        with CaptureReader(part) as reader:
            assert reader.version == 2
    _assert_each_run_replays_to_its_parts(tmp_path, out, cap, ("--rotate-time", "0.5"))


def test_a_run_killed_mid_part_is_continued_and_its_parts_left_as_they_are(
    tmp_path: Path,
) -> None:
    """A power cut (SIGKILL): the killed run's parts, the torn one included, stay byte for
    byte; the same command continues after the highest part of the log or capture."""
    out, cap = tmp_path / "scans.log", tmp_path / "cap.cap"
    argv = (
        "log", FAKE, "-o", out, "--capture", cap, "--rotate-time", "0.5",
        "--rotate-continue", "--scans", "240",
    )  # fmt: skip
    proc, err = start_cli(*argv, workdir=tmp_path)
    try:
        wait_for(lambda: len(find_parts(out)) >= 2, 60, "two parts of the first run")
        proc.kill()
        proc.wait(timeout=60)
    finally:
        stop_process(proc)
    killed = {p: p.read_bytes() for p in find_parts(out) + find_parts(cap)}
    highest = max(int(p.name.split("-")[-1].split(".")[0]) for p in killed)
    last = killed[find_parts(out)[-1]].rstrip(b"\n").rsplit(b"\n", 1)[-1]
    assert not last.startswith(b"# end of run"), "the first run ended before it was killed"
    again = run_cli(*argv)
    assert again.returncode == 0, again.stderr
    begins = f"continuing after the parts on disk: this run begins at {out.parent}/scans-"
    assert f"{begins}{highest + 1:04d}.log" in again.stderr, again.stderr
    assert {p: p.read_bytes() for p in killed} == killed
    continued = [p for p in find_parts(out) if p not in killed]
    assert _owner(continued[0])[0] == highest + 1
    run = _owner(continued[0])[1]
    assert {_owner(p)[1] for p in continued} == {run}
    replayed = tmp_path / "replayed.log"
    run_ok("replay", cap, "--run", run, "-o", replayed, "--quiet")
    assert replayed.read_bytes() == join_parts(continued)


def test_a_bad_rotate_continue_key_exits_2_naming_it(tmp_path: Path) -> None:
    config = tmp_path / "run.toml"
    config.write_text(
        f'[device]\nurl = "{FAKE}"\n[log]\npath = "s.log"\nrotate_time = 1\n'
        'rotate_continue = "yes"\n'
    )
    proc = run_cli("log", "--config", config)
    assert proc.returncode == 2 and "log.rotate_continue" in proc.stderr, proc.stderr


def test_open_replay_reads_one_run_and_names_the_runs_otherwise(tmp_path: Path) -> None:
    from ranger_driver.replay_source import open_replay

    target = _two_runs_of_captures(tmp_path)
    with pytest.raises(ValueError, match="parts of 2 runs on disk: run-a .*; run-b .*--run RUN"):
        open_replay(target)
    with pytest.raises(ValueError, match="no run run-c among its parts on disk"):
        open_replay(target, run="run-c")
    for run, parts in (("run-a", 3), ("run-b", 2)):
        source = open_replay(target, run=run)
        assert len(source.paths) == parts and source.metadata["run"] == run
        assert {c.data for c in source} == {run.encode()}


def test_a_run_without_its_first_or_a_middle_part_is_refused(tmp_path: Path) -> None:
    from ranger_driver.replay_source import open_replay

    target = _two_runs_of_captures(tmp_path, keep=4)  # run a's part 1 deleted
    with pytest.raises(ValueError, match="the first part of run run-a is missing"):
        open_replay(target, run="run-a")
    assert len(open_replay(target, run="run-b").paths) == 2
    (tmp_path / "cap-0003.cap").unlink()
    with pytest.raises(ValueError, match="the first part of run run-a is missing"):
        open_replay(target, run="run-a")
    target = _two_runs_of_captures(tmp_path / "b")
    (tmp_path / "b" / "cap-0002.cap").unlink()
    with pytest.raises(ValueError, match="part 2 of run run-a is missing"):
        open_replay(target, run="run-a")


def test_run_of_a_capture_that_is_not_rotated_must_match(tmp_path: Path) -> None:
    from ranger_driver.capture import CaptureWriter
    from ranger_driver.replay_source import open_replay

    path = tmp_path / "one.cap"
    with CaptureWriter(path, {"run": "run-a"}) as writer:
        writer.write_chunk("r", 1, b"x")
    assert open_replay(path, run="run-a").metadata["run"] == "run-a"
    with pytest.raises(ValueError, match="one.cap: is not of run run-b \\(its run: run-a\\)"):
        open_replay(path, run="run-b")
