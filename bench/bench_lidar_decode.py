"""Rotating lidars: decode throughput against a naive per-byte decoder, and live logging CPU.

Part 1 (in-process, no I/O): each family's fake produces ``--seconds`` of its
stream in its fastest or typical mode (8 s: several 64 KiB blocks even for the slowest); the family's decoder decodes it in
64 KiB blocks (as a replay reads a capture) and in reads of ``--live-chunk``
s of data (as a live session reads, 50 ms), and a naive decoder — a
byte-at-a-time state machine that builds Python values sample by sample,
written here from the protocol description the way a first client would be
— decodes the same bytes. Both must yield the same sample count. Reported:
Msamples per CPU second, medians of ``--rounds`` rounds that run the naive decoder and
ours in turn (a load change on a shared machine hits both), the ratios (the median of the
rounds' own ratios; target >= 10x), and the CPU microseconds per live read, ours and the
naive decoder's.

The streaming families (LDROBOT, LDS-01, XV-11) are decoded by their adapter's
``receive_data`` (its vectorised framer and ``decode``, the reads it holds until a turn
ends, the SampleBatch events); their naive decoders walk the bytes one at a time, check
each packet's checksum and build the samples in Python.

Part 2 (live, subprocesses on a pty): ``ranger-driver log`` against the fake of every
rotating family and mode above (``LIVE``; ``--only`` picks some) and then, in the same run,
against the fake Hokuyo UTM-30LX (40 Hz, ME with intensities, the project's reference
path); the logging process's CPU in steady state (from schedstat, see logproc.py) per
second of data (the run is real time: ms of CPU per s of log). Target: each lidar <= half
the UTM-30LX's.

Part 3 (``--paced N``, instead of parts 1 and 2): N live reads of each stream, one at a
time, each after ``--gap`` s asleep (the caches go cold, as between a live session's
reads): the thread CPU of a read, and apart the reads held (nothing out) and those that
decoded. Compare the compiled kernels with the pure paths by running it again with
``RANGER_DRIVER_PURE=1`` in the same minutes. With ``--revolution``: the revolution
assembler's share instead (the streaming families; each read's batches made by the adapter
first, untimed): a read's thread CPU in ``add`` and ``assemble``, cold, and the Python calls
it makes (cProfile, load-independent; numpy's ufuncs are not counted).

    python bench/bench_lidar_decode.py [--seconds 8] [--rounds 5] [--duration 20] [--no-live]
        [--only TEXT] [--paced N [--gap 0.025] [--revolution]]
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from logproc import CLI, run_log, stop, wait_for

from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.command_lidar import HOLD_BELOW
from ranger_driver.devices.events import SampleBatch, SensorSpec
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.ydlidar import protocol as yp
from ranger_driver.fakes.ldlidar import make_device as ldlidar_fake
from ranger_driver.fakes.lds01 import make_device as lds01_fake
from ranger_driver.fakes.rplidar import RplidarFake
from ranger_driver.fakes.xv11 import make_device as xv11_fake
from ranger_driver.fakes.ydlidar import YdlidarFake
from ranger_driver.revolution import RevolutionAssembler

CHUNK_S = 0.01


# --- naive per-byte decoders (the baseline) -----------------------------------------------


def naive_rplidar(data: bytes, packet: int, per_capsule: int) -> int:
    """Byte at a time: find the descriptor, then collect packets; per-sample Python values."""
    state, window, buf, count = "sync", b"", bytearray(), 0
    prev: bytes | None = None
    for b in data:
        if state == "sync":
            window = (window + bytes((b,)))[-7:]
            if len(window) == 7 and window[:2] == b"\xa5\x5a":
                state = "data"
            continue
        buf.append(b)
        if len(buf) < packet:
            continue
        pkt, buf = bytes(buf), bytearray()
        if packet == 5:
            if (pkt[0] & 1) == ((pkt[0] >> 1) & 1) or not pkt[1] & 1:
                continue
            _angle = ((pkt[1] >> 1) | (pkt[2] << 7)) / 64.0
            _dist = (pkt[3] | (pkt[4] << 8)) / 4.0
            count += 1
            continue
        cs = 0
        for x in pkt[2:]:
            cs ^= x
        if cs != ((pkt[0] & 0xF) | ((pkt[1] & 0xF) << 4)):
            continue
        at = 8 if packet == 170 else 2  # ultra-dense: timestamp and status come first
        if prev is not None:
            start = ((prev[at] | (prev[at + 1] << 8)) & 0x7FFF) / 64.0
            delta = (((pkt[at] | (pkt[at + 1] << 8)) & 0x7FFF) / 64.0 - start) % 360.0
            for j in range(per_capsule):
                _angle = start + delta * j / per_capsule
                if packet == 132:  # the major of the cabin (scale and predictions omitted)
                    w = int.from_bytes(prev[4 + 4 * (j // 3) : 8 + 4 * (j // 3)], "little")
                    _dist = w & 0xFFF
                elif per_capsule == 40:
                    _dist = prev[4 + 2 * j] | (prev[5 + 2 * j] << 8)
                elif packet == 170:  # 20-bit sample: 2-bit scale, distance in its steps
                    cab = prev[10 + 5 * (j // 2) : 15 + 5 * (j // 2)]
                    k = 2 * (j % 2)
                    w = cab[k] | (cab[k + 1] << 8) | (((cab[4] >> (2 * k)) & 0xF) << 16)
                    s = w & 3
                    _dist = ((w >> 2) & ((1 << (10 + s)) - 1)) * (s + 2) + (0, 2046, 8187, 24567)[s]
                else:
                    cab = prev[4 + 5 * (j // 2) : 9 + 5 * (j // 2)]
                    _dist = (cab[2 * (j % 2)] | (cab[2 * (j % 2) + 1] << 8)) >> 2
                count += 1
        prev = pkt
    return count


def naive_ydlidar(data: bytes, tof: bool) -> int:
    """Byte at a time: AA 55 header, 8 header bytes, LSN samples, XOR check, per-sample angle
    (with the triangulation correction for the models that need it)."""
    count, i, n = 0, 0, len(data)
    while i + 10 <= n:
        if data[i] != 0xAA or data[i + 1] != 0x55:
            i += 1
            continue
        ct, lsn = data[i + 2], data[i + 3]
        fsa = data[i + 4] | (data[i + 5] << 8)
        lsa = data[i + 6] | (data[i + 7] << 8)
        cs = data[i + 8] | (data[i + 9] << 8)
        end = i + 10 + 2 * lsn
        if lsn == 0 or end > n:
            i += 1
            continue
        x = 0x55AA ^ fsa ^ lsa ^ (lsn << 8 | ct)
        for j in range(lsn):
            x ^= data[i + 10 + 2 * j] | (data[i + 11 + 2 * j] << 8)
        if x != cs:
            i += 1
            continue
        a0, a1 = (fsa >> 1) / 64.0, (lsa >> 1) / 64.0
        span = (a1 - a0) % 360.0
        for j in range(lsn):
            word = data[i + 10 + 2 * j] | (data[i + 11 + 2 * j] << 8)
            d = word if tof else word / 4.0
            angle = a0 + span * j / max(lsn - 1, 1)
            if d > 0 and not tof:
                angle += math.degrees(math.atan(21.8 * (155.3 - d) / (155.3 * d)))
            count += 1
        i = end
    return count


def naive_ldlidar(data: bytes) -> int:
    """Byte at a time: 54 2C, 47 bytes, CRC-8 bit by bit, 12 points with angles."""
    buf, count = bytearray(), 0
    for b in data:
        if not buf and b != 0x54:
            continue
        buf.append(b)
        if len(buf) == 2 and b != 0x2C:
            buf.clear()
            continue
        if len(buf) < 47:
            continue
        pkt, buf = bytes(buf), bytearray()
        crc = 0
        for x in pkt[:46]:
            crc ^= x
            for _ in range(8):
                crc = ((crc << 1) ^ 0x4D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        if crc != pkt[46]:
            continue
        start = (pkt[4] | (pkt[5] << 8)) / 100.0
        end = (pkt[42] | (pkt[43] << 8)) / 100.0
        step = ((end - start) % 360.0) / 11
        for i in range(12):
            _angle = (start + step * i) % 360.0
            _dist = pkt[6 + 3 * i] | (pkt[7 + 3 * i] << 8)
            _quality = pkt[8 + 3 * i]
            count += 1
    return count


def naive_fa(data: bytes, size: int, per: int, first_reading: int, reading: int) -> int:
    """Byte at a time for the FA families (LDS-01: 42 bytes, sum-8; XV-11: 22 bytes, fold)."""
    buf, count = bytearray(), 0
    for b in data:
        if not buf and b != 0xFA:
            continue
        buf.append(b)
        if len(buf) < size:
            continue
        pkt, buf = bytes(buf), bytearray()
        if size == 22:
            c = 0
            for w in range(10):
                c = (c << 1) + (pkt[2 * w] | (pkt[2 * w + 1] << 8))
            ok = ((c & 0x7FFF) + (c >> 15)) & 0x7FFF == (pkt[20] | (pkt[21] << 8))
        else:
            c = (0xFF - sum(pkt[:40])) & 0xFF
            ok = c in (pkt[40], pkt[41])
        if not ok:
            continue
        index = pkt[1] - 0xA0
        for j in range(per):
            o = first_reading + reading * j
            _angle = float(index * per + j)
            if size == 22:
                _valid = not pkt[o + 1] & 0x80
                _dist = pkt[o] | ((pkt[o + 1] & 0x3F) << 8)
            else:
                _dist = pkt[o + 2] | (pkt[o + 3] << 8)
            count += 1
    return count


def streaming_fast(module, settings: dict | None = None) -> Callable[[list[bytes]], int]:
    """The adapter's own path, one read after another: ``receive_data`` (its framer, its
    ``decode`` per run of packets, and the LDS-01's and XV-11's reads inside a turn held
    until the turn ends), the flush after the last; samples counted from its batches."""

    def run(chunks: list[bytes]) -> int:
        adapter = module.create(settings or {}, passive=True)
        adapter.start(0.0)
        adapter.next_events()
        n, t = 0, 0.0
        for c in chunks:
            t += CHUNK_S
            adapter.receive_data(c, t)
            for e in adapter.next_events():
                if type(e) is SampleBatch:
                    n += e.values.size
        adapter.flush(t)
        return n + sum(e.values.size for e in adapter.next_events() if type(e) is SampleBatch)

    return run


# --- streams -------------------------------------------------------------------------------


def stream(fake, request: bytes, seconds: float) -> list[bytes]:
    """``seconds`` of the fake's output in ~10 ms chunks after ``request``."""
    fake.output(0.0)
    fake.receive(request, 0.001)
    chunks = []
    t = 0.001
    while t < seconds:
        t += CHUNK_S
        data = fake.output(t)
        if data:
            chunks.append(data)
    return chunks


