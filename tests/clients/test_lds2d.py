"""lds2d (PyPI, 0.7.0: a Python port of kaiaai/LDS) against the fakes on a pty, for every model
it has that a fake stands for.

Each test opens the fake as lds2d's README shows (``Lidar.open(MODEL, port)``, ``start()``,
``scans()``) and checks what its user sees: it connects, gets whole turns (lds2d's ``scans()``
splits where the angle drops by more than 180 degrees), the points a turn has at the fake's
rate, and each point's distance is the fake's scene (``fakes.spinning.SceneSampler``) at the
angle lds2d gives it, for the revolution the fake measured it in (the fake runs in this
process, so its head position tells which revolutions a turn may come from).

What lds2d does differently from this project, and why it is not a fake's bug:
- XV-11/LDS02RR readings with the strength-warning flag (bit 6) are dropped (kaiaai/LDS
  ``LDS_NEATO_XV11.cpp``: ``BAD_DATA_MASK`` = invalid | strength warning); the adapter keeps
  them as ranges. The fake sets the flag only near the end of the unit's range.
- LDS-01 packets are checked by the XV-11 fold (kaiaai/LDS ``LDS_HLS_LFCD2.cpp``
  ``calcChecksum``); nothing says a unit uses it (devices/lds01.py), so the fake sends it
  here with ``checksum=fold``; with the sum-8 rule lds2d takes no packet.
- YDLIDAR distances are whole millimetres (``raw // 4``, the fraction kept for the angle
  correction only) and the correction is truncated to 1/64 degree (kaiaai's fixed point):
  distances are the scene's to the millimetre, angles to two scene steps. lds2d has no G4 or
  TG model.

Client bugs, strict xfails naming their sources:
- lds2d's YDLIDAR driver computes the start-of-revolution flag of a zero packet (CT bit 0)
  but does not use it; ``scans()`` splits turns on angle drops only. A triangulation unit's
  samples near angle 0 are corrected back by up to 8 degrees, except the ones without a
  return (no distance, no correction: YDLIDAR SDK ``YDlidarDriver.cpp`` parsePoints), so a
  no-return sample among them drops the angle twice and ``scans()`` cuts a piece of a few
  points off the turn. The revolution is the zero packet's (YDLIDAR SDK protocol document
  ``doc/YDLidar-SDK-Communication-Protocol.md``: CT bit 0 marks the start of a circle;
  ``YDlidarDriver.cpp`` publishes a revolution at each zero packet). The fake's turns are
  read with those pieces left out.
- lds2d's Neato XV11 driver mirrors every angle
to ``(360 - a) % 360`` (``drivers/neato_xv11.py`` ``parse_packet``, ``cw=False``, after
kaiaai's ``cw == false``), so a turn's angles run 0, 359, 358 ... 1 and the next turn starts
with 0 after 1: an increase. ``LidarDriver.scans()`` (``core.py``) starts a turn only where
the angle *drops* by more than 180 degrees, so it never yields a turn from an XV-11 (nor from
its LDS01RR alias); ``points()`` gives every reading, and those are the scene.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pytest
import serial
from lds2d import Lidar

from ranger_driver.fakes import ldlidar as fake_ldlidar
from ranger_driver.fakes import lds01 as fake_lds01
from ranger_driver.fakes import xv11 as fake_xv11
from ranger_driver.fakes.pty import PtyHost
from ranger_driver.fakes.rplidar import RplidarFake
from ranger_driver.fakes.ydlidar import YdlidarFake

TURNS = 4  # whole turns read after the first, partial one
WAIT = 30.0  # s for them: generous, the machine may be loaded
SCENE_STEP = 1.0 / 64  # degrees between the scene's samples


class NoWholeTurns(AssertionError):
    """The client read for ``WAIT`` seconds (or its byte budget) without giving the turns
    asked for."""


class Transport:
    """What lds2d reads through (its ``transport=``): pyserial on the pty, with a deadline, so
    a client that never yields a turn fails the test instead of hanging it."""

    def __init__(self, path: str, baud: int, budget: int | None = None) -> None:
        self.port = serial.Serial(path, baud, timeout=0.1)
        self.deadline = time.monotonic() + WAIT
        self.budget = budget  # bytes it may read, if bounded

    def read(self, size: int) -> bytes:
        if time.monotonic() > self.deadline:
            raise NoWholeTurns(f"no {TURNS} whole turns within {WAIT:g} s")
        if self.budget is not None:
            if self.budget <= 0:
                raise NoWholeTurns(f"no {TURNS} whole turns in the bytes of {TURNS + 2}")
            size = min(size, self.budget)
        data = self.port.read(size)
        if self.budget is not None:
            self.budget -= len(data)
        return data

    def write(self, data: bytes) -> int:
        return self.port.write(data)

    def reset_input(self) -> None:
        self.port.reset_input_buffer()

    def close(self) -> None:
        self.port.close()


class Motor:
    """The PWM output lds2d's host-motor drivers (XV-11, LDS02RR) drive: the fake's motor
    turns by itself, so the duty is only recorded."""

    def __init__(self) -> None:
        self.duty: list[float] = []

    def set_duty(self, duty: float) -> None:
        self.duty.append(duty)

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class Case:
    """An lds2d model and the fake that stands for it."""

    client: str  # lds2d's model name
    make: object  # () -> the fake device
    baud: int
    per_turn: float  # points a turn at the fake's nominal rate
    mirrored: bool = False  # lds2d's angle is 360 - the device's clockwise angle
    steps: int = 0  # scene steps an angle may be off (kaiaai's fixed point)
    far_flagged_mm: int = 0  # readings beyond this carry the strength warning (dropped)
    #: scans() may cut a few-point piece off a turn (the YDLIDAR bug, module docstring)
    fragments: bool = False


def _streaming(module, **args):
    return lambda: module.make_device(args)


CASES = {
    c.client: c
    for c in (
        Case("LD06", _streaming(fake_ldlidar, model="LD06"), 230400, 450.0),
        Case("LD19", _streaming(fake_ldlidar, model="LD19"), 230400, 450.0),
        Case("STL19P", _streaming(fake_ldlidar, model="STL-19P"), 230400, 500.0),
        Case("LDS-01", _streaming(fake_lds01, model="LDS-01", checksum="fold"), 230400, 360.0),
        Case("LDS02RR", _streaming(fake_xv11, model="LDS02RR"), 115200, 360.0, far_flagged_mm=4500),
        Case(
            "XV11",
            _streaming(fake_xv11, model="XV-11"),
            115200,
            360.0,
            mirrored=True,
            far_flagged_mm=4500,
        ),
        Case("YDLIDAR-X4", lambda: YdlidarFake("X4"), 128000, 5000 / 7.0, steps=2, fragments=True),
        Case("YDLIDAR-X2", lambda: YdlidarFake("X2"), 115200, 3000 / 7.0, steps=2, fragments=True),
        Case("RPLIDAR-A1", lambda: RplidarFake("A1"), 115200, 1970 / 5.5),
        Case("RPLIDAR-C1", lambda: RplidarFake("C1"), 460800, 5000 / 10.0),
    )  # fmt: skip
}
#: the client's bug (module docstring): its scans() never splits a mirrored driver's turns
NO_TURNS = {"XV11"}


class Run:
    """The fake on a pty and lds2d reading it."""

    def __init__(self, case: Case, budget: int | None = None) -> None:
        self.case = case
        self.budget = budget
        self.fake = case.make()
        self.host = PtyHost(self.fake)

    def __enter__(self) -> Run:
        self.host.start()
        kw = {"motor": Motor()} if getattr(_driver(self.case.client), "NEEDS_MOTOR", False) else {}
        self.lidar = Lidar.open(
            self.case.client, transport=Transport(self.host.path, self.case.baud, self.budget), **kw
        )
        try:
            self.lidar.start()
        except Exception as exc:  # a self-spinning model has no start command
            if type(exc).__name__ != "NotSupportedError":
                raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.lidar.close()
        finally:
            self.host.stop()

    def revolution(self) -> int:
        """The revolution the fake's head is in now."""
        return int(np.floor(self.fake.spinner.turns(time.monotonic())))

    def turns(self) -> list[tuple[list, int]]:
        """``TURNS`` whole turns (the first, partial one skipped), each with the revolution
        the fake was in when lds2d gave it; with ``fragments``, pieces of under a tenth of
        a turn are left out (counted in ``self.fragments``)."""
        out = []
        self.fragments = 0
        scans = self.lidar.scans()
        next(scans)
        for scan in scans:
            if self.case.fragments and len(scan.points) < 0.1 * self.case.per_turn:
                self.fragments += 1
                continue
            out.append((scan.points, self.revolution()))
            if len(out) == TURNS:
                return out
        raise AssertionError("scans() ended")


