"""Byte transports under the session runner: a pyserial port (any URL) or a recorded capture.

TODO(lead): implementation in progress. Contract:

    class Transport:
        url: str
        def read(self, timeout: float) -> tuple[bytes, float]   # data ('' on timeout), arrival time (s, epoch)
        def write(self, data: bytes) -> float                    # returns the write time (s, epoch)
        def close(self) -> None

Reads raise ``EOFError`` at the end of a recorded capture and ``TransportError``
when the port vanishes.
"""
