"""What a flood of mutated datagrams costs the ground station's MAVLink reader, end to end
(issue 12 §8, "100000 mutated frames"): decode *and* dispatch, through ``MavlinkSession.service``
on a real UDP socket, per mutation kind, against the same number of valid telemetry datagrams.

A session locked on a vehicle (sysid 1) receives, per kind, 2000 datagrams made by the fault
campaign's mutator (drivers/faults/mutate.py) from a mix of genuine telemetry frames (ATTITUDE,
HIGHRES_IMU, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, TIMESYNC, SYS_STATUS, EXTENDED_SYS_STATE);
it is serviced until the socket is empty. Prints the reader's CPU time (thread time) per datagram,
the longest ``service()`` call, the longest the session lock was held in one go (what the flight
loop's ``poll()`` and ``health()`` may wait), the most datagrams one call read, and what was
counted.

    python benchmarks/bench_flood_service.py
"""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.clock import MonotonicClock  # noqa: E402
from drivers.faults.mutate import KINDS, Mutator  # noqa: E402
from drivers.mavlink.codec import MavCodec, mav  # noqa: E402
from drivers.mavlink.session import MavlinkSession  # noqa: E402
from drivers.transport import UdpTransport  # noqa: E402
from groundstation.config import load_config  # noqa: E402

N = 2000


class TimedLock:
    """The session lock, timed from the outermost acquire to its release (this benchmark is
    single-threaded), in the reader's CPU time (thread time: free of this busy machine's
    preemptions): how long the flight loop's poll() or health() could wait for it."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.depth = 0
        self.t0 = 0.0
        self.longest = 0.0

    def __enter__(self) -> TimedLock:
        self.inner.acquire()
        self.depth += 1
        if self.depth == 1:
            self.t0 = time.thread_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.depth -= 1
        if self.depth == 0:
            self.longest = max(self.longest, time.thread_time() - self.t0)
        self.inner.release()


def genuine(vehicle: MavCodec, k: int) -> bytes:
    ms = 10_000 + 10 * k
    frames = [
        lambda: vehicle.encode("attitude", ms, 0.01, -0.02, 0.3, 0.001, 0.002, 0.003),
        lambda: vehicle.encode("highres_imu", ms * 1000, 0.1, 0.0, -9.8, 0.01, 0.0, 0.0, 0.2, 0.0, 0.4,
                               1000.0, 0.0, 10.0, 25.0, 0x1FF, 0),
        lambda: vehicle.encode("local_position_ned", ms, 0.1, 0.2, -1.0, 0.5, 0.0, 0.0),
        lambda: vehicle.encode("global_position_int", ms, 473977420, 85455940, 500000, 1000, 50, 0, 0, 0),
        lambda: vehicle.encode("timesync", 10**9 + ms * 10**6, 12345),
        lambda: vehicle.encode("sys_status", 0, 0, 0, 500, 12000, 700, 90, 0, 0, 0, 0, 0, 0),
        lambda: vehicle.encode("extended_sys_state", 0, mav.MAV_LANDED_STATE_IN_AIR),
    ]
    return frames[k % len(frames)]()


def run(kind: str | None, seed: int) -> dict[str, float]:
    cfg = load_config().link
    ground = UdpTransport(bind=("127.0.0.1", 0))
    s = MavlinkSession(ground, MonotonicClock(), cfg, threaded=False)
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    addr = ("127.0.0.1", ground.local_port)
    vehicle = MavCodec(1, 1)
    veh.sendto(vehicle.encode("heartbeat", mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                              mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_ACTIVE), addr)
    time.sleep(0.01)
    s.service()
    assert s.first_heartbeat is not None
    lock = TimedLock(s.lock)
    s.lock = lock  # type: ignore[assignment]
    mut = Mutator(seed)
    grams: list[bytes] = []
    k = 0
    while len(grams) < N:
        f = genuine(vehicle, k)
        k += 1
        if kind is None:
            grams.append(f)
            continue
        out = mut.mutate(f, kind)
        if out is not None:
            grams.append(out[1])
    cpu = 0.0
    longest = 0.0
    most = 0
    sent = 0
    datagrams0 = s.datagrams_read if hasattr(s, "datagrams_read") else 0
    while sent < len(grams):  # bursts of 500: what the socket buffer holds for sure
        for g in grams[sent:sent + 500]:
            veh.sendto(g, addr)
        sent += 500
        time.sleep(0.005)
        while True:
            before = s.datagrams_read if hasattr(s, "datagrams_read") else 0
            t0, w0 = time.thread_time(), time.perf_counter()
            s.service()
            cpu += time.thread_time() - t0
            longest = max(longest, time.perf_counter() - w0)
            n = (s.datagrams_read - before) if hasattr(s, "datagrams_read") else -1
            most = max(most, n)
            if not ground.wait(0.0):
                break
    veh.close()
    ground.close()
    lock_counts = s.vehicle.counts if hasattr(s, "vehicle") else {}  # the vehicle lock's own
    c = {**s.counters, **lock_counts}
    return {"us": cpu / len(grams) * 1e6, "longest_ms": longest * 1e3, "most": most,
            "lock_ms": lock.longest * 1e3,
            "read": (s.datagrams_read - datagrams0) if hasattr(s, "datagrams_read") else -1,
            "counted": s.codec.bad_frames + s.codec.unknown + s.codec.decoded - 1,
            "events": sum(1 for x in s.samples if type(x).__name__ == "LinkEvent"),
            "dropped": c["foreign_system"] + c["other_component"] + c["nonfinite"] + c["implausible"]
            + c["out_of_order"] + c["unknown_enum"] + s.codec.bad_frames}


def main() -> None:
    print(f"{'datagrams':<12} {'n':>5} {'reader CPU µs each':>19} {'longest service()':>18} "
          f"{'longest lock hold (CPU)':>24} {'most per call':>14} {'frames counted':>15} {'link events':>12}")
    for kind in (None, *KINDS):
        r = run(kind, seed=1)
        print(f"{kind or 'valid':<12} {N:>5} {r['us']:>19.1f} {r['longest_ms']:>15.1f} ms "
              f"{r['lock_ms']:>21.2f} ms {r['most']:>14} {r['counted']:>15} {r['events']:>12}")


if __name__ == "__main__":
    main()
