"""Shared core of the streaming rotating-lidar adapters (LDROBOT, LDS-01, XV-11): sans-I/O.

Framing. These lidars stream fixed-size packets that start with a sync byte, carry a
checksum and nothing else marks their ends. :class:`PacketFramer` finds them without a
per-byte loop: from a sync byte it checks the headers of every whole packet at the packet
stride on the bytes themselves (strided slices and ``translate``), takes that run as one
numpy array, checks the checksums in one go, and accepts the run up to the first bad
packet. A packet that fails its check is counted once (reason ``checksum``) and the
search restarts one byte after its start, so the stream is back in step within one packet
(candidates inside the bad packet that also fail are part of that resync and not counted
again). Bytes that start no packet are counted once per stretch (``sync``), unless the
family claims them (the XV-11 boot banner). Packets of another kind (LDROBOT health
packets) go to the family's ``other`` hook.

Speed. A live read brings 50 ms of data, a dozen packets or so: there, each numpy call
costs more than the work it does, so the families decode with few of them (one word view
of the rows, one conversion, lookup tables built once, read-only angle slices for
consecutive packets) instead of shuffling bytes.

Adapter. :class:`SpinningAdapter` is the Adapter the three families share: it announces
the model (``SensorSpec``, ``DeviceInfo``), queues the family's start command (if the model
takes one), turns each run of good packets into one ``SampleBatch`` (the family's
``decode``), and fails with a message naming the bit rate when no valid packet came within
``NO_DATA_TIMEOUT`` seconds. ``wire_delay`` of a batch: the bytes from the start of its last
packet to the end of the chunk at the bit rate, plus the samples after the first at the
sample period (the device sends a packet once its last sample is measured).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ranger_driver.devices.adapter import Adapter, AdapterSettings
from ranger_driver.devices.events import (
    DeviceFailure,
    DeviceInfo,
    Rejected,
    SampleBatch,
    SensorSpec,
)

#: seconds without a single valid packet after the start before the adapter gives up
NO_DATA_TIMEOUT = 3.0
#: reads shorter than this (a live read: 50 ms of data is a few hundred bytes) may be held
#: until a turn ends in them; a replay's blocks are framed as they come
HOLD_BELOW = 8192


@dataclass(frozen=True)
class LidarModel:
    """What a model's datasheet says: link, rate, range; and whether it takes commands."""

    name: str
    baud: int
    sample_rate: float  # samples per second
    scan_rate: float  # revolutions per second at the default speed
    min_mm: int
    max_mm: int
    commands: bool = False  # start/stop commands on the data line
    aliases: tuple[str, ...] = ()
    notes: str = ""

    @property
    def samples_per_rev(self) -> float:
        return self.sample_rate / self.scan_rate


def find_model(models: dict[str, LidarModel], name: str | None, family: str) -> LidarModel:
    """The model called ``name`` (case-insensitive, aliases too); ValueError lists them."""
    if name is None:
        return next(iter(models.values()))
    key = name.strip().upper()
    for model in models.values():
        if key == model.name.upper() or key in (a.upper() for a in model.aliases):
            return model
    known = ", ".join(models)
    raise ValueError(f"unknown {family} model {name!r} (known: {known})")


class Decoded(NamedTuple):
    """Samples of a run of packets: angles (deg, clockwise), raw values, quality, validity
    (None: value > 0), seconds per sample, revolutions per second (0: not reported), the
    device clock of the first packet (None: no clock)."""

    angles: np.ndarray
    values: np.ndarray
    quality: np.ndarray
    valid: np.ndarray | None
    period: float
    rate: float
    device_time: int | None


@dataclass(frozen=True)
class LidarSettings(AdapterSettings):
    """What the streaming lidar adapters take: the model (None: the family's first), the
    bit rate (None: the model's) and whether quality becomes intensities."""

    model: str | None = None
    baud: int | None = None
    intensities: bool = False


@dataclass
class Run:
    """Consecutive good packets (``rows``: k x size bytes) ending at stream offset ``end``."""

    rows: np.ndarray
    end: int


@dataclass
class Other:
    """A packet of another kind the family's hook decoded (an event to emit)."""

    event: Any


