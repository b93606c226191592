"""``--foxglove [HOST:]PORT``: the scans that go into the log, live in Foxglove as well.

A second sink beside the log writer, at the one point where scans reach it: a
``session.ScanTee`` wraps the run's writer (after the merge of several devices, so the
viewer gets the log's scans in the log's order) and hands each scan the writer took to
:meth:`FoxgloveStream.offer`. The stream serves the Foxglove WebSocket protocol through
Foxglove's own SDK (``foxglove-sdk``, the ``[foxglove]`` extra): index 0's scans are
``foxglove.LaserScan`` messages on ``/scan`` (frame ``laser``), index N's on ``/scan_N``
(frame ``laser_N``), and ``/tf`` carries a ``foxglove.FrameTransform`` from ``base_link``
to each laser, from the device pose of its 4:1 geometry.

What a viewer gets is what the log holds: the scan's time as its line carries it (the
millisecond of ``%014.3f``), its ranges (metres) and intensities as its lines' ``%.3f``
tokens read back, ``start_angle`` the config's min angle and ``end_angle`` min + (count -
1) x resolution (the 4:5 values, before the 4:5 line rounds them to 6 decimals).

The log never waits for the stream. The writer's thread only appends the scan to a bounded
queue (dropping the oldest one waiting when it is full, counted as ``dropped``) and only
while a viewer is subscribed; a thread of the stream's own encodes and publishes. The
SDK's send does not block either: each viewer has an outbox of ``BACKLOG`` messages, and
for a viewer that does not read, the SDK drops the oldest (``send_lossy.rs`` in
foxglove-sdk). Those drops happen inside the SDK, per viewer, and its Python API does not
report them: they are not in ``dropped``. Stopping the server waits for a viewer that does
not read (seen with foxglove-sdk 0.30): :meth:`FoxgloveStream.close` gives it
``STOP_WAIT`` seconds on a thread of its own and then lets the run end without it.
"""

from __future__ import annotations

import argparse
import collections
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ranger_driver import foxglove_messages as msg
from ranger_driver import logformat as fmt
from ranger_driver.console import install_hint
from ranger_driver.model import Geometry, RangerConfig, Scan

#: the host the server binds to unless one is given (only this machine can connect)
DEFAULT_HOST = "127.0.0.1"
#: scans waiting for the stream's thread; the oldest goes when another comes
QUEUE = 64
#: messages the SDK keeps per viewer before it drops the oldest (its default is 1024)
BACKLOG = 64
#: seconds ``close`` waits for the server to stop (a viewer that does not read holds it)
STOP_WAIT = 1.0
#: the transforms are sent again this often (log time, seconds), for viewers that join later
TF_PERIOD = 1.0
EXTRA = install_hint("foxglove")
TF_TOPIC = "/tf"
BASE_FRAME = "base_link"


class StreamError(Exception):
    """The stream cannot start (no SDK, a port in use, a host that cannot be bound)."""


@dataclass(frozen=True)
class Endpoint:
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


def endpoint(text: str) -> Endpoint:
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT`` (argparse type of ``--foxglove``); port 0
    takes any free port (the one taken is printed)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected [HOST:]PORT, a port 0..65535 (e.g. 8765 or 0.0.0.0:8765)"
        )
    return Endpoint(host, int(port))


def add_stream_argument(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--foxglove",
        type=endpoint,
        metavar="[HOST:]PORT",
        help=f"serve {what} as a Foxglove WebSocket stream (ws://HOST:PORT; host"
        f" {DEFAULT_HOST} unless given); needs the foxglove extra: {EXTRA}",
    )


def topic(index: int) -> str:
    """The scans' topic of a device index: ``/scan``, ``/scan_1``, ..."""
    return "/scan" if index == 0 else f"/scan_{index}"


def frame(index: int) -> str:
    """The frame of a device index's laser: ``laser``, ``laser_1``, ..."""
    return "laser" if index == 0 else f"laser_{index}"


def log_time(timestamp: float) -> tuple[int, int]:
    """(seconds, nanoseconds) of the time a log line carries for ``timestamp``: its
    ``%.3f`` digits, read as the whole milliseconds they are."""
    ms = int((b"%.3f" % timestamp).replace(b".", b""))
    seconds, rest = divmod(ms, 1000)
    return seconds, rest * 1_000_000


