"""Drift estimators side by side: drift error (ppm) and its lever (ms) as a run goes on.

Each run is the sans-I/O live path of ``bench/stamp_sim.py`` (the fake UTM-30LX, 100 ppm,
0-8 ms extra latency, its hard floor or the layered delays of ``fakes/timing.py``, every
mirror relation of the ``--table``); the calls the assembler makes on its device clock are
recorded once and replayed into a clock per estimator, which is read at 10, 20, 30, 60 and
120 s. Per estimator and floor it prints, over relations and seeds, the worst and the median

* drift error: |fitted drift - true drift| in ppm (the truth: the fake's clock rate);
* lever: that error times the device seconds the stamps are carried by the drift, the
  larger of the time since the pinned minimum (the envelope's intercept) and, while the TM
  burst is young (``calibration_span``), the time since the burst (ms).

Issue 25's target: drift error <= 10 ppm from 10 s on, the lever under 0.2 ms.

Estimators (``ESTIMATORS``): ``clock``, the clock as it is (the median slope of pooled block
minima, ``ranger_driver/clock/drift.py``); ``prior200``, the same with the drift clamped to a
+-200 ppm crystal prior; ``hull-blocks``, the lower hull of the block minima (the clock before
issue 25); ``hull-all``, the lower hull of every point of the segment; ``pairs-*``, the median
with other pools or pair distances; ``phase40/60/120``, the clock with another phase window.
Issue 25's fourth round tried, on soft floors: ``klow3``, a block's level the mean of its
3 lowest points, not its least; ``lower-half``, the median slope again over the pools below
the median's line only; ``floor-weighted``, the median slope with each pool weighted by its
height above the running floor (the least of its neighbours); ``qreg25``, the 25 % quantile
line of the pool minima; ``pools6``, six pools spanning the window in device time, not
pools of 40 points; ``block0.5``, ``block2``:
blocks of 0.5 or 2 device seconds; ``hull-if-hard``, the lower hull of the pools where
the floor looks hard, the median elsewhere.
And oracles, which show what the data leave unknown: ``oracle-floor`` (the hull of every point
with the fake's own layered floor taken off each), ``oracle-phase`` (every stamp given its
true sub-tick phase), ``oracle-both``; and the clock's own estimator told the same truths
(``clock-floor``: every arrival less its layered floor's excess; ``clock-phase``;
``clock-both``), which bound what any choice among block minima can gain.
``--old-clock NAME=CLOCK`` adds another version of the clock (a clock/ folder or clock.py)
as estimator NAME.

    python bench/bench_drift.py [--seeds 3] [--seconds 125] [--estimators a,b]
        [--old-clock NAME=CLOCK]...
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_timestamps import FLOORS, RELATIONS
from stamp_sim import T0, load_clock, sim_run

from ranger_driver.clock import DeviceClock, Envelope, PhaseFit
from ranger_driver.clock import drift as drift_module
from ranger_driver.fakes.timing import LAYERED, TimingConfig

CHECKPOINTS = (10.0, 20.0, 30.0, 60.0, 120.0)


@dataclass
class Stream:
    """The calls the assembler made on its clock, the fake's true drift, and per scan stamp
    the layered floor's excess over its least (for the oracle)."""

    calls: list[tuple] = field(default_factory=list)
    kwargs: dict = field(default_factory=dict)
    s_true: float = 0.0
    floor_excess: dict[int, float] = field(default_factory=dict)
    #: per scan stamp the true fraction of a tick from the stamp to its event
    phase: dict[int, float] = field(default_factory=dict)


