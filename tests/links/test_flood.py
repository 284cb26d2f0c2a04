"""A flood of mutated frames on a real UDP socket (issue 12 §8, "100000 mutated frames"): the
reader takes it in bounded batches, counts every datagram, and pays no log line, no event and no
numpy repr per bad message (bench_flood_service.py gives the costs; bench_faults.py the flight)."""

from __future__ import annotations

import logging
import math
import pathlib
import socket

import pytest

from drivers.clock import MonotonicClock
from drivers.faults.mutate import KINDS, Mutator
from drivers.mavlink.codec import MavCodec, mav
from drivers.mavlink.session import SERVICE_BATCH, MavlinkSession
from drivers.mavlink.vehicle_lock import LISTED_MAX
from drivers.transport import UdpTransport
from groundstation.config import load_config
from groundstation.core.types import as_vector
from groundstation.ports import LinkEvent, LinkEventKind


@pytest.fixture
def rig():
    ground = UdpTransport(bind=("127.0.0.1", 0))
    s = MavlinkSession(ground, MonotonicClock(), load_config().link, threaded=False)
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", ground.local_port)
    vehicle = MavCodec(1, 1)
    veh.sendto(heartbeat(vehicle), addr)
    assert ground.wait(2.0)
    s.service()
    assert s.first_heartbeat is not None  # locked on sysid 1
    yield s, ground, lambda data: veh.sendto(data, addr), vehicle
    veh.close()
    ground.close()


def heartbeat(codec: MavCodec) -> bytes:
    return codec.encode("heartbeat", mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_ACTIVE)


def flood(vehicle: MavCodec, n: int) -> list[bytes]:
    mut = Mutator(seed=5)
    out: list[bytes] = []
    k = 0
    while len(out) < n:
        ms = 5000 + 10 * k
        genuine = (vehicle.encode("attitude", ms, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0) if k % 3 else
                   vehicle.encode("local_position_ned", ms, 0.1, 0.2, -1.0, 0.0, 0.0, 0.0) if k % 2 else
                   heartbeat(vehicle))
        k += 1
        m = mut.mutate(genuine, KINDS[k % len(KINDS)])
        if m is not None:
            out.append(m[1])
    return out


def serve_all(s: MavlinkSession, ground: UdpTransport) -> list[int]:
    """service() until the socket is empty; the datagrams each call read."""
    per_call = []
    while ground.wait(0.05):
        before = s.datagrams_read
        s.service()
        per_call.append(s.datagrams_read - before)
    return per_call


def test_a_flood_is_read_in_bounded_batches_and_every_datagram_counted(rig, caplog):
    s, ground, send, vehicle = rig
    grams = flood(vehicle, 600)
    for g in grams:
        send(g)
    n0 = s.datagrams_read
    with caplog.at_level(logging.DEBUG, logger="drivers"):
        per_call = serve_all(s, ground)
    # the flight loop's poll()/health() never wait behind more than one bounded batch
    assert per_call[0] == SERVICE_BATCH and max(per_call) <= SERVICE_BATCH, per_call
    assert s.datagrams_read - n0 == len(grams)
    c, codec = {**s.counters, **s.vehicle.counts}, s.codec
    dropped = (c["foreign_system"] + c["other_component"] + c["nonfinite"] + c["implausible"]
               + c["out_of_order"] + c["unknown_enum"] + codec.bad_frames + codec.unknown)
    accepted = s.messages_received - 1  # the locking heartbeat
    assert dropped + accepted >= len(grams)  # every datagram counted somewhere, none silently lost
    assert codec.bad_frames > 100 and c["foreign_system"] + c["other_component"] > 50
    assert c["nonfinite"] + c["implausible"] > 20
    # no log line at INFO or above and at most a few events for 600 bad datagrams
    loud = [r for r in caplog.records if r.levelno >= logging.INFO]
    events = [x for x in s.samples if isinstance(x, LinkEvent)]
    assert len(loud) <= 2 * LISTED_MAX and len(events) <= 2 * LISTED_MAX, (loud[:5], events[:5])


def test_forged_autopilot_ids_beyond_the_listed_ones_are_only_counted(rig, caplog):
    s, ground, send, _ = rig
    n = LISTED_MAX + 24
    with caplog.at_level(logging.WARNING, logger="drivers"):
        for sysid in range(2, 2 + n):
            send(heartbeat(MavCodec(sysid, 1)))
        serve_all(s, ground)
    assert s.vehicle.counts["second_autopilot"] == n
    assert len(s.other_autopilots) == LISTED_MAX
    events = [x for x in s.samples if isinstance(x, LinkEvent) and x.kind is LinkEventKind.SECOND_AUTOPILOT]
    assert len(events) == LISTED_MAX
    assert len([r for r in caplog.records if "second autopilot" in r.getMessage()]) == LISTED_MAX


def test_a_non_finite_vector_is_named_without_numpy_repr():
    """numpy's repr of a 3-vector with NaN costs ~0.4 ms: per message of a NaN flood."""
    with pytest.raises(ValueError) as exc:
        as_vector("v_ned", [math.nan, 1.0, math.inf], (3,))
    assert "[nan, 1.0, inf]" in str(exc.value) and "array" not in str(exc.value)


def test_datagrams_the_kernel_dropped_are_counted():
    """A reader that falls behind loses datagrams in the kernel (its receive buffer full), where
    nothing of ours sees them; the socket's drop count in /proc/net/udp does."""
    if not pathlib.Path("/proc/net/udp").exists():
        pytest.skip("no /proc/net/udp on this system: kernel drops cannot be read here")

    rx = UdpTransport(bind=("127.0.0.1", 0))
    try:
        rx._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a tiny buffer
        assert rx.kernel_drops() == 0
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(2000):  # nobody reads: most of these cannot fit
            tx.sendto(b"x" * 200, ("127.0.0.1", rx.local_port))
        tx.close()
        read = 0
        while batch := rx.read_datagrams(256):
            read += len(batch)
        drops = rx.kernel_drops()
        assert drops is not None and drops > 0 and read + drops == 2000, (read, drops)
    finally:
        rx.close()
    assert rx.kernel_drops() is None