def decoded(dec, kind: type, chunks: list[bytes]) -> int:
    """Samples a command lidar's decoder gives for ``chunks`` as its adapter drives it: a
    read short enough may be held until a turn starts in it (the decoder's ``hold``), the
    rest fed; the held bytes fed at the end."""
    n = 0
    for c in [*chunks, b""]:
        if c and len(c) < HOLD_BELOW and dec.hold(c) is not None:
            continue
        for item in dec.feed(c):
            if type(item) is kind:
                n += item.values.size
    return n


def rplidar_fast(chunks: list[bytes]) -> int:
    return decoded(rp.ReplyDecoder(), rp.Samples, chunks)


def ydlidar_fast(chunks: list[bytes], tof: bool) -> int:
    return decoded(yp.PacketDecoder(tof=tof), yp.Packets, chunks)


# (name, fake, request, RPLIDAR packet size and samples per packet | None, YDLIDAR tof)
CASES = [
    ("RPLIDAR A1 Standard", lambda: RplidarFake("A1"), rp.encode_request(rp.CMD_SCAN), (5, 1), None),
    ("RPLIDAR A1 Express", lambda: RplidarFake("A1"), rp.express_request(0), (84, 32), None),
    ("RPLIDAR A3 Sensitivity", lambda: RplidarFake("A3"), rp.express_request(3), (132, 96), None),
    ("RPLIDAR S2 DenseBoost", lambda: RplidarFake("S2"), rp.express_request(1), (84, 40), None),
    ("RPLIDAR S2 UltraDense", lambda: RplidarFake("S2"), rp.express_request(2), (170, 64), None),
    ("YDLIDAR X4", lambda: YdlidarFake("X4"), yp.command(yp.CMD_SCAN), None, False),
    ("YDLIDAR TG30", lambda: YdlidarFake("TG30"), yp.command(yp.CMD_SCAN), None, True),
]  # fmt: skip

