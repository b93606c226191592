"""End to end on ptys: fake LDROBOT / LDS-01 / XV-11 -> `ranger-driver log` -> `check`.

Every judged bin must equal the scene's range at an angle inside that bin (the families
count in whole millimetres, so: exactly), the device's right must lie at Player -90 deg,
every scan has the same bin count spanning a full turn, a capture replays to the same log,
and bad input fails with a clear message. Runs are a few revolutions long.
"""

from __future__ import annotations

import math
import os
import tty
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    check_valid,
    config_records,
    intensities_records,
    log_from,
    ranges_records,
    read_records,
    run_cli,
    run_ok,
    start_cli,
    stop_process,
    unplug_while_logging,
)

from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.spinning import find_model
from ranger_driver.fakes.ldlidar import make_device
from ranger_driver.fakes.pty import PtyHost
from ranger_driver.fakes.spinning import SceneSampler

FAMILIES = {"ldlidar": ldlidar.MODELS, "lds01": lds01.MODELS, "xv11": xv11.MODELS}
CASES = [(kind, name) for kind, models in FAMILIES.items() for name in models]
SCANS = 5


def one_count(scans, nominal: float) -> int:
    """Every scan has the same bin count: the samples a turn gave when the run started
    (the fake's speed ripples by up to 2.3 % around the model's rate)."""
    counts = {len(s.ranges) for s in scans}
    assert len(counts) == 1, counts
    (n,) = counts
    assert abs(n - nominal) <= 0.03 * nominal, (n, nominal)
    return n


def bin_candidates(kind: str, n_bins: int, corrected: bool = False) -> list[np.ndarray]:
    """Device angles (degrees, clockwise) a sample of bin b may have: the whole degree for
    the degree-grid families, every 0.01 degree inside the bin for LDROBOT; for an LD08,
    whose corrected angles leave that grid, every scene step (1/64 degree) inside the bin
    and one step beyond either edge."""
    res = 360.0 / n_bins
    out = []
    for b in range(n_bins):
        theta = (-(-180.0 + b * res)) % 360.0
        if corrected:
            lo = math.floor((theta - res / 2) * 64) - 1
            hi = math.ceil((theta + res / 2) * 64) + 1
            out.append(np.arange(lo, hi + 1) / 64.0)
        elif kind == "ldlidar":
            # a sample on a bin's edge may go either way: both bins list it
            lo = math.ceil((theta - res / 2) * 100 - 1e-6)
            hi = math.floor((theta + res / 2) * 100 + 1e-6)
            out.append(np.arange(lo, hi + 1) / 100.0)
        else:
            out.append(np.array([round(theta) % 360], dtype=np.float64))
    return out


