"""The PX4 driver's raw messages for the flight log (flight.tlog): MAVSDK's own forwarding, to a local
socket.

MAVSDK 4.x's Python binding hands out no bytes: no ``mavlink_passthrough`` plugin (3.x had one
over gRPC), and ``mavlink_direct`` gives decoded JSON. A second, parallel pymavlink listener on PX4's
GCS port (14550) would record another link (the GCS link's streams, without our setpoints and
commands, and without what MAVSDK asked for on the offboard link). So: the driver adds a second
MAVSDK connection ``udpout://127.0.0.1:PORT`` with forwarding on (``add_any_connection_with_
forwarding``, also on the vehicle's connection) to a socket it reads itself. MAVSDK forwards every
message the vehicle sent on the offboard link unchanged (the message as received: sequence
numbers, ids, signature): the incoming side of exactly the link the driver flies on. Outgoing,
MAVSDK 4.1 sends only its HEARTBEAT on every connection; its commands, parameter requests and
offboard setpoints go to the vehicle's connection alone, so they are NOT in the tlog (measured
against the emulator: 3 s after connect, 294 incoming messages of 15 types, 5 outgoing, all
HEARTBEAT). Nothing is ever sent back.

TIMESYNC replies come through here too (``on_timesync``): PX4 v1.15 leaves the reply's target
fields uninitialised (mavlink_timesync.cpp; 200 / 111 measured on SIH), and MAVSDK 4.x delivers a
message addressed to another system to no plugin (mavlink_direct saw PX4's own TIMESYNC requests,
not one reply), but forwards it: that was the pre-flight's "offset unknown".

Direction: a message from the vehicle's system id is incoming, one from our ids outgoing; another
system's message (MAVSDK forwards those too) is incoming. Times are the ground time the tap read
it (within a fraction of a millisecond of MAVSDK's own send or receive, on loopback).
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
from collections import deque
from collections.abc import Callable

from groundstation.ports import Clock, RawMessage

log = logging.getLogger("drivers.px4.link")


def _frames(buf: bytes) -> list[bytes]:
    """Whole MAVLink 1/2 frames of one datagram (MAVSDK sends one or more per datagram)."""
    out = []
    i = 0
    while i < len(buf):
        magic = buf[i]
        if magic == 0xFD and i + 10 <= len(buf):
            n = 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
        elif magic == 0xFE and i + 6 <= len(buf):
            n = 8 + buf[i + 1]
        else:
            break
        out.append(buf[i:i + n])
        i += n
    return out


def _source_system(frame: bytes) -> int:
    return frame[5] if frame[0] == 0xFD else frame[3]


def timesync_of(frame: bytes) -> tuple[int, int] | None:
    """(tc1, ts1) of a TIMESYNC frame (MAVLink 2 trims trailing zero bytes), else None."""
    if frame[0] == 0xFD:
        if len(frame) < 12 or int.from_bytes(frame[7:10], "little") != TIMESYNC_ID:
            return None
        payload = frame[10:10 + frame[1]]
    else:
        if len(frame) < 8 or frame[5] != TIMESYNC_ID:
            return None
        payload = frame[6:6 + frame[1]]
    tc1, ts1 = struct.unpack("<qq", payload[:16].ljust(16, b"\0"))
    return tc1, ts1


TIMESYNC_ID = 111


class Px4Tap:
    """A local UDP socket MAVSDK forwards to; :meth:`take` returns what came, in order."""

    def __init__(self, clock: Clock, our_system_id: int, capacity: int = 20000,
                 on_timesync: Callable[[int, int, int, float], None] | None = None):
        """``on_timesync(system_id, tc1, ts1, t)`` for every incoming TIMESYNC (tap thread)."""
        self._clock = clock
        self._on_timesync = on_timesync
        self._ours = our_system_id
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.2)
        self._q: deque[RawMessage] = deque()
        self._capacity = capacity
        self._lock = threading.Lock()
        self.dropped = 0
        self._running = True
        self._thread = threading.Thread(target=self._run, name="px4-tap", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """for MAVSDK's ``add_any_connection_with_forwarding``"""
        return f"udpout://127.0.0.1:{self._sock.getsockname()[1]}"

    def _run(self) -> None:
        while self._running:
            try:
                buf = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            t = self._clock.now()
            frames = _frames(buf)
            with self._lock:
                for f in frames:
                    if len(self._q) >= self._capacity:
                        self._q.popleft()
                        self.dropped += 1
                    self._q.append(RawMessage(_source_system(f) == self._ours, t, f))
            if self._on_timesync is None:
                continue
            for f in frames:
                sysid = _source_system(f)
                ts = timesync_of(f) if sysid != self._ours else None
                if ts is not None:
                    self._on_timesync(sysid, ts[0], ts[1], t)

    def take(self) -> list[RawMessage]:
        with self._lock:
            out = list(self._q)
            self._q.clear()
        return out

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._sock.close()
