"""The SICK CoLa adapter (TiM5xx/7xx, LMS1xx, LMS5xx; sans-I/O): open sequence, scans, stop.

Live, each step of ``_STEPS`` is one request on the exchange core (``devices.exchange``):
``DeviceIdent`` (in the dialect configured, or with ``cola = "auto"`` CoLa A then CoLa B
by turns until one answers), ``sEN LMDscandata 0`` (a stream left running stops),
``SerialNumber``, ``FirmwareVersion``, ``SCdevicestate`` and ``LMPscancfg`` (the scan
configuration in use) into ``DeviceInfo``; the login
``SetAccessMode`` at the configured user level; ``mLMPsetscancfg`` when a frequency or a
resolution is asked for and the model offers it; ``LMDscandatacfg`` (RSSI on/off);
``LMPoutputRange`` when an angle window is asked for; ``LMCstartmeas``, ``Run`` (leave the
user level: the settings take effect); then ``sEN LMDscandata 1`` (stream) or ``sRN
LMDscandata`` one scan at a time (poll). ``stop()`` sends ``sEN LMDscandata 0``.

Each ``LMDscandata`` telegram becomes a ``DeviceFrame`` of its ``DIST1`` channel (the first
echo; ``RSSI1`` as intensities) stamped with the unit's microsecond clock ("time since
power-up" at the scan's first value) and the lead to its transmission, so the clock pairs
the stamp with the arrival less that lead (``DeviceFrame.lead``). Angles are steps of
1/10000 deg on a circle of 3 600 000 (SICK's 90 deg straight ahead), so a telegram's start
angle and angular step are the frame's first step and cluster exactly. Passive (a replay),
it decodes whatever arrives; a telegram repeated with the same counters and clock (a
packet capture's retransmission) is dropped as ``Rejected("repeat")``.

Facts: ``devices/sick_cola/cola.py``, ``scandata.py``, ``commands.py`` name their sources.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ranger_driver.devices.adapter import AdapterSettings, PhasedAdapter
from ranger_driver.devices.events import (
    NO_ECHO,
    DeviceFailure,
    DeviceFrame,
    DeviceInfo,
    DeviceWarning,
    EchoChoice,
    Rejected,
    SensorSpec,
)
from ranger_driver.devices.exchange import Exchange, Request
from ranger_driver.devices.options import Check, positive
from ranger_driver.devices.registry import family
from ranger_driver.devices.sick_cola import commands as cmd
from ranger_driver.devices.sick_cola.cola import BadFrame, ColaParser, FieldError, Telegram
from ranger_driver.devices.sick_cola.models import ColaModel, find_model, model_for_ident
from ranger_driver.devices.sick_cola.scandata import SCAN_NAMES, ScanData, decode_scandata

ATTEMPTS = 3
#: steps of 1/10000 deg in a turn, and the offset that makes every SICK angle from -180 deg
#: a step >= 0 (the assembler's steps count from 0)
STEPS_PER_REV = 3_600_000
STEP_OFFSET = 1_800_000
FRONT_STEP = 900_000 + STEP_OFFSET  # SICK's 90 deg is straight ahead
CLOCK_MODULUS = 1 << 32  # the microsecond counters are u32
#: a lead beyond this is not a scan's own (a firmware sending 0 as the transmission time)
MAX_LEAD = 1.0
#: range limits (m) without a model to take them from
GENERIC_RANGE = (0.001, 100.0)
#: seconds allowed for Run (an LMS5xx restarts its measurement core) and the scan config
SLOW_TIMEOUT = 5.0

#: a poll waits this share of a scan period after an answer (POLL_IDLE s before any scan)
POLL_SHARE = 0.5
POLL_IDLE = 0.02

_PHASE_STATE = {"stream": "streaming", "poll": "streaming", "stopping": "stopping"}


@dataclass(frozen=True, slots=True)
class ColaSettings(AdapterSettings):
    """The ``sick-cola`` adapter's typed settings (see ``settings_from``)."""

    model: str | None = None
    cola: str = "auto"
    intensities: bool = False
    min_angle: float | None = None
    max_angle: float | None = None
    scan_frequency: float | None = None
    resolution: float | None = None
    login: str = "client"
    password: str | None = None
    mode: str = "stream"
    timeout: float = 1.0
    #: not ``first``: every echo the model has (DIST1..n; the assembler selects)
    echo: EchoChoice = "first"

    def __post_init__(self) -> None:
        if self.model is not None:
            try:
                find_model(self.model)
            except KeyError as exc:
                raise ValueError(f"sick-cola setting 'model': {exc.args[0]}") from None
        if self.password is not None:
            try:
                value = int(self.password, 16)
            except ValueError:
                value = -1
            if not 0 <= value < 1 << 32:
                raise ValueError(
                    f"sick-cola setting 'password': expected the 8 hex digits of the hash,"
                    f" got {self.password!r}"
                )
        lo, hi = self.min_angle, self.max_angle
        if lo is not None and hi is not None and lo >= hi:
            raise ValueError("sick-cola settings: min_angle must be less than max_angle")


