"""RPLIDAR and YDLIDAR adapters against their fakes, in-process with a simulated clock."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import feed_passive
from helpers.passive import Link

from ranger_driver.devices.events import (
    DeviceFailure,
    DeviceInfo,
    DeviceWarning,
    Rejected,
    SampleBatch,
    SensorSpec,
)
from ranger_driver.devices.registry import create_adapter
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.rplidar.models import MODELS as RP_MODELS
from ranger_driver.devices.ydlidar import protocol as yp
from ranger_driver.fakes.command_fake import CommandLidarFake
from ranger_driver.fakes.faults import FaultConfig
from ranger_driver.fakes.rplidar import RplidarFake
from ranger_driver.fakes.ydlidar import YdlidarFake


def of(events, kind) -> list:
    return [e for e in events if isinstance(e, kind)]


def replay(family: str, settings: dict, chunks) -> list:
    """A passive adapter fed a recording: host->device through ``sent``, the rest as data."""
    return feed_passive(create_adapter(family, settings, passive=True), chunks)


def same_batches(a: list[SampleBatch], b: list[SampleBatch]) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert x.arrival == y.arrival and x.revolution_start == y.revolution_start
        np.testing.assert_array_equal(x.angles, y.angles)
        np.testing.assert_array_equal(x.values, y.values)


# --- RPLIDAR ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "mode", "answer"),
    [
        ("A1", "Sensitivity", rp.ANS_ULTRA),
        ("A2", "Boost", rp.ANS_ULTRA),
        ("A3", "Sensitivity", rp.ANS_ULTRA),
        ("C1", "DenseBoost", rp.ANS_DENSE),
        ("S1", "DenseBoost", rp.ANS_DENSE),
        ("S2", "DenseBoost", rp.ANS_DENSE),
    ],
)
def test_rplidar_opens_in_the_typical_mode_and_streams(model, mode, answer):
    link = Link(create_adapter("rplidar", {"model": model}), RplidarFake(model))
    events = link.run(1.5)
    assert link.written[0] == rp.encode_request(rp.CMD_STOP)  # before anything else
    (spec,) = of(events, SensorSpec)
    assert spec.extra["scan mode"] == mode
    assert link.adapter.decoder.answer_type == answer
    batches = of(events, SampleBatch)
    assert sum(b.revolution_start for b in batches) >= 5
    assert not of(events, Rejected) and not of(events, DeviceWarning)
    info = {k: v for e in of(events, DeviceInfo) for k, v in e.fields.items()}
    assert info["model"].startswith("RPLIDAR") and "firmware" in info and "serial" in info
    if model != "C1":
        assert any(k.startswith("scan mode") for k in info)
    link.stop()
    tail = link.written[-1]
    assert tail.startswith(rp.encode_request(rp.CMD_STOP))
    motor = {"A1": None, "C1": None, "A2": rp.pwm_request(0), "A3": rp.pwm_request(0)}
    motor |= {"S1": rp.rpm_request(0), "S2": rp.rpm_request(0)}
    if motor[model] is not None:
        assert tail.endswith(motor[model])
    else:
        assert link.adapter.wanted_dtr is True  # DTR asserted: motor stopped


def test_rplidar_takes_the_units_model_and_warns_only_when_another_was_named():
    # no --model: the A2 the unit reports is taken quietly (issue 26: "not A1" unasked)
    link = Link(create_adapter("rplidar", {}), RplidarFake("A2"))
    events = link.run(1.5)
    assert link.adapter.model.name == "A2"
    assert not of(events, DeviceWarning)
    assert sum(b.revolution_start for b in of(events, SampleBatch)) >= 3
    # --model A1 on an A2: the same switch, and a warning naming both
    link = Link(create_adapter("rplidar", {"model": "A1"}), RplidarFake("A2"))
    (warning,) = of(link.run(1.5), DeviceWarning)
    assert "the unit is an RPLIDAR A2M8, not A1" in warning.message
    assert link.adapter.model.name == "A2"


@pytest.mark.parametrize("model", list(RP_MODELS))
def test_rplidar_reads_every_mode_the_unit_reports(model):
    """GET_LIDAR_CONF walks the fake's modes: exactly the model table's, each decodable."""
    link = Link(create_adapter("rplidar", {"model": model}), RplidarFake(model))
    link.run(1.0)
    want = RP_MODELS[model].modes
    assert link.adapter.modes == {m.id: m for m in want}
    assert link.adapter.typical_id == RP_MODELS[model].typical_mode.id
    assert {m.answer_type for m in want} <= set(rp.STREAM_SIZES)


@pytest.mark.parametrize(
    ("model", "mode"),
    [(m, mode.name) for m in RP_MODELS for mode in RP_MODELS[m].modes],
)
def test_rplidar_streams_every_mode_of_every_model(model, mode):
    link = Link(create_adapter("rplidar", {"model": model, "scan_mode": mode}), RplidarFake(model))
    events = link.run(1.2)
    (spec,) = of(events, SensorSpec)
    assert spec.extra["scan mode"] == mode
    assert sum(b.revolution_start for b in of(events, SampleBatch)) >= 3
    assert not of(events, Rejected)


def test_rplidar_motor_commands_on_open():
    link = Link(create_adapter("rplidar", {"model": "A2", "motor_pwm": 500}), RplidarFake("A2"))
    link.run(0.6)
    assert rp.pwm_request(500) in b"".join(link.written)
    assert link.fake.pwm == 500
    a1 = Link(create_adapter("rplidar", {"model": "A1"}), RplidarFake("A1"))
    assert a1.adapter.wanted_dtr is False  # A1: DTR cleared = motor runs, from the start
    s2 = Link(create_adapter("rplidar", {"model": "S2", "motor_rpm": 480}), RplidarFake("S2"))
    s2.run(0.6)
    assert s2.fake.rpm == 480


def test_rplidar_scan_mode_setting_and_unknown_names():
    link = Link(
        create_adapter("rplidar", {"model": "A3", "scan_mode": "express"}), RplidarFake("A3")
    )
    (spec,) = of(link.run(1.0), SensorSpec)
    assert spec.extra["scan mode"] == "Express" and spec.unit == 0.001
    with pytest.raises(ValueError, match="modes: Standard, Express, Boost"):
        create_adapter("rplidar", {"model": "A1", "scan_mode": "Turbo"})
    with pytest.raises(ValueError, match="models: A1, A2, A3, C1, S1, S2"):
        create_adapter("rplidar", {"model": "A9"})


def test_rplidar_stream_left_running_is_stopped_and_flushed():
    fake = RplidarFake("A1", running="Standard")
    fake.output(-1.0)  # it has been streaming for a second
    link = Link(create_adapter("rplidar", {"model": "A1"}), fake)
    events = link.run(1.5)
    assert link.adapter.dropped_bytes > 0
    assert of(events, SensorSpec) and of(events, SampleBatch)
    assert not of(events, Rejected) and not of(events, DeviceFailure)


def test_rplidar_health_policy():
    warn = Link(create_adapter("rplidar", {"model": "A2"}), RplidarFake("A2", health="warning"))
    events = warn.run(1.0)
    assert any("health warning, error code 0x0005" in w.message for w in of(events, DeviceWarning))
    assert of(events, SampleBatch)
    err = Link(create_adapter("rplidar", {"model": "A2"}), RplidarFake("A2", health="error"))
    events = err.run(2.5)
    assert err.fake.resets == 1 and of(events, SampleBatch)
    stuck = Link(
        create_adapter("rplidar", {"model": "A2"}),
        RplidarFake("A2", health="stuck", error_code=0x8001),
    )
    (failure,) = of(stuck.run(3.0), DeviceFailure)
    assert "error code 0x8001" in failure.message and failure.runtime
    assert stuck.fake.resets == 1


def test_rplidar_no_reply_names_the_bit_rate():
    fake = RplidarFake("A3")
    fake.line_speed(115200)  # the client talks at the wrong rate: the unit hears junk
    link = Link(create_adapter("rplidar", {"model": "A3", "baud": 115200}), fake)
    (failure,) = of(link.run(3.0), DeviceFailure)
    assert "GET_INFO at 115200 bit/s" in failure.message and not failure.runtime


def _assert_replay_is_the_run(family: str, model: str, fake: CommandLidarFake) -> None:
    """A run against a corrupting fake, replayed from its recorded bytes, gives the same sample
    batches and the same rejections, in order (and the corruption did cause some)."""
    settings = {"model": model}
    link = Link(create_adapter(family, settings), fake)
    live = link.run(1.5)
    again = replay(family, settings, link.chunks)
    same_batches(of(live, SampleBatch), of(again, SampleBatch))
    assert [r.reason for r in of(live, Rejected)] == [r.reason for r in of(again, Rejected)]
    assert of(live, Rejected)


@pytest.mark.parametrize("model", ["A1", "A3", "S2"])
def test_rplidar_replay_of_the_recording_gives_the_same_batches(model):
    _assert_replay_is_the_run(
        "rplidar", model, RplidarFake(model, faults=FaultConfig(corrupt=0.02, seed=1))
    )


def _requests(link) -> list[int]:
    """The command bytes the adapter sent, in order."""
    return [r.cmd for r in rp.parse_requests(bytearray(b"".join(link.written)))]


@pytest.mark.parametrize(
    ("firmware", "asked", "streams", "warns"),
    [
        # before 1.17 (sl_lidar_cmd.h: GET_SAMPLERATE, EXPRESS_SCAN "added in fw 1.17"):
        # standard SCAN, and neither request is sent
        ((1, 15), None, "Standard", None),
        # 1.17..1.23: no GET_LIDAR_CONF ("added in fw 1.24"): legacy express, as the SDK's
        # getTypicalScanMode (SL_LIDAR_CONF_SCAN_COMMAND_EXPRESS for such a unit)
        ((1, 20), None, "Express", None),
        ((1, 20), "Sensitivity", "Standard", "firmware 1.20 has no Sensitivity scan mode"),
        ((1, 15), "Express", "Standard", "firmware 1.15 has no Express scan mode"),
        # ultra capsules from 1.23 ("added in FW ver 1.23alpha"), by the table's mode id
        ((1, 23), "Boost", "Boost", None),
    ],
)
def test_rplidar_scans_what_the_firmware_has(firmware, asked, streams, warns):
    settings = {"model": "A1"} | ({"scan_mode": asked} if asked else {})
    link = Link(create_adapter("rplidar", settings), RplidarFake("A1", firmware=firmware))
    events = link.run(1.5)
    (spec,) = of(events, SensorSpec)
    assert spec.extra["scan mode"] == streams
    assert sum(b.revolution_start for b in of(events, SampleBatch)) >= 3
    sent = _requests(link)
    assert rp.CMD_GET_LIDAR_CONF not in sent
    assert (rp.CMD_GET_SAMPLERATE in sent) == (firmware >= rp.FW_EXPRESS)
    warnings = [w.message for w in of(events, DeviceWarning)]
    if warns is None:
        assert not warnings
    else:
        (warning,) = warnings
        assert warning.startswith(f"RPLIDAR {warns} (answer 0x")
        assert warning.endswith(": scanning in Standard mode")
    assert not of(events, DeviceFailure)


def test_rplidar_unanswered_express_falls_back_to_standard_scan():
    # a unit that reports new firmware yet leaves EXPRESS_SCAN unanswered
    fake = RplidarFake("A2")
    fake.features = rp.Features(samplerate=True, express=False, ultra=False, conf=True)
    link = Link(create_adapter("rplidar", {"model": "A2", "scan_mode": "Express"}), fake)
    events = link.run(4.0)
    (warning,) = of(events, DeviceWarning)
    assert warning.message == (
        "no RPLIDAR reply to EXPRESS_SCAN (Express, sent 2 times; firmware 1.27): "
        "scanning in Standard mode"
    )
    (spec,) = of(events, SensorSpec)
    assert spec.extra["scan mode"] == "Standard"
    assert sum(b.revolution_start for b in of(events, SampleBatch)) >= 3
    assert not of(events, DeviceFailure)


def test_rplidar_wire_delay_and_sample_period():
    adapter = create_adapter("rplidar", {"model": "A1", "scan_mode": "Standard"})
    link = Link(adapter, RplidarFake("A1"))
    batches = of(link.run(1.0), SampleBatch)
    b = batches[-1]
    assert b.sample_period == pytest.approx(508e-6)
    assert b.wire_delay >= (b.values.size - 1) * 508e-6 + 5 * 10 / 115200 - 1e-12


# --- YDLIDAR ------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["X2", "X4", "G4", "TG15", "TG30"])
def test_ydlidar_opens_and_streams(model):
    link = Link(create_adapter("ydlidar", {"model": model}), YdlidarFake(model))
    events = link.run(1.5)
    (spec,) = of(events, SensorSpec)
    batches = of(events, SampleBatch)
    assert sum(b.revolution_start for b in batches) >= 7
    assert not of(events, Rejected)
    timed = [b.device_time for b in batches if b.device_time is not None]
    assert bool(timed) == (model in ("TG15", "TG30"))
    if model == "X2":
        assert link.written == []  # one-way: nothing is ever sent
    else:
        assert link.written[0] == yp.command(yp.CMD_STOP)
        assert yp.command(yp.CMD_HEALTH) in b"".join(link.written)
    if model == "X4":
        assert link.adapter.wanted_dtr is True  # X4: DTR asserted runs the motor
        link.stop()
        assert link.adapter.wanted_dtr is False


def test_ydlidar_health_falls_back_to_the_manual_opcode():
    fake = YdlidarFake("G4")
    real = fake._handle

    def no_sdk_opcode(cmd, now):
        if cmd != yp.CMD_HEALTH:
            real(cmd, now)

    fake._handle = no_sdk_opcode
    link = Link(create_adapter("ydlidar", {"model": "G4"}), fake)
    events = link.run(2.5)
    assert yp.command(yp.CMD_HEALTH_MANUAL) in b"".join(link.written)
    assert of(events, SampleBatch)


def test_ydlidar_health_error_after_reset_fails():
    fake = YdlidarFake("TG30", health="stuck", error_code=0x0102)
    (failure,) = of(
        Link(create_adapter("ydlidar", {"model": "TG30"}), fake).run(3.0), DeviceFailure
    )
    assert "0x0102" in failure.message and failure.runtime


@pytest.mark.parametrize("model", ["X4", "TG30"])
def test_ydlidar_replay_gives_the_same_batches(model):
    _assert_replay_is_the_run(
        "ydlidar", model, YdlidarFake(model, faults=FaultConfig(corrupt=0.03, seed=2))
    )


def test_ydlidar_unknown_model_lists_the_models():
    with pytest.raises(ValueError, match="models: X2, X4, G4, TG15, TG30"):
        create_adapter("ydlidar", {"model": "T-mini"})


def test_dtr_on_a_port_without_modem_lines_is_a_debug_note(caplog):
    """A pty refuses the modem-line ioctl (ENOTTY): the session's DTR step must not fail."""
    import logging
    import os
    import pty

    from ranger_driver.session import send_pending
    from ranger_driver.transport import SerialTransport

    master, slave = pty.openpty()
    try:
        transport = SerialTransport(os.ttyname(slave), 115200)
        adapter = create_adapter("rplidar", {"model": "A1"})
        adapter.start(0.0)
        with caplog.at_level(logging.DEBUG, logger="ranger_driver.transport"):
            send_pending(adapter, transport)  # STOP, then DTR cleared (motor on)
            adapter.stop(0.1)
            send_pending(adapter, transport)  # STOP, then DTR asserted (motor off)
        assert transport.dtr is True
        assert all(r.levelno == logging.DEBUG for r in caplog.records)
        assert os.read(master, 64).startswith(rp.encode_request(rp.CMD_STOP))
        transport.close()
    finally:
        os.close(master)
        os.close(slave)
