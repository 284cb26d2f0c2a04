"""EXTENDED_SYS_STATE from the emulated ArduPilot through the real driver (MAVLink bytes, the
session's decoding): the land detector's state as typed samples, ON_GROUND on the ground and IN_AIR
in flight; an undefined landed_state is dropped and counted, never passed on."""

from __future__ import annotations

import time

import pytest

from drivers.mavlink.codec import MavCodec
from groundstation.core.types import LandedState, LandedStateSample
from tests.links.lockrig import make_lockrig
from tests.links.rig import make_rig


def _landed(samples) -> list[LandedStateSample]:
    return [s for s in samples if isinstance(s, LandedStateSample)]


def test_landed_state_decoded_on_the_ground_and_in_flight():
    r = make_lockrig(("sim.autopilot.estimator_ready_s=1.0",))
    r.link.connect()
    ok = r.link.request_rates(r.cfg.link.rates_hz())
    assert ok["EXTENDED_SYS_STATE"], ok
    r.idle(1.0)
    ground = _landed(r.samples)
    # 5 Hz requested: about 5 in a second, all ON_GROUND (disarmed on the terrain)
    assert len(ground) >= 4 and {s.state for s in ground} == {LandedState.ON_GROUND}
    assert all(s.t_recv_s <= r.clock.now() for s in ground)
    r.ready_to_fly()
    r.settle_at(1.0)
    n = len(r.samples)
    r.idle(0.6)  # the emulator's own hover hold keeps it up meanwhile
    air = _landed(r.samples[n:])
    assert air and air[-1].state is LandedState.IN_AIR


def test_unknown_landed_state_dropped_and_counted():
    r = make_lockrig()
    r.link.connect()
    r.link.request_rates({"EXTENDED_SYS_STATE": 0.0})  # the vehicle's own stream off
    r.idle(0.3)
    v = MavCodec(1, 1)
    n0 = r.link.health().counters["unknown_enum"]
    m0 = len(_landed(r.samples))
    r.vehicle_end.write(v.encode("extended_sys_state", 0, 9))  # MAV_LANDED_STATE has 0..4
    r.vehicle_end.write(v.encode("extended_sys_state", 0, 2))
    r.idle(0.2)
    assert r.link.health().counters["unknown_enum"] == n0 + 1
    got = _landed(r.samples)[m0:]
    assert [s.state for s in got] == [LandedState.IN_AIR]


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_landed_state_over_udp_from_both_links(kind):
    """Over a real UDP socket, through pymavlink (ArduPilot) and MAVSDK's landed state (PX4)."""
    r = make_rig(kind)
    try:
        r.link.connect(10.0)
        assert r.link.request_rates({"EXTENDED_SYS_STATE": 5.0})["EXTENDED_SYS_STATE"]
        got: list[LandedStateSample] = []
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            got += _landed(r.link.poll())
            time.sleep(0.02)
        assert got and got[0].state is LandedState.ON_GROUND
    finally:
        r.link.close()
        r.runner.stop()
        r.transport.close()
