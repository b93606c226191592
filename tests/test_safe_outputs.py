"""Issue 17 items 1, 2 and 4: a failed or concurrent command never damages a file on disk.

The CLI runs in this process (``cli.main``) where it can; a second writer runs as a
subprocess, as it would for a user.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from helpers import wait_for

from ranger_driver import cli
from ranger_driver.safeoutput import (
    OutputBusy,
    OutputError,
    OutputExists,
    OutputGroup,
    SafeOutput,
    check_distinct,
    report_failure,
)

FAKE = "fake://hokuyo?model=UTM-30LX"


def run(capsys, *argv: str) -> tuple[int, str]:
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


@pytest.fixture(scope="module")
def scans_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "scans.log"
    assert cli.main(["log", FAKE, "--scans", "20", "-q", "-o", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cap")
    cap = d / "s.cap"
    assert (
        cli.main(
            ["log", FAKE, "--scans", "10", "-q", "-o", str(d / "x.log"), "--capture", str(cap)]
        )
        == 0
    )
    return cap


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


# -- the module --------------------------------------------------------------------------


def test_safe_output_commits_by_rename_and_cleans_up_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    with SafeOutput(str(target), label="test") as out:
        assert out.path == f"{target}.partial" and not target.exists()
        Path(out.path).write_bytes(b"new")
    assert target.read_bytes() == b"new" and not Path(f"{target}.partial").exists()
    with pytest.raises(OutputExists, match=r"out.bin: exists \(3 bytes\)"):
        SafeOutput(str(target))
    with pytest.raises(RuntimeError), SafeOutput(str(target), force=True) as out:
        Path(out.path).write_bytes(b"half")
        raise RuntimeError("the command failed")
    assert target.read_bytes() == b"new" and not Path(f"{target}.partial").exists()


def test_a_symlinked_target_keeps_its_link(tmp_path):
    real = tmp_path / "real.log"
    real.write_bytes(b"old")
    link = tmp_path / "link.log"
    link.symlink_to(real)
    with SafeOutput(str(link), force=True) as out:
        Path(out.path).write_bytes(b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"


def test_a_directory_or_a_missing_directory_is_a_usage_error(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        SafeOutput(str(tmp_path))
    with pytest.raises(OutputError, match="cannot write the log: No such file"):
        SafeOutput(str(tmp_path / "no" / "x.log"), label="log")


def test_devices_and_stdout_are_written_in_place(tmp_path):
    for target in ("-", os.devnull):
        out = SafeOutput(target)
        assert out.in_place and out.path == target and out.committed
        out.close()


def test_group_commits_together_and_removes_partials_when_nothing_was_written(tmp_path):
    group = OutputGroup()
    a, b = group.add(str(tmp_path / "a.log"), "log"), group.add(str(tmp_path / "b.cap"), "capture")
    assert Path(a.path).exists() and Path(b.path).exists()
    group.close()
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "b.cap").write_bytes(b"old")
    with pytest.raises(OutputExists):
        OutputGroup().add(str(tmp_path / "b.cap"), "capture")


def test_check_distinct_names_both_paths(tmp_path):
    f = tmp_path / "d.log"
    f.write_text("x")
    link = tmp_path / "link.log"
    link.symlink_to(f)
    with pytest.raises(OutputError, match=r"plot .*link.log and log .*d.log are the same file"):
        check_distinct([("log", str(f))], [("plot", str(link))])
    with pytest.raises(OutputError, match=r"capture .*new.cap and log .*new.cap"):
        check_distinct(
            [], [("log", str(tmp_path / "new.cap")), ("capture", str(tmp_path / "new.cap"))]
        )
    check_distinct([("log", str(f))], [("out", str(tmp_path / "other")), ("stdout", "-")])


HOLDER = textwrap.dedent(
    """
    import sys
    from ranger_driver.safeoutput import SafeOutput
    out = SafeOutput(sys.argv[1], force=True, label="log")
    print("locked", flush=True)
    sys.stdin.readline()
    """
)


def _holder(target: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(target)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.mark.parametrize("exists", [False, True], ids=["before-commit", "after-commit"])
def test_a_second_writer_is_refused_naming_the_first_pid(tmp_path, exists):
    target = tmp_path / "s.log"
    if exists:
        target.write_bytes(b"## old\n")
    proc = _holder(target)
    try:
        with pytest.raises(
            OutputBusy, match=rf"s.log: log is being written by process {proc.pid}"
        ) as info:
            SafeOutput(str(target), force=True, label="log")
        assert info.value.pid == proc.pid
    finally:
        proc.communicate("\n", timeout=10)
    SafeOutput(str(target), force=True).close()  # free again once the first has gone


# -- the commands (the reproductions) --------------------------------------------


def test_a_failed_start_never_touches_an_existing_log(capsys, tmp_path, scans_log):
    p = tmp_path / "p.log"
    p.write_bytes(scans_log.read_bytes())
    before = _snapshot(tmp_path)
    code, err = run(capsys, "log", f"{FAKE}&wrong_baud=1", "-o", str(p), "--scans", "5")
    assert code == 2 and f"{p}: exists ({len(before['p.log'])} bytes" in err and "--force" in err
    code, err = run(capsys, "log", f"{FAKE}&wrong_baud=1", "-o", str(p), "--scans", "5", "--force")
    assert code == 2, err
    assert _snapshot(tmp_path) == before  # no byte changed, no partial left behind


def test_force_replaces_the_log_once_scans_arrive(capsys, tmp_path, scans_log):
    p = tmp_path / "p.log"
    p.write_bytes(scans_log.read_bytes())
    code, err = run(capsys, "log", FAKE, "-o", str(p), "--scans", "3", "--force", "-q")
    assert code == 0, err
    assert p.stat().st_size < scans_log.stat().st_size
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.log"]


def test_replay_and_plot_refuse_an_existing_output(capsys, tmp_path, capture, scans_log):
    out = tmp_path / "r.log"
    out.write_bytes(b"mine")
    code, err = run(capsys, "replay", str(capture), "-o", str(out))
    assert code == 2 and "r.log: exists (4 bytes)" in err
    png = tmp_path / "p.png"
    png.write_bytes(b"mine")
    code, err = run(capsys, "plot", str(scans_log), "-o", str(png))
    assert code == 2 and "p.png: exists (4 bytes)" in err
    assert out.read_bytes() == png.read_bytes() == b"mine"


def test_input_and_output_must_differ(capsys, tmp_path, capture, scans_log):
    cap = tmp_path / "s.cap"
    cap.write_bytes(capture.read_bytes())
    log = tmp_path / "d.log"
    log.write_bytes(scans_log.read_bytes())
    before = _snapshot(tmp_path)
    for argv in (
        ["replay", str(cap), "-o", str(cap), "--force"],
        ["plot", str(log), "-o", str(log), "--force"],
        ["log", FAKE, "-o", str(tmp_path / "x.log"), "--capture", str(tmp_path / "x.log")],
    ):
        code, err = run(capsys, *argv)
        assert code == 2 and "are the same file" in err, (argv, err)
    assert _snapshot(tmp_path) == before


def test_two_loggers_on_one_output(tmp_path):
    out = tmp_path / "s.log"
    first = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ranger_driver",
            "log",
            FAKE,
            "--duration",
            "30",
            "-q",
            "-o",
            str(out),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # the first holds its lock once its partial (or, after a scan, the log) exists
        wait_for(lambda: out.exists() or Path(f"{out}.partial").exists(), 30, "first log's lock")
        second = subprocess.run(
            [
                sys.executable,
                "-m",
                "ranger_driver",
                "log",
                FAKE,
                "--scans",
                "3",
                "--force",
                "-o",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2, second.stderr
        assert f"being written by process {first.pid}" in second.stderr
        # A run stopped before its first scan exits 1 (nothing logged), so the first is
        # stopped only once its first scan has committed the log: on a busy machine the
        # second can be refused before the first has read anything.
        wait_for(out.exists, 30, "first log's first scan")
    finally:
        first.terminate()
        first.wait(timeout=30)
    assert first.returncode == 0, first.stderr.read()
    assert b"\0" not in out.read_bytes()
    assert cli.main(["check", str(out)]) == 0


def test_report_failure_names_the_file_and_gives_the_status(capsys, tmp_path) -> None:
    target = str(tmp_path / "out.png")
    partial = OSError(28, "No space left on device", target + ".partial")

    def report(exc: BaseException) -> int:
        return report_failure(
            "prog", exc, unnamed="in.log", target=target, statuses=((KeyError, 1),)
        )

    assert report(partial) == 2
    assert capsys.readouterr().err == f"prog: {target}: No space left on device\n"
    assert report(OSError(5, "Input/output error")) == 2
    assert capsys.readouterr().err == "prog: in.log: Input/output error\n"
    assert report(OutputExists(f"{target}: exists")) == 2
    assert capsys.readouterr().err == f"prog: {target}: exists\n"
    assert report(KeyError("k")) == 1
    assert capsys.readouterr().err == "prog: 'k'\n"
    with pytest.raises(ZeroDivisionError):
        report(ZeroDivisionError())
