"""The forward's added latency per message (``--forward``, drivers/mavlink/forward.py): vehicle
bytes in at the ground station's socket → the same bytes out at a second ground station's socket.

A stand-in vehicle (a UDP socket sending ArduPilot-like frames, some of them signed) talks to an
``ArduPilotLink`` in real time (its reader thread, as ``fly`` runs it) with one ``udpout`` forward;
a second socket plays the second GCS. One message at a time (sent, then waited for), so the figure
is the path's latency, not queueing. The baseline is the same stand-in sending straight to the
second GCS's socket (one loopback hop): the difference is what the ground station adds (its
reader's wake-up, decoding, the vehicle checks, the forward's write). Prints medians and p99 in
microseconds and checks that every frame arrived byte for byte.

    .venv/bin/python benchmarks/bench_forward.py [--messages N] [--rate-hz R]
"""

from __future__ import annotations

import argparse
import socket
import threading
import time

import numpy as np

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec
from drivers.mavlink.forward import Forwarder
from groundstation.config.link import LinkConfig


def _frames(n: int) -> list[bytes]:
    """HEARTBEAT, ATTITUDE, HIGHRES_IMU in turn from sysid 1; every fourth one signed."""
    plain, signed = MavCodec(1, 1), MavCodec(1, 1)
    signed.enable_signing(bytes(range(32)), 10**12)
    out = []
    for k in range(n):
        v = signed if k % 4 == 3 else plain
        if k % 3 == 0:
            out.append(v.encode("heartbeat", 2, 3, 89, 20, 4))
        elif k % 3 == 1:
            out.append(v.encode("attitude", 1000 + k, 0.01, -0.02, 0.3, 0.0, 0.0, 0.0))
        else:
            out.append(v.encode("highres_imu", (1000 + k) * 1000, 0.1, 0.0, -9.8, 0.0, 0.0, 0.0,
                                0.2, 0, 0.4, 1013.0, 0, 10.0, 25.0, 0x1FFF))
    return out


def _udp(bind: bool = True) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if bind:
        s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def _measure(vehicle: socket.socket, to: tuple[str, int], gcs2: socket.socket,
             frames: list[bytes], period_s: float) -> tuple[list[float], int]:
    """Per frame: send, wait for it at ``gcs2``; the latencies (s) and the frames that differed
    or never came."""
    lat, bad = [], 0
    for f in frames:
        t0 = time.perf_counter()
        vehicle.sendto(f, to)
        try:
            got = gcs2.recv(65535)
        except TimeoutError:
            bad += 1
            continue
        lat.append(time.perf_counter() - t0)
        bad += got != f
        rest = period_s - (time.perf_counter() - t0)
        if rest > 0:
            time.sleep(rest)
    return lat, bad


def _stats(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=3000)
    ap.add_argument("--rate-hz", type=float, default=200.0, help="messages per second sent")
    args = ap.parse_args()
    frames = _frames(args.messages)
    period = 1.0 / args.rate_hz

    vehicle, gcs2 = _udp(), _udp()
    base_lat, base_bad = _measure(vehicle, gcs2.getsockname(), gcs2, frames, period)

    cfg = LinkConfig()
    fw = Forwarder([f"udpout:127.0.0.1:{gcs2.getsockname()[1]}"], cfg)
    gs_sock = _udp()
    gs_port = gs_sock.getsockname()[1]
    gs_sock.close()
    link = ArduPilotLink(f"udpin:127.0.0.1:{gs_port}", MonotonicClock(), cfg, forward=fw)
    try:
        stop = threading.Event()

        def beat() -> None:  # heartbeats until the link has locked on the stand-in
            while not stop.wait(0.05):
                vehicle.sendto(frames[0], ("127.0.0.1", gs_port))

        threading.Thread(target=beat, daemon=True).start()
        link.connect(5.0)
        stop.set()
        time.sleep(0.2)
        gcs2.settimeout(0.05)
        try:
            while True:
                gcs2.recv(65535)  # what the connection sent
        except TimeoutError:
            pass
        gcs2.settimeout(2.0)
        fwd_lat, fwd_bad = _measure(vehicle, ("127.0.0.1", gs_port), gcs2, frames, period)
        c = link.health().counters
    finally:
        link.close()
    bm, bp = _stats(base_lat)
    fm, fp = _stats(fwd_lat)
    print(f"{args.messages} messages at {args.rate_hz:g}/s, one at a time (1 in 4 signed)")
    print(f"  direct loopback hop (baseline):  median {bm:7.1f} us   p99 {bp:7.1f} us   "
          f"lost/changed {base_bad}")
    print(f"  through the ground station:      median {fm:7.1f} us   p99 {fp:7.1f} us   "
          f"lost/changed {fwd_bad}")
    print(f"  added by the forward:            median {fm - bm:7.1f} us   p99 {fp - bp:7.1f} us")
    print(f"  forward counters: out {c['forward_out']}, write errors {c['forward_write_errors']}")


if __name__ == "__main__":
    main()