@dataclass
class PacketFramer:
    """Fixed-size packets in a byte stream: framing, checking and resync without a per-byte
    loop.

    A data packet starts with ``sync`` and one of the bytes of ``second`` (its kind or
    index byte). The headers of a run are checked on the bytes themselves (strided slices,
    ``translate``: no array needed); ``check(rows)`` takes the run as a (k, size) uint8
    array and returns a bool per row. ``other(buf, p)`` looks at a sync byte that starts no
    data packet: it returns (bytes consumed, event) for a packet of another kind, (0, None)
    when there is none, or None while it needs more bytes. ``claim(data)`` may take skipped
    bytes (True: they are not garbage).
    """

    size: int
    sync: int
    second: bytes
    check: Callable[[np.ndarray], np.ndarray]
    other: Callable[[bytes, int], tuple[int, Any] | None] | None = None
    claim: Callable[[bytes], bool] | None = None
    #: ``second`` is one turn's index bytes in order (LDS-01, XV-11): reads inside a turn
    #: may then wait unframed (:meth:`hold`)
    indexed: bool = False
    #: ``check`` without side effects (None: ``check`` has none), to weigh two candidates
    verify: Callable[[np.ndarray], np.ndarray] | None = None
    rejected: list[Rejected] = field(default_factory=list)
    _buf: bytes = b""
    _offset: int = 0  # stream offset of _buf[0]
    _quiet_until: int = -1  # stream offset before which failed candidates are resync noise
    _sync_byte: bytes = b""
    _second_map: bytes = b""  # translate table: 1 for a valid second byte, 0 otherwise
    _skip_end: int = -1  # stream offset where the last skipped stretch ended
    _expect: int = -(1 << 62)  # stream offset just after the last good packet
    _last_index: int = -1  # the index byte of the last good packet (indexed families)

    def __post_init__(self) -> None:
        self._sync_byte = bytes([self.sync])
        self._second_map = bytes(1 if b in self.second else 0 for b in range(256))

    @property
    def fed(self) -> int:
        """Bytes fed so far."""
        return self._offset + len(self._buf)

    def feed(self, data: bytes, final: bool = False) -> list[Run | Other]:
        """Add bytes; returns the runs of good packets and other packets, in stream order.
        ``final``: no more bytes will come (a candidate that waits for the packet after it
        is judged without it)."""
        buf = self._buf + data if self._buf else bytes(data)
        out: list[Run | Other] = []
        pos, end, size, sync = 0, len(buf), self.size, self._sync_byte
        while pos < end:
            p = buf.find(sync, pos)
            if p < 0:
                self._skip(buf, pos, end)
                pos = end
                break
            if p > pos:
                self._skip(buf, pos, p)
                pos = p
            if end - p < 2:
                break
            expect = self._expect - self._offset  # where the packet after the last good one began
            stride = expect + size
            if expect < p < stride and self._second_map[buf[p + 1]]:
                # A candidate inside a damaged packet: the slot after that packet first. A
                # packet that starts there is the stream going on, and a false packet framed
                # across its header would take its place (an 8-bit check, LDS-01's or LDROBOT's,
                # passes 1 in 256 of those). That header is in the buffer whenever the
                # candidate is whole, unless the candidate begins one byte into the damaged
                # packet: then it is judged alone.
                if (
                    end - stride >= 2
                    and buf[stride] == sync[0]
                    and self._second_map[buf[stride + 1]]
                ):
                    # unless bytes were put in rather than changed: then the candidate
                    # passes its check and the packet at the slot does not
                    if end - stride < size and not final:
                        break  # the slot's packet decides: wait for it
                    if not self._inserted(buf, p, stride):
                        self._skip(buf, p, stride)
                        pos = stride
                        continue
            if not self._second_map[buf[p + 1]]:
                found = self.other(buf, p) if self.other is not None else (0, None)
                if found is None:
                    break  # another kind of packet, not complete yet
                used, event = found
                if used:
                    out.append(Other(event))
                    pos = p + used
                else:
                    self._skip(buf, p, p + 1)
                    pos = p + 1
                continue
            k = (end - p) // size
            if k == 0:
                break  # a data packet, not complete yet
            r = self._good_headers(buf, p, k)
            # a copy of the run's bytes: a view into ``buf`` at an odd offset would make the
            # families' word views unaligned, and numpy's unaligned paths are many times slower
            rows = np.frombuffer(buf[p : p + r * size], np.uint8).reshape(r, size)
            good = self.check(rows).tobytes().find(b"\0")
            if good < 0:
                good = r
            if good:
                out.append(Run(rows[:good], self._offset + p + good * size))
                self._expect = self._offset + p + good * size
                self._last_index = buf[p + (good - 1) * size + 1]
            if good < r:
                bad = self._offset + p + good * size
                if bad >= self._quiet_until:
                    self.rejected.append(Rejected("checksum", "packet check failed", bad))
                self._quiet_until = bad + size
                pos = p + good * size + 1
            else:
                pos = p + r * size
        self._buf = buf[pos:]
        self._offset += pos
        return out

    def hold(self, data: bytes) -> int | None:
        """Keep ``data`` unframed when the bytes waiting, with it, go on in order from the
        last good packet inside its turn: whole packets with their sync and the next index
        bytes up to the turn's last, then at most part of one more. Framing them later finds
        the same packets (their checks are left to then), and no turn ends in them, so the
        family decodes once for several reads. Returns how many whole packets wait now, or
        None when ``data`` must be fed (nothing is kept)."""
        if not self.indexed or self._expect != self._offset or self._last_index < 0:
            return None
        buf = self._buf + data if self._buf else data
        size = self.size
        k = len(buf) // size
        stop = k * size
        if buf[:1] != self._sync_byte or buf[0:stop:size].lstrip(self._sync_byte):
            return None
        p = self._last_index - self.second[0] + 1  # where the packet after the last good one is
        want = self.second[p : p + k]
        if len(want) != k or buf[1:stop:size] != want:
            return None  # a turn ends here, a packet went missing, or these are not packets
        self._buf = bytes(buf)
        return k

    def _inserted(self, buf: bytes, p: int, slot: int) -> bool:
        """Whether the candidate at ``p`` passes its check and the packet at ``slot`` (which
        begins inside it) does not, or is cut short by the end of the stream: garbage came
        before the candidate, no packet was damaged."""
        size = self.size
        if len(buf) - p < size:
            return False
        tail = buf[slot : slot + size]
        rows = np.frombuffer(buf[p : p + size] + tail.ljust(size, b"\0"), np.uint8)
        ok = (self.verify or self.check)(rows.reshape(2, size))
        return bool(ok[0]) and (len(tail) < size or not ok[1])

    def _good_headers(self, buf: bytes, p: int, k: int) -> int:
        """How many of the ``k`` packet slots from ``p`` on start with a data header (the
        first does): the sync bytes and second bytes at the packet stride, as bytes."""
        stop = p + k * self.size
        heads = buf[p : stop : self.size]
        r = k - len(heads.lstrip(self._sync_byte))
        seconds = buf[p + 1 : stop : self.size].translate(self._second_map)
        bad = seconds.find(b"\0", 0, r)
        return r if bad < 0 else bad

    def _skip(self, buf: bytes, lo: int, hi: int) -> None:
        """Bytes that start no packet: garbage once per stretch, unless claimed or resync."""
        if hi <= lo:
            return
        if self.claim is not None and self.claim(buf[lo:hi]):
            return
        start = self._offset + lo
        if start >= self._quiet_until and start != self._skip_end:
            self.rejected.append(Rejected("sync", "bytes outside any packet", start))
        self._skip_end = self._offset + hi  # a stretch counts once, however it was fed