def record(timing: TimingConfig, ppm: float, seed: int, seconds: float) -> Stream:
    """One run of the live path; what its clock was fed."""
    stream = Stream()

    class Recorder(DeviceClock):
        def __init__(self, *a, **kw) -> None:
            stream.kwargs = dict(kw)
            super().__init__(*a, **kw)

        def update(self, raw, arrival):
            stream.calls.append(("update", raw, arrival))
            return super().update(raw, arrival)

        def add_calibration(self, *a, **kw):
            stream.calls.append(("add_calibration", a, kw))
            return super().add_calibration(*a, **kw)

        def check_reading(self, *a):
            stream.calls.append(("check_reading", a))
            return super().check_reading(*a)

        def reset(self):
            stream.calls.append(("reset",))
            return super().reset()

    made: list[tuple[int, float, int]] = []  # per scan: stamp, host time made, bytes
    fakes = []

    def watch(fake) -> None:
        send = fake._send

        def sending(t, message, payload=None, truth=None):
            if truth is not None:
                made.append((truth[1], t, len(message)))
                k, ts = truth[0], truth[1]
                stream.phase[ts] = min(
                    max((fake.device_ms(fake.rev_time(k)) - ts + 0.5) % (1 << 24) - 0.5, 0.0),
                    0.999999,
                )
            return send(t, message, payload, truth)

        fake._send = sending
        fakes.append(fake)

    sim_run(
        timing, seconds=seconds, warmup=0.0, clock_ppm=ppm, seed=seed,
        clock_factory=Recorder, on_fake=watch,
    )  # fmt: skip
    fake = fakes[0]
    # host = a + (1 + s) * device: the fake's device clock runs (1 + ppm) fast
    stream.s_true = 1.0 / fake.rate - 1.0
    link = fake._link
    if link.active:
        for ts, t_done, size in made:
            stream.floor_excess[ts] = link.delivered(t_done, size) - t_done
        least = min(stream.floor_excess.values())
        stream.floor_excess = {k: v - least for k, v in stream.floor_excess.items()}
    return stream


# ------------------------------------------------------------------ estimators


def _lower_hull(t: np.ndarray, y: np.ndarray) -> list[int]:
    hull: list[int] = []
    for i in range(len(t)):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (t[b] - t[a]) * (y[i] - y[a]) - (y[b] - y[a]) * (t[i] - t[a]) <= 0.0:
                hull.pop()
            else:
                break
        hull.append(i)
    return hull


def hull_slope(t: np.ndarray, y: np.ndarray) -> float | None:
    """The edge of the lower hull over the points' mean time (the LP of passive sync)."""
    if len(t) < 2 or t[-1] - t[0] < 1.0:
        return None
    h = _lower_hull(t, y)
    mean = float(t.mean())
    for a, b in zip(h, h[1:], strict=False):
        if t[b] >= mean and t[b] > t[a]:
            return float((y[b] - y[a]) / (t[b] - t[a]))
    return None


class _PointsEnvelope(Envelope):
    """An envelope that also keeps every point of its segment (device s with the phase, y,
    phase key) for an estimator of all points; ``excess`` (stamp -> s) is taken off y."""

    excess: dict[int, float] = {}

    def __init__(self, params, phase) -> None:
        self._all: list[tuple[float, float, float, tuple | None, int]] = []
        super().__init__(params, phase)

    def begin_segment(self) -> None:
        super().begin_segment()
        self._all = []

    def _add_point(self, tau, t, arrival, residual, key) -> None:
        x = round(self.last_t / self.tick)
        self._all.append((tau, t, arrival - self.excess.get(x, 0.0), key, x))
        super()._add_point(tau, t, arrival, residual, key)

    def _points(self) -> tuple[np.ndarray, np.ndarray]:
        horizon = self._tau - self._window
        pts = [p for p in self._all if p[0] >= horizon]
        t = np.array([self._phase.retime(p[1], p[3]) for p in pts])
        a = np.array([p[2] for p in pts])
        return t, a - self.ref - t

    def _fit_drift(self) -> bool:
        s = self._estimate()
        if s is None:
            return super()._fit_drift()
        self.s = min(self._s_max, max(-self._s_max, s))
        self.rate_known = True
        return True

    def _estimate(self) -> float | None:
        t, y = self._points()
        return hull_slope(t, y)


class _BlockHullEnvelope(Envelope):
    def _fit_drift(self) -> bool:
        pts = [(t, y) for _, seg, t, y, _, _, _ in self._blocks if seg == self.seg]
        s = drift_module._support_slope(pts) if len(pts) >= 8 else None
        if s is None:
            return super()._fit_drift()
        self.s = min(self._s_max, max(-self._s_max, s))
        self.rate_known = True
        return True


class _PhaseOracle(PhaseFit):
    """Knows each stamp's true sub-tick phase."""

    truth: dict[int, float] = {}

    def observe(self, x: int) -> tuple[tuple | None, float | None]:
        self.latest = self.truth.get(x)
        return None, self.latest

    def refit(self) -> bool:
        return False


