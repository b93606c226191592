"""The systemd unit and udev rules in contrib/ are well formed (docs/service.md installs them).

The unit is checked by systemd's own parser (``systemd-analyze verify``); the test skips
where that is absent. udev rules are checked against the rule syntax of udev(7).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "contrib" / "systemd" / "ranger-driver.service"
RULES = ROOT / "contrib" / "udev" / "99-ranger-driver.rules"


def _unit_settings() -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.startswith(("#", "[")):
            key, value = line.split("=", 1)
            settings.setdefault(key.strip(), []).append(value.strip())
    return settings


def test_unit_restarts_on_failure_but_not_on_a_configuration_error():
    s = _unit_settings()
    assert s["Restart"] == ["on-failure"]
    assert s["RestartPreventExitStatus"] == ["2"]  # exit 2: configuration/usage error
    assert "dialout" in s["SupplementaryGroups"][0].split()
    # a restarted run continues after its parts rather than refusing them with exit 2
    assert s["ExecStart"][0].endswith("log --config /etc/ranger-driver.toml --rotate-continue")
    assert s["KillSignal"] == ["SIGINT"]  # the logger stops the device and closes the log
    assert "/var/log/ranger-driver" in s["ReadWritePaths"][0]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze absent")
def test_systemd_accepts_the_unit(tmp_path: Path):
    exe = shutil.which("ranger-driver")
    if exe is None:
        pytest.skip("the ranger-driver console script is not on PATH")
    # verify insists that ExecStart exists: point it at this installation's script
    text = UNIT.read_text().replace("/usr/local/bin/ranger-driver", exe)
    unit = tmp_path / UNIT.name
    unit.write_text(text)
    done = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    # verify exits 0 on settings it ignores; a clean unit prints nothing about itself
    complaints = [line for line in done.stderr.splitlines() if UNIT.name in line]
    assert done.returncode == 0 and not complaints, done.stderr


def test_systemd_check_catches_a_bad_setting(tmp_path: Path):
    """The check above can fail: a misspelt restart policy is reported."""
    if shutil.which("systemd-analyze") is None or shutil.which("ranger-driver") is None:
        pytest.skip("systemd-analyze or the console script is absent")
    text = UNIT.read_text().replace("/usr/local/bin/ranger-driver", shutil.which("ranger-driver"))
    unit = tmp_path / UNIT.name
    unit.write_text(text.replace("Restart=on-failure", "Restart=sometimes"))
    done = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    assert any(UNIT.name in line for line in done.stderr.splitlines())


# udev(7): comma-separated KEY op "value" pairs; match keys use == or !=, assignments = += :=
_PAIR = re.compile(r'\s*([A-Z]+(?:\{[^}]+\})?)\s*(==|!=|\+=|:=|=)\s*"([^"]*)"\s*')
_MATCH = {"SUBSYSTEM", "KERNEL", "ATTRS", "ENV", "ACTION", "DRIVERS"}
_ASSIGN = {"SYMLINK", "MODE", "GROUP", "OWNER", "TAG"}


def _rules() -> list[list[tuple[str, str, str]]]:
    rules = []
    for number, line in enumerate(RULES.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        pairs = []
        for part in line.split(","):
            m = _PAIR.fullmatch(part)
            assert m, f'{RULES.name}:{number}: not a udev KEY=="value" pair: {part!r}'
            key, op, value = m.groups()
            base = key.split("{")[0]
            if op in ("==", "!="):
                assert base in _MATCH, f"{RULES.name}:{number}: {key} is not a match key"
            else:
                assert base in _ASSIGN, f"{RULES.name}:{number}: {key} is not an assignment"
            pairs.append((key, op, value))
        rules.append(pairs)
    return rules


def test_udev_rules_name_tty_devices_by_usb_ids_for_the_dialout_group():
    rules = _rules()
    assert len(rules) >= 3
    vendors = set()
    for pairs in rules:
        keys = {(k, op): v for k, op, v in pairs}
        assert keys[("SUBSYSTEM", "==")] == "tty"
        assert re.fullmatch(r"[0-9a-f]{4}", keys[("ATTRS{idVendor}", "==")])
        assert keys[("SYMLINK", "+=")].startswith("ranger/")
        assert keys[("GROUP", "=")] == "dialout"
        vendors.add(keys[("ATTRS{idVendor}", "==")])
    assert {"15d1", "10c4", "0403"} <= vendors  # Hokuyo, CP210x (RPLIDAR), FTDI
