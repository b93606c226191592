"""The Hokuyo SCIP 2.0 / 1.1 adapter (sans-I/O): open sequence, streaming or polling, clean stop.

Live, it opens the unit whatever state it is in: drain, ``QT`` (hunting the RS-232 rate when
nothing answers; switching a SCIP 1.1 unit to 2.0, else polling it in 1.1), ``VV``/``PP``/
``II``, the ``TM`` clock calibration, then ``MD``/``ME`` streaming or ``GD``/``GE`` polling.
Each step is a row of ``_STEPS``, run as one request on the exchange core
(``devices.exchange``); ``tick(now)`` drives the timeouts. Passive (a replay), it only
decodes. Replies give the same events live and passive for the same bytes and times, so a
replay of a capture gives the live run's frames. docs/hokuyo.md describes the sequence and
the events.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from ranger_driver.devices.adapter import AdapterSettings, PhasedAdapter, Restart
from ranger_driver.devices.events import (
    ClockReading,
    ClockSample,
    DeviceFailure,
    DeviceFrame,
    DeviceInfo,
    DeviceWarning,
    EchoChoice,
    Rejected,
    SensorSpec,
)
from ranger_driver.devices.exchange import BaudHunt, Exchange, Request
from ranger_driver.devices.hokuyo.models import RS232_RATES, lookup
from ranger_driver.devices.hokuyo.scip import (
    BadReply,
    InfoReply,
    PPInfo,
    Reply,
    ReplyEvent,
    ScanReply,
    ScipParser,
    SwitchReply,
    cmd_gd,
    cmd_md,
    cmd_scip1_g,
    cmd_scip1_l,
    cmd_scip1_v,
    cmd_scip2,
    cmd_simple,
    cmd_tm,
    firmware_major,
    parse_ii,
    parse_pp,
    parse_v_params,
)
from ranger_driver.devices.hokuyo.status import describe, is_ok, is_soft
from ranger_driver.devices.options import Check, boolean, positive
from ranger_driver.devices.registry import family

DRAIN_QUIET = 0.15  # s of silence that ends the drain (> 1 URG-04LX revolution + margin)
DRAIN_MAX = 0.6  # s: a running stream never goes quiet; send QT anyway after this
ATTEMPTS = 3  # sends of one command before giving up on it
# RS-232 rates tried, after the requested one, when QT gets no reply; over USB or TCP the
# rate is irrelevant and the first try answers.
HUNT_RATES = RS232_RATES
HUNT_TIMEOUT = 0.35  # s for QT at a hunted rate (one send: a unit answers within a revolution)
TM_SAMPLES = 16  # TM1 round trips of the start-up clock calibration
TM1_TIMEOUT = 0.3  # s for one TM1 answer (in adjust mode a unit answers within ~1 ms)
# Where in its reply delay (a scan cycle: 100 ms on a URG-04LX) a unit samples II TIME is
# not known: taken as no earlier than this long before the request was sent.
II_TIME_EARLY = 0.25
HEALTHY_STAT = (
    "Sensor works well",
    "Stable 000 no error",
    "sensor is working normally",
    "failed to synchronize",
    "detected multiple master sensor",
)

# parameter errors (01-07) and generic command errors (0A-0I): the device refused a request
_REFUSALS = frozenset(("01", "02", "03", "04", "05", "06", "07")) | frozenset(
    "0" + c for c in "ABCDEFGHI"
)
_NOT_A_REPLY = frozenset(("garbage", "overflow"))
#: %ST codes (scip.md 5.15)
LASER_STATES = {
    "000": "standby", "001": "booting", "002": "time adjust", "003": "single scan",
    "004": "multi scan", "005": "sleep", "006": "waking", "900": "error detected",
}  # fmt: skip
_SCAN_COMMANDS = frozenset(("GD", "GS", "GE", "MD", "MS", "ME", "G", "HD", "HE", "ND", "NE"))
_SCIP2_SCAN_REQUESTS = frozenset(c.encode() for c in _SCAN_COMMANDS if len(c) == 2)
#: command, start step, end step and cluster count: the echo's part that must equal the request
_SCAN_PARAMS = 12
#: phases in which a scan reply goes to the request in flight (the exchange core judges it)
_SCAN_ANSWERS = frozenset({"stopping", "switch"})
#: the phases in which ``_step`` does something with a scan reply: those, and the two in
#: which one moves the sequence on by itself (``_step_scan``)
_SCAN_STEP_PHASES = _SCAN_ANSWERS | {"ack", "poll"}

_PHASE_STATE = {
    "idle": "opening",
    "stream": "streaming",
    "poll": "streaming",
    "stopping": "stopping",
    "stopped": "stopped",
    "failed": "failed",
}


@dataclass(frozen=True, slots=True)
class HokuyoSettings(AdapterSettings):
    """The adapter's options (see ``settings_from`` for the keys)."""

    model: str | None = None
    intensities: bool = False
    min_angle: float | None = None
    max_angle: float | None = None
    cluster: int = 1
    skip: int = 0
    mode: str = "stream"
    timeout: float = 1.0
    reset: bool = False
    baud: int | None = None
    hunt: bool = True
    calibrate: bool = True
    #: not ``first``: multi-echo scans (ND/NE, HD/HE polled); the assembler selects
    echo: EchoChoice = "first"

    def __post_init__(self) -> None:
        for key in ("min_angle", "max_angle"):
            value = getattr(self, key)
            if value is not None and not -math.pi <= value <= math.pi:
                raise ValueError(
                    f"hokuyo setting {key!r}: expected radians in -pi..pi, got {value}"
                )
        lo, hi = self.min_angle, self.max_angle
        if lo is not None and hi is not None and lo > hi:
            raise ValueError("hokuyo settings: min_angle is greater than max_angle")
        if self.model is not None and lookup(self.model) is None:
            raise ValueError(f"hokuyo setting 'model': unknown model {self.model!r}")

    def restarted(self, restart: Restart) -> HokuyoSettings:
        # the link's rate is known: stay at it, do not hunt for another
        return replace(
            self, hunt=False, baud=restart.baud or self.baud, reset=self.reset or restart.reset
        )