def as_logged(values: np.ndarray, exact: np.ndarray | None, intensities: bool) -> np.ndarray:
    """The values a log line's ``%.3f`` tokens read back as. ``exact`` (``Scan.exact``'s
    integers for these values): then the values are those integers' doubles (mm / 1000,
    or the counts), which ``%.3f`` writes and reads back unchanged; else the tokens are
    formatted as the writer formats them and read back."""
    if exact is not None:
        return values
    text = fmt.format_intensities(values) if intensities else fmt.format_ranges(values)
    return np.fromstring(text, dtype=np.float64, sep=" ")


def _geometry_key(geometry: Geometry) -> tuple:
    return geometry.pose.as_tuple()


class FoxgloveStream:
    """The Foxglove WebSocket server of a run and the thread that publishes to it.

    ``offer`` is the writer thread's side (cheap, never blocks); everything else of a scan
    happens on the stream's thread. Counters: ``offered`` (every scan the log took),
    ``published`` (scans handed to the SDK),
    ``dropped`` (scans the queue had no room for), ``unwatched`` (scans that came while no
    viewer was subscribed: not encoded at all).
    """

    def __init__(
        self,
        where: Endpoint,
        indexes: Iterable[int] = (),
        *,
        name: str = "ranger-driver",
        queue: int = QUEUE,
    ) -> None:
        try:
            import foxglove
            from foxglove.messages import FrameTransform, LaserScan
        except ImportError:
            raise StreamError(
                f"--foxglove needs the Foxglove SDK, which is not installed: {EXTRA}"
            ) from None
        self.where = where
        self._foxglove = foxglove
        self._scan_schema = LaserScan.get_schema()
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._subscriptions = 0
        self._tf_round = 0  # bumped by every new subscription to /tf
        # The channels exist before the server does: a channel made while a viewer is
        # connected is advertised to it at once, but foxglove-sdk 0.30 can refuse a subscribe
        # that follows at once ("Unknown channel ID"), seen while this thread kept the GIL.
        self._tf = foxglove.Channel(
            TF_TOPIC,
            schema=FrameTransform.get_schema(),
            message_encoding="protobuf",
            context=self._context,
        )
        self._channels: dict[int, tuple[Any, bytes]] = {}
        for index in indexes:
            self.open_index(index)
        try:
            self._server = foxglove.start_server(
                name=name,
                host=where.host,
                port=where.port,
                context=self._context,
                server_listener=_listener(self),
                message_backlog_size=BACKLOG,
            )
        except RuntimeError as exc:
            text = str(exc).removeprefix("FoxgloveError: ")
            if "in use" in text:
                raise StreamError(f"--foxglove {where}: port {where.port} is in use") from None
            raise StreamError(f"--foxglove {where}: cannot serve there: {text}") from None
        self.port = self._server.port
        self._queue: collections.deque = collections.deque()
        self._limit = queue
        self._wake = threading.Event()
        self.offered = 0
        self.published = 0
        self.dropped = 0
        self.unwatched = 0
        self.failure: str | None = None
        self._tf_sent: dict[int, tuple[float, int, tuple]] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="foxglove stream", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{Endpoint(self.where.host, self.port)}"

    def open_index(self, index: int) -> None:
        """Advertise ``index``'s topic (the run's devices' are made before the server starts;
        an index that only shows up later gets its topic at its first scan)."""
        if index not in self._channels:
            channel = self._foxglove.Channel(
                topic(index),
                schema=self._scan_schema,
                message_encoding="protobuf",
                context=self._context,
            )
            self._channels[index] = (channel, msg.scan_head(frame(index)))

    # -- from the SDK's listener (on its threads) ------------------------------------------

    def subscribed(self, topic_name: str) -> None:
        with self._lock:
            self._subscriptions += 1
            if topic_name == TF_TOPIC:
                self._tf_round += 1

    def unsubscribed(self) -> None:
        with self._lock:
            self._subscriptions = max(self._subscriptions - 1, 0)

    # -- the writer's thread ---------------------------------------------------------------

    def offer(self, index: int, scan: Scan, geometry: Geometry, config: RangerConfig) -> None:
        """A scan the log took, for the viewers (a ScanTee's sink); never waits."""
        self.offered += 1
        if not self._subscriptions or self._closed:
            self.unwatched += 1
            return
        queue = self._queue
        if len(queue) >= self._limit:
            try:
                queue.popleft()
                self.dropped += 1
            except IndexError:
                pass  # the stream's thread took it meanwhile
        queue.append((index, scan, geometry, config))
        if not self._wake.is_set():
            self._wake.set()

    # -- the stream's thread ---------------------------------------------------------------

    def _run(self) -> None:
        queue, wake = self._queue, self._wake
        while True:
            wake.wait()
            wake.clear()
            while True:
                try:
                    item = queue.popleft()
                except IndexError:
                    break
                if item is None:
                    return
                if self.failure is None:
                    try:
                        self._publish(*item)
                    except Exception as exc:  # the stream stops; the log goes on
                        self.failure = f"{type(exc).__name__}: {exc}"

    def _publish(self, index: int, scan: Scan, geometry: Geometry, config: RangerConfig) -> None:
        if index not in self._channels:
            self.open_index(index)
        channel, head = self._channels[index]
        seconds, nanos = log_time(scan.timestamp)
        mm, counts = scan.exact or (None, None)
        ranges = as_logged(scan.ranges, mm, False)
        intens = scan.intensities
        if intens is not None:
            intens = as_logged(intens, counts, True)
        start = config.min_angle
        end = start + (ranges.size - 1) * config.angular_res if ranges.size else start
        stamp_ns = seconds * 1_000_000_000 + nanos
        payload = msg.laser_scan(seconds, nanos, head, start, end, ranges, intens)
        self._transform(index, seconds, nanos, scan.timestamp, geometry, stamp_ns)
        channel.log(payload, log_time=stamp_ns)
        self.published += 1

    def _transform(
        self, index: int, seconds: int, nanos: int, t: float, geometry: Geometry, stamp_ns: int
    ) -> None:
        """base_link -> this laser, when it is new, changed, TF_PERIOD old or a viewer has
        subscribed to /tf since it was last sent."""
        key = _geometry_key(geometry)
        last = self._tf_sent.get(index)
        tf_round = self._tf_round
        if last is not None and last[1] == tf_round and last[2] == key and t - last[0] < TF_PERIOD:
            return
        pose = geometry.pose
        payload = msg.frame_transform(
            seconds,
            nanos,
            BASE_FRAME,
            frame(index),
            (pose.x, pose.y, pose.z),
            msg.quaternion_from_rpy(pose.roll, pose.pitch, pose.yaw),
        )
        self._tf.log(payload, log_time=stamp_ns)
        self._tf_sent[index] = (t, tf_round, key)

    # -- the end ---------------------------------------------------------------------------

    def close(self) -> None:
        """Publish what is queued, stop the server (waiting at most STOP_WAIT for it)."""
        if self._closed:
            return
        self._closed = True
        self._queue.append(None)
        self._wake.set()
        self._thread.join(5.0)
        stopper = threading.Thread(target=self._server.stop, name="foxglove stop", daemon=True)
        stopper.start()
        stopper.join(STOP_WAIT)

    def summary(self) -> str:
        text = (
            f"foxglove {self.url}: {self.published} scans streamed, {self.dropped} dropped"
            f" (the stream's queue was full), {self.unwatched} not streamed while no viewer watched"
        )
        if self.failure:
            text += f"; the stream stopped: {self.failure}"
        return text


def _listener(stream: FoxgloveStream) -> Any:
    """The SDK's ServerListener for ``stream``: it counts the viewers' subscriptions."""
    from foxglove.websocket import ChannelView, Client, ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client: Client, channel: ChannelView) -> None:
            stream.subscribed(channel.topic)

        def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
            stream.unsubscribed()

    return Listener()


__all__ = [
    "BACKLOG",
    "DEFAULT_HOST",
    "EXTRA",
    "Endpoint",
    "FoxgloveStream",
    "StreamError",
    "add_stream_argument",
    "as_logged",
    "endpoint",
    "frame",
    "log_time",
    "topic",
]