def _pairs_variant(name: str, pool: int, far: float) -> type[Envelope]:
    """The clock's median of pair slopes with pools of ``pool`` points and pairs at least
    ``far`` of the span apart."""

    def fit(self) -> bool:
        saved = drift_module._POOL_POINTS
        drift_module._POOL_POINTS = pool
        try:
            mine = drift_module.pooled_minima(self._blocks, self.seg, self.s)
        finally:
            drift_module._POOL_POINTS = saved
        if len(mine) >= drift_module._PAIR_MIN_BLOCKS:
            arr = np.array(mine)
            tt, yy = arr[:, 0], arr[:, 1]
            i, j = np.triu_indices(len(tt), 1)
            dt = tt[j] - tt[i]
            ok = dt >= far * (tt[-1] - tt[0])
            if ok.any() and dt[ok].min() > 0:
                s = float(np.median((yy[j][ok] - yy[i][ok]) / dt[ok]))
                self.s = min(self._s_max, max(-self._s_max, s))
                self.rate_known = True
                return True
        return Envelope._fit_drift(self)

    return type(name, (Envelope,), {"_fit_drift": fit})


class _FloorFree(Envelope):
    """The clock's envelope fed every arrival less its layered floor's excess (``excess``:
    stamp -> s): the clock's own estimator on a hard floor, in the same run."""

    excess: dict[int, float] = {}

    def add(self, x: int, te: float, arrival: float, key: tuple | None) -> bool:
        return super().add(x, te, arrival - self.excess.get(x, 0.0), key)


class _Fitted(Envelope):
    """An envelope whose drift is :meth:`_slope` of the current segment's pooled, unraised
    block minima once there are 8 of them (the clock's fit before that)."""

    def _fit_drift(self) -> bool:
        pools = drift_module._unraised(
            drift_module.pooled_minima(self._blocks, self.seg, self.s), self.s
        )
        s = self._slope(pools) if len(pools) >= drift_module._PAIR_MIN_BLOCKS else None
        if s is None or not np.isfinite(s):
            return super()._fit_drift()
        self.s = min(self._s_max, max(-self._s_max, float(s)))
        self.rate_known = True
        return True

    def _slope(self, pools: list[tuple[float, float]]) -> float | None:
        raise NotImplementedError


class _LowerHalf(_Fitted):
    def _slope(self, pools):
        s = drift_module._pair_slope(pools)
        if s is None:
            return None
        r = np.array([y - s * t for t, y in pools])
        low = [p for p, ri in zip(pools, r, strict=True) if ri <= np.median(r)]
        return drift_module._pair_slope(low) if len(low) >= 4 else s


class _FloorWeighted(_Fitted):
    """The median slope weighted: each pair by exp(-h/0.5 ms) of both pools, h a pool's
    height above the lowest of its neighbours within 3 pools (above the running floor)."""

    def _slope(self, pools):
        s = drift_module._pair_slope(pools)
        if s is None:
            return None
        arr = np.array(pools)
        t, y = arr[:, 0], arr[:, 1]
        v = y - s * t
        floor = np.array([v[max(0, k - 3) : k + 4].min() for k in range(len(v))])
        w = np.exp(-(v - floor) / 0.0005)
        i, j = np.triu_indices(len(t), 1)
        far = t[j] - t[i] >= 0.25 * (t[-1] - t[0])
        slopes = (y[j][far] - y[i][far]) / (t[j][far] - t[i][far])
        order = np.argsort(slopes)
        weight = np.cumsum((w[i] * w[j])[far][order])
        return float(slopes[order][np.searchsorted(weight, weight[-1] / 2)])


class _QuantileLine(_Fitted):
    """The line through two pool minima a quarter of the span apart that minimises the 25 %
    quantile loss over all of them."""

    def _slope(self, pools):
        arr = np.array(pools)
        t, y = arr[:, 0], arr[:, 1]
        i, j = np.triu_indices(len(t), 1)
        far = t[j] - t[i] > 0.25 * (t[-1] - t[0])
        i, j = i[far], j[far]
        b = (y[j] - y[i]) / (t[j] - t[i])
        r = y[None, :] - (y[i] - b * t[i])[:, None] - b[:, None] * t[None, :]
        loss = np.where(r >= 0.0, 0.25 * r, -0.75 * r).sum(axis=1)
        return float(b[np.argmin(loss)]) if len(b) else None