# (name, fake, request, fast decoder, naive decoder): the streaming families
STREAMING = [
    ("LDROBOT STL-27L", lambda: ldlidar_fake({"model": "STL-27L"}), b"",
     streaming_fast(ldlidar), naive_ldlidar),
    ("LDROBOT LD06", lambda: ldlidar_fake({"model": "LD06"}), b"",
     streaming_fast(ldlidar), naive_ldlidar),
    ("LDROBOT LD08", lambda: ldlidar_fake({"model": "LD08"}), b"",
     streaming_fast(ldlidar, {"model": "LD08"}), naive_ldlidar),
    ("ROBOTIS LDS-01", lambda: lds01_fake({}), lds01.START,
     streaming_fast(lds01), lambda d: naive_fa(d, 42, 6, 4, 6)),
    ("Neato XV-11", lambda: xv11_fake({}), b"",
     streaming_fast(xv11), lambda d: naive_fa(d, 22, 4, 4, 4)),
]  # fmt: skip


def blocks(data: bytes, size: int) -> list[bytes]:
    return [data[i : i + size] for i in range(0, len(data), size)]


def interleaved(runs: dict[str, tuple[Callable, object]], rounds: int) -> dict[str, list]:
    """CPU seconds of each ``fn(arg)`` in each of ``rounds`` rounds that run every decoder
    once in turn (a load change on a shared machine then hits the naive decoder and ours
    alike), and what the last run returned: {name: [seconds per round, result]}."""
    got: dict[str, list] = {k: [[], 0] for k in runs}
    for _ in range(rounds):
        for k, (fn, arg) in runs.items():
            t0 = time.process_time()
            got[k][1] = fn(arg)
            got[k][0].append(max(time.process_time() - t0, 1e-9))
    return got