#: options set by the program rather than the configuration (the runner, tests)
_OPTIONS: dict[str, Check] = {"timeout": positive, "reset": boolean, "hunt": boolean}


def settings_from(values: Mapping[str, Any]) -> HokuyoSettings:
    """Settings from values. Keys (all optional): ``model`` (fallback table name),
    ``intensities``, ``min_angle``/``max_angle`` (radians; None = whole AMIN..AMAX),
    ``cluster`` (1..99), ``skip`` (0..9), ``mode`` (``stream`` MD/ME, or ``poll`` GD/GE),
    ``timeout`` (s per reply, default 1.0), ``reset`` (send RS while opening), ``baud``,
    ``hunt`` (hunt the RS-232 rate, default True), ``calibrate`` (TM clock calibration,
    default True), ``echo`` (``first``: MD/ME as a single-echo unit; else the multi-echo
    ND/NE, HD/HE polled, NE/HE for ``strongest``). Other keys are ignored; a bad value raises ValueError naming the key."""
    checks = {**family("hokuyo").checks(), **_OPTIONS}
    return HokuyoSettings.build(values, checks, "hokuyo setting")


def step_range(pp: PPInfo, min_angle: float | None, max_angle: float | None) -> tuple[int, int]:
    """First and last step for an angle window, rounded inwards (the scan stays inside the
    requested angles) and clipped to AMIN..AMAX. angle(step) = (step - AFRT) * 2pi / ARES."""
    per_rad = pp.ares / (2 * math.pi)
    first, last = pp.amin, pp.amax
    if min_angle is not None:
        first = max(first, math.ceil(pp.afrt + min_angle * per_rad - 1e-9))
    if max_angle is not None:
        last = min(last, math.floor(pp.afrt + max_angle * per_rad + 1e-9))
    return first, last


def _short_model(text: str) -> str:
    return text.split("(")[0].strip() or text.strip()