def index_bytes(first: int, count: int) -> bytes:
    """The index bytes ``first .. first + count - 1`` of packets that carry one (LDS-01,
    XV-11): what ``PacketFramer.second`` takes."""
    return bytes(range(first, first + count))


@dataclass(frozen=True)
class DegreeTable:
    """The angles of packets where packet p holds degrees ``p * per .. p * per + per - 1``
    (index byte ``first + p``, ``count`` packets a turn): ``by_index[b]`` the ``per`` angles of
    index byte ``b``; ``turns`` two turns of angles in a row and ``indices`` two turns of
    index bytes, so consecutive packets (the usual run) take a slice, no lookup."""

    first: int
    count: int
    per: int
    by_index: np.ndarray
    turns: np.ndarray
    indices: bytes


def degree_table(first: int, count: int, per: int) -> DegreeTable:
    """The read-only angle tables of an indexed family (LDS-01, XV-11)."""
    by_index = np.zeros((256, per), dtype=np.float64)
    one_turn = np.arange(count * per, dtype=np.float64)
    by_index[first : first + count] = one_turn.reshape(count, per)
    turns = np.concatenate([one_turn, one_turn])
    for table in (by_index, turns):
        table.flags.writeable = False
    return DegreeTable(first, count, per, by_index, turns, index_bytes(first, count) * 2)


