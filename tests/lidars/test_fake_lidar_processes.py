"""``ranger-driver fake rplidar|ydlidar|ldlidar|xv11|lds01`` as processes: each stops within a
second of SIGTERM, whatever its client is doing (issue 24: an RPLIDAR A3 fake once ignored
SIGTERM for over 3 s; a service manager's stop, or a test's teardown, waits on it). Every
RPLIDAR model streams its typical mode."""

from __future__ import annotations

import time

import serial

from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.rplidar.models import MODELS as RP_MODELS
from ranger_driver.devices.ydlidar import protocol as yp
from ranger_driver.devices.ydlidar.models import MODELS as YD_MODELS

STOP_WITHIN = 1.0  # s from SIGTERM to the process's exit
STREAM_BYTES = 8_000  # read before the signal: the stream is flowing
BACKED_UP = 2_048  # unread bytes that say a client has stopped reading (a pty holds 4,095)


def _rplidar_scan(model: str) -> bytes:
    mode = RP_MODELS[model].typical_mode
    if mode.answer_type == rp.ANS_NODE:
        return rp.encode_request(rp.CMD_SCAN)
    return rp.express_request(mode.id)


#: (kind, model, bit rate, what starts the stream, what the client does when the signal
#: comes: reads on, stopped reading (the stream backs up behind it), or closed the port)
CASES = [
    ("rplidar", name, RP_MODELS[name].baud, _rplidar_scan(name), client)
    for name, client in (
        ("A1", "reading"),
        ("A2", "gone"),
        ("A3", "not reading"),
        ("C1", "reading"),
        ("S1", "not reading"),
        ("S2", "gone"),
    )
] + [
    ("ydlidar", "X4", YD_MODELS["X4"].baud, yp.command(yp.CMD_SCAN), "reading"),
    ("ydlidar", "G4", YD_MODELS["G4"].baud, yp.command(yp.CMD_SCAN), "not reading"),
    ("ydlidar", "TG30", YD_MODELS["TG30"].baud, yp.command(yp.CMD_SCAN), "gone"),
    ("ydlidar", "X2", YD_MODELS["X2"].baud, b"", "not reading"),
    ("ldlidar", "LD06", ldlidar.MODELS["LD06"].baud, b"", "reading"),
    ("ldlidar", "STL-27L", ldlidar.MODELS["STL-27L"].baud, b"", "not reading"),
    ("xv11", "XV-11", xv11.MODELS["XV-11"].baud, b"", "gone"),
    ("lds01", "LDS-01", lds01.MODELS["LDS-01"].baud, lds01.START, "not reading"),
]


def test_every_family_stops_within_a_second_of_sigterm(fakes):
    # all start at once: their start-ups overlap (the stream of a fake not yet read backs
    # up in its pty and blocks it, as a client that stopped reading does)
    started = fakes.start_many([(kind, "--model", model) for kind, model, *_ in CASES])
    took = {}
    for fake, (kind, model, baud, start, client) in zip(started, CASES, strict=True):
        port = serial.Serial(fake.path, baud, timeout=0.2)
        port.reset_input_buffer()
        port.write(start)
        got, deadline = 0, time.monotonic() + 30.0
        while got < STREAM_BYTES:
            assert time.monotonic() < deadline, f"{kind} {model}: no stream"
            got += len(port.read(65536))
        if client == "gone":
            port.close()
        if client == "not reading":
            while port.in_waiting < BACKED_UP:  # the stream backs up behind the client
                assert time.monotonic() < deadline, f"{kind} {model}: the stream stopped"
                time.sleep(0.02)
        took[f"{kind} {model} ({client})"] = fake.seconds_to_stop()
        port.close()
    assert max(took.values()) < STOP_WITHIN, took
