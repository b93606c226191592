"""The RPLIDAR adapter (A1, A2, A3, C1, S1, S2): open sequence, motor, scan modes (sans-I/O).

Open sequence (``command_lidar`` has the shared parts):

1. STOP, then ``SETTLE`` s in which arriving bytes are dropped (a scan left
   running); with the setting ``reset`` (the watchdog's second step) RESET
   and ``RESET_WAIT`` s instead;
2. GET_INFO (model, firmware, hardware, serial); GET_HEALTH (warning -> a
   warning; error -> RESET, wait, ask again, then fail naming the code);
   GET_SAMPLERATE from firmware 1.17 on;
3. with firmware >= 1.24 (or a C/S unit): GET_LIDAR_CONF for the scan
   modes (count, typical, then name, µs per sample, answer type and max
   distance of each); otherwise the model table's modes, as far as the
   firmware has them (``protocol.Features``: the SDK headers date EXPRESS_SCAN
   to 1.17, ultra capsules to 1.23, GET_LIDAR_CONF to 1.24);
4. motor: S series the RPM command (``motor_rpm``), A2/A3 the PWM command
   (``motor_pwm``, default 660) when GET_ACC_BOARD_FLAG says the board
   takes it, else (A1, C1) the DTR line cleared (``wanted_dtr``);
5. SCAN for ``Standard``, EXPRESS_SCAN with the mode id otherwise (0 for
   legacy express on old firmware); the scan descriptor -> ``SensorSpec``,
   then ``SampleBatch`` events per revolution segment. The mode: the one
   asked for, else the unit's typical one, else (no GET_LIDAR_CONF) legacy
   express, as Slamtec's SDK 2.x (``getTypicalScanMode`` answers
   ``SL_LIDAR_CONF_SCAN_COMMAND_EXPRESS`` for such a unit), but Standard
   before 1.17: there the SDK still sends EXPRESS_SCAN, which its own
   header dates to 1.17 (and its ``_getLegacySampleDuration_uS`` skips
   GET_SAMPLERATE below 1.17), so such a unit would not answer it. A mode the
   firmware lacks, or an EXPRESS_SCAN the unit does not answer, falls back
   to SCAN (Standard) with a warning.

``stop()`` sends STOP and turns the motor off (PWM 0 / RPM 0 / DTR asserted).

Settings: ``model`` (A1, A2, A3, C1, S1, S2; default A1), ``scan_mode``
(a mode name, default the unit's typical mode), ``motor_pwm`` (0..1023),
``motor_rpm``, ``baud`` (default the model's), ``intensities`` (standard
nodes' 6-bit quality, ultra-dense capsules' 8-bit quality; the other capsules carry
none), ``reset``. Distances: standard nodes in 1/4 mm,
capsule modes in mm.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, cast

from ranger_driver.devices.adapter import AdapterSettings, Restart
from ranger_driver.devices.command_lidar import SETTLE, CommandLidarAdapter
from ranger_driver.devices.events import DeviceInfo, DeviceWarning, SensorSpec
from ranger_driver.devices.options import boolean, integer, string
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.rplidar.models import (
    DEFAULT_PWM,
    DEFAULT_RPM,
    MAX_PWM,
    MODELS,
    RplidarModel,
    ScanMode,
    find_model,
    model_for_byte,
)

#: the model table used until a unit that was given no ``--model`` says what it is
DEFAULT_MODEL = "A1"


@dataclass(frozen=True, slots=True)
class RplidarSettings(AdapterSettings):
    """The ``rplidar`` adapter's typed settings (see the module docstring)."""

    #: the model named (None: none; the adapter starts with DEFAULT_MODEL's table and takes
    #: the one the unit reports, without a warning)
    model: str | None = None
    scan_mode: str | None = None
    motor_pwm: int = DEFAULT_PWM
    motor_rpm: int = DEFAULT_RPM
    baud: int | None = None  # None: the model's
    intensities: bool = False
    reset: bool = False

    def restarted(self, restart: Restart) -> RplidarSettings:
        return replace(self, baud=restart.baud or self.baud, reset=self.reset or restart.reset)


CHECKS = {
    "model": string,
    "scan_mode": string,
    "motor_pwm": integer(0, MAX_PWM),
    "motor_rpm": integer(0, 65535),
    "baud": integer(300, 12_000_000),
    "intensities": boolean,
    "reset": boolean,
}


