"""The YDLIDAR adapter (X2, X4, G4, TG15, TG30): open sequence, motor, AA 55 stream (sans-I/O).

Open sequence (``command_lidar`` has the shared parts): STOP (0x65), then
``SETTLE`` s in which arriving bytes are dropped; device info (0x90); health
with the SDK's opcode 0x92 and, when that gets no reply, the manuals' 0x91
(warning -> a warning; error -> RESET 0x80, wait, ask again, then fail
naming the code); for X4 the motor through DTR, asserted = run (the
opposite of RPLIDAR A1: ``wanted_dtr``); SCAN (0x60); its descriptor ->
``SensorSpec``, then a ``SampleBatch`` per revolution segment, the zero
packet starting a revolution. ``stop()`` sends STOP (and clears DTR on X4).

X2 is one-way: it streams from power-up, so the adapter sends nothing and
decodes from the start. Triangulation models (X2, X4, G4) get the
distance-dependent angle correction; TOF models (TG) send mm with ``AA 66``
device-time packets, which go out as ``SampleBatch.device_time`` (ms).

Settings: ``model`` (default X4), ``baud`` (default the model's), ``reset``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from ranger_driver.devices.adapter import AdapterSettings, Restart
from ranger_driver.devices.command_lidar import SETTLE, CommandLidarAdapter
from ranger_driver.devices.events import DeviceInfo, DeviceWarning, SensorSpec
from ranger_driver.devices.options import boolean, integer, string
from ranger_driver.devices.ydlidar import protocol as yp
from ranger_driver.devices.ydlidar.models import MODELS, YdlidarModel, find_model, model_for_byte

TOF_FREQUENCY_OFFSET = 3.0  # Hz a TOF unit's zero packet reports below its real rate (SDK)


@dataclass(frozen=True, slots=True)
class YdlidarSettings(AdapterSettings):
    """The ``ydlidar`` adapter's typed settings (see the module docstring)."""

    model: str = "X4"
    baud: int | None = None  # None: the model's
    reset: bool = False

    def restarted(self, restart: Restart) -> YdlidarSettings:
        return replace(self, baud=restart.baud or self.baud, reset=self.reset or restart.reset)


CHECKS = {"model": string, "baud": integer(300, 12_000_000), "reset": boolean}


def settings_from(values: Mapping[str, Any]) -> YdlidarSettings:
    """The settings from configuration values; ValueError names the bad key or model."""
    s = YdlidarSettings.build(values, CHECKS, "ydlidar")
    try:
        return replace(s, model=find_model(s.model).name)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None