def _driver(name: str):
    from lds2d.core import driver_for

    return driver_for(name)


def scene_match(run: Run, points: list, rev_now: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(points whose distance is the scene's at their angle, the scene's distance there, the
    revolution that fits best): a turn given in revolution ``rev_now`` was measured in one of
    the few before it, and a YDLIDAR turn by corrected angles holds the first samples of the
    next revolution too, so each point may come from the best one or a neighbour."""
    case = run.case
    angles = np.array([p.angle_deg for p in points])
    dist = np.array([p.dist_mm for p in points], dtype=np.int64)
    device = np.mod(360.0 - angles, 360.0) if case.mirrored else angles
    offsets = np.arange(-case.steps, case.steps + 1) * SCENE_STEP
    grid = (device[:, None] + offsets[None, :]).ravel()

    def fits(rev: int) -> tuple[np.ndarray, np.ndarray]:
        if rev < 0:
            return np.zeros(dist.size, dtype=bool), np.zeros(dist.size, dtype=np.int64)
        truth, _ = run.fake.scene.sample(grid, np.full(grid.size, rev))
        truth = truth.reshape(dist.size, -1)
        return (truth == dist[:, None]).any(axis=1), truth[:, case.steps]

    candidates = range(rev_now - 4, rev_now + 1)
    best = max(candidates, key=lambda r: int(fits(r)[0][dist > 0].sum()))
    hit, truth = fits(best)
    for rev in (best - 1, best + 1):
        hit |= fits(rev)[0]
    return hit, truth, best


@pytest.mark.parametrize("model", [m for m in CASES if m not in NO_TURNS])
def test_lds2d_reads_whole_turns_of_the_scene(model):
    case = CASES[model]
    with Run(case) as run:
        turns = run.turns()
    revs = []
    for points, rev_now in turns:
        # the fake's speed ripples by up to 2.3 %; a turn by angle drops may gain or lose a
        # point at either end
        assert abs(len(points) - case.per_turn) <= 0.05 * case.per_turn + 2, len(points)
        dist = np.array([p.dist_mm for p in points])
        hit, truth, rev = scene_match(run, points, rev_now)
        revs.append(rev)
        valid = dist > 0
        assert valid.mean() > 0.3, valid.mean()
        assert hit[valid].mean() > 0.99, (hit[valid].mean(), model)
        # a point without a distance is one the scene has none for, or one whose flag the
        # client drops (the XV-11's strength warning near the end of its range); the YDLIDAR
        # fake also reports none where no distance is its own scene range at its corrected
        # angle (the scene's noise differs between neighbouring steps: a few in a hundred)
        flagged = truth > (case.far_flagged_mm or 1 << 30)
        unexplained = ~valid & (truth > 0) & ~flagged
        assert unexplained.mean() < (0.1 if case.steps else 0.01), unexplained.mean()
    assert revs == sorted(revs) and len(set(revs)) == len(revs), revs  # one turn each


class Replay:
    """A transport serving prepared bytes (then ``NoWholeTurns``): lds2d on a fixed stream."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def read(self, size: int) -> bytes:
        if not self.data:
            raise NoWholeTurns("the stream ended")
        out, self.data = self.data[:size], self.data[size:]
        return out

    def write(self, data: bytes) -> int:
        return len(data)

    def reset_input(self) -> None:
        pass

    def close(self) -> None:
        pass


@pytest.mark.xfail(
    strict=True,
    reason="lds2d bug: the YDLIDAR driver ignores the zero packet (CT bit 0) and scans() "
    "(core.py) splits on angle drops, so a no-return sample among the corrected samples near "
    "0 degrees cuts a few-point piece off the turn",
)
def test_lds2d_ydlidar_turns_follow_the_zero_packets():
    """Three X4 revolutions at 1 degree a sample, 1000 mm everywhere but one no-return
    sample at 4 degrees: each revolution, from its zero packet, is one turn of 360."""
    from ranger_driver.devices.ydlidar import protocol as yp

    stream = bytearray()
    for _ in range(3):
        stream += yp.encode_packet(0.0, 0.0, [4000], zero=True, frequency=7.0)
        for first in range(1, 360, 10):
            words = [0 if a == 4 else 4000 for a in range(first, min(first + 10, 360))]
            stream += yp.encode_packet(first, first + len(words) - 1, words)
    lidar = Lidar.open("YDLIDAR-X4", transport=Replay(bytes(stream)))
    sizes = []
    with pytest.raises(NoWholeTurns):
        sizes.extend(len(scan) for scan in lidar.scans())
    assert sizes[1:] == [360], sizes  # the first turn is the one the stream began in


@pytest.mark.xfail(
    strict=True,
    raises=NoWholeTurns,
    reason="lds2d bug: the Neato XV11 driver mirrors angles to 360 - a (neato_xv11.py "
    "parse_packet, cw=False), and scans() (core.py) splits turns only on a drop of more than "
    "180 degrees, which mirrored angles never make: no turn is ever yielded",
)
def test_lds2d_xv11_scans_yields_turns():
    # the bytes of TURNS + 2 turns (90 packets of 22 bytes a turn, fakes/xv11.py), not WAIT
    # seconds: a client that has not split a turn by then never does
    with Run(CASES["XV11"], budget=(TURNS + 2) * 90 * 22) as run:
        assert len(run.turns()) == TURNS


def test_lds2d_xv11_points_are_the_scene():
    """Without ``scans()`` an XV-11's readings reach lds2d's user whole: 90 packets of 4 a
    turn, the mirrored angles undone are the device's, the distances the scene's."""
    case = CASES["XV11"]
    with Run(case) as run:
        points, it = [], run.lidar.points()
        for p in it:
            points.append(p)
            if len(points) == 3 * 360:
                break
        rev_now = run.revolution()
    # a turn's readings, in order, from the one at device angle 0
    start = next(i for i, p in enumerate(points) if p.angle_deg == 0.0)
    turn = points[start : start + 360]
    assert [p.angle_deg for p in turn] == [float((360 - a) % 360) for a in range(360)]
    hit, _, _ = scene_match(run, turn, rev_now)
    valid = np.array([p.dist_mm > 0 for p in turn])
    assert valid.mean() > 0.3 and hit[valid].mean() > 0.99
