"""Issue 6: bad input to `ranger-driver log` gets a clear message naming what is wrong, exit 2.

Configuration is validated before any port is opened, so those cases run
against a port that does not exist and must still report the configuration
error. Port cases use real ptys. Tests run as root here, where file
permissions do not apply; the permission test then drops CAP_DAC_OVERRIDE
(and CAP_DAC_READ_SEARCH) from the child's capability bounding set, which
makes a root process obey a chmod 000 again, and skips when it cannot.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import time
import tty
from pathlib import Path

import pytest
from helpers import count_scans, run_cli, start_cli, stop_process, wait_for

NO_PORT = "/nonexistent/ttyACM9"


def _log(tmp_path: Path, *args: str, timeout: float = 30.0):
    start = time.monotonic()
    proc = run_cli("log", *args, "--scans", "3", "-o", str(tmp_path / "x.log"), timeout=timeout)
    return proc, time.monotonic() - start


def _config(tmp_path: Path, text: str) -> str:
    path = tmp_path / "run.toml"
    path.write_text(text)
    return str(path)


CONFIG_CASES = [
    ("unknown key", "[scan]\nclustr = 2\n", r"run.toml: unknown key scan.clustr"),
    ("unknown section", "[scann]\ncluster = 2\n", r"run.toml: unknown section \[scann\]"),
    ("wrong type", '[scan]\ncluster = "two"\n', r"run.toml: scan.cluster: expected an integer"),
    ("wrong type bool", '[scan]\nintensities = "yes"\n', r"scan.intensities: expected true"),
    ("out of range", "[scan]\nskip = 12\n", r"scan.skip: expected an integer in 0..9, got 12"),
    ("short vector", "[geometry]\npose = [0, 0, 0]\n", r"geometry.pose: expected a list of 6"),
    (
        "impossible angles",
        "[scan]\nmin_angle = 1.0\nmax_angle = 0.5\n",
        r"run.toml: scan.min_angle \(1.0\) must be less than scan.max_angle \(0.5\)",
    ),
    ("angle beyond pi", "[scan]\nmax_angle = 4.0\n", r"scan.max_angle: expected radians in -pi"),
    ("not toml", "[scan\n", r"run.toml: not valid TOML"),
    ("unknown adapter", '[device]\nadapter = "lidar"\n', r"device.adapter: expected one of"),
]


@pytest.mark.parametrize(
    ("text", "expect"), [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES]
)
def test_bad_config_file_names_the_file_and_key(tmp_path, text, expect):
    proc, _ = _log(tmp_path, NO_PORT, "--config", _config(tmp_path, text))
    assert proc.returncode == 2, proc.stderr
    assert re.search(expect, proc.stderr), proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x.log").exists()  # nothing was started


FLAG_CASES = [
    ("min-angle beyond pi", ["--min-angle", "4"], r"scan.min_angle: expected radians in -pi..pi"),
    ("reversed angles", ["--min-angle", "1", "--max-angle", "-1"], r"must be less than"),
    ("unknown model", ["--model", "URG-99"], r"unknown model 'URG-99'"),
    ("unknown preset", ["--preset", "nosuch"], r"unknown rangefinder preset 'nosuch' \(known: "),
    ("cluster out of range", ["--cluster", "100"], r"--cluster: expected an integer in 1..99"),
    (
        "missing config",
        ["--config", "/nonexistent/run.toml"],
        r"/nonexistent/run.toml: cannot read",
    ),
    ("zero scans", ["--scans", "0"], r"--scans: expected a positive count"),
    ("negative duration", ["--duration", "-1"], r"--duration: expected a positive time"),
]


@pytest.mark.parametrize(
    ("flags", "expect"), [c[1:] for c in FLAG_CASES], ids=[c[0] for c in FLAG_CASES]
)
def test_bad_flags_name_the_flag(tmp_path, flags, expect):
    if "--scans" in flags or "--duration" in flags:
        proc = run_cli("log", NO_PORT, *flags, "-o", str(tmp_path / "x.log"))
    else:
        proc, _ = _log(tmp_path, NO_PORT, *flags)
    assert proc.returncode == 2, proc.stderr
    assert re.search(expect, proc.stderr), proc.stderr
    assert "Traceback" not in proc.stderr


def test_unknown_fake_model_in_a_url(tmp_path):
    proc, _ = _log(tmp_path, "fake://hokuyo?model=NOPE")
    assert proc.returncode == 2 and "unknown Hokuyo model 'NOPE'" in proc.stderr, proc.stderr


def test_a_port_that_does_not_exist(tmp_path):
    proc, _ = _log(tmp_path, NO_PORT)
    assert proc.returncode == 2
    assert f"{NO_PORT}: no such port" in proc.stderr, proc.stderr


@pytest.fixture
def pty_nothing_behind():
    """A raw pty nobody answers on; the master end is held open (and never read)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    yield name
    for fd in (master, slave):
        os.close(fd)