def settings_from(values: Mapping[str, Any]) -> RplidarSettings:
    """The settings from configuration values; ValueError names the bad key or model."""
    s = RplidarSettings.build(values, CHECKS, "rplidar")
    try:
        model = find_model(s.model or DEFAULT_MODEL)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None
    if s.scan_mode is not None:
        try:
            model.mode(s.scan_mode)
        except KeyError as exc:
            raise ValueError(exc.args[0]) from None
    return replace(s, model=model.name if s.model is not None else None)


class RplidarAdapter(CommandLidarAdapter[rp.Answer]):
    name = "rplidar"
    family = "RPLIDAR"

    def __init__(
        self,
        model: RplidarModel,
        *,
        scan_mode: str | None = None,
        motor_pwm: int = DEFAULT_PWM,
        motor_rpm: int = DEFAULT_RPM,
        baud: int | None = None,
        intensities: bool = False,
        reset: bool = False,
        passive: bool = False,
        named: bool = True,
    ) -> None:
        super().__init__(baud or model.baud, passive=passive)
        self.model = model
        #: whether the user named the model (a unit that is another is then worth a warning)
        self.named = named
        self.scan_mode = scan_mode
        self.motor_pwm = motor_pwm
        self.motor_rpm = motor_rpm
        self.want_quality = intensities
        self.reset_first = reset
        self.decoder = rp.ReplyDecoder(quality=intensities)
        self.info: rp.Info | None = None
        self.samplerate: tuple[int, int] | None = None
        self.modes: dict[int, ScanMode] = {}  # from GET_LIDAR_CONF
        self.typical_id: int | None = None
        self.mode: ScanMode | None = None
        self._conf_wait: list[tuple[int, int | None]] = []  # conf requests sent, in order
        self._conf_queue: list[tuple[int, int | None]] = []  # conf requests still to send
        self._conf_keys: dict[int, dict[int, object]] = {}
        self._requested_mode: int | None = None  # mode id of the scan request seen
        self.features: rp.Features | None = None  # from GET_INFO's model and firmware
        self._motor_ctrl = "dtr" if model.motor == "dtr" else None
        if model.motor == "dtr" or model.model_byte >> 4 in (4, 5):
            self.wanted_dtr = False  # A1 (and a board without PWM): DTR cleared = motor runs

    # --- open sequence ------------------------------------------------------------------
    def start(self, now: float) -> None:
        if self.passive:
            return
        if self.reset_first:
            self._reset(now)
            self._wait(now, 1.0, self._ask_info)
        else:
            self._send(rp.encode_request(rp.CMD_STOP))
            self._wait(now, SETTLE, self._ask_info)

    def _reset(self, now: float) -> None:
        self._send(rp.encode_request(rp.CMD_RESET))

    def _ask_info(self, now: float) -> None:
        self._ask(
            now,
            rp.encode_request(rp.CMD_GET_INFO),
            "GET_INFO",
            lambda r: r.answer_type == rp.ANS_INFO,
            self._on_info,
        )

    def _on_info(self, reply: rp.Answer, now: float) -> None:
        self._ask_health(now)

    def _ask_health(self, now: float) -> None:
        self._ask(
            now,
            rp.encode_request(rp.CMD_GET_HEALTH),
            "GET_HEALTH",
            lambda r: r.answer_type == rp.ANS_HEALTH,
            lambda r, t: self._health(
                *rp.decode_health(r.payload), t, self._reset, self._ask_health,
                self._ask_samplerate,
            ),
        )  # fmt: skip

    def _ask_samplerate(self, now: float) -> None:
        if self.features is not None and not self.features.samplerate:
            self._ask_conf(now)  # before firmware 1.17: no GET_SAMPLERATE
            return
        self._ask(
            now,
            rp.encode_request(rp.CMD_GET_SAMPLERATE),
            "GET_SAMPLERATE",
            lambda r: r.answer_type == rp.ANS_SAMPLERATE,
            lambda r, t: self._ask_conf(t),
            lambda t: self._ask_conf(t),  # old firmware: no sample rates, go on
            tries=1,
        )

    def _has_conf(self) -> bool:
        return self.features is not None and self.features.conf

    def _ask_conf(self, now: float) -> None:
        if not self._has_conf():
            self._motor(now)
            return
        self._conf_queue = [(rp.CONF_TYPICAL_MODE, None), (rp.CONF_MODE_COUNT, None)]
        self._next_conf(now)

    def _next_conf(self, now: float) -> None:
        if not self._conf_queue:
            self._motor(now)
            return
        key, mode = self._conf_queue.pop(0)
        self._ask(
            now,
            rp.conf_request(key, mode),
            f"GET_LIDAR_CONF 0x{key:02X}",
            lambda r: r.answer_type == rp.ANS_CONF,
            self._on_conf,
            lambda t: self._conf_failed(t),
        )

    def _conf_failed(self, now: float) -> None:
        self._emit(DeviceWarning("no reply to GET_LIDAR_CONF: using the model's scan modes"))
        self._conf_queue = []
        self.modes = {}
        self._motor(now)

    def _firmware(self) -> str:
        """The unit's firmware as a message names it (before GET_INFO: "the unit")."""
        return f"firmware {self.info.firmware_text}" if self.info else "the unit"

    def _on_conf(self, reply: rp.Answer, now: float) -> None:
        key, _ = rp.decode_conf(reply.payload)
        if key == rp.CONF_MODE_COUNT:  # then each mode's name, sample time, answer, range
            count = int(cast(int, self._conf_keys.get(key, {}).get(0, 0)))  # decode_conf's u16
            per_mode = (
                rp.CONF_MODE_NAME, rp.CONF_US_PER_SAMPLE, rp.CONF_ANSWER_TYPE,
                rp.CONF_MAX_DISTANCE,
            )  # fmt: skip
            self._conf_queue += [(k, m) for m in range(count) for k in per_mode]
        self._next_conf(now)

    def _motor(self, now: float) -> None:
        major = self.model.model_byte >> 4 if self.info is None else self.info.model >> 4
        if major >= 6:
            self._motor_ctrl = "rpm"
            self._send(rp.rpm_request(self.motor_rpm))
            self._scan(now)
        elif major >= 2:
            self._ask(
                now,
                rp.acc_board_request(),
                "GET_ACC_BOARD_FLAG",
                lambda r: r.answer_type == rp.ANS_ACC_BOARD_FLAG,
                self._on_acc_board,
                lambda t: self._motor_by_dtr(t),
                tries=1,
            )
        else:
            self._motor_by_dtr(now)

    def _on_acc_board(self, reply: rp.Answer, now: float) -> None:
        flags = struct.unpack_from("<I", reply.payload)[0] if len(reply.payload) >= 4 else 0
        if flags & 1:
            self._motor_ctrl = "pwm"
            self.wanted_dtr = None
            self._send(rp.pwm_request(self.motor_pwm))
            self._scan(now)
        else:
            self._motor_by_dtr(now)

    def _motor_by_dtr(self, now: float) -> None:
        self._motor_ctrl = "dtr"
        self.wanted_dtr = False
        self._scan(now)

    def _choose_mode(self) -> ScanMode:
        if self.scan_mode is not None:
            mode = next(
                (m for m in self.modes.values() if m.name.lower() == self.scan_mode.lower()),
                None,
            ) or self.model.mode(self.scan_mode)
        elif self.modes and self.typical_id in self.modes:
            return self.modes[self.typical_id]
        elif self.features is None or self.features.conf:
            return self.model.typical_mode
        else:  # no mode table: legacy express where the firmware has it (the SDK's choice)
            legacy = [m for m in self.model.modes if m.answer_type == rp.ANS_CAPSULE]
            mode = legacy[0] if legacy and self.features.express else self.model.modes[0]
        if self.features is None or self.features.offers(mode.answer_type):
            return mode
        self._emit(
            DeviceWarning(
                f"RPLIDAR {self._firmware()} has no {mode.name} scan mode "
                f"(answer 0x{mode.answer_type:02X}): scanning in Standard mode"
            )
        )
        return self.model.modes[0]

    def _scan(self, now: float) -> None:
        mode = self._choose_mode()
        if mode.answer_type == rp.ANS_NODE:
            data = rp.encode_request(rp.CMD_SCAN)
        else:
            legacy = not self.modes and mode.answer_type == rp.ANS_CAPSULE
            data = rp.express_request(0 if legacy else mode.id)
        standard = mode.answer_type == rp.ANS_NODE
        self._ask(
            now,
            data,
            f"{'SCAN' if standard else 'EXPRESS_SCAN'} ({mode.name})",
            lambda r: isinstance(r, rp.StreamStarted),
            lambda r, t: None,
            None if standard else (lambda t: self._express_unanswered(mode, t)),
            tries=2,
            timeout=1.0,
        )

    def _express_unanswered(self, mode: ScanMode, now: float) -> None:
        firmware = self._firmware()
        self._emit(
            DeviceWarning(
                f"no RPLIDAR reply to EXPRESS_SCAN ({mode.name}, sent 2 times; {firmware}): "
                "scanning in Standard mode"
            )
        )
        self.scan_mode = self.model.modes[0].name
        self._scan(now)

    # --- what was sent (live and replay) ------------------------------------------------
    def sent(self, data: bytes, t: float) -> None:
        self.flush(t)  # held samples first: a request may end the stream
        buf = bytearray(data)
        for req in rp.parse_requests(buf):
            cmd = req.cmd
            if cmd == rp.CMD_STOP:
                self._drop_for(t, SETTLE)
                self.decoder.discard()
            elif cmd == rp.CMD_RESET:
                self._drop_for(t, 1.0)
                self.decoder.discard()
            elif cmd in (rp.CMD_SET_MOTOR_PWM, rp.CMD_SET_MOTOR_RPM):
                continue  # no reply
            else:
                self.decoder.expect_reply()
                if cmd == rp.CMD_GET_LIDAR_CONF and len(req.payload) >= 4:
                    key = struct.unpack_from("<I", req.payload)[0]
                    mode = (
                        struct.unpack_from("<H", req.payload, 4)[0]
                        if len(req.payload) >= 6
                        else None
                    )
                    self._conf_wait.append((key, mode))
                elif cmd == rp.CMD_SCAN or cmd == rp.CMD_FORCE_SCAN:
                    self._requested_mode = 0
                elif cmd == rp.CMD_EXPRESS_SCAN and req.payload:
                    self._requested_mode = req.payload[0]

    # --- replies and samples --------------------------------------------------------------
    decoder: rp.ReplyDecoder
    skipped = rp.Skipped

    def _decode(self, data: bytes, now: float) -> None:
        self._take(self.decoder.feed(data), now)

    def _take(self, items: list, now: float) -> None:
        """What the decoder gave for a read at ``now``: samples, replies, skipped bytes."""
        for item in items:
            if isinstance(item, rp.Samples):
                if self._state == "streaming":
                    self._batches(item.angles, item.values, item.quality, item.starts, now)
            elif isinstance(item, rp.SingleReply):
                self._single(item, now)
            elif isinstance(item, rp.StreamStarted):
                self._stream_started(item, now)
            elif isinstance(item, rp.Skipped):
                if item.reason != "sync" or self._state == "streaming":
                    self._reject(item.reason, f"{item.count} bytes", item.offset)

    def _single(self, item: rp.SingleReply, now: float) -> None:
        try:
            if item.answer_type == rp.ANS_INFO:
                self._got_info(rp.decode_info(item.payload))
            elif item.answer_type == rp.ANS_SAMPLERATE:
                self.samplerate = rp.decode_samplerate(item.payload)
                std, exp = self.samplerate
                self._emit(
                    DeviceInfo(
                        {"sample time standard": f"{std} us", "sample time express": f"{exp} us"},
                        kind="samplerate",
                    )
                )
            elif item.answer_type == rp.ANS_CONF:
                self._got_conf(item.payload)
            elif item.answer_type == rp.ANS_HEALTH and self.passive:
                rp.decode_health(item.payload)  # live, the exchange applies the policy
        except rp.RplidarFormatError as exc:
            self._reject("format", str(exc), item.offset)
            return
        self._offer(item, now)

    def _got_info(self, info: rp.Info) -> None:
        self.info = info
        self.features = rp.Features.of(info.model, info.firmware)
        self._emit(
            DeviceInfo(
                {
                    "model": f"RPLIDAR {info.model_name} (0x{info.model:02X})",
                    "firmware": info.firmware_text,
                    "hardware": str(info.hardware),
                    "serial": info.serial.hex().upper(),
                },
                kind="version",
            )
        )
        known = model_for_byte(info.model)
        if known is not None and known.name != self.model.name:
            if self.named:
                self._emit(
                    DeviceWarning(
                        f"the unit is an RPLIDAR {info.model_name}, not {self.model.name}: "
                        f"using the {known.name} model's settings"
                    )
                )
            self.model = known

    def _got_conf(self, payload: bytes) -> None:
        key, value = rp.decode_conf(payload)
        want = self._conf_wait.pop(0) if self._conf_wait else (key, None)
        mode_id = want[1] if want[0] == key else None
        if not value:
            return
        v = rp.conf_value(key, value)
        self._conf_keys.setdefault(key, {})[0 if mode_id is None else mode_id] = v
        if key == rp.CONF_TYPICAL_MODE:
            self.typical_id = int(v)
        if mode_id is None or key == rp.CONF_MODE_COUNT:
            return
        old = self.modes.get(mode_id) or ScanMode(mode_id, f"mode {mode_id}", 0, 0.0, 0.0)
        fields = {
            rp.CONF_MODE_NAME: "name",
            rp.CONF_US_PER_SAMPLE: "us_per_sample",
            rp.CONF_ANSWER_TYPE: "answer_type",
            rp.CONF_MAX_DISTANCE: "max_distance",
        }
        if key in fields:
            values = {f: getattr(old, f) for f in ("id", "name", "answer_type", "us_per_sample",
                                                    "max_distance")}  # fmt: skip
            values[fields[key]] = v
            self.modes[mode_id] = ScanMode(**values)
        if key == rp.CONF_MAX_DISTANCE:
            m = self.modes[mode_id]
            self._emit(
                DeviceInfo(
                    {f"scan mode {mode_id}": f"{m.name}: {1e6 / m.us_per_sample:.0f} samples/s, "
                     f"answer 0x{m.answer_type:02X}, max {m.max_distance:g} m"
                     + (" (typical)" if mode_id == self.typical_id else "")},
                    kind="scan modes",
                )
            )  # fmt: skip

    def _stream_mode(self, answer_type: int) -> ScanMode:
        rid = self._requested_mode
        if rid is not None and rid in self.modes and self.modes[rid].answer_type == answer_type:
            return self.modes[rid]
        for m in self.model.modes:
            if m.id == rid and m.answer_type == answer_type:
                return m
        return next(
            (m for m in self.model.modes if m.answer_type == answer_type), self.model.modes[0]
        )

    def _stream_started(self, item: rp.StreamStarted, now: float) -> None:
        mode = self._stream_mode(item.answer_type)
        self.mode = mode
        self.sample_period = mode.us_per_sample * 1e-6
        self.packet_bytes = rp.STREAM_SIZES[item.answer_type]
        self.lag_samples = rp.CAPSULE_SAMPLES.get(item.answer_type, 0)
        unit = 0.00025 if item.answer_type == rp.ANS_NODE else 0.001
        m = self.model
        name = f"RPLIDAR {self.info.model_name if self.info else m.name} {mode.name}"
        self.spec = SensorSpec(
            model=name,
            unit=unit,
            min_value=round(m.min_range / unit),
            max_value=round(m.max_range / unit),
            range_res=unit,
            scan_rate=m.scan_rate,
            samples_per_rev=m.samples_per_rev(mode),
            extra={"scan mode": mode.name, "motor": self._motor_ctrl or m.motor},
        )
        self._emit(self.spec)
        self._state = "streaming"
        self._offer(item, now)

    # --- stop -----------------------------------------------------------------------------
    def stop(self, now: float) -> None:
        self.flush(now)
        if self._state in ("stopped", "failed") and self._stopped.done:
            return
        self.exchange.cancel()
        self._wait_until = None
        self._send(rp.encode_request(rp.CMD_STOP))
        ctrl = self._motor_ctrl or self.model.motor
        if ctrl == "pwm":
            self._send(rp.pwm_request(0))
        elif ctrl == "rpm":
            self._send(rp.rpm_request(0))
        if ctrl == "dtr" or self.wanted_dtr is not None:
            self.wanted_dtr = True  # DTR asserted: the A1's motor stops
        self._state = "stopped"
        self._emit_stopped()


def default_baud(model: str | None) -> int:
    """The bit rate a unit of ``model`` talks at (the default model's when unknown)."""
    try:
        return find_model(model or DEFAULT_MODEL).baud
    except KeyError:
        return find_model(DEFAULT_MODEL).baud


def create(settings: RplidarSettings | Mapping[str, Any], *, passive: bool = False):
    """The adapter for typed settings (or configuration values, checked here)."""
    if not isinstance(settings, RplidarSettings):
        settings = settings_from(settings)
    return RplidarAdapter(
        find_model(settings.model or DEFAULT_MODEL),
        scan_mode=settings.scan_mode,
        motor_pwm=settings.motor_pwm,
        motor_rpm=settings.motor_rpm,
        baud=settings.baud,
        intensities=settings.intensities,
        reset=settings.reset,
        passive=passive,
        named=settings.model is not None,
    )


__all__ = ["MODELS", "RplidarAdapter", "RplidarSettings", "create", "settings_from"]