_OPTIONS: dict[str, Check] = {"timeout": positive}


def settings_from(values: Mapping[str, Any]) -> ColaSettings:
    """Settings from values. Keys (all optional): ``model`` (TiM571...: range limits, the
    scan configurations allowed), ``cola`` (``a``, ``b`` or ``auto``), ``intensities``
    (RSSI), ``min_angle``/``max_angle`` (radians, 0 straight ahead: LMPoutputRange),
    ``scan_frequency`` (Hz) and ``resolution`` (deg) for mLMPsetscancfg, ``login`` (user level),
    ``password`` (its hash, 8 hex digits), ``mode`` (``stream``/``poll``), ``timeout``,
    ``echo`` (not ``first``: LMDscandatacfg asks for every echo the model has)."""
    checks = {**family("sick-cola").checks(), **_OPTIONS}
    return ColaSettings.build(values, checks, "sick-cola setting")


def _echoes(channels: list, dist) -> np.ndarray | None:
    """DIST1..n (or RSSI1..n) as ``DeviceFrame.echoes``: None for one channel, or channels
    that do not lie over DIST1's steps; 0 in DIST2.. (nothing returned) is ``NO_ECHO``."""
    if len(channels) < 2 or any(
        len(c.values) != len(dist.values) or (c.start, c.step) != (dist.start, dist.step)
        for c in channels
    ):
        return None
    rows = np.stack([np.asarray(c.values, dtype=np.int64) for c in channels])
    rows[1:][rows[1:] == 0] = NO_ECHO
    return rows


def _matches(kind: str, name: str) -> Callable[[Telegram], bool]:
    """The answer to ``kind name``: its answer type and name, or an error telegram."""
    answer = cmd.ANSWER[kind]
    return lambda t: t.kind == "sFA" or (t.kind == answer and t.name == name)


def _deg(angle: int) -> float:
    return angle / 10000.0