def degrees(rows: np.ndarray, table: DegreeTable) -> np.ndarray:
    """The angles of the samples of packets ``rows`` (k x size bytes, byte 1 the index), in
    order: a read-only slice of ``table.turns`` when the packets are consecutive."""
    k = rows.shape[0]
    index = rows[:, 1].tobytes()
    p = index[0] - table.first
    if k <= table.count and table.indices[p : p + k] == index:
        return table.turns[p * table.per : (p + k) * table.per]
    return table.by_index[rows[:, 1]].reshape(-1)


def turn_timing(speed_sum: int, packets: int, scale: float) -> tuple[float, float]:
    """(seconds per sample, turns per second) from the sum of ``packets`` speed fields in
    rpm x ``scale`` (one sample per degree)."""
    mean_rpm = speed_sum / scale / packets if packets else 0.0
    period = 60.0 / (mean_rpm * 360.0) if mean_rpm > 0 else 0.0
    return period, mean_rpm / 60.0


def fold_checksum(words: np.ndarray, n: int) -> np.ndarray:
    """The XV-11 fold over the first ``n`` little-endian words of every row of ``words``
    (k x >= n): ``c = (c << 1) + w`` word by word, then ``((c & 0x7FFF) + (c >> 15)) &
    0x7FFF``. ``c`` is the words' sum weighted 2**(n-1) .. 2**0, exact in 64 bits for
    n <= 47. (C code keeps ``c`` in a ``uint32_t``, which overflows over 20 words; that
    changes ``c >> 15`` by multiples of 2**17 only, which the last mask drops: the same.)"""
    c = words[:, :n].astype(np.int64) @ _fold_weights(n)  # int64 @ int64: the fast loop
    return ((c & 0x7FFF) + (c >> 15)) & 0x7FFF


_FOLD_WEIGHTS: dict[int, np.ndarray] = {}


def _fold_weights(n: int) -> np.ndarray:
    w = _FOLD_WEIGHTS.get(n)
    if w is None:
        w = _FOLD_WEIGHTS[n] = np.left_shift(1, np.arange(n - 1, -1, -1)).astype(np.int64)
    return w


def u16(rows: np.ndarray, col: int) -> np.ndarray:
    """Little-endian u16 at byte ``col`` of every row, as int64."""
    return rows[:, col].astype(np.int64) | (rows[:, col + 1].astype(np.int64) << 8)