class YdlidarAdapter(CommandLidarAdapter[yp.Reply]):
    name = "ydlidar"
    family = "YDLIDAR"

    def __init__(
        self,
        model: YdlidarModel,
        *,
        baud: int | None = None,
        reset: bool = False,
        passive: bool = False,
    ) -> None:
        super().__init__(baud or model.baud, passive=passive)
        self.model = model
        self.reset_first = reset
        self.decoder = yp.PacketDecoder(tof=model.tof, correct=not model.tof)
        self.sample_period = 1.0 / model.sample_rate
        self.info: yp.Info | None = None
        if model.motor == "dtr":
            self.wanted_dtr = True  # X4: DTR asserted runs the motor

    # --- open sequence --------------------------------------------------------------------
    def start(self, now: float) -> None:
        if self.model.one_way:
            self._streaming(now)
            return
        if self.passive:
            return
        if self.reset_first:
            self._send(yp.command(yp.CMD_RESET))
            self._wait(now, 1.0, self._ask_info)
        else:
            self._send(yp.command(yp.CMD_STOP))
            self._wait(now, SETTLE, self._ask_info)

    def _is(self, answer_type: int):
        return lambda r: not r.descriptor.streaming and r.descriptor.answer_type == answer_type

    def _ask_info(self, now: float) -> None:
        self._ask(now, yp.command(yp.CMD_INFO), "device info (0x90)", self._is(yp.ANS_INFO),
                  lambda r, t: self._ask_health(t))  # fmt: skip

    def _ask_health(self, now: float, opcode: int = yp.CMD_HEALTH) -> None:
        other = yp.CMD_HEALTH_MANUAL if opcode == yp.CMD_HEALTH else None
        self._ask(
            now,
            yp.command(opcode),
            f"health (0x{opcode:02X})",
            self._is(yp.ANS_HEALTH),
            self._on_health,
            (lambda t: self._ask_health(t, other)) if other else None,
            tries=1 if other else 2,
        )

    def _on_health(self, reply: yp.Reply, now: float) -> None:
        status, code = yp.decode_health(reply.payload)
        self._health(
            status, code, now, lambda t: self._send(yp.command(yp.CMD_RESET)),
            self._ask_health, self._scan,
        )  # fmt: skip

    def _scan(self, now: float) -> None:
        self._ask(
            now,
            yp.command(yp.CMD_SCAN),
            "SCAN (0x60)",
            lambda r: r.descriptor.streaming,
            lambda r, t: None,
            tries=2,
            timeout=1.0,
        )

    # --- what was sent (live and replay) ------------------------------------------------
    def sent(self, data: bytes, t: float) -> None:
        self.flush(t)  # held samples first: a request may end the stream
        for cmd in yp.parse_commands(bytearray(data)):
            if cmd in (yp.CMD_STOP, yp.CMD_FORCE_STOP):
                self._drop_for(t, SETTLE)
                self.decoder.discard()
            elif cmd in (yp.CMD_RESET, 0x40):
                self._drop_for(t, 1.0)
                self.decoder.discard()
            else:
                self.decoder.expect_reply()

    # --- replies and samples --------------------------------------------------------------
    decoder: yp.PacketDecoder
    skipped = yp.Skipped

    def _decode(self, data: bytes, now: float) -> None:
        self._take(self.decoder.feed(data), now)

    def _take(self, items: list, now: float) -> None:
        """What the decoder gave for a read at ``now``: samples, replies, skipped bytes."""
        for item in items:
            if isinstance(item, yp.Packets):
                if self._state == "streaming":
                    # a zero packet reports the last revolution's rate (TOF units 3 Hz low,
                    # which the SDK adds back)
                    extra = TOF_FREQUENCY_OFFSET if self.model.tof else 0.0
                    rates = {
                        int(s): f + extra
                        for s, f in zip(item.starts, item.frequencies, strict=False)
                        if f > 0
                    }
                    self._batches(
                        item.angles, item.values, None, item.starts, now, item.device_time, rates
                    )
            elif isinstance(item, yp.Reply):
                self._reply(item, now)
            elif isinstance(item, yp.Skipped):
                if item.reason != "sync" or self._state == "streaming":
                    self._reject(item.reason, f"{item.count} bytes", item.offset)

    def _reply(self, item: yp.Reply, now: float) -> None:
        d = item.descriptor
        if d.streaming:
            if self._state != "streaming":
                self._streaming(now)
            self._offer(item, now)
            return
        try:
            if d.answer_type == yp.ANS_INFO:
                self._got_info(yp.decode_info(item.payload))
            elif d.answer_type == yp.ANS_HEALTH:
                yp.decode_health(item.payload)
        except yp.YdlidarFormatError as exc:
            self._reject("format", str(exc), item.offset)
            return
        self._offer(item, now)

    def _got_info(self, info: yp.Info) -> None:
        self.info = info
        known = model_for_byte(info.model)
        self._emit(
            DeviceInfo(
                {
                    "model": f"YDLIDAR {known.name if known else '?'} (model code {info.model})",
                    "firmware": info.firmware_text,
                    "hardware": str(info.hardware),
                    "serial": info.serial.hex().upper(),
                },
                kind="version",
            )
        )
        if known is not None and known.name != self.model.name:
            self._emit(
                DeviceWarning(
                    f"the unit reports model code {info.model} ({known.name}), not "
                    f"{self.model.name}: keeping the {self.model.name} settings (--model)"
                )
            )

    def _streaming(self, now: float) -> None:
        m = self.model
        self.packet_bytes = yp.HEADER_SIZE + 2 * m.max_lsn
        self.spec = SensorSpec(
            model=f"YDLIDAR {m.name}",
            unit=m.unit,
            min_value=round(m.min_range / m.unit),
            max_value=round(m.max_range / m.unit),
            range_res=m.unit,
            scan_rate=m.scan_rate,
            samples_per_rev=m.samples_per_rev,
            clock_tick=0.001,
            extra={"motor": m.motor, "tof": str(m.tof).lower()},
        )
        self._emit(self.spec)
        self._state = "streaming"

    # --- stop -----------------------------------------------------------------------------
    def stop(self, now: float) -> None:
        self.flush(now)
        self.exchange.cancel()
        self._wait_until = None
        if not self.model.one_way:
            self._send(yp.command(yp.CMD_STOP))
        if self.model.motor == "dtr":
            self.wanted_dtr = False
        self._state = "stopped"
        self._emit_stopped()


def default_baud(model: str | None) -> int:
    """The bit rate a unit of ``model`` talks at (the default model's when unknown)."""
    try:
        return find_model(model or "X4").baud
    except KeyError:
        return find_model("X4").baud


def create(settings: YdlidarSettings | Mapping[str, Any], *, passive: bool = False):
    """The adapter for typed settings (or configuration values, checked here)."""
    if not isinstance(settings, YdlidarSettings):
        settings = settings_from(settings)
    model = find_model(settings.model)
    return YdlidarAdapter(model, baud=settings.baud, reset=settings.reset, passive=passive)


__all__ = ["MODELS", "YdlidarAdapter", "YdlidarSettings", "create", "settings_from"]
