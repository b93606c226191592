"""Benchmark of the capture format: write and read MB/s, and peak RSS while reading a big capture.

Generates a synthetic capture (default 1 GiB, chunks of 1..4096 bytes in both
directions, seeded) into a temporary file, reads it back with
``CaptureReader`` and through ``ReplayTransport``, prints the figures and
deletes the file. Reading runs in a child process so its peak RSS is not
inflated by the writer.

    python bench/bench_capture.py [--size-mb 1024] [--max-chunk 4096] [--dir /tmp]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from ranger_driver.capture import CaptureReader, CaptureWriter


def generate(path: str, size: int, max_chunk: int, seed: int) -> tuple[int, float]:
    rng = np.random.default_rng(seed)
    pool = rng.integers(0x30, 0x70, size=1 << 20, dtype=np.uint8).tobytes()
    sizes = rng.integers(1, max_chunk + 1, size=1 << 16)
    t_ns = 1_700_000_000 * 10**9
    chunks = 0
    written = 0
    start = time.perf_counter()
    with CaptureWriter(path, {"url": "bench://", "adapter": "hokuyo"}) as w:
        while written < size:
            n = int(sizes[chunks % len(sizes)])
            at = (chunks * 7919) % (len(pool) - n)
            w.write_chunk("w" if chunks % 50 == 0 else "r", t_ns, pool[at : at + n])
            t_ns += 25_000
            chunks += 1
            written += n
        total = w.bytes_written
    return chunks, total / (time.perf_counter() - start)


def read_child(path: str, mode: str) -> None:
    start = time.perf_counter()
    count = 0
    payload = 0
    if mode == "reader":
        for chunk in CaptureReader(path):
            count += 1
            payload += len(chunk.data)
    else:
        from ranger_driver.replay_source import ReplayTransport, open_replay

        t = ReplayTransport(open_replay(path))
        while True:
            try:
                data, _ = t.read(0.0)
            except EOFError:
                break
            count += 1
            payload += len(data)
    elapsed = time.perf_counter() - start
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    size = os.path.getsize(path)
    print(json.dumps({"chunks": count, "payload": payload, "seconds": elapsed,
                      "mb_s": size / elapsed / 1e6, "rss_mb": rss_kib / 1024}))  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size-mb", type=float, default=1024.0)
    parser.add_argument("--max-chunk", type=int, default=4096)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--dir", default=None, help="where to put the temporary capture")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        read_child(*args.child)
        return 0
    fd, path = tempfile.mkstemp(suffix=".rdcap", dir=args.dir)
    os.close(fd)
    try:
        size = int(args.size_mb * (1 << 20))
        chunks, write_rate = generate(path, size, args.max_chunk, args.seed)
        file_size = os.path.getsize(path)
        print(f"capture: {file_size / 1e6:.1f} MB, {chunks} chunks of 1..{args.max_chunk} bytes")
        print(f"write:   {write_rate / 1e6:.1f} MB/s (one unbuffered write per chunk)")
        for mode in ("reader", "transport"):
            out = subprocess.run(
                [sys.executable, __file__, "--child", path, mode],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            r = json.loads(out)
            print(
                f"{mode + ':':10s}{r['mb_s']:.1f} MB/s, {r['chunks'] / r['seconds']:.0f} chunks/s, "
                f"peak RSS {r['rss_mb']:.1f} MB ({r['chunks']} chunks)"
            )
    finally:
        os.unlink(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