class ColaAdapter(PhasedAdapter):
    """SICK scanners speaking SOPAS CoLa A or CoLa B (see the module docstring)."""

    name = "sick-cola"

    def __init__(self, settings: ColaSettings, *, passive: bool = False) -> None:
        super().__init__(passive=passive)
        self.settings = settings
        self.model: ColaModel | None = find_model(settings.model) if settings.model else None
        self.parser = ColaParser()
        self._exchange: Exchange[Telegram] = Exchange(self._send)
        self._phase = "idle"
        self._dialect = "b" if settings.cola == "b" else "a"
        self._spec: SensorSpec | None = None
        self._layout: tuple | None = None
        self._last_scan: tuple[int, int, int] | None = None
        self._status: tuple[int, int] = (0, 0)
        self._info: dict[str, str] = {}
        self._offset_warned = False
        self._poll_at: float | None = None  # when the next poll is sent
        # passive: host->device requests of a capture (``sent``), and whether the live run
        # was taking scans at this point (True until a request says otherwise)
        self._requests = ColaParser()
        self._gate = True
        self.frames = 0
        self.repeats = 0

    # --- Adapter interface ---------------------------------------------------------------
    @property
    def state(self) -> str:
        if self.passive:
            if self._phase == "stopped":
                return "stopped"
            return "streaming" if self.frames else "opening"
        if self._phase in ("stopped", "failed"):
            return self._phase
        return _PHASE_STATE.get(self._phase, "opening")

    @property
    def dialect(self) -> str:
        """The dialect in use: ``a`` or ``b`` (the one the unit answered in)."""
        return self._dialect

    def start(self, now: float) -> None:
        if self.passive:
            self._phase = "passive"
            return
        self._go("ident", now)

    def receive_data(self, data: bytes, now: float) -> None:
        for ev in self.parser.feed(data):
            if isinstance(ev, BadFrame):
                self._emit(Rejected(ev.reason, ev.detail, ev.offset))
                continue
            if ev.kind in ("sSN", "sRA") and ev.name in SCAN_NAMES:
                self._on_scan(ev, now)
                if self._phase == "poll" and ev.kind == "sRA":
                    self._exchange.offer(ev, now)
                elif self._phase == "stream" and self._exchange.pending is not None:
                    self._exchange.cancel()  # scans flow: the sEA answer was lost
                continue
            if ev.kind == "sMA":
                continue  # a method accepted, its answer (sAN) follows
            if self.passive:
                self._on_passive(ev)
            elif not self._exchange.offer(ev, now) and ev.kind == "sFA":
                self._emit(DeviceWarning(f"unit reports {cmd.describe_error(ev.name)}"))
        self._exchange.check(now)

    def tick(self, now: float) -> None:
        if self.passive:
            return
        if self._poll_at is not None and now >= self._poll_at and self._phase == "poll":
            self._poll_at = None
            self._go("poll", now)
        self._exchange.check(now)

    def next_deadline(self) -> float | None:
        if self.passive:
            return None
        if self._poll_at is not None and self._phase == "poll":
            return self._poll_at
        return self._exchange.next_deadline()

    def _send_stop(self, now: float) -> None:
        self._go("stopping", now)

    # --- scans (live and passive alike) ----------------------------------------------------
    def sent(self, data: bytes, t: float) -> None:
        """Replaying a capture, follow our own requests as the live run made them: scans are
        taken from the request that starts them (``sEN LMDscandata 1``, ``sRN LMDscandata``)
        until another kind of request (a reopening) is sent, as live they are taken only in
        the streaming and stopping phases. A dump without requests takes every scan."""
        if not self.passive:
            return
        for req in self._requests.feed(data):
            if type(req) is not Telegram:
                continue
            if req.name in SCAN_NAMES and req.kind in ("sEN", "sRN"):
                if req.kind == "sRN" or req.body.strip() not in (b"0", b"\x00"):
                    self._gate = True
            else:
                self._gate = False

    def _on_scan(self, t: Telegram, now: float) -> None:
        if not self.passive and self._phase not in ("stream", "poll", "stopping"):
            return  # a stream left running, before our configuration applies
        if self.passive and not self._gate:
            return  # the capture's live run had not asked for scans yet
        try:
            scan = decode_scandata(t.fields)
        except FieldError as exc:
            self._emit(Rejected("scandata", str(exc), t.offset))
            return
        key = (scan.telegram_counter, scan.scan_counter, scan.time_scan)
        last, self._last_scan = self._last_scan, key
        if last is not None and key[1:] == last[1:]:
            # the same scan again: a packet capture's retransmission (the same telegram),
            # or a poll answered before the next scan was ready (a new telegram of it)
            if key == last:
                self.repeats += 1
                self._emit(Rejected("repeat", f"telegram {key[0]} again", t.offset))
            return
        dist = scan.channel("DIST1")
        if dist is None or not len(dist.values):
            self._emit(Rejected("scandata", "a scan without a DIST1 channel", t.offset))
            return
        if dist.scale <= 0 or not math.isfinite(dist.scale) or dist.step <= 0:
            self._emit(Rejected("scandata", f"DIST1 scale {dist.scale} step {dist.step}", t.offset))
            return
        self._check_status(scan)
        rssi = scan.channel("RSSI1")
        if rssi is not None and len(rssi.values) != len(dist.values):
            rssi = None
        want_rssi = self.passive or self.settings.intensities
        self._describe(scan, dist, rssi is not None and want_rssi)
        lead_us = (scan.time_transmit - scan.time_scan) % CLOCK_MODULUS
        lead = lead_us * 1e-6 if lead_us * 1e-6 <= MAX_LEAD else 0.0
        self.frames += 1
        self._emit(
            DeviceFrame(
                values=dist.values,
                intensities=rssi.values if rssi is not None and want_rssi else None,
                arrival=now,
                device_time=scan.time_scan,
                first_step=dist.start + STEP_OFFSET,
                cluster=dist.step,
                lead=lead,
                echoes=_echoes(scan.echoes("DIST"), dist),
                echo_intensities=_echoes(scan.echoes("RSSI"), dist),
            )
        )

    def _check_status(self, scan: ScanData) -> None:
        # device status: 0 0 is "ok" (telegram listing); anything else is told once per change
        if scan.status != self._status:
            self._status = scan.status
            if scan.status != (0, 0):
                self._emit(
                    DeviceWarning(
                        f"scan telegram device status {scan.status[0]} {scan.status[1]}"
                        " (0 0 = ok): the unit reports an error or contamination"
                    )
                )

    def _describe(self, scan: ScanData, dist, rssi: bool) -> None:
        layout = (dist.start, dist.step, len(dist.values), dist.scale, scan.scan_frequency, rssi)
        if layout == self._layout:
            return
        self._layout = layout
        if dist.offset and not self._offset_warned:
            self._offset_warned = True
            self._emit(
                DeviceWarning(
                    f"DIST1 scale offset {dist.offset} taken as mm (SICK's listing);"
                    " sick_scan_xd adds it in metres"
                )
            )
        model = self.model or model_for_ident(self._info.get("DeviceIdent", ""))
        lo_m, hi_m = (model.min_range, model.max_range) if model else GENERIC_RANGE
        if model is None and self._spec is None:
            self._emit(
                DeviceWarning(
                    f"no model known (--model TiM571...): range limits {GENERIC_RANGE[0]:g}"
                    f" .. {GENERIC_RANGE[1]:g} m"
                )
            )
        lo = max(1, math.ceil(lo_m * 1000 / dist.scale - 1e-9))
        hi = max(lo, math.floor(hi_m * 1000 / dist.scale + 1e-9))
        first = dist.start + STEP_OFFSET
        spec = SensorSpec(
            model=model.name if model else (self._info.get("DeviceIdent") or "SICK CoLa"),
            unit=dist.scale / 1000.0,
            min_value=lo,
            max_value=hi,
            range_res=dist.scale / 1000.0,
            steps_per_rev=STEPS_PER_REV,
            front_step=FRONT_STEP,
            first_step=first,
            last_step=first + (len(dist.values) - 1) * dist.step,
            scan_rate=scan.scan_frequency / 100.0,
            extra={"source": "LMDscandata", "dialect": self._dialect},
            clock_modulus=CLOCK_MODULUS,
            clock_tick=1e-6,
        )
        if spec != self._spec:
            self._spec = spec
            self._emit(spec)

    def _on_passive(self, t: Telegram) -> None:
        """Replies in a replay: the identification and errors; the rest only says what the
        live run did."""
        if t.kind == "sRA" and t.name in _INFO_NAMES:
            self._read_info(t)
        elif t.kind == "sFA":
            self._emit(DeviceWarning(f"unit reports {cmd.describe_error(t.name)}"))
        elif t.kind == "sEA" and t.name in SCAN_NAMES and t.body.strip() in (b"0", b"\x00"):
            if self.frames and self._phase != "stopped":
                self._phase = "stopped"
                self._emit_stopped()

    def _read_info(self, t: Telegram) -> bool:
        f = t.fields
        new: dict[str, str] = {}
        try:
            if t.name == "DeviceIdent":
                new["DeviceIdent"] = f.string("device name").strip()
                if f.remaining:
                    new["version"] = f.string("device version").strip()
            elif t.name == "SCdevicestate":
                state = f.u(1, "device state")
                new["SCdevicestate"] = f"{state} {cmd.DEVICE_STATES.get(state, '?')}"
            elif t.name == "LMPscancfg":
                # frequency [1/100 Hz], sectors, then resolution, start, stop [1/10000 deg]
                # per sector (LMS5xx operating instructions 8013796, "Read scanning
                # frequency, angular resolution and scan area")
                freq, sectors = f.record("IH", "LMPscancfg")
                res, start, stop = f.record("Iii", "LMPscancfg sector")
                new["LMPscancfg"] = (
                    f"{freq / 100:g} Hz, {res / 10000:g} deg from {start / 10000:g} to"
                    f" {stop / 10000:g} deg ({sectors} sector{'s' if sectors != 1 else ''})"
                )
            else:
                new[t.name] = f.string(t.name).strip()
        except FieldError as exc:
            self._emit(Rejected("reply", f"{t.kind} {t.name}: {exc}", t.offset))
            return False
        self._info.update(new)
        kind = {"SCdevicestate": "state", "LMPscancfg": "parameters"}.get(t.name, "version")
        self._emit(DeviceInfo(new, kind=kind))
        return True

    # --- live sequence: the steps in ``_STEPS`` --------------------------------------------
    def _go(self, phase: str, now: float) -> None:
        step = _STEPS[phase]
        data = self._request(step)
        if data is None:  # a step that this configuration skips
            self._then(step, now)
            return
        kind, name = step.asks
        self._phase = phase
        self._exchange.ask(
            Request(
                data,
                _matches(kind, name),
                getattr(self, step.answered),
                getattr(self, step.unanswered),
                self.settings.timeout * step.patience,
                step.tries,
                f"{kind} {name}",
                on_resend=self._on_resend,
                tag=phase,
            ),
            now,
        )

    def _then(self, step: _Step, now: float) -> None:
        """Go on after ``step``: to the phase its ``then`` names, or run the method it names."""
        if step.then in _STEPS:
            self._go(step.then, now)
        else:
            getattr(self, step.then)(now)

    def _on_resend(self, req: Request[Telegram], now: float) -> None:
        if req.tag == "ident" and self.settings.cola == "auto":
            # the port may speak the other dialect: ask in it
            self._dialect = "b" if self._dialect == "a" else "a"
            req.data = self._plain(_STEPS["ident"])
            return
        if req.tag != "poll" or req.sends == 1:
            self._emit(DeviceWarning(f"no reply to {req.what} within {req.timeout:.3g} s; resent"))

    def _fail(self, message: str, *, runtime: bool = False) -> None:
        self._phase = "failed"
        self._exchange.cancel()
        self._emit(DeviceFailure(message, runtime=runtime))

    def _refused(self, t: Telegram, step: str) -> bool:
        """An ``sFA`` answer: a failure of ``step`` naming the unit's error (True)."""
        if t.kind != "sFA":
            return False
        self._fail(f"{step} refused: {cmd.describe_error(t.name)}", runtime=True)
        return True

    def _going_on(self, t: Telegram, now: float) -> None:
        """An informative step: note what it says, go on whatever it says."""
        step = _STEPS[self._phase]
        if t.kind == "sFA":
            self._emit(DeviceWarning(f"{step.asks[1]}: {cmd.describe_error(t.name)}; going on"))
        elif t.name in _INFO_NAMES:
            self._read_info(t)
            if t.name == "SCdevicestate" and self._info.get("SCdevicestate", "").startswith("2"):
                self._fail("the unit reports SCdevicestate 2 (error)", runtime=True)
                return
            if t.name == "SCdevicestate" and self._info.get("SCdevicestate", "").startswith("0"):
                self._emit(DeviceWarning("the unit reports SCdevicestate 0 (busy); going on"))
        self._then(step, now)

    def _unanswered_going_on(self, now: float) -> None:
        step = _STEPS[self._phase]
        self._emit(DeviceWarning(f"no reply to {step.asks[0]} {step.asks[1]}; going on"))
        self._then(step, now)

    def _no_ident(self, now: float) -> None:
        tried = "CoLa A and CoLa B" if self.settings.cola == "auto" else f"CoLa {self._dialect}"
        self._fail(f"no answer to sRN DeviceIdent ({tried}): is a SICK CoLa scanner on this port?")

    def _ident_answered(self, t: Telegram, now: float) -> None:
        self._dialect = t.dialect
        if t.kind == "sFA":
            self._emit(DeviceWarning(f"DeviceIdent: {cmd.describe_error(t.name)}"))
        else:
            self._read_info(t)
            model = model_for_ident(self._info.get("DeviceIdent", ""))
            if self.model is None and model is not None:
                self.model = model
        self._go("halt", now)

    # requests of each step (None: skip the step)
    def _request(self, step: _Step) -> bytes | None:
        """The request of ``step``: built by its own method, or, for a step without one,
        the plain telegram its ``asks`` names (read a variable, call a method without
        arguments, or start/end a subscription)."""
        if step.request:
            built: bytes | None = getattr(self, step.request)()
            return built
        return self._plain(step)

    def _plain(self, step: _Step) -> bytes:
        kind, name = step.asks
        if kind == "sRN":
            return cmd.read(self._dialect, name)
        if kind == "sMN":
            return cmd.method(self._dialect, name)
        return cmd.subscribe(self._dialect, name, step.subscribe)

    def _req_login(self) -> bytes | None:
        s = self.settings
        if s.login == "none":
            return None
        level, default = cmd.LEVELS[s.login]
        password = int(s.password, 16) if s.password else default
        return cmd.login(self._dialect, level, password)

    def _req_scancfg(self) -> bytes | None:
        s = self.settings
        if s.scan_frequency is None and s.resolution is None:
            return None
        model = self.model
        if model is None or not model.configurable:
            # the step is skipped; _check_scancfg said why
            return None
        freq = s.scan_frequency if s.scan_frequency is not None else model.frequency
        res = s.resolution if s.resolution is not None else model.resolution
        start, stop = round(model.start * 10000), round(model.stop * 10000)
        return cmd.set_scancfg(self._dialect, freq, res, start, stop)

    def _req_datacfg(self) -> bytes:
        bits = self.model.rssi_bits if self.model else 16
        echoes = self.model.echoes if self.model and self.settings.echo != "first" else 1
        return cmd.set_datacfg(self._dialect, self.settings.intensities, bits == 16, echoes)

    def _req_range(self) -> bytes | None:
        s = self.settings
        if s.min_angle is None and s.max_angle is None:
            return None
        model = self.model
        lo_deg, hi_deg = (model.start, model.stop) if model else (-180.0, 180.0)
        res = (s.resolution or (model.resolution if model else 0.0)) or 0.5
        step = round(res * 10000)
        # Player angle 0 is SICK's 90 deg; the window rounded inwards to whole steps
        first = math.degrees(s.min_angle) + 90.0 if s.min_angle is not None else lo_deg
        last = math.degrees(s.max_angle) + 90.0 if s.max_angle is not None else hi_deg
        base = round(lo_deg * 10000)
        start = base + math.ceil((max(first, lo_deg) * 10000 - base) / step - 1e-9) * step
        stop = base + math.floor((min(last, hi_deg) * 10000 - base) / step + 1e-9) * step
        if start > stop:
            return None
        return cmd.set_output_range(self._dialect, step, start, stop)

    # what each answer means
    def _after_state(self, now: float) -> None:
        s = self.settings
        if (s.scan_frequency is not None or s.resolution is not None) and not self._scancfg_ok():
            return
        self._go("login", now)

    def _scancfg_ok(self) -> bool:
        s, model = self.settings, self.model
        if model is None:
            self._emit(DeviceWarning("no model known: frequency/resolution not set"))
            return True
        freq = s.scan_frequency if s.scan_frequency is not None else model.frequency
        res = s.resolution if s.resolution is not None else model.resolution
        if not model.allows(freq, res):
            offered = ", ".join(f"{f:g} Hz at {r:g} deg" for f, r in model.configs)
            self._fail(f"{model.name} offers {offered}; not {freq:g} Hz at {res:g} deg")
            return False
        return True

    def _login_answered(self, t: Telegram, now: float) -> None:
        if self._refused(t, "SetAccessMode"):
            return
        try:
            ok = t.fields.u(1, "SetAccessMode result")
        except FieldError as exc:
            self._fail(f"unreadable answer to SetAccessMode: {exc}")
            return
        if ok != 1:
            level = cmd.LEVELS[self.settings.login][0]
            self._fail(
                f"the unit refused the password for user level {level} ({self.settings.login})"
                " (sAN SetAccessMode 0)",
                runtime=True,
            )
            return
        self._go("scancfg", now)

    def _scancfg_answered(self, t: Telegram, now: float) -> None:
        if self._refused(t, "mLMPsetscancfg"):
            return
        try:
            status = t.fields.u(1, "mLMPsetscancfg status")
        except FieldError as exc:
            self._fail(f"unreadable answer to mLMPsetscancfg: {exc}")
            return
        if status:
            meaning = cmd.SCANCFG_ERRORS.get(status, "unknown status")
            self._fail(f"mLMPsetscancfg refused: status {status} ({meaning})", runtime=True)
            return
        self._go("datacfg", now)

    def _written(self, t: Telegram, now: float) -> None:
        step = _STEPS[self._phase]
        if self._refused(t, step.asks[1]):
            return
        self._then(step, now)

    def _startmeas_answered(self, t: Telegram, now: float) -> None:
        if self._refused(t, "LMCstartmeas"):
            return
        self._go("run", now)

    def _run_answered(self, t: Telegram, now: float) -> None:
        if self._refused(t, "Run"):
            return
        self._go("poll" if self.settings.mode == "poll" else "stream", now)

    def _stream_answered(self, t: Telegram, now: float) -> None:
        if self._refused(t, "sEN LMDscandata 1"):
            return
        self._phase = "stream"

    def _poll_answered(self, t: Telegram, now: float) -> None:
        if t.kind == "sFA":
            self._emit(Rejected("status", f"sRN LMDscandata: {cmd.describe_error(t.name)}"))
        # a unit answers with the latest scan at once: ask again when the next is due
        rate = self._spec.scan_rate if self._spec is not None else 0.0
        self._phase = "poll"
        self._poll_at = now + (POLL_SHARE / rate if rate > 0 else POLL_IDLE)

    def _unanswered(self, now: float) -> None:
        step = _STEPS[self._phase]
        self._fail(f"no answer to {step.asks[0]} {step.asks[1]}")

    def _stop_answered(self, t: Telegram | None = None, now: float = 0.0) -> None:
        self._phase = "stopped"
        self._emit_stopped()

    def _no_stop_answer(self, now: float) -> None:
        self._emit(DeviceWarning("no answer to sEN LMDscandata 0 after stop; giving up waiting"))
        self._stop_answered()


