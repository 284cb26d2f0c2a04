"""``take_messages``: the raw MAVLink messages of the flight log, both directions, over a real UDP
socket on loopback against the ArduPilot-like emulator stepped in real time; the bounded buffer."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec, mav
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import UdpTransport
from groundstation.config import Config, load_config
from groundstation.core.types import AttitudeCommand, FlightMode
from groundstation.ports import RawMessage

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


class Vehicle:
    """World + emulator served on a bound UDP socket, stepped in real time."""

    def __init__(self) -> None:
        self.cfg: Config = load_config(None, ["sim.camera.rate_hz=1"])
        self.world = World(self.cfg)
        self.transport = UdpTransport(bind=("127.0.0.1", 0))
        self.emu = make_emulator(self.world, self.cfg, self.transport)
        self.runner = SimRunner(self.world, self.emu)
        self.runner.start_realtime()
        self.url = f"udpout:127.0.0.1:{self.transport.local_port}"

    def stop(self) -> None:
        self.runner.stop()
        self.transport.close()


@pytest.fixture
def vehicle() -> Iterator[Vehicle]:
    v = Vehicle()
    try:
        yield v
    finally:
        v.stop()


def decoded(msgs: list[RawMessage]) -> list[tuple[RawMessage, object]]:
    """Each raw message parsed alone by a fresh parser: it must be exactly one whole message."""
    out = []
    for m in msgs:
        parsed = MavCodec(42, 42).decode(m.raw)
        assert len(parsed) == 1, m
        out.append((m, parsed[0]))
    return out


def test_heartbeat_and_attitude_target_both_directions(vehicle: Vehicle):
    cfg = vehicle.cfg
    link = ArduPilotLink(vehicle.url, MonotonicClock(), cfg.link)
    try:
        link.connect(5.0)
        assert link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
        assert link.params.prepare_attitude_control().thrust_is_thrust
        assert all(link.request_rates({"ATTITUDE_TARGET": 10.0}).values())
        link.set_hover_throttle(vehicle.world.hover_throttle, vehicle.world.hover_thrust_n)
        link.take_messages()
        cmd = AttitudeCommand(0.0, LEVEL, 0.8 * vehicle.world.hover_thrust_n)
        with vehicle.runner.lock:
            n_targets = vehicle.emu.targets_received
        timing = link.send_attitude_target(cmd)
        assert 0.0 < timing.encode_s < 0.05 and 0.0 < timing.write_s < 0.05
        time.sleep(1.6)  # at least one HEARTBEAT each way (1 Hz)
        msgs = decoded(link.take_messages())
        throttle = link.throttle_for(cmd)
        with vehicle.runner.lock:
            assert vehicle.emu.targets_received == n_targets + 1
            got_thrust = vehicle.emu.target.value
    finally:
        link.close()

    def of(kind: str, outgoing: bool) -> list:
        return [p for m, p in msgs if m.outgoing is outgoing and p.get_type() == kind]

    ours = of("HEARTBEAT", True)
    assert ours and all(p.get_srcSystem() == cfg.link.system_id and p.type == mav.MAV_TYPE_GCS
                        for p in ours)
    theirs = of("HEARTBEAT", False)
    assert theirs and all(p.get_srcSystem() == 1
                          and p.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA for p in theirs)
    (target,) = of("SET_ATTITUDE_TARGET", True)
    assert target.get_srcSystem() == cfg.link.system_id and target.type_mask == 0b111
    assert target.thrust == pytest.approx(throttle, abs=1e-6)  # float32 on the wire
    assert list(target.q) == pytest.approx(list(LEVEL))
    assert got_thrust == pytest.approx(target.thrust, abs=1e-6)  # the bytes the vehicle flew
    assert of("ATTITUDE_TARGET", False)  # the vehicle's echo, the other direction
    for outgoing in (True, False):  # each direction in order
        ts = [m.t_s for m, _ in msgs if m.outgoing is outgoing]
        assert ts == sorted(ts)
    assert link.health().counters["raw_dropped"] == 0


def test_bounded_buffer_counts_what_it_drops(vehicle: Vehicle):
    capacity = 8
    link = ArduPilotLink(vehicle.url, MonotonicClock(), vehicle.cfg.link, raw_capacity=capacity)
    try:
        link.connect(5.0)
        assert all(link.request_rates({"ATTITUDE": 20.0}).values())
        link.set_hover_throttle(vehicle.world.hover_throttle, vehicle.world.hover_thrust_n)
        time.sleep(1.0)
        link.send_attitude_target(AttitudeCommand(0.0, LEVEL, 1.0))
    finally:
        link.close()  # the reader stops: the counts below are final
    kept = link.take_messages()
    codec = link.session.codec
    dropped = link.health().counters["raw_dropped"]
    assert len(kept) == capacity
    assert dropped == codec.sent + codec.decoded - capacity > 20
    assert [m for m in decoded(kept) if m[1].get_type() == "SET_ATTITUDE_TARGET"]  # the newest
    assert link.take_messages() == []
