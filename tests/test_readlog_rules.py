"""Our logs against Player 3.1 readlog's parse rules, restated from their description.

No Player build is available here, so this is a model, written from the documented
behaviour of readlog's ranger parser (not from its code): whitespace tokens; lines whose
first token is exactly ``#``/``##`` skipped; a header of 7 tokens (time by atof, the
integers by atoi); a line is played only if its robot field is the server's port, its
index the provided one, and its host 0 or 127.0.0.1; 4:1 needs 18 tokens (element pose
count at token 16, size count after the poses), 4:5 needs 14 (values at 7..13); 1:1/1:3
take the count at token 7 and every token after it, and fail unless they agree; 1:2/1:4
walk the values two tokens per counted value, so a count of 2 or more never matches.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import ranger_driver
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan, Size

LOCALHOST = 16777343
MAX_TOKENS = 4096


def atoi(token: str) -> int:
    m = re.match(r"\s*([+-]?\d+)", token)
    return int(m.group(1)) if m else 0


def atof(token: str) -> float:
    m = re.match(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", token)
    return float(m.group(0)) if m else 0.0


@dataclass
class ReadlogModel:
    """What one readlog instance serving ``ranger:index`` on ``port`` takes from a file."""

    port: int = 6665
    index: int = 0
    played: list[tuple[float, str, list[float]]] = field(default_factory=list)
    geometry: list[float] | None = None
    config: list[float] | None = None
    rejected: list[tuple[int, str]] = field(default_factory=list)
    ignored: int = 0

    def feed(self, lineno: int, line: str) -> None:
        tokens = line.split()
        assert len(tokens) <= MAX_TOKENS, f"line {lineno}: readlog would abort"
        if tokens and tokens[0] in ("#", "##"):
            return
        if len(tokens) < 7 or tokens[3] != "ranger":  # blank, short, or unknown interface
            self.rejected.append((lineno, "invalid line"))
            return
        host, robot, index = atoi(tokens[1]), atoi(tokens[2]), atoi(tokens[4])
        if robot != self.port or index != self.index or host not in (0, LOCALHOST):
            self.ignored += 1  # another device's line: not this driver's
            return
        t, mtype, subtype = atof(tokens[0]), atoi(tokens[5]), atoi(tokens[6])
        if mtype == 4 and subtype == 1:
            if len(tokens) < 18:
                self.rejected.append((lineno, "geometry too short"))
                return
            poses = atoi(tokens[16])
            self.geometry = [atof(x) for x in tokens[7:16]] + [float(poses)]
            self.geometry.append(float(atoi(tokens[17 + 6 * poses])))
        elif mtype == 4 and subtype == 5:
            if len(tokens) < 14:
                self.rejected.append((lineno, "config too short"))
                return
            self.config = [atof(x) for x in tokens[7:14]]
        elif mtype == 1 and subtype in (1, 3):
            count = atoi(tokens[7])
            values = [atof(x) for x in tokens[8:]]
            if len(values) != count:
                self.rejected.append((lineno, "count mismatch"))
                return
            self.played.append((t, "ranges" if subtype == 1 else "intensities", values))
        elif mtype == 1 and subtype in (2, 4):
            count = atoi(tokens[7])
            seen = 0
            i = 8
            while i < 8 + count and i < len(tokens):
                seen += 1
                i += 2  # the laser reader's range/intensity pairs
            if seen != count:
                self.rejected.append((lineno, "range count mismatch"))
                return
            self.played.append((t, "stamped", [atof(x) for x in tokens[8 : 8 + count]]))
        else:
            self.rejected.append((lineno, "unknown subtype"))

    def read(self, path: Path) -> ReadlogModel:
        for lineno, line in enumerate(path.read_text(encoding="latin-1").splitlines(), 1):
            self.feed(lineno, line)
        return self


CONFIG = RangerConfig(-2.356194, 2.356194, 0.004363, 0.023, 60.0, 0.001, 40.0)
GEOM = Geometry.single_element(Pose(0.1, 0.0, 0.3), Size(0.06, 0.06, 0.087))


def _log(path: Path, records: str = "plain", robot: int = 6665, beams: int = 1081) -> None:
    rng = np.random.default_rng(7)
    with LogWriter(str(path), robot=robot) as w:
        w.write_geometry(1.7e9, GEOM)
        w.write_config(1.7e9, CONFIG)
        for i in range(20):
            mm = rng.integers(0, 60000, beams)
            w.write_scan(
                Scan(1.7e9 + 0.025 * i, mm / 1000.0, mm % 4000 * 1.0), records, GEOM, CONFIG
            )
        w.write_comment("end of run")


def test_plain_records_are_read_with_every_value_equal(tmp_path: Path) -> None:
    path = tmp_path / "plain.log"
    _log(path)
    model = ReadlogModel().read(path)
    assert model.rejected == []
    assert model.config == pytest.approx(list(CONFIG.as_tuple()), abs=5e-7)
    assert model.geometry is not None and model.geometry[0] == pytest.approx(0.1)
    scans = list(ranger_driver.read_scans(path))
    ranges = [v for _, kind, v in model.played if kind == "ranges"]
    intens = [v for _, kind, v in model.played if kind == "intensities"]
    times = [t for t, kind, _ in model.played if kind == "ranges"]
    assert len(ranges) == len(intens) == len(scans) == 20
    for scan, r, i, t in zip(scans, ranges, intens, times, strict=True):
        assert scan.ranges.tolist() == r
        assert scan.intensities is not None and scan.intensities.tolist() == i
        assert scan.time == t


@pytest.mark.parametrize("records", ["stamped", "both"])
def test_stamped_records_are_rejected_by_readlog(tmp_path: Path, records: str) -> None:
    path = tmp_path / "stamped.log"
    _log(path, records)
    model = ReadlogModel().read(path)
    stamped_lines = 40  # 20 scans x (1:2 + 1:4)
    assert len(model.rejected) == stamped_lines
    assert {why for _, why in model.rejected} == {"range count mismatch"}
    assert all(kind != "stamped" for _, kind, _ in model.played)


def test_a_one_value_stamped_scan_is_the_only_kind_readlog_takes(tmp_path: Path) -> None:
    path = tmp_path / "one.log"
    _log(path, "stamped", beams=1)
    model = ReadlogModel().read(path)
    assert model.rejected == []
    assert len([p for p in model.played if p[1] == "stamped"]) == 40


def test_robot_field_must_match_the_server_port(tmp_path: Path) -> None:
    path = tmp_path / "robot.log"
    _log(path, robot=6666)
    assert ReadlogModel(port=6665).read(path).played == []
    played = ReadlogModel(port=6666).read(path).played
    assert len(played) == 40


def test_model_rejects_what_readlog_rejects() -> None:
    model = ReadlogModel()
    model.feed(1, "1.000 16777343 6665 ranger 00 001 001 0002 1.000 \n")
    model.feed(2, "#note 1 2 3 4 5 6 7\n")
    model.feed(3, "")
    model.feed(4, "## comment\n")
    assert [why for _, why in model.rejected] == ["count mismatch", "invalid line", "invalid line"]