_INFO_NAMES = frozenset(
    ("DeviceIdent", "SerialNumber", "FirmwareVersion", "SCdevicestate", "LMPscancfg")
)


@dataclass(frozen=True, slots=True)
class _Step:
    """One request of the sequence: what it asks (type, name), the methods its answer and
    its silence run, ``then``: the next step (its phase, or a method to run) where the
    sequence goes on by itself (also when the step is skipped), ``request``: the method
    building a request with arguments (``_req_<phase>``; none: the plain telegram of
    ``asks``, with ``subscribe`` for an ``sEN``), ``tries`` (0: without end) and
    ``patience`` (timeouts of the configured one)."""

    asks: tuple[str, str]
    answered: str
    unanswered: str
    then: str = ""
    request: str = ""
    subscribe: bool = False
    tries: int = ATTEMPTS
    patience: float = 1.0


_ON = "_going_on", "_unanswered_going_on"  # an informative step: go on whatever it says

#: the open sequence, the polling loop and the stop
_STEPS: dict[str, _Step] = {
    "ident": _Step(("sRN", "DeviceIdent"), "_ident_answered", "_no_ident", tries=4),
    "halt": _Step(("sEN", "LMDscandata"), *_ON, "serial"),
    "serial": _Step(("sRN", "SerialNumber"), *_ON, "firmware"),
    "firmware": _Step(("sRN", "FirmwareVersion"), *_ON, "state"),
    "state": _Step(("sRN", "SCdevicestate"), *_ON, "scanread"),
    "scanread": _Step(("sRN", "LMPscancfg"), *_ON, "_after_state", tries=1),
    "login": _Step(
        ("sMN", "SetAccessMode"), "_login_answered", "_unanswered", "scancfg", "_req_login"
    ),
    "scancfg": _Step(
        ("sMN", "mLMPsetscancfg"), "_scancfg_answered", "_unanswered", "datacfg",
        "_req_scancfg", patience=SLOW_TIMEOUT,
    ),
    "datacfg": _Step(("sWN", "LMDscandatacfg"), "_written", "_unanswered", "range", "_req_datacfg"),
    "range": _Step(("sWN", "LMPoutputRange"), "_written", "_unanswered", "startmeas", "_req_range"),
    "startmeas": _Step(("sMN", "LMCstartmeas"), "_startmeas_answered", "_unanswered"),
    "run": _Step(("sMN", "Run"), "_run_answered", "_unanswered", patience=SLOW_TIMEOUT),
    "stream": _Step(("sEN", "LMDscandata"), "_stream_answered", "_unanswered", subscribe=True),
    "poll": _Step(("sRN", "LMDscandata"), "_poll_answered", "_unanswered", tries=0),
    "stopping": _Step(("sEN", "LMDscandata"), "_stop_answered", "_no_stop_answer"),
}  # fmt: skip


def create(settings: ColaSettings | Mapping[str, Any], *, passive: bool) -> ColaAdapter:
    """Build the adapter from its settings (or from values, see ``settings_from``)."""
    if not isinstance(settings, ColaSettings):
        settings = settings_from(settings)
    return ColaAdapter(settings, passive=passive)


def login_levels() -> tuple[str, ...]:
    return ("none", *cmd.LEVELS)