class HokuyoAdapter(PhasedAdapter):
    """SCIP 1.1 / 2.0 scanners (URG, UTM, UST, UXM series). See the module docstring."""

    name = "hokuyo"

    def __init__(self, settings: HokuyoSettings, *, passive: bool = False) -> None:
        super().__init__(passive=passive)
        self.settings = settings
        self.parser = ScipParser()
        # what the scan reply being received still needs: its echo gives its size (the
        # parser's own method, a call less on every read)
        self.bytes_needed = self.parser.still_needed  # type: ignore[method-assign]
        self._phase = "idle"  # a key of _STEPS while a request is in flight
        self._exchange: Exchange[ReplyEvent] = Exchange(self._send)
        self._drain_start = 0.0
        self._last_rx = 0.0
        # reply-driven knowledge
        self._pp: PPInfo | None = None  # from a PP reply
        self._v_pp: PPInfo | None = None  # from a SCIP 1.1 V FIRM line
        self._product = ""  # VV/V PROD
        self._spec: SensorSpec | None = None  # last SensorSpec emitted
        self._frames = 0
        self.unplaced_scans = 0  # scans dropped because nothing said how to interpret them
        # live decisions
        self._scip1 = False
        self._kind = ""  # scan command in use
        self._scan_cmd = b""
        self._stream_seen = False  # scans arrived while draining: a stream is running
        # bit-rate hunting: the runner sets the port to ``wanted_baud`` whenever it changes
        self._hunt = BaudHunt(settings.baud or 115200, HUNT_RATES)
        self.wanted_baud: int | None = None
        self._hunt_reported = False
        # TM calibration: send times of TM1 requests not answered yet (both modes), TM1
        # answers of the burst, whether TM0 put the unit into adjust mode (live)
        self._tm1_sent: deque[float] = deque()
        self._ii_sent: deque[float] = deque(maxlen=8)  # send times of II requests
        #: the parameters (command, start, end, cluster) of the last scan request sent
        self._scan_sent: bytes | None = None
        self._tm_answers = 0
        self._tm_adjust = False
        self._tm0_status = ""

    # --- Adapter interface ---------------------------------------------------------------
    @property
    def state(self) -> str:
        if self.passive and self._phase not in ("stopped",):
            return "streaming" if self._frames else "opening"
        return _PHASE_STATE.get(self._phase, "opening")

    @property
    def scan_params(self) -> PPInfo | None:
        """The parameters scans are interpreted with (PP, else SCIP 1.1 V, else the table)."""
        if self._pp is not None:
            return self._pp
        if self._v_pp is not None:
            return self._v_pp
        model = lookup(self.settings.model) or lookup(self._product)
        return model.pp if model is not None else None

    def start(self, now: float) -> None:
        self._drain_start = self._last_rx = now
        if self.passive:
            self._phase = "passive"
            return
        self._phase = "drain"
        self.wanted_baud = self._hunt.current

    def receive_data(self, data: bytes, now: float) -> None:
        self._last_rx = now
        for ev in self.parser.feed(data):
            if type(ev) is ScanReply:  # (what _on_reply does with one, a call less per scan)
                scan = True
                self._on_scan(ev, now)
            else:
                scan = False
                self._on_reply(ev, now)
            if not self.passive:
                phase = self._phase
                if phase == "drain" and scan:
                    self._stream_seen = True
                # a scan moves the sequence on only in these phases (see _step)
                if not scan or phase in _SCAN_STEP_PHASES:
                    self._step(ev, now)
        self._check_time(now)

    def tick(self, now: float) -> None:
        self._check_time(now)

    def next_deadline(self) -> float | None:
        """When ``tick`` next has something to do (None: only replies matter now)."""
        if self.passive:
            return None
        if self._phase == "drain":
            return min(self._last_rx + DRAIN_QUIET, self._drain_start + DRAIN_MAX)
        return self._exchange.next_deadline()

    def sent(self, data: bytes, t: float) -> None:
        """Note when TM1 requests left, to pair each TM1 answer with its request.

        A TM0 or TM2 ends a burst: an answer still outstanding is not paired (it would be
        paired with a later request, whose send time is no bound on it).
        """
        for line in data.replace(b"\r", b"\n").split(b"\n"):
            if line[:2] in _SCIP2_SCAN_REQUESTS and len(line) >= _SCAN_PARAMS:
                self._scan_sent = line[:_SCAN_PARAMS]
            if line.startswith(b"II"):
                self._ii_sent.append(t)
            if line.startswith(b"TM1"):
                self._tm1_sent.append(t)
            elif line.startswith((b"TM0", b"TM2")):
                self._tm1_sent.clear()

    def _send_stop(self, now: float) -> None:
        self._go("stopping", cmd_simple("QT"), now)

    # --- reply-driven part (same in live and passive mode) -------------------------------
    def _on_reply(self, ev: ReplyEvent, now: float) -> None:
        if isinstance(ev, ScanReply):
            self._on_scan(ev, now)
        elif isinstance(ev, BadReply):
            self._emit(Rejected(ev.reason, ev.detail, ev.offset))
        elif isinstance(ev, InfoReply):
            self._on_info(ev)
        elif isinstance(ev, Reply):
            if ev.command in _SCAN_COMMANDS and not ev.scip1 and not is_ok(ev.status):
                if ev.status in _REFUSALS:  # the request was refused: no scan was lost
                    if ev.command[0] not in "HN" or self.passive:  # (live: _single_echo)
                        self._emit(DeviceWarning(describe(ev.command, ev.status)))
                else:  # laser off, hardware trouble, unstable: a scan that did not come
                    self._emit(Rejected("status", describe(ev.command, ev.status), ev.offset))
            elif ev.command == "G" and ev.scip1 and ev.status != "0":
                self._emit(Rejected("status", f"G status {ev.status}", ev.offset))
            elif not ev.scip1 and is_soft(ev.command, ev.status):
                self._emit(DeviceWarning(describe(ev.command, ev.status)))
            if ev.command == "TM" and not ev.scip1 and ev.params.startswith("1"):
                self._on_tm1(ev, now)
            if self.passive and ev.command == "QT" and self._frames and self._phase != "stopped":
                self._phase = "stopped"
                self._emit_stopped()

    def _on_info(self, ev: InfoReply) -> None:
        if ev.scip1:  # SCIP 1.1 V
            self._product = ev.fields.get("PROD", self._product)
            self._v_pp = parse_v_params(ev.fields)
            self._emit(DeviceInfo(dict(ev.fields), kind="version"))
            return
        if ev.command == "II" and self._ii_sent:
            # the clock as II reports it, placed by its request's send time: after a reopen
            # it shows a unit that lost power (counting from 0 again) with calibration off too
            t_sent = self._ii_sent.popleft()
            time = parse_ii(ev.fields).time if is_ok(ev.status) else None
            if time is not None:
                self._emit(ClockReading(time, t_sent - II_TIME_EARLY))
        if not is_ok(ev.status):
            return
        if ev.command == "VV":
            self._product = ev.fields.get("PROD", self._product)
            self._emit(DeviceInfo(dict(ev.fields), kind="version"))
        elif ev.command == "II":
            self._emit(DeviceInfo(dict(ev.fields), kind="status"))
        elif ev.command == "PP":
            self._emit(DeviceInfo(dict(ev.fields), kind="parameters"))
            try:
                pp = parse_pp(ev.fields)
            except ValueError as exc:
                self._emit(Rejected("pp", str(exc), ev.offset))
                return
            self._pp = pp
            self._emit_spec(self._make_spec(pp, "PP"))

    def _on_tm1(self, ev: Reply, now: float) -> None:
        # FIFO: a TM1 answer belongs to the oldest request not answered yet; paired with an
        # older one after a lost answer it is still bounded (only more loosely)
        if not self._tm1_sent:
            return
        t_sent = self._tm1_sent.popleft()
        if is_ok(ev.status) and ev.timestamp is not None and t_sent <= now:
            model = lookup(self.settings.model) or lookup(self._product)
            on_tick = model is not None and model.tm1_on_tick
            self._emit(ClockSample(ev.timestamp, t_sent, now, on_tick=on_tick))

    def _make_spec(self, pp: PPInfo, source: str) -> SensorSpec:
        name = _short_model(pp.model) or _short_model(
            self._product.split()[-1] if self._product else ""
        )
        return SensorSpec(
            model=name or "Hokuyo",
            unit=0.001,
            min_value=pp.dmin,
            max_value=pp.dmax,
            range_res=0.001,
            steps_per_rev=pp.ares,
            front_step=pp.afrt,
            first_step=pp.amin,
            last_step=pp.amax,
            scan_rate=pp.scan_rpm / 60.0,
            extra={"source": source, "MODL": pp.model},
        )

    def _emit_spec(self, spec: SensorSpec) -> None:
        # ``extra`` only says where the values came from; same values, no new spec
        if self._spec is None or replace(spec, extra={}) != replace(self._spec, extra={}):
            self._spec = spec
            self._emit(spec)

    def _on_scan(self, ev: ScanReply, now: float) -> None:
        sent = self._scan_sent
        if sent is not None and ev.echo[:2] == sent[:2] and ev.echo[:_SCAN_PARAMS] != sent:
            # The echo line carries no checksum: a flipped digit of its step range or cluster
            # count can leave the reply self-consistent (a one-step scan), and the values
            # would then be placed at the wrong angles. The request we sent is the truth.
            self._emit(
                Rejected(
                    "echo",
                    f"scan echo {ev.echo[:_SCAN_PARAMS].decode('latin-1')!r} differs from"
                    f" the request {sent.decode('latin-1')!r}",
                    ev.offset,
                )
            )
            return
        if self._spec is None:
            if self._v_pp is not None:
                self._emit_spec(self._make_spec(self._v_pp, "V"))
            else:
                model = lookup(self.settings.model) or lookup(self._product)
                if model is None:
                    # typically a stream another client left running, seen while draining:
                    # expected, so one warning rather than a "bad reply" per scan
                    self.unplaced_scans += 1
                    # while draining, a running stream is expected (our own, after a
                    # restart or a reconnect): no warning then
                    if self.unplaced_scans == 1 and self._phase not in ("drain", "qt"):
                        self._emit(
                            DeviceWarning(
                                f"{ev.command} scan data before any PP reply and no model "
                                "setting to interpret it with: dropped (a stream left running?)"
                            )
                        )
                    return
                self._emit_spec(self._make_spec(replace(model.pp, model=model.name), "table"))
        self._frames += 1
        intensities = ev.intensities
        if ev.echoes is not None and not self.settings.intensities:
            intensities = None  # NE/HE taken for ``strongest``: its intensities rank echoes
        self._emit(
            DeviceFrame(
                values=ev.ranges,
                intensities=intensities,
                arrival=now,
                device_time=ev.timestamp,
                first_step=ev.start,
                cluster=max(ev.cluster, 1),
                skip=ev.skip or 0,
                echoes=ev.echoes,
                echo_intensities=ev.echo_intensities,
            )
        )

    # --- live open sequence: the steps in ``_STEPS``, one request each ----------------------
    def _go(
        self,
        phase: str,
        data: bytes,
        now: float,
        *,
        expect: str | None = None,
        timeout: float | None = None,
        tries: int | None = None,
    ) -> None:
        """Enter ``phase`` (a key of ``_STEPS``) by sending ``data``."""
        step = _STEPS[phase]
        expect = expect or step.expect
        assert expect is not None, f"{phase}: a step without its own echo is told what to expect"
        self._phase = phase
        self._exchange.ask(
            Request(
                data,
                step.matcher(expect),
                getattr(self, step.answered),
                getattr(self, step.unanswered),
                self.settings.timeout if timeout is None else timeout,
                step.tries if tries is None else tries,
                expect,
                on_resend=self._on_resend,
            ),
            now,
        )

    def _on_resend(self, req: Request[ReplyEvent], now: float) -> None:
        # a poll is resent without end (the watchdog judges a stalled device): warn once
        if req.sends == 1 or self._phase != "poll":
            self._emit(DeviceWarning(f"no reply to {req.what} within {req.timeout:.3g} s; resent"))

    def _fail(self, message: str) -> None:
        self._phase = "failed"
        self._exchange.cancel()
        self._emit(DeviceFailure(message))

    def _check_time(self, now: float) -> None:
        if self.passive:
            return
        if self._phase == "drain":
            # a running stream never goes quiet: stop it at once instead of waiting DRAIN_MAX
            if (
                self._stream_seen
                or now - self._last_rx >= DRAIN_QUIET
                or now - self._drain_start >= DRAIN_MAX
            ):
                hunting = self._hunt.hunting
                # one short try per hunted rate
                self._go(
                    "qt",
                    cmd_simple("QT"),
                    now,
                    timeout=HUNT_TIMEOUT if hunting else None,
                    tries=1 if hunting else None,
                )
            return
        self._exchange.check(now)

    def _step(self, ev: ReplyEvent, now: float) -> None:
        """Advance the open sequence / polling loop on a reply."""
        phase = self._phase
        if phase in ("drain", "idle", "failed", "stopped"):
            return
        if isinstance(ev, ScanReply) and phase not in _SCAN_ANSWERS:
            self._step_scan(ev, now)
        elif phase == "poll" and isinstance(ev, BadReply) and ev.reason not in _NOT_A_REPLY:
            self._poll(now)  # our scan reply arrived damaged: the device is free, ask again
        else:
            self._exchange.offer(ev, now)

    # QT, and what its answer says about the unit
    def _qt_answered(self, ev: Reply, now: float) -> None:
        if ev.scip1 and ev.status == "E":
            self._go("switch", cmd_scip2(), now)
        elif ev.status == "0E":
            self._go("tm2", cmd_tm(2), now)
        else:
            if not is_ok(ev.status) and not is_soft("QT", ev.status):
                self._emit(DeviceWarning(describe("QT", ev.status) + "; going on"))
            self._after_qt(now)

    def _qt_unanswered(self, now: float) -> None:
        if self.settings.hunt and (rate := self._hunt.advance()) is not None:
            self.wanted_baud = rate
            self._phase = "drain"
            self._drain_start = self._last_rx = now
            return
        self._no_scip_reply(now)

    def _no_scip_reply(self, now: float) -> None:
        tried = ", ".join(str(r) for r in self._hunt.tried())
        self._fail(f"no SCIP reply to QT (tried {tried} bit/s): is a Hokuyo scanner on this port?")

    def _tm2_answered(self, ev: Reply, now: float) -> None:
        self._go("qt", cmd_simple("QT"), now)

    def _switch_answered(self, ev: SwitchReply, now: float) -> None:
        if ev.ok:
            self._after_qt(now)
        else:
            self._emit(DeviceWarning(f"SCIP2.0 refused (status {ev.status}); using SCIP 1.1"))
            self._go("v", cmd_scip1_v(), now)

    def _switch_unanswered(self, now: float) -> None:
        self._emit(DeviceWarning("no reply to SCIP2.0; trying SCIP 1.1"))
        self._go("v", cmd_scip1_v(), now)

    def _v_answered(self, ev: Reply | InfoReply, now: float) -> None:
        if isinstance(ev, InfoReply):
            self._scip1_start(ev, now)
        else:
            self._fail(f"SCIP 1.1 V refused (status {ev.status})")

    def _v_unanswered(self, now: float) -> None:
        self._fail("no reply to SCIP 1.1 V")

    def _after_qt(self, now: float) -> None:
        if self._hunt.hunting and not self._hunt_reported:
            self._hunt_reported = True
            self._emit(
                DeviceWarning(
                    f"the scanner answered at {self.wanted_baud} bit/s, not {self._hunt.order[0]}"
                    " (staying at that rate)"
                )
            )
        if self.settings.reset:
            self._go("rs", cmd_simple("RS"), now)
        else:
            self._send_vv(now)

    # RS, VV, PP, II: informative; whatever they answer (or not), the sequence goes on
    def _answered_going_on(self, ev: Reply | InfoReply, now: float) -> None:
        if not is_ok(ev.status):
            self._emit(DeviceWarning(describe(ev.command, ev.status)))
        getattr(self, _STEPS[self._phase].then)(now)

    def _unanswered_going_on(self, now: float) -> None:
        step = _STEPS[self._phase]
        self._emit(DeviceWarning(f"no reply to {step.expect}; going on"))
        getattr(self, step.then)(now)

    def _send_vv(self, now: float) -> None:
        self._go("vv", cmd_simple("VV"), now)

    def _send_pp(self, now: float) -> None:
        self._go("pp", cmd_simple("PP"), now)

    def _pp_answered(self, ev: Reply | InfoReply, now: float) -> None:
        self._after_pp(now)

    def _after_pp(self, now: float) -> None:
        if self._pp is None:
            params = self.scan_params
            if params is None:
                self._fail("no usable PP reply and no known model to fall back on")
                return
            self._emit(DeviceWarning("no usable PP reply; using the built-in model table"))
        self._go("ii", cmd_simple("II"), now)

    def _ii_answered(self, ev: Reply | InfoReply, now: float) -> None:
        if isinstance(ev, InfoReply) and is_ok(ev.status):
            stat = parse_ii(ev.fields).status
            if stat and not any(stat.startswith(h) for h in HEALTHY_STAT):
                self._emit(DeviceWarning(f"II reports STAT {stat!r}"))
        model = lookup(self._product)
        if model is not None and model.state_commands:  # UST: the laser state, for `info`
            self._go("st", b"%ST\n", now)
            return
        self._calibrate(now)

    def _st_answered(self, ev: Reply | InfoReply, now: float) -> None:
        if isinstance(ev, Reply) and is_ok(ev.status) and ev.lines:
            code = ev.lines[0].decode("latin-1")
            meaning = LASER_STATES.get(code, "unstable" if code.startswith("1") else "?")
            self._emit(DeviceInfo({"%ST": f"{code} {meaning}"}, kind="state"))
        self._calibrate(now)

    # --- TM calibration (live): TM0, TM_SAMPLES x TM1, TM2 ------------------------------------
    def _tm_command(self, code: int, now: float) -> None:
        # one send each: calibration is optional, never worth a retry
        timeout = min(self.settings.timeout, TM1_TIMEOUT) if code == 1 else None
        self._go(f"cal{code}", cmd_tm(code), now, timeout=timeout)

    def _calibrate(self, now: float) -> None:
        """Measure the device clock against host time before scanning (setting ``calibrate``).

        Each TM1 answer becomes a ``ClockSample`` (paired in ``_on_tm1``, in passive mode
        too). A refused TM0 still tries TM1 (UST and UTM-30LX-EW answer it outside adjust
        mode); whatever fails, one warning and the scans start as they would without.
        """
        if not self.settings.calibrate:
            self._begin(now)
            return
        self._tm_answers = 0
        self._tm_adjust = False
        self._tm0_status = ""
        self._tm_command(0, now)

    def _tm0_answered(self, ev: Reply, now: float) -> None:
        # 02: already in adjust mode, as good as entering it
        self._tm_adjust = is_ok(ev.status) or ev.status == "02"
        if not self._tm_adjust:
            self._tm0_status = ev.status
        self._tm_command(1, now)

    def _tm0_unanswered(self, now: float) -> None:
        # the answer may be what was lost: leave adjust mode in case the unit entered it
        self._emit(DeviceWarning("no reply to TM0: no clock calibration"))
        self._tm_command(2, now)

    def _tm1_answered(self, ev: Reply, now: float) -> None:
        if is_ok(ev.status) and isinstance(ev, Reply) and ev.timestamp is not None:
            self._tm_answers += 1
            if self._tm_answers < TM_SAMPLES:
                self._tm_command(1, now)
                return
        elif not self._tm_answers:
            refused = describe("TM", ev.status)
            if self._tm0_status:
                refused = f"{describe('TM', self._tm0_status)}, then {refused}"
            self._emit(DeviceWarning(f"no clock calibration: {refused}"))
        self._calibrated(now)

    def _tm1_unanswered(self, now: float) -> None:
        wait = min(self.settings.timeout, TM1_TIMEOUT)
        self._emit(
            DeviceWarning(
                f"no reply to TM1 within {wait:.3g} s: clock calibration "
                + ("stopped" if self._tm_answers else "skipped")
            )
        )
        self._calibrated(now)

    def _calibrated(self, now: float) -> None:
        if self._tm_adjust:
            self._tm_command(2, now)
        else:
            self._begin(now)

    def _tm2_done(self, ev: Reply, now: float) -> None:
        self._begin(now)

    def _tm2_unanswered(self, now: float) -> None:
        self._emit(DeviceWarning("no reply to TM2; going on"))
        self._begin(now)

    # --- scanning: MD/ME stream, or BM then GD/GE (SCIP 1.1: G) one scan at a time ----------
    def _window(self) -> tuple[int, int] | None:
        params = self.scan_params
        if params is None:
            self._fail("no scan parameters (PP, V or model table)")
            return None
        first, last = step_range(params, self.settings.min_angle, self.settings.max_angle)
        if first > last:
            self._fail(
                f"angle window {self.settings.min_angle}..{self.settings.max_angle} rad selects "
                f"no step inside {params.amin}..{params.amax}"
            )
            return None
        return first, last

    def _begin(self, now: float) -> None:
        window = self._window()
        if window is None:
            return
        first, last = window
        s = self.settings
        # the multi-echo forms (ND/NE, HD/HE) unless the first echo is all that is wanted;
        # ``strongest`` ranks echoes by their intensities (NE/HE)
        multi = s.echo != "first"
        data = "E" if s.intensities or (multi and s.echo == "strongest") else "D"
        if s.mode == "stream":
            self._kind = ("N" if multi else "M") + data
            self._scan_cmd = cmd_md(first, last, s.cluster, s.skip, 0, kind=self._kind)
            self._go("ack", self._scan_cmd, now, expect=self._kind)
        else:
            self._kind = ("H" if multi else "G") + data
            self._scan_cmd = cmd_gd(first, last, s.cluster, kind=self._kind)
            self._go("bm", cmd_simple("BM"), now)

    def _single_echo(self, status: str) -> None:
        """The unit refused the multi-echo scan (a single-echo unit answers 0E, command not
        defined): go on with its single-echo form, echo 1 of every step."""
        single = ("M" if self._kind[0] == "N" else "G") + self._kind[1]
        self._emit(
            DeviceWarning(
                f"{self._kind} refused ({describe(self._kind, status)}): the scanner gives one"
                f" echo a step; scanning {single} (--echo {self.settings.echo} sees echo 1)"
            )
        )
        self._kind = single
        self._scan_cmd = single.encode() + self._scan_cmd[2:]

    def _streaming(self) -> None:
        self._phase = "stream"
        self._exchange.cancel()

    def _ack_answered(self, ev: Reply | InfoReply, now: float) -> None:
        status = ev.status
        if is_ok(status):
            self._streaming()
        elif self._kind[0] == "N":
            self._single_echo(status)
            self._go("ack", self._scan_cmd, now, expect=self._kind)
        elif self._kind == "ME":
            self._emit(
                DeviceWarning(
                    f"ME refused ({describe('ME', status)}); streaming without intensities"
                )
            )
            self._kind = "MD"
            self._scan_cmd = b"MD" + self._scan_cmd[2:]
            self._go("ack", self._scan_cmd, now, expect="MD")
        else:
            self._fail(f"scanner refused to stream: {describe(self._kind, status)}")

    def _scan_unanswered(self, now: float) -> None:
        self._fail(
            f"no reply to {_STEPS[self._phase].expect or self._kind}: the scanner does not answer scan requests"
        )

    def _bm_answered(self, ev: Reply, now: float) -> None:
        if is_ok(ev.status) or is_soft("BM", ev.status):
            self._poll(now)
        else:
            self._fail(f"laser cannot be switched on: {describe('BM', ev.status)}")

    def _poll(self, now: float) -> None:
        # A scan reply comes within about two revolutions; waiting the full timeout for one
        # that noise made unrecognisable would cost many scans.
        params = self.scan_params
        wait = self.settings.timeout
        if params is not None and params.scan_rpm > 0:
            wait = min(wait, max(0.1, 4 * 60.0 / params.scan_rpm))
        self._go("poll", self._scan_cmd, now, expect=self._kind, timeout=wait)

    def _poll_answered(self, ev: Reply | InfoReply, now: float) -> None:
        if self._kind == "G" and ev.status == "2":  # SCIP 1.1 laser off: L1, poll again
            self._go("l1", cmd_scip1_l(True), now)
        elif ev.status == "10":  # laser went off: BM, then poll again
            self._go("bm", cmd_simple("BM"), now)
        elif self._kind[0] == "H" and ev.status in _REFUSALS:
            self._single_echo(ev.status)
            self._poll(now)
        else:
            self._poll(now)  # the error was reported as Rejected; ask again

    def _l1_answered(self, ev: Reply, now: float) -> None:
        self._poll(now)

    def _step_scan(self, ev: ScanReply, now: float) -> None:
        if self._phase == "ack" and ev.command == self._kind:
            self._streaming()  # the acknowledgement was lost; the stream runs anyway
        elif self._phase == "poll" and ev.command == self._kind:
            self._poll(now)

    def _scip1_start(self, ev: InfoReply, now: float) -> None:
        major = firmware_major(ev.fields.get("FIRM", ""))
        self._emit(
            DeviceWarning(
                f"scanner stays in SCIP 1.1 (firmware {ev.fields.get('FIRM', '?')}); "
                "polling with G, 2-character ranges (max 4095 mm)"
                + ("" if major is None or major >= 3 else ", no SCIP 2.0 on firmware < 3")
            )
        )
        self._scip1 = True
        window = self._window()
        if window is None:
            return
        first, last = window
        if last > 999:
            self._fail(f"SCIP 1.1 cannot address step {last}")
            return
        self._kind = "G"
        self._scan_cmd = cmd_scip1_g(first, last, min(self.settings.cluster, 99))
        self._poll(now)

    # --- stopping -------------------------------------------------------------------------
    def _qt_echo(self, ev: Reply, now: float) -> None:
        self._phase = "stopped"
        self._emit_stopped()

    def _no_qt_echo(self, now: float) -> None:
        self._emit(DeviceWarning("no QT echo after stop; giving up waiting"))
        self._phase = "stopped"
        self._emit_stopped()


