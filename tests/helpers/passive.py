"""A passive adapter fed a recording, as ``replay`` feeds it; and ``Link``, an adapter against
an in-process fake in simulated time that records such a recording."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def feed_passive(adapter: Any, chunks: Iterable[tuple[str, float, bytes]]) -> list:
    """Start the passive ``adapter`` and feed it recorded ``(direction, t, data)`` chunks:
    host->device (``"w"``) through ``sent``, device->host as data; its events in order."""
    adapter.start(0.0)
    events: list = []
    for direction, t, data in chunks:
        if direction == "w":
            adapter.sent(data, t)
        else:
            adapter.receive_data(data, t)
        events += adapter.next_events()
    return events


class Link:
    """Adapter <-> fake with a simulated clock; records both directions like a capture."""

    def __init__(self, adapter, fake, step: float = 0.01) -> None:
        self.adapter, self.fake, self.step = adapter, fake, step
        self.t = 0.0
        self.events: list = []
        self.chunks: list[tuple[str, float, bytes]] = []
        self.written: list[bytes] = []
        adapter.start(self.t)

    def run(self, seconds: float) -> list:
        end = self.t + seconds
        while self.t < end and self.adapter.state not in ("failed", "stopped"):
            self.flush()
            self.t += self.step
            data = self.fake.output(self.t)
            if data:
                self.chunks.append(("r", self.t, data))
                self.adapter.receive_data(data, self.t)
            else:
                self.adapter.tick(self.t)
            self.events += self.adapter.next_events()
        return self.events

    def flush(self) -> None:
        out = self.adapter.data_to_send()
        if out:
            self.written.append(out)
            self.chunks.append(("w", self.t, out))
            self.fake.receive(out, self.t)
            self.adapter.sent(out, self.t)

    def stop(self) -> None:
        self.adapter.stop(self.t)
        self.flush()
        self.events += self.adapter.next_events()