TARGET = 10.0  # the target: at least this many times the naive decoder


def median_ratio(fast_t: list[float], fast_n: int, slow_t: list[float], slow_n: int) -> float:
    """The median over the rounds of (our rate / the naive rate) in the same round."""
    return statistics.median(
        (fast_n / f) / (slow_n / s) for f, s in zip(fast_t, slow_t, strict=True)
    )


def decode_part(
    seconds: float, live_chunk: float, rounds: int, only: str = ""
) -> list[tuple[str, float, float]]:
    """Prints the side-by-side table; returns (stream, bulk ratio, live ratio) per stream.

    Rates are medians over the rounds; a ratio is the median of the rounds' own ratios
    (naive and ours timed in the same round)."""
    print(
        f"decode throughput, Msamples/s of CPU ({seconds:g} s of each stream; bulk = 64 KiB"
        f" blocks as a replay reads, live = {live_chunk * 1e3:.0f} ms of data per read;"
        f" medians of {rounds} interleaved rounds)"
    )
    print(
        f"  {'stream':<24} {'naive':>7} {'bulk':>7} {'ratio':>6} {'live':>7} {'ratio':>6}"
        f"   {'us/read':>7} {'naive':>7}  target {TARGET:g}x"
    )
    cases = []
    for name, make, request, packet, tof in CASES:
        if packet is not None:
            cases.append((name, make, request, lambda d, p=packet: naive_rplidar(d, *p),
                          rplidar_fast, True))  # fmt: skip
        else:
            cases.append((name, make, request, lambda d, t=tof: naive_ydlidar(d, t),
                          lambda c, t=tof: ydlidar_fast(c, t), True))  # fmt: skip
    for name, make, request, fast, naive in STREAMING:
        cases.append((name, make, request, naive, fast, False))
    results = []
    for name, make, request, naive, fast, approximate in cases:
        if only.lower() not in name.lower():
            continue
        data = b"".join(stream(make(), request, seconds))
        rate = len(data) / seconds
        bulk, live = blocks(data, 1 << 16), blocks(data, max(1, int(rate * live_chunk)))
        got = interleaved(
            {"naive": (naive, data), "bulk": (fast, bulk), "live": (fast, live)}, rounds
        )
        (slow_t, slow_n), (bulk_t, bulk_n), (live_t, live_n) = (
            got["naive"],
            got["bulk"],
            got["live"],
        )
        # the command lidars' naive decoders do not drop what a lost capsule spoils: close
        if (abs(bulk_n - slow_n) > max(200, bulk_n // 50)) if approximate else (bulk_n != slow_n):
            print(f"  {name}: sample counts differ ({bulk_n} vs {slow_n})")
        if live_n != bulk_n:
            print(f"  {name}: live and bulk sample counts differ ({live_n} vs {bulk_n})")

        slow = slow_n / statistics.median(slow_t) / 1e6
        b = bulk_n / statistics.median(bulk_t) / 1e6
        lv = live_n / statistics.median(live_t) / 1e6
        rb = median_ratio(bulk_t, bulk_n, slow_t, slow_n)
        rl = median_ratio(live_t, live_n, slow_t, slow_n)
        per_read = statistics.median(live_t) / len(live) * 1e6
        naive_read = statistics.median(slow_t) / len(live) * 1e6
        verdict = "meets" if min(rb, rl) >= TARGET else "bulk only" if rb >= TARGET else "misses"
        print(
            f"  {name:<24} {slow:>7.3f} {b:>7.2f} {rb:>5.1f}x {lv:>7.2f} {rl:>5.1f}x"
            f"   {per_read:>7.1f} {naive_read:>7.1f}  {verdict}"
        )
        results.append((name, rb, rl))
    return results


# --- cold reads ------------------------------------------------------------------------------

PACED_WARM = 40  # reads decoded back to back first (imports, tables, the decoder's state)


def read_steps(name: str) -> Callable[[bytes], int]:
    """A live read's work for stream ``name``, one read a call (what the live ratio times):
    a command lidar's decoder holding the read or decoding it, a streaming family's adapter
    taking it; returns how many items or events it gave (0: held, or nothing whole yet)."""
    for case, _, _, packet, tof in CASES:
        if case == name:
            dec = rp.ReplyDecoder() if packet is not None else yp.PacketDecoder(tof=bool(tof))
            return lambda c: 0 if len(c) < HOLD_BELOW and dec.hold(c) is not None else len(
                dec.feed(c))  # fmt: skip
    module, settings = STREAMING_ADAPTERS[name]
    adapter = module.create(settings, passive=True)
    adapter.start(0.0)
    adapter.next_events()
    clock = [0.0]

    def step(c: bytes) -> int:
        clock[0] += CHUNK_S
        adapter.receive_data(c, clock[0])
        return len(adapter.next_events())

    return step


#: the streaming families' adapter modules and settings, by stream name
STREAMING_ADAPTERS = {
    "LDROBOT STL-27L": (ldlidar, {"model": "STL-27L"}),
    "LDROBOT LD06": (ldlidar, {"model": "LD06"}),
    "LDROBOT LD08": (ldlidar, {"model": "LD08"}),
    "ROBOTIS LDS-01": (lds01, {}),
    "Neato XV-11": (xv11, {}),
}


def paced_part(seconds: float, live_chunk: float, reads: int, gap: float, only: str) -> None:
    """Each stream's live reads one at a time with ``gap`` s of sleep before each (caches
    go cold, as they do between a live session's reads): the thread CPU of each read."""
    print(
        f"cold reads: thread CPU per {live_chunk * 1e3:.0f} ms read, {gap * 1e3:.0f} ms asleep"
        f" before each ({reads} reads after {PACED_WARM} back to back; median of the reads"
        f" that gave nothing (held) and of those that gave samples)"
    )
    print(f"  {'stream':<24} {'us/read':>8} {'held':>12} {'decoding':>14}")
    makers = {name: (make, request) for name, make, request, *_ in [*CASES, *STREAMING]}
    for name, (make, request) in makers.items():
        if only.lower() not in name.lower():
            continue
        data = b"".join(stream(make(), request, seconds))
        live = blocks(data, max(1, int(len(data) / seconds * live_chunk)))
        step = read_steps(name)
        for c in live[:PACED_WARM]:
            step(c)
        held, decoding = [], []
        for c in live[PACED_WARM : PACED_WARM + reads]:
            time.sleep(gap)  # the caches go cold
            t0 = time.thread_time_ns()
            gave = step(c)
            (decoding if gave else held).append((time.thread_time_ns() - t0) / 1e3)
        mean = (sum(held) + sum(decoding)) / max(1, len(held) + len(decoding))
        parts = [
            f"{len(v):>3} x {statistics.median(v) if v else 0:>6.1f}" for v in (held, decoding)
        ]
        print(f"  {name:<24} {mean:>8.1f} {parts[0]:>12} {parts[1]:>14}")
    print(f"  (load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")


def revolution_step(assembler: RevolutionAssembler, events: list) -> int:
    """The revolution assembler's work on one read's events: the revolutions it assembled."""
    done = 0
    for e in events:
        if type(e) is SampleBatch:
            for rev in assembler.add(e):
                assembler.assemble(rev)
                done += 1
        elif isinstance(e, SensorSpec):
            assembler.set_spec(e)
    return done


def paced_revolution(seconds: float, live_chunk: float, reads: int, gap: float, only: str) -> None:
    """The revolution assembler's share of each streaming family's live reads, cold."""
    print(
        f"revolution assembler, cold: thread CPU per {live_chunk * 1e3:.0f} ms read of"
        f" add + assemble, {gap * 1e3:.0f} ms asleep before each; Python calls a read"
    )
    print(f"  {'stream':<24} {'us/read':>8} {'adding':>12} {'turn-ending':>14} {'calls':>7}")
    makers = {name: (make, request) for name, make, request, *_ in STREAMING}
    for name, (make, request) in makers.items():
        if only.lower() not in name.lower():
            continue
        data = b"".join(stream(make(), request, seconds))
        module, settings = STREAMING_ADAPTERS[name]
        adapter = module.create(settings, passive=True)
        adapter.start(0.0)
        per_read, t = [adapter.next_events()], 0.0
        for c in blocks(data, max(1, int(len(data) / seconds * live_chunk))):
            t += CHUNK_S
            adapter.receive_data(c, t)
            per_read.append(adapter.next_events())
        timed = [e for e in per_read[PACED_WARM:] if any(type(b) is SampleBatch for b in e)]
        timed = timed[:reads]
        counting = RevolutionAssembler()
        for events in per_read[:PACED_WARM]:
            revolution_step(counting, events)
        profile = cProfile.Profile()
        profile.runcall(lambda a, rs: [revolution_step(a, e) for e in rs], counting, timed)
        calls = pstats.Stats(profile).total_calls / max(1, len(timed)) - 1  # less the lambda
        assembler = RevolutionAssembler()
        for events in per_read[:PACED_WARM]:
            revolution_step(assembler, events)
        adding, ending = [], []
        for events in timed:
            time.sleep(gap)  # the caches go cold
            t0 = time.thread_time_ns()
            done = revolution_step(assembler, events)
            (ending if done else adding).append((time.thread_time_ns() - t0) / 1e3)
        mean = statistics.mean(adding + ending) if adding or ending else 0.0
        parts = [
            f"{len(v):>3} x {statistics.median(v) if v else 0:>6.1f}" for v in (adding, ending)
        ]
        print(f"  {name:<24} {mean:>8.1f} {parts[0]:>12} {parts[1]:>14} {calls:>7.1f}")
    print(f"  (load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")


# --- live CPU -------------------------------------------------------------------------------


def live_run(work: Path, kind: str, fake_args: list[str], log_args: list[str], duration: float):
    link, out = work / f"{kind}.pty", work / f"{kind}.log"
    fake = subprocess.Popen(
        [*CLI, "fake", kind, *fake_args, "--link", str(link)],
        stdout=subprocess.DEVNULL,
        stderr=open(work / f"{kind}.fake.stderr", "wb"),
        stdin=subprocess.DEVNULL,
    )
    try:
        wait_for(link.exists, 30.0, f"the fake's pty link {link}")
        run = run_log(
            [str(link), *log_args, "--duration", str(duration), "-o", str(out), "-q"], out
        )
    finally:
        stop(fake)
    return run


# (name, fake kind, fake arguments, log arguments, data rate): every rotating family
LIVE = [
    ("RPLIDAR A1 Standard", "rplidar", ["--model", "A1"],
     ["--adapter", "rplidar", "--model", "A1", "--scan-mode", "Standard"], "1970 samples/s"),
    ("RPLIDAR A1 Express", "rplidar", ["--model", "A1"],
     ["--adapter", "rplidar", "--model", "A1", "--scan-mode", "Express"], "3940 samples/s"),
    ("RPLIDAR A3 Sensitivity", "rplidar", ["--model", "A3"],
     ["--adapter", "rplidar", "--model", "A3"], "16000 samples/s, 10 Hz"),
    ("RPLIDAR S2 DenseBoost", "rplidar", ["--model", "S2"],
     ["--adapter", "rplidar", "--model", "S2", "--scan-mode", "DenseBoost"], "32000 samples/s"),
    ("RPLIDAR S2 UltraDense", "rplidar", ["--model", "S2"],
     ["--adapter", "rplidar", "--model", "S2", "--scan-mode", "UltraDense"], "32000 samples/s"),
    ("YDLIDAR X4", "ydlidar", ["--model", "X4"], ["--adapter", "ydlidar", "--model", "X4"],
     "5000 samples/s"),
    ("YDLIDAR TG30", "ydlidar", ["--model", "TG30"], ["--adapter", "ydlidar", "--model", "TG30"],
     "20000 samples/s"),
    ("LDROBOT STL-27L", "ldlidar", ["--model", "STL-27L"],
     ["--adapter", "ldlidar", "--model", "STL-27L"], "21600 samples/s, 10 Hz"),
    ("LDROBOT LD06", "ldlidar", ["--model", "LD06"], ["--adapter", "ldlidar", "--model", "LD06"],
     "4500 samples/s"),
    ("LDROBOT LD08", "ldlidar", ["--model", "LD08"], ["--adapter", "ldlidar", "--model", "LD08"],
     "2300 samples/s"),
    ("ROBOTIS LDS-01", "lds01", [], ["--adapter", "lds01"], "1800 samples/s"),
    ("Neato XV-11", "xv11", [], ["--adapter", "xv11"], "1800 samples/s"),
]  # fmt: skip
UTM = ("Hokuyo UTM-30LX ME", "hokuyo", ["--model", "UTM-30LX"],
       ["--intensities", "--records", "stamped"], "1081 steps x 40 Hz")  # fmt: skip
LIVE_TARGET = 0.5  # the target: at most this share of the UTM-30LX path's CPU


def live_part(duration: float, only: str = "") -> None:
    """Each family's live run, then the UTM-30LX's, one after the other (the same machine,
    minutes apart: a load change moves the ratios; run ``--rounds`` of it to see by how much)."""
    work = Path(tempfile.mkdtemp(prefix="bench_lidar."))
    try:
        print(
            f"live logging CPU (steady state, {duration:g} s runs, same machine, one after the other;"
            f" target <= {LIVE_TARGET:g} x the UTM-30LX path)"
        )
        cases = [c for c in LIVE if only.lower() in c[0].lower()]
        runs = [(c, live_run(work, c[1], c[2], c[3], duration)) for c in [*cases, UTM]]
        utm = runs[-1][1].steady_percent
        for (name, _, _, _, rate), run in runs:
            pct = run.steady_percent
            text = f"{pct * 10:.1f} ms CPU per s of data" if pct is not None else "n/a"
            ratio = ""
            if pct is not None and utm and name != UTM[0]:
                r = pct / utm
                ratio = f"  {r:.2f} x UTM ({'meets' if r <= LIVE_TARGET else 'misses'})"
            print(f"  {name:<24} {text:>26}{ratio}  ({rate}; exit {run.returncode})")
        print(f"  (load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds of stream to decode")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of each live run")
    ap.add_argument("--live-chunk", type=float, default=0.05, help="seconds of data per live read")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per stream")
    ap.add_argument("--no-live", action="store_true", help="decode throughput only")
    ap.add_argument("--only", default="", help="only the streams whose name holds this text")
    ap.add_argument(
        "--paced",
        type=int,
        default=0,
        metavar="N",
        help="instead: N reads of each stream paced --gap apart (cold caches)",
    )
    ap.add_argument("--gap", type=float, default=0.025, help="seconds asleep before a paced read")
    ap.add_argument(
        "--revolution", action="store_true", help="with --paced: the revolution assembler's share"
    )
    args = ap.parse_args()
    if args.paced and args.revolution:
        paced_revolution(args.seconds, args.live_chunk, args.paced, args.gap, args.only)
        return 0
    if args.paced:
        paced_part(args.seconds, args.live_chunk, args.paced, args.gap, args.only)
        return 0
    decode_part(args.seconds, args.live_chunk, args.rounds, args.only)
    if not args.no_live:
        live_part(args.duration, args.only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
