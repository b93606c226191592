"""The floor of a Python live logger, for bench/bench_cold.py: no decoding at all.

    python bench/relay_logger.py PORT OUT LATENCY DURATION

It opens a Hokuyo SCIP 2.0 port as bench/live_logger.c does (raw tty, QT, drain, then
``ME0000108000000``: ranges and intensities, every step), then for DURATION seconds:
poll() before every read, a reply is the bytes up to an empty line, and each reply is
written with one write() twice over (about the bytes a logger writes as text for an ME
reply). Nothing is decoded, checked or stamped: what it costs is what any Python process
pays to wake 40 times a second, read 20 KB and write 40 KB. The latency file has, per
reply, the time of the read that completed it and the time its bytes were written.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty


def main() -> int:
    port, out_path, lat_path, duration = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    os.write(fd, b"QT\n")
    while poller.poll(200):  # drain until quiet
        os.read(fd, 65536)
    termios.tcflush(fd, termios.TCIFLUSH)
    os.write(fd, b"ME0000108000000\n")
    out = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    buf = bytearray()
    stamps: list[tuple[float, float]] = []
    clock = time.monotonic
    stop_at = clock() + duration
    while clock() < stop_at:
        if not poller.poll(100):
            continue
        data = os.read(fd, 65536)
        if not data:
            print("read: port gone", file=sys.stderr)
            break
        t = clock()
        buf += data
        end = buf.find(b"\n\n")
        while end >= 0:
            reply = bytes(buf[: end + 2])
            del buf[: end + 2]
            os.write(out, reply + reply)
            stamps.append((t, clock()))
            end = buf.find(b"\n\n")
    os.write(fd, b"QT\n")
    os.close(out)
    with open(lat_path, "w") as lat:
        lat.writelines(f"{a:.9f} {b:.9f}\n" for a, b in stamps)
    print(f"replies {len(stamps)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