def judge(kind: str, model_name: str, log: Path, seed: int = 0, rate: float = 0.0) -> list[int]:
    """Asserts the log is the scene; returns the fake revolution of each scan. ``rate``: the
    fake's ``--rate`` (default: the model's)."""
    model = find_model(FAMILIES[kind], model_name, kind)
    rate = rate or model.scan_rate
    records = read_records(log)
    scans = ranges_records(records)
    assert scans, "no scans logged"
    n = one_count(scans, 360 if kind != "ldlidar" else model.sample_rate / rate)
    config = config_records(records)[0].config
    assert config.min_angle == pytest.approx(-math.pi, abs=1e-6)
    assert config.angular_res == pytest.approx(2 * math.pi / n, abs=1e-6)
    assert config.max_angle == pytest.approx(-math.pi + (n - 1) * 2 * math.pi / n, abs=1e-6)
    sampler = SceneSampler(model.min_mm, model.max_mm, model.scan_rate, seed)
    # the LD08's axis correction rounds each range to the mm: the family's resolution
    corrected = model.name == "LD08"
    tol = 1 if corrected else 0
    cands = bin_candidates(kind, n, corrected)
    flat = np.concatenate(cands)
    owner = np.repeat(np.arange(n), [c.size for c in cands])

    # A turn ends where the corrected angles pass 0, not the measured ones: an LD08 scan may
    # end with points measured early in the next turn (corrected back by up to 6.8 degrees)
    # and begin with points from the end of the last one (corrected forward by up to 0.4).
    wrapped = np.mod(flat, 360.0)
    borrow = {1: wrapped > 360.0 - 6.9, -1: wrapped < 0.45} if corrected else {}

    def consistent(mm: np.ndarray, rev: int) -> np.ndarray:
        truth, _ = sampler.sample(flat, np.full(flat.size, rev))
        hit = np.abs(truth - mm[owner]) <= tol
        for step, where in borrow.items():
            if rev + step < 0:
                continue
            other, _ = sampler.sample(flat, np.full(flat.size, rev + step))
            hit |= where & (np.abs(other - mm[owner]) <= tol)
        ok = np.zeros(n, dtype=bool)
        np.logical_or.at(ok, owner, hit)
        # an empty bin (0) is fine only where some candidate angle has no return, or where
        # the bins are finer than the samples (LDROBOT leaves bins between samples empty)
        if kind == "ldlidar":
            return ok | (mm == 0)
        empty_ok = np.zeros(n, dtype=bool)
        np.logical_or.at(empty_ok, owner, truth == 0)
        return ok | ((mm == 0) & empty_ok)

    revs = []
    start = 0
    for k, scan in enumerate(scans):
        mm = np.rint(np.asarray(scan.ranges) * 1000).astype(np.int64)
        # the fake turns from its start, the log begins when the logger is up (seconds later
        # on a loaded machine); after that, revolutions follow one another
        for rev in range(start, start + (600 if k == 0 else 40)):
            if consistent(mm, rev).all():
                break
        else:
            best = max(range(start, start + 40), key=lambda r: consistent(mm, r).sum())
            bad = np.flatnonzero(~consistent(mm, best))
            raise AssertionError(
                f"{log}: scan {k}: no revolution explains it; best {best}, bins {bad[:10]} off"
                f" ({mm[bad[:10]]}); summary: {log.read_text().splitlines()[-1]}"
            )
        revs.append(rev)
        start = rev + 1
        assert (mm > 0).mean() > 0.3, "too few bins hold a range"
    assert revs == list(range(revs[0], revs[0] + len(revs))), revs  # none lost, none twice
    # stamps: the first sample of each revolution, one turn apart (loose: the fake's speed
    # ripples by a few per cent, and the machine is loaded)
    stamps = np.array([s.timestamp for s in scans])
    assert (np.diff(stamps) > 0).all()
    assert np.diff(stamps).mean() == pytest.approx(1.0 / rate, rel=0.3)
    # the device's right (clockwise 90 deg) is Player -90 deg (bin n/4): the scan matches
    # the scene as above, and the mirror image (device angles taken counter-clockwise) not
    first = np.rint(np.asarray(scans[0].ranges) * 1000).astype(np.int64)
    right, _ = sampler.sample(cands[n // 4], np.full(cands[n // 4].size, revs[0]))
    assert (np.abs(right - first[n // 4]) <= tol).any() or first[n // 4] == 0
    mirrored, _ = sampler.sample(-flat, np.full(flat.size, revs[0]))
    hit = np.zeros(n, dtype=bool)
    np.logical_or.at(hit, owner, np.abs(mirrored - first[owner]) <= tol)
    assert hit[first > 0].mean() < 0.5
    return revs


@pytest.mark.parametrize("kind, model", CASES)
def test_fake_to_log_is_the_scene(fakes, tmp_path, kind, model):
    fake = fakes.start(kind, "--model", model)
    out = tmp_path / f"{kind}-{model}.log"
    log_from(fake.path, out, "--adapter", kind, "--model", model, "--scans", str(SCANS))
    fake.stop_cleanly()
    check_valid(out)
    assert len(judge(kind, model, out)) == SCANS


def test_fake_url_with_intensities_and_bins(tmp_path):
    """``fake://xv11?model=...`` implies the adapter and model; --bins and --intensities."""
    out = tmp_path / "url.log"
    log_from("fake://xv11?model=LDS02RR", out, "--scans", "3", "--intensities", "--bins", "720")
    check_valid(out)
    records = read_records(out)
    scans, intens = ranges_records(records), intensities_records(records)
    assert {len(s.ranges) for s in scans} == {720} and len(intens) == len(scans) == 3
    filled = np.asarray(scans[0].ranges) > 0
    assert (np.asarray(intens[0].intensities)[filled] > 0).mean() > 0.9
    assert (np.asarray(intens[0].intensities)[~filled] == 0).all()


def test_zero_offset_turns_the_scan(fakes, tmp_path):
    fake = fakes.start("lds01")
    plain, turned = tmp_path / "plain.log", tmp_path / "turned.log"
    log_from(fake.path, plain, "--adapter", "lds01", "--scans", "3")
    log_from(
        fake.path,
        turned,
        "--adapter",
        "lds01",
        "--scans",
        "3",
        "--zero-offset",
        str(math.radians(10)),
    )
    fake.stop_cleanly()
    a = np.asarray(ranges_records(read_records(plain))[0].ranges)
    b = np.asarray(ranges_records(read_records(turned))[0].ranges)
    # +10 deg of mounting yaw: what was at Player phi is now at phi + 10 deg (the room is
    # static; noise and the moving object differ between the runs)
    close = np.abs(np.roll(a, 10) - b) <= 0.01
    assert close.mean() > 0.8 > (np.abs(a - b) <= 0.01).mean()


@pytest.mark.parametrize(
    "kind, model",
    [("ldlidar", "LD06"), ("ldlidar", "LD08"), ("lds01", "LDS-01"), ("xv11", "XV-11")],
)
def test_capture_replays_byte_identical(fakes, tmp_path, kind, model):
    fake = fakes.start(kind, "--model", model)
    live, replayed, capture = tmp_path / "live.log", tmp_path / "replay.log", tmp_path / "c.cap"
    log_from(
        fake.path, live, "--adapter", kind, "--model", model, "--scans", "4", "--capture", capture
    )
    fake.stop_cleanly()
    run_ok("replay", capture, "-o", replayed, "--adapter", kind, "--model", model, "--quiet")
    check_valid(replayed)

    def body(p: Path) -> list[bytes]:
        return [ln for ln in p.read_bytes().splitlines() if not ln.startswith(b"#")]

    assert body(replayed) == body(live)
    assert len(ranges_records(read_records(live))) == 4


def test_faults_are_rejected_and_counted(fakes, tmp_path):
    fake = fakes.start("ldlidar", "--model", "LD19", "--corrupt", "0.05", "--noise", "0.0005")
    out = tmp_path / "faults.log"
    log_from(fake.path, out, "--adapter", "ldlidar", "--model", "LD19", "--scans", "8")
    assert fake.stop_cleanly()["corrupted"] > 0
    check_valid(out)
    summary = out.read_text().splitlines()[-1]
    assert "checksum" in summary, summary
    scans = ranges_records(read_records(out))
    assert one_count(scans, 450) and len(scans) == 8


@pytest.mark.parametrize(
    "kind, listed",
    [("ldlidar", "LD06, LD19, STL-19P, STL-27L, LD08"), ("lds01", "LDS-01"),
     ("xv11", "XV-11, LDS02RR")],
)  # fmt: skip
def test_unknown_model_exits_2_listing_the_models(tmp_path, kind, listed):
    proc = run_cli(
        "log", f"fake://{kind}", "--adapter", kind, "--model", "LD07", "-o", tmp_path / "x.log"
    )
    assert proc.returncode == 2, proc.stderr
    assert "LD07" in proc.stderr and listed in proc.stderr


@pytest.mark.parametrize("kind", ["lds01", "xv11"])
def test_a_fake_without_health_reports_refuses_the_knob(kind):
    proc = run_cli("fake", kind, "--health", "error")
    assert proc.returncode == 2, proc.stderr
    assert "no health report" in proc.stderr, proc.stderr


@pytest.fixture
def silent_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    yield os.ttyname(slave)
    for fd in (master, slave):
        os.close(fd)


def test_no_data_names_the_bit_rate(silent_pty, tmp_path):
    proc = run_cli(
        "log", silent_pty, "--adapter", "ldlidar", "--model", "STL-27L", "-o", tmp_path / "x.log"
    )
    assert proc.returncode == 2, proc.stderr
    assert "no STL-27L data within 3 s at 921600 bit/s" in proc.stderr, proc.stderr
    assert "no bytes at all" in proc.stderr


def test_wrong_bit_rate_is_named(fakes, tmp_path):
    fake = fakes.start("xv11")
    proc = run_cli(
        "log", fake.path, "--adapter", "xv11", "--baud", "230400", "-o", tmp_path / "x.log"
    )
    assert proc.returncode == 2, proc.stderr
    assert "at 230400 bit/s" in proc.stderr and "none a valid packet" in proc.stderr, proc.stderr
    assert "streams at 115200 bit/s" in proc.stderr


def test_a_stall_goes_through_the_watchdog(fakes, tmp_path):
    fake = fakes.start("ldlidar", "--stall-every", "1.5", "--stall-for", "1.2")
    out = tmp_path / "stall.log"
    log_from(fake.path, out, "--adapter", "ldlidar", "--duration", "4")
    fake.stop_cleanly()
    check_valid(out)
    summary = out.read_text().splitlines()[-1]
    restarts = int(summary.split("watchdog restarts ")[1].split(",")[0])
    assert restarts >= 1, summary
    assert len(ranges_records(read_records(out))) >= 5


def test_health_packets_become_warnings(fakes, tmp_path):
    fake = fakes.start("ldlidar", "--model", "LD06", "--health", "warning")
    out = tmp_path / "health.log"
    proc = run_ok("log", fake.path, "--adapter", "ldlidar", "-o", out, "--duration", "2.5")
    fake.stop_cleanly()
    check_valid(out)
    assert "warning: lidar health: window blocked" in proc.stderr, proc.stderr
    assert ranges_records(read_records(out))


def test_banner_and_lds01_start_command(fakes, tmp_path):
    """The XV-11 banner is info, not garbage; the LDS-01 streams only after ``b``."""
    fake = fakes.start("xv11", "--banner")
    proc = run_cli("info", fake.path, "--adapter", "xv11", timeout=60)
    fake.stop_cleanly()
    assert proc.returncode == 0, proc.stderr
    assert "Piccolo Laser Distance Scanner" in proc.stdout, proc.stdout
    assert "line 3" in proc.stdout and "300 rpm" in proc.stdout
    proc = run_cli("info", "fake://lds01", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "turn rate" in proc.stdout and "LDS-01" in proc.stdout


def test_drops_and_noise_on_an_xv11_keep_scans_whole(fakes, tmp_path):
    fake = fakes.start("xv11", "--drop", "0.0005", "--noise", "0.0005")
    out = tmp_path / "drops.log"
    log_from(fake.path, out, "--adapter", "xv11", "--scans", "8")
    fake.stop_cleanly()
    check_valid(out)
    summary = out.read_text().splitlines()[-1]
    assert "bad replies 0," not in summary, summary  # the damage was seen and counted
    scans = ranges_records(read_records(out))
    assert len(scans) == 8 and {len(s.ranges) for s in scans} == {360}


def test_unplug_and_replug_keeps_logging(tmp_path):
    """An LD19 unplugged twice while logging: the log reconnects and goes on. The fake runs
    in this process behind a ``PtyHost`` so that each unplug comes once the logger is
    logging: a fake process unplugging on its own schedule (``--disconnect-every``) could
    unplug before a logger slowed by a busy machine has even opened the port."""
    link = tmp_path / "lidar"
    host = PtyHost(make_device({"model": "LD19"}), str(link))
    host.start()
    out = tmp_path / "replug.log"
    try:
        proc, err = start_cli(
            "log", str(link), "--adapter", "ldlidar", "--model", "LD19", "--duration", "300",
            "-o", str(out), "--quiet", workdir=tmp_path,
        )  # fmt: skip
        try:
            unplug_while_logging(host, proc, err, out, cycles=2, outage=0.5, timeout=30)
        finally:
            stop_process(proc)
    finally:
        host.stop()
    assert host.outages == 2
    check_valid(out)
    summary = out.read_text().splitlines()[-1]
    assert "reconnects 2," in summary, summary
    scans = ranges_records(read_records(out))
    assert len(scans) >= 9 and one_count(scans, 450)


def test_the_streaming_fakes_unplug_schedule_counts_from_its_start():
    """``--disconnect-every 1.5 --reappear-after 0.5`` (sans-I/O): the first unplug 1.5 s
    after the fake's start, then one every 2 s (1.5 s up, 0.5 s down); none in between."""
    fake = make_device({"model": "LD19", "disconnect_every": 1.5, "reappear_after": 0.5})
    t0 = 1000.0
    asked = {t: fake.wants_disconnect(t0 + t) for t in (0.0, 1.0, 1.49, 1.5, 2.0, 3.4, 3.5, 3.6)}
    assert asked == {0.0: None, 1.0: None, 1.49: None, 1.5: 0.5, 2.0: None, 3.4: None,
                     3.5: 0.5, 3.6: None}  # fmt: skip


@pytest.mark.parametrize("rate", [6.0, 12.0])
def test_default_bins_leave_no_comb_of_empty_bins(fakes, tmp_path, rate):
    """An LD06 turning at 6 or 12 Hz (4500 samples/s: 750 or 375 a turn) is logged with as
    many bins as a turn has samples, measured when the run starts: of the bins where the
    scene has a return at every angle of the bin, at most 1 % are empty (720 bins, the old
    default, left 3 in 8 empty at 10 Hz, 1 in 2 at 12 Hz). The fake turns without its
    speed ripple (a turn 2 % slower than the first would leave 2 % empty)."""
    fake = fakes.start("ldlidar", "--model", "LD06", "--rate", str(rate), "--no-jitter")
    out = tmp_path / "ld06.log"
    log_from(fake.path, out, "--adapter", "ldlidar", "--model", "LD06", "--scans", "4")
    fake.stop_cleanly()
    scans = ranges_records(read_records(out))
    n = one_count(scans, 4500.0 / rate)
    assert abs(n - 4500.0 / rate) <= 1.5 and n % 2 == 0
    revs = judge("ldlidar", "LD06", out, rate=rate)  # every range is the scene's
    model = find_model(ldlidar.MODELS, "LD06", "ldlidar")
    sampler = SceneSampler(model.min_mm, model.max_mm, model.scan_rate)
    cands = bin_candidates("ldlidar", n)
    flat = np.concatenate(cands)
    owner = np.repeat(np.arange(n), [c.size for c in cands])
    for scan, rev in zip(scans, revs, strict=True):
        truth, _ = sampler.sample(flat, np.full(flat.size, rev))
        returns = np.ones(n, dtype=bool)
        np.logical_and.at(returns, owner, truth > 0)
        assert returns.mean() > 0.3
        empty = np.asarray(scan.ranges)[returns] == 0
        assert empty.mean() <= 0.01, (int(empty.sum()), int(returns.sum()))