def _echo_of(expect: str) -> Callable[[ReplyEvent], bool]:
    """Matches the reply (or info reply) to the command ``expect``."""
    return lambda ev: isinstance(ev, (Reply, InfoReply)) and ev.command == expect


def _tm_echo(code: str) -> Callable[[str], Callable[[ReplyEvent], bool]]:
    """Matches the answer to ``TM<code>``."""
    return lambda expect: (
        lambda ev: (
            isinstance(ev, (Reply, InfoReply))
            and ev.command == "TM"
            and getattr(ev, "params", "").startswith(code)
        )
    )


def _switch_reply(expect: str) -> Callable[[ReplyEvent], bool]:
    return lambda ev: isinstance(ev, SwitchReply)


@dataclass(frozen=True, slots=True)
class _Step:
    """One step of the open sequence: its request's answer, and where each outcome leads.

    ``answered(ev, now)`` runs on the answer, ``unanswered(now)`` after the last try went
    unanswered (method names of ``HokuyoAdapter``); ``then`` is the next step of an
    informative command that the sequence goes on from either way.
    """

    expect: str | None  # command whose echo answers the step (None: the scan command in use)
    answered: str
    unanswered: str
    tries: int = ATTEMPTS  # sends in all (0: without end)
    then: str = ""
    matcher: Callable[[str], Callable[[ReplyEvent], bool]] = _echo_of