class _TimePools(Envelope):
    """The median slope of six pools spanning the segment's blocks in device time."""

    def _fit_drift(self) -> bool:
        blocks = [b for b in self._blocks if b[1] == self.seg]
        if len(blocks) >= 8 and blocks[-1][2] - blocks[0][2] >= 4.0:
            t0, width = blocks[0][2], (blocks[-1][2] - blocks[0][2]) / 6
            best: dict[int, tuple[float, float, float]] = {}
            for b in blocks:
                k, v = min(5, int((b[2] - t0) / width)), b[3] - self.s * b[2]
                if k not in best or v < best[k][0]:
                    best[k] = (v, b[2], b[3])
            s = drift_module._pair_slope([best[k][1:] for k in sorted(best)])
            if s is not None:
                self.s = min(self._s_max, max(-self._s_max, s))
                self.rate_known = True
                return True
        return super()._fit_drift()


class _HullIfHard(Envelope):
    """The clock's median slope, or the lower hull of its pools where the floor looks hard:
    after 30 s, each eighth of the baseline has a pool minimum within 0.2 ms of the hull."""

    def _fit_drift(self) -> bool:
        if not super()._fit_drift():
            return False
        pools = drift_module._unraised(
            drift_module.pooled_minima(self._blocks, self.seg, self.s), self.s
        )
        if len(pools) < drift_module._PAIR_MIN_BLOCKS or pools[-1][0] - pools[0][0] < 30.0:
            return True
        hull = drift_module._support_slope(pools)
        if hull is None:
            return True
        t0, width = pools[0][0], (pools[-1][0] - pools[0][0]) / 8
        lows = [np.inf] * 8
        for t, y in pools:
            k = min(7, int((t - t0) / width))
            lows[k] = min(lows[k], y - hull * t)
        if max(lows) - min(lows) <= 0.0002:
            self.s = min(self._s_max, max(-self._s_max, hull))
        return True


class _LowestMean(Envelope):
    """A block's level the mean of its 3 lowest points (at its least point's time)."""

    def __init__(self, params, phase) -> None:
        self._low: list[float] = []
        super().__init__(params, phase)

    def _add_point(self, tau, t, arrival, residual, key) -> None:
        self._low.append(arrival - self.ref - t - self.s * t)
        super()._add_point(tau, t, arrival, residual, key)

    def _close_block(self, tau) -> None:
        assert self._blk_best is not None
        least, t, arrival, key = self._blk_best
        level = sum(sorted(self._low)[:3]) / min(3, len(self._low))
        self._blk_best, self._low = (level, t, arrival + level - least, key), []
        super()._close_block(tau)

    def begin_segment(self) -> None:
        self._low = []
        super().begin_segment()

    def new_path(self) -> None:
        self._low = []
        super().new_path()


def _clock_with(
    envelope_class: type[Envelope] | None, phase: dict[int, float] | None = None, **params
) -> Callable[..., DeviceClock]:
    def make(**kw) -> DeviceClock:
        clock = DeviceClock(**{**kw, **params})
        if phase is not None:
            clock.phase = type("_P", (_PhaseOracle,), {"truth": phase})(clock.params)
            clock.envelope = Envelope(clock.params, clock.phase)
        if envelope_class is not None:
            clock.envelope = envelope_class(clock.params, clock.phase)
        clock.envelope.defer_close = True  # as the clock's own: the close after the stamp
        return clock

    return make


def _oracle(excess: dict[int, float]) -> type[Envelope]:
    return type("_Oracle", (_PointsEnvelope,), {"excess": excess})


#: name -> (envelope class or None for the clock as it is, clock parameters, oracle of the
#: floor (None; "points": the hull of every point less its floor; "arrivals": the envelope
#: given every arrival less its floor), oracle of the phase)
ESTIMATORS: dict[str, tuple] = {
    "clock": (None, {}, None, False),
    "prior200": (None, {"expected_rate_ppm_max": 200.0}, None, False),
    "hull-blocks": (_BlockHullEnvelope, {}, None, False),
    "phase60": (None, {"phase_window": 60.0}, None, False),
    "hull-phase60": (_PointsEnvelope, {"phase_window": 60.0}, None, False),
    "phase40": (None, {"phase_window": 40.0}, None, False),
    "phase120": (None, {"phase_window": 120.0}, None, False),
    "pairs-half": (_pairs_variant("_Half", 40, 0.5), {}, None, False),
    "pairs-pool80": (_pairs_variant("_Pool80", 80, 0.25), {}, None, False),
    "pairs-pool20": (_pairs_variant("_Pool20", 20, 0.25), {}, None, False),
    "hull-all": (_PointsEnvelope, {}, None, False),
    "klow3": (_LowestMean, {}, None, False),
    "lower-half": (_LowerHalf, {}, None, False),
    "qreg25": (_QuantileLine, {}, None, False),
    "floor-weighted": (_FloorWeighted, {}, None, False),
    "pools6": (_TimePools, {}, None, False),
    "block0.5": (None, {"block": 0.5}, None, False),
    "block2": (None, {"block": 2.0}, None, False),
    "hull-if-hard": (_HullIfHard, {}, None, False),
    "oracle-floor": (None, {}, "points", False),
    "oracle-phase": (_PointsEnvelope, {}, None, True),
    "oracle-both": (None, {}, "points", True),
    "clock-floor": (None, {}, "arrivals", False),
    "clock-phase": (None, {}, None, True),
    "clock-both": (None, {}, "arrivals", True),
}


