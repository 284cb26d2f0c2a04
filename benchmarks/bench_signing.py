"""Cost of MAVLink 2 signing per message in the codec: SET_ATTITUDE_TARGET packed and parsed,
unsigned and signed (HMAC-SHA-256 truncated to 48 bits, 13 more bytes on the wire). Prints the
minimum over repeats (the least disturbed run on a shared machine).

    .venv/bin/python benchmarks/bench_signing.py [--messages N] [--repeats K]
"""

from __future__ import annotations

import argparse
import time

from drivers.mavlink.codec import MavCodec

KEY = bytes(range(32))
TARGET = ("set_attitude_target", 1, 1, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)


def run(signed: bool, n: int) -> tuple[float, float, int]:
    """(encode µs, decode µs, frame bytes) per message."""
    tx, rx = MavCodec(255, 190), MavCodec(1, 1)
    if signed:
        tx.enable_signing(KEY, 10**12)
        rx.enable_signing(KEY, 10**12)
    t0 = time.perf_counter()
    frames = [tx.encode(*TARGET) for _ in range(n)]
    t1 = time.perf_counter()
    for f in frames:
        if len(rx.decode(f)) != 1:
            raise AssertionError("frame refused")
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6, len(frames[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--messages", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    for signed in (False, True):
        runs = [run(signed, a.messages) for _ in range(a.repeats)]
        enc, dec = min(r[0] for r in runs), min(r[1] for r in runs)
        print(f"{'signed  ' if signed else 'unsigned'}: encode {enc:6.1f} us, decode {dec:6.1f} us, "
              f"frame {runs[0][2]} bytes")


if __name__ == "__main__":
    main()
