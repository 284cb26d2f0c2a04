"""Vehicle-link benchmark: telemetry decode rate and send_attitude_target call-to-socket latency.

Targets (issue 4): decode >= 20 000 telemetry messages/s on one core; send_attitude_target p99 <= 1
ms. Prints medians over repeated runs, with pymavlink's bare parser as the baseline run side by side
(the driver adds time stamping, validation and conversion to typed samples on top of it).

    .venv/bin/python benchmarks/bench_link.py [--messages N] [--repeats K] [--calls M]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import UdpTransport, pipe_pair
from groundstation.config import load_config
from groundstation.core.types import AttitudeCommand


def telemetry_bytes(n: int) -> bytes:
    """A realistic mix: ATTITUDE, HIGHRES_IMU, LOCAL_POSITION_NED, GLOBAL_POSITION_INT."""
    v = MavCodec(1, 1)
    rng = np.random.default_rng(1)
    out = [v.encode("heartbeat", 2, 3, 89, 20, 3)]
    for k in range(n):
        t_ms = 1000 + k
        r = rng.normal(0.0, 0.05, 6)
        kind = k % 4
        if kind == 0:
            out.append(v.encode("attitude", t_ms, *r))
        elif kind == 1:
            out.append(v.encode("highres_imu", t_ms * 1000, r[0], r[1], -9.8 + r[2], r[3], r[4],
                                r[5],
                                0.2, 0, 0.4, 1013.0, 0, 10.0, 25.0, 0x1FFF))
        elif kind == 2:
            out.append(v.encode("local_position_ned", t_ms, r[0], r[1], -2 + r[2], r[3], r[4],
                                r[5]))
        else:
            out.append(v.encode("global_position_int", t_ms, -353632610, 1491652300, 586000, 2000,
                                12, -5, 3, 9000))
    return b"".join(out)


def bench_baseline(data: bytes, chunk: int = 4096) -> float:
    c = MavCodec(255, 190)
    t = time.perf_counter()
    n = 0
    for i in range(0, len(data), chunk):
        n += len(c.decode(data[i:i + chunk]))
    return n / (time.perf_counter() - t)


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        self.t += 1e-6
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def bench_driver(data: bytes, chunk: int = 4096) -> tuple[float, int]:
    gs, veh = pipe_pair()
    link = ArduPilotLink(gs, _Clock(), threaded=False)
    veh.write(data[:200])  # the heartbeat: identify
    link.connect(1.0)
    link.poll()
    t = time.perf_counter()
    n_samples = 0
    s = link.session
    before = s.messages_received
    for i in range(0, len(data), chunk):
        veh.write(data[i:i + chunk])
        n_samples += len(link.poll())
    dt = time.perf_counter() - t
    return (s.messages_received - before) / dt, n_samples


def bench_latency(calls: int) -> list[float]:
    cfg = load_config(None, ["sim.camera.rate_hz=1"])
    world = World(cfg)
    server = UdpTransport(bind=("127.0.0.1", 0))
    emu = make_emulator(world, cfg, server)
    runner = SimRunner(world, emu)
    runner.start_realtime()
    link = ArduPilotLink(f"udpout:127.0.0.1:{server.local_port}", MonotonicClock(), cfg.link)
    try:
        link.connect(5.0)
        link.set_hover_throttle(0.36, world.hover_thrust_n)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        lat = []
        for k in range(calls):
            cmd = AttitudeCommand(0.0, q, world.hover_thrust_n * (1.0 + 0.01 * (k % 7)))
            t0 = time.perf_counter()
            link.send_attitude_target(cmd)
            lat.append(time.perf_counter() - t0)
            time.sleep(0.002)
            if k % 50 == 0:
                link.poll()
        return lat
    finally:
        link.close()
        runner.stop()
        server.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--messages", type=int, default=40000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--calls", type=int, default=3000)
    args = ap.parse_args()
    data = telemetry_bytes(args.messages)
    base = [bench_baseline(data) for _ in range(args.repeats)]
    drv = [bench_driver(data)[0] for _ in range(args.repeats)]
    mb, md = statistics.median(base), statistics.median(drv)
    print(f"decode, pymavlink parser only (baseline): median {mb:9.0f} msg/s")
    print(f"decode, ArduPilotLink (parse + stamp + typed samples): median {md:9.0f} msg/s "
          f"({md / mb:.2f} x baseline; target >= 20000)")
    lat = np.array(bench_latency(args.calls)) * 1e3
    print(f"send_attitude_target call-to-socket latency over {len(lat)} calls (real UDP): "
          f"median {np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, "
          f"max {lat.max():.3f} ms (target p99 <= 1 ms)")


if __name__ == "__main__":
    main()