def replay(stream: Stream, factory: Callable[..., DeviceClock]) -> list[tuple[float, float]]:
    """(drift error ppm, lever ms) at each checkpoint."""
    clock = factory(**stream.kwargs)
    out: list[tuple[float, float]] = []
    marks = list(CHECKPOINTS)
    for call in stream.calls:
        kind = call[0]
        if kind == "update":
            clock.update(call[1], call[2])
            if marks and call[2] - T0 >= marks[0]:
                marks.pop(0)
                clock.settle()  # the state after the scan, its block close included
                out.append(_measure(clock, stream.s_true))
        elif kind == "add_calibration":
            clock.add_calibration(*call[1], **call[2])
        elif kind == "check_reading":
            clock.check_reading(*call[1])
        else:
            clock.reset()
    return out


def _measure(clock: DeviceClock, s_true: float) -> tuple[float, float]:
    env = clock.envelope
    ds = abs(env.s - s_true)
    age = env._tau - env._pin[0][0] if env._pin else 0.0
    burst = clock.calibration.burst
    if burst:
        since = env.last_t - burst[-1][0] * clock.tick
        if since <= clock.params.calibration_span:
            age = max(age, since)
    return ds * 1e6, ds * age * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=125.0)
    parser.add_argument("--estimators", default=",".join(ESTIMATORS))
    parser.add_argument(
        "--old-clock", action="append", default=[], metavar="NAME=CLOCK",
        help="another version of the clock (a clock/ folder or clock.py) as estimator NAME",
    )  # fmt: skip
    args = parser.parse_args()
    names = args.estimators.split(",")
    others = {}
    for item in args.old_clock:
        name, _, path = item.partition("=")
        others[name] = load_clock(path)
        names.append(name)
    started = time.time()
    results: dict[tuple[str, str], list[list[tuple[float, float]]]] = {}
    for floor, layered in FLOORS:
        for _, knobs, ppm in RELATIONS:
            timing = TimingConfig(tm_on_tick=False, **knobs, **(LAYERED if layered else {}))
            for seed in range(1, args.seeds + 1):
                stream = record(timing, ppm, seed, args.seconds)
                for name in names:
                    if name in others:
                        got = replay(stream, others[name])
                        results.setdefault((name, floor), []).append(got)
                        continue
                    cls, params, floor_known, phase_known = ESTIMATORS[name]
                    if floor_known == "points":
                        cls = _oracle(stream.floor_excess)
                    elif floor_known == "arrivals":
                        cls = type("_Told", (_FloorFree,), {"excess": stream.floor_excess})
                    phase = stream.phase if phase_known else None
                    got = replay(stream, _clock_with(cls, phase, **params))
                    results.setdefault((name, floor), []).append(got)
    print(
        f"{len(RELATIONS)} mirror relations x {args.seeds} seeds per floor, TM1 at once, "
        f"0-8 ms extra latency; drift error |ppm| and lever ms at each time, worst (median)"
    )
    head = "".join(f"{f'{c:g} s':>22s}" for c in CHECKPOINTS)
    print(f"{'estimator':12s} {'floor':8s}{head}")
    for (name, floor), runs in results.items():
        cells = []
        for i in range(len(CHECKPOINTS)):
            at = [r[i] for r in runs if len(r) > i]
            if not at:  # a run shorter than the checkpoint (--seconds)
                cells.append("-")
                continue
            ppm = np.array([a[0] for a in at])
            lever = np.array([a[1] for a in at])
            cells.append(
                f"{ppm.max():5.1f}({np.median(ppm):4.1f}) {lever.max():4.2f}({np.median(lever):4.2f})"
            )
        print(f"{name:12s} {floor:8s}" + "".join(f"{c:>22s}" for c in cells))
    print(f"({time.time() - started:.0f} s)")


if __name__ == "__main__":
    main()