#: the open sequence, polling and the stop, as h11 writes its state machines: a table
_STEPS: dict[str, _Step] = {
    "qt": _Step("QT", "_qt_answered", "_qt_unanswered"),
    "tm2": _Step("TM", "_tm2_answered", "_no_scip_reply"),
    "switch": _Step("SCIP2.0", "_switch_answered", "_switch_unanswered", 1, matcher=_switch_reply),
    "v": _Step("V", "_v_answered", "_v_unanswered"),
    "rs": _Step("RS", "_answered_going_on", "_unanswered_going_on", then="_send_vv"),
    "vv": _Step("VV", "_answered_going_on", "_unanswered_going_on", then="_send_pp"),
    "pp": _Step("PP", "_pp_answered", "_after_pp"),
    "ii": _Step("II", "_ii_answered", "_unanswered_going_on", then="_calibrate"),
    "st": _Step("%ST", "_st_answered", "_unanswered_going_on", 1, then="_calibrate"),
    "cal0": _Step("TM", "_tm0_answered", "_tm0_unanswered", 1, matcher=_tm_echo("0")),
    "cal1": _Step("TM", "_tm1_answered", "_tm1_unanswered", 1, matcher=_tm_echo("1")),
    "cal2": _Step("TM", "_tm2_done", "_tm2_unanswered", 1, matcher=_tm_echo("2")),
    "ack": _Step(None, "_ack_answered", "_scan_unanswered"),
    "bm": _Step("BM", "_bm_answered", "_scan_unanswered"),
    "poll": _Step(None, "_poll_answered", "_scan_unanswered", 0),
    "l1": _Step("L", "_l1_answered", "_scan_unanswered"),
    "stopping": _Step("QT", "_qt_echo", "_no_qt_echo"),
}


def create(settings: HokuyoSettings | Mapping[str, Any], *, passive: bool) -> HokuyoAdapter:
    """Build the adapter from its settings (or from values, see ``settings_from``)."""
    if not isinstance(settings, HokuyoSettings):
        settings = settings_from(settings)
    return HokuyoAdapter(settings, passive=passive)
