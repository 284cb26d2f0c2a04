"""The PX4 driver's tap (drivers/px4/tap.py): whole frames out of MAVSDK's forwarded datagrams, and
TIMESYNC read from the bytes (the replies MAVSDK 4.x hands to no plugin), over a real UDP socket."""

from __future__ import annotations

import socket
import time

from drivers.clock import MonotonicClock
from drivers.mavlink.codec import MavCodec
from drivers.px4.tap import Px4Tap, timesync_of


def test_timesync_read_from_trimmed_mavlink2_payloads():
    px4 = MavCodec(1, 1)
    reply = px4.encode("timesync", 71000123456789, 5)  # ts1 = 5: MAVLink 2 trims its zero bytes
    assert reply[1] < 16  # trimmed on the wire
    assert timesync_of(reply) == (71000123456789, 5)
    assert timesync_of(px4.encode("heartbeat", 2, 12, 0, 0, 3)) is None


def test_tap_splits_datagrams_sorts_directions_and_hands_out_timesync():
    got: list[tuple[int, int, int]] = []
    tap = Px4Tap(MonotonicClock(), our_system_id=255,
                 on_timesync=lambda sysid, tc1, ts1, t: got.append((sysid, tc1, ts1)))
    px4, us = MavCodec(1, 1), MavCodec(255, 190)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = int(tap.url.rsplit(":", 1)[1])
        two = px4.encode("heartbeat", 2, 12, 0, 0, 3) + px4.encode("timesync", 42_000_000, 77)
        s.sendto(two, ("127.0.0.1", port))  # two frames in one datagram
        s.sendto(us.encode("timesync", 0, 99), ("127.0.0.1", port))  # ours: not a reply
        end = time.monotonic() + 2.0
        msgs = []
        while len(msgs) < 3 and time.monotonic() < end:
            msgs += tap.take()
            time.sleep(0.01)
    finally:
        s.close()
        tap.close()
    assert [m.outgoing for m in msgs] == [False, False, True]
    assert msgs[0].raw == two[:len(msgs[0].raw)] and msgs[1].raw == two[len(msgs[0].raw):]
    assert got == [(1, 42_000_000, 77)] and tap.dropped == 0