def _drop_dac_caps() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def test_permission_denied_on_the_port(tmp_path, pty_nothing_behind):
    os.chmod(pty_nothing_behind, 0)
    preexec = None
    if os.geteuid() == 0:
        try:  # can this process drop capabilities at all? (a child, to keep ours)
            probe = run_cli("--version", preexec_fn=_drop_dac_caps)
        except (
            OSError,
            subprocess.SubprocessError,
        ) as exc:  # pragma: no cover - depends on the host
            pytest.skip(f"running as root and cannot drop CAP_DAC_OVERRIDE: {exc}")
        if probe.returncode != 0:  # pragma: no cover
            pytest.skip(f"running as root and cannot drop CAP_DAC_OVERRIDE: {probe.stderr}")
        preexec = _drop_dac_caps
    proc = run_cli(
        "log", pty_nothing_behind, "--scans", "3", "-o", str(tmp_path / "x.log"),
        preexec_fn=preexec,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert f"{pty_nothing_behind}: permission denied" in proc.stderr, proc.stderr


def test_a_port_already_in_use_by_a_running_log(fakes, tmp_path):
    fake = fakes.start("hokuyo", "--model", "UTM-30LX")
    first_log = tmp_path / "first.log"
    first, err = start_cli(
        "log", fake.path, "--duration", "60", "-o", str(first_log), workdir=tmp_path
    )
    try:
        wait_for(lambda: count_scans(first_log) >= 3 or first.poll() is not None, 30, "scans")
        assert first.poll() is None, err.read_text()
        proc, took = _log(tmp_path, fake.path)
        assert proc.returncode == 2, proc.stderr
        assert f"{fake.path}: port already in use" in proc.stderr, proc.stderr
        assert first.poll() is None  # the first run was not disturbed
        before = count_scans(first_log)
        wait_for(lambda: count_scans(first_log) > before, 10, "the first run to go on")
        first.send_signal(signal.SIGINT)
        assert first.wait(timeout=15) == 0, err.read_text()
    finally:
        stop_process(first)


def _assert_no_reply_diagnosis(proc, took: float, port: str) -> None:
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr
    assert "no SCIP reply to QT" in err, err  # what was sent
    assert "tried 115200, 19200, 38400, 57600, 250000, 500000, 750000 bit/s" in err, err
    assert f"port {port}" in err, err  # where
    assert took < 20, took  # a diagnosis, not a hang (3 QT sends at 115200, then one per rate)


def test_nothing_behind_the_port_is_diagnosed_not_a_hang(tmp_path, pty_nothing_behind):
    proc, took = _log(tmp_path, pty_nothing_behind)
    _assert_no_reply_diagnosis(proc, took, pty_nothing_behind)


def test_a_device_at_another_bit_rate_is_diagnosed(fakes, tmp_path):
    fake = fakes.start("hokuyo", "--model", "UTM-30LX", "--wrong-baud")
    proc, took = _log(tmp_path, fake.path)
    _assert_no_reply_diagnosis(proc, took, fake.path)


def test_an_output_directory_that_does_not_exist(fakes, tmp_path):
    fake = fakes.start("hokuyo", "--model", "UTM-30LX")
    out = tmp_path / "missing" / "x.log"
    proc = run_cli("log", fake.path, "--scans", "3", "-o", str(out))
    assert proc.returncode == 2, proc.stderr
    assert f"{out}: cannot write the log" in proc.stderr, proc.stderr
    assert "No such file or directory" in proc.stderr