class SpinningAdapter(Adapter):
    """Adapter base of the streaming rotating lidars; a family module fills in the codec.

    Subclasses set ``name``, ``family``, ``MODELS`` and define :meth:`make_framer` and
    :meth:`decode`; ``start_command``/``stop_command`` are sent when the model takes
    commands.
    """

    family = ""
    MODELS: dict[str, LidarModel] = {}
    #: let 50 ms of packets collect per read (as the command lidars do): a revolution takes
    #: 100-200 ms, and each read's fixed cost is spread over a dozen packets or more
    read_interval = 0.05
    #: reads shorter than this may be held until a turn ends in them (0: never)
    hold_below = HOLD_BELOW
    start_command = b""
    stop_command = b""
    #: metres per raw distance unit and the distance resolution (m)
    unit = 0.001
    #: modulus of the packets' device clock (0: none or a power of two)
    clock_modulus = 0
    #: the packets' u16 at bytes 2..3 is the speed in rpm x this (0: the family has none)
    speed_scale = 0.0

    def __init__(self, settings: LidarSettings | Mapping[str, Any], *, passive: bool = False):
        super().__init__(passive=passive)
        if not isinstance(settings, LidarSettings):
            settings = self.settings_from(settings)
        self.model = find_model(self.MODELS, settings.model, self.family)
        self.baud = int(settings.baud or self.model.baud)
        self.intensities = bool(settings.intensities)
        self.framer = self.make_framer()
        self._state = "opening"
        self._started_at: float | None = None
        self._rejects_seen = 0
        self.packets = 0
        self._run_end = -1  # stream offset where the last batch's packets ended
        #: reads the framer holds (``PacketFramer.hold``): (host time, bytes fed by then)
        self._held: list[tuple[float, int]] = []

    # --- family hooks -------------------------------------------------------------------
    def make_framer(self) -> PacketFramer:
        raise NotImplementedError

    def decode(self, rows: np.ndarray) -> Decoded:
        """Good packets (k x size bytes) -> their samples."""
        raise NotImplementedError

    def samples(self, rows: np.ndarray) -> Decoded:
        """``decode`` for a caller that takes the timing from :meth:`timings`: a family may
        leave the period and rate out (0.0) to save their work."""
        return self.decode(rows)

    def timings(self, rows: np.ndarray, parts: list[tuple[int, int]]) -> list[tuple[float, float]]:
        """(seconds per sample, turns per second) of the packets ``rows[p:q]`` for each
        ``(p, q)`` of ``parts``, as ``decode`` gives them: from the speed words in one go
        when the family has them at bytes 2..3 (``speed_scale``)."""
        if self.speed_scale:
            speeds = rows.view("<u2")[:, 1].tolist()
            return [turn_timing(sum(speeds[p:q]), q - p, self.speed_scale) for p, q in parts]
        return [self.decode(rows[p:q])[4:6] for p, q in parts]

    @classmethod
    def settings_from(cls, values: Mapping[str, Any]) -> LidarSettings:
        """Typed settings from configuration values; ValueError names a bad key or lists the
        models for an unknown one."""
        from ranger_driver.devices.registry import family

        settings = LidarSettings.build(values, family(cls.family).checks(), f"{cls.family} setting")
        find_model(cls.MODELS, settings.model, cls.family)
        return settings

    @classmethod
    def default_baud(cls, model: str | None) -> int:
        """The bit rate a unit of ``model`` talks at (the first model's when unknown: the
        adapter itself reports an unknown model)."""
        try:
            return find_model(cls.MODELS, model, cls.family).baud
        except ValueError:
            return next(iter(cls.MODELS.values())).baud

    def spec(self) -> SensorSpec:
        m = self.model
        return SensorSpec(
            model=m.name,
            unit=self.unit,
            min_value=m.min_mm,
            max_value=m.max_mm,
            range_res=self.unit,
            scan_rate=m.scan_rate,
            samples_per_rev=m.samples_per_rev,
            clock_modulus=self.clock_modulus,
            extra={"family": self.family, "baud": str(self.baud)},
        )

    # --- Adapter --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self._state

    def start(self, now: float) -> None:
        self._started_at = now
        self._emit(self.spec())
        info = {"model": self.model.name, "family": self.family, "baud": str(self.baud)}
        self._emit(DeviceInfo(info, kind="model"))
        if self.model.commands and self.start_command:
            self._send(self.start_command)
        # "opening" until the first good packet (this adapter's no-data check names the bit
        # rate); then "streaming", where the session's watchdog looks after the stream
        self._state = "opening"

    def flush(self, now: float) -> None:
        """No more bytes will come: frame and decode what the framer holds (the stop does
        it too)."""
        self._frame(b"", now, final=True)

    def stop(self, now: float) -> None:
        self.flush(now)  # the held packets are samples too
        if self.model.commands and self.stop_command:
            self._send(self.stop_command)
        if self._state != "failed":
            self._state = "stopped"
        self._emit_stopped()

    def next_deadline(self) -> float | None:
        if self.passive or self._started_at is None or self._state != "opening":
            return None
        return self._started_at + NO_DATA_TIMEOUT

    def tick(self, now: float) -> None:
        deadline = self.next_deadline()
        if deadline is not None and now >= deadline:
            fed = self.framer.fed
            what = (
                f"{fed} bytes, none a valid packet (a wrong bit rate?)"
                if fed
                else "no bytes at all (wrong port, or the motor is not spinning?)"
            )
            self._state = "failed"
            self._emit(
                DeviceFailure(
                    f"no {self.model.name} data within {NO_DATA_TIMEOUT:g} s at {self.baud} "
                    f"bit/s: {what}; the {self.model.name} streams at {self.model.baud} bit/s"
                )
            )

    def receive_data(self, data: bytes, now: float) -> None:
        if self._state == "streaming" and len(data) < self.hold_below:
            if self.framer.hold(data) is not None:
                self._held.append((now, self.framer.fed))
                return
        self._frame(data, now)

    def _frame(self, data: bytes, now: float, final: bool = False) -> None:
        items = self.framer.feed(data, final)
        rejected = self.framer.rejected
        if rejected:
            for r in rejected:
                self._emit(r)
            rejected.clear()
        if not items:
            self._held.clear()
            if not final:
                self.tick(now)
            return
        byte_time = 10.0 / self.baud
        fed = self.framer.fed
        for item in items:
            if isinstance(item, Other):
                if item.event is not None:
                    self._emit(item.event)
                continue
            if not (self._held and self._emit_held(item, now, fed, byte_time)):
                self._emit_batch(item, now, fed, byte_time)
        self._held.clear()

    def _emit_held(self, run: Run, now: float, fed_now: int, byte_time: float) -> bool:
        """The packets of ``run``, decoded at once and sent out as the batches the reads
        would have made, had none been held (each read's packets, its arrival, its wire
        delay, the sample period of its packets' speeds): the same events, later, so the
        stamps downstream are the same to the bit. False (nothing sent) when no held read
        had one of them whole."""
        size, rows = self.framer.size, run.rows.shape[0]
        start = run.end - rows * size
        k = 0
        reads = []  # (arrival, first packet, end packet, bytes fed by then)
        for t, fed in self._held:
            whole = min((fed - start) // size, rows)
            if whole > k:
                reads.append((t, k, whole, fed))
                k = whole
        if not reads:
            return False
        if k < rows:
            reads.append((now, k, rows, fed_now))  # this read's own
        scale = self.speed_scale
        split = len(reads) > 1
        decoded = self.samples(run.rows) if split and scale else self.decode(run.rows)
        per = decoded.values.size // rows
        angles, values, samples_quality, valid, period, rate, device_time = decoded
        # the batches carry no quality unless intensities were asked for: no slices of it
        quality = samples_quality if self.intensities else None
        timings: list[tuple[float, float]] | None = None
        speeds: list[int] | None = None
        if split:
            if scale:  # the speed words in one go (as ``timings``), summed per read below
                speeds = run.rows.view("<u2")[:, 1].tolist()
            else:
                timings = self.timings(run.rows, [(p, q) for _, p, q, _ in reads])
        # the batches' fixed cost is paid once per held read: one loop, no tuples between
        emit, packets = self._events.append, self.packets
        for i, (t, p, q, fed) in enumerate(reads):
            if speeds is not None:
                period, rate = turn_timing(sum(speeds[p:q]), q - p, scale)
            elif timings is not None:
                period, rate = timings[i]
            a, b = p * per, q * per
            end = start + q * size
            if self._state == "opening":
                self.packets = packets
                self._announce(period, rate)
            emit(
                SampleBatch(
                    angles[a:b],
                    values[a:b],
                    None if quality is None else quality[a:b],
                    None if valid is None else valid[a:b],
                    t,
                    device_time if p == 0 else None,
                    (size + fed - end) * byte_time + (b - a - 1) * period,
                    False,
                    period,
                    rate or None,
                    end - (q - p) * size == self._run_end,
                )
            )
            self._run_end = end
            packets += q - p
        self.packets = packets
        return True

    def _emit_batch(self, run: Run, now: float, fed: int, byte_time: float) -> None:
        decoded = self.decode(run.rows)
        trailing = fed - run.end
        delay = (self.framer.size + trailing) * byte_time + (
            decoded.values.size - 1
        ) * decoded.period
        self._emit_decoded(decoded, run.rows.shape[0], run.end, now, delay)

    def _announce(self, period: float, rate: float) -> None:
        """The first good packets: the stream is on, at the rate they give."""
        self._state = "streaming"
        self._emit(
            DeviceInfo(
                {"turn rate": f"{rate:.2f} Hz", "sample rate": f"{1 / period:.0f}/s"}
                if period > 0
                else {"turn rate": "motor not turning"},
                kind="stream",
            )
        )

    def _emit_decoded(
        self, decoded: Decoded, rows: int, end: int, now: float, delay: float
    ) -> None:
        angles, values, quality, valid, period, rate, device_time = decoded
        self.packets += rows
        if self._state == "opening":
            self._announce(period, rate)
        # every byte since the last batch was a data packet: nothing lost (the assembler
        # needs no gap test, which the LD08's distance-dependent angles would fool)
        contiguous = end - rows * self.framer.size == self._run_end
        self._run_end = end
        self._emit(
            SampleBatch(
                angles,
                values,
                quality if self.intensities else None,
                valid,
                now,
                device_time=device_time,
                wire_delay=delay,
                sample_period=period,
                rev_rate=rate or None,
                contiguous=contiguous,
            )
        )


def module_functions(cls: type[SpinningAdapter]) -> tuple[Callable, Callable, Callable]:
    """A family module's ``settings_from``, ``create`` and ``default_baud`` (what the
    registry calls) for its adapter class."""

    def settings_from(values: Mapping[str, Any]) -> LidarSettings:
        return cls.settings_from(values)

    def create(settings: LidarSettings | Mapping[str, Any], *, passive: bool = False):
        return cls(settings, passive=passive)

    def default_baud(model: str | None) -> int:
        return cls.default_baud(model)

    return settings_from, create, default_baud
