"""Plausibility at the decoder (issue 12 §2): valid MAVLink frames carrying absurd finite values (a
1e30 accelerometer, a 1e30 m/s velocity, a 1e9 rad/s body rate, a 100 km position jump, a vehicle
time of 2^63 µs) are dropped and counted in ``counters["implausible"]`` (and in
``invalid_messages``), like the NaN samples; ordinary telemetry keeps flowing."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.mavlink.codec import MavCodec
from groundstation.core.frames import euler_to_quat
from groundstation.core.plausibility import SensorBounds, implausible
from groundstation.core.types import (
    AttitudeSample,
    ImuSample,
    PositionSample,
    VelocitySample,
)
from tests.links.lockrig import make_lockrig


@pytest.fixture
def r():
    rig = make_lockrig()
    rig.link.connect()
    rig.link.request_rates({"ATTITUDE": 20.0, "HIGHRES_IMU": 20.0, "LOCAL_POSITION_NED": 10.0})
    rig.idle(1.0)
    return rig


def test_absurd_values_dropped_and_counted(r):
    v = MavCodec(1, 1)
    t = int(r.emu.time_boot_s * 1000) + 1
    h0 = r.link.health()
    n0 = h0.counters["implausible"]
    n_samples = len(r.samples)
    frames = [
        v.encode("highres_imu", t * 1000, 0.0, 0.0, 1e30, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        v.encode("highres_imu", t * 1000 + 1, 0.0, 0.0, -9.8, 1e9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        v.encode("attitude", t, 0.0, 0.0, 0.0, 0.0, 1e9, 0.0),
        # position 100 km away (a jump) and a 1e30 m/s velocity in one message: two samples
        v.encode("local_position_ned", t + 1, 1e5 - 1.0, 0.0, 0.0, 1e30, 0.0, 0.0),
        v.encode("global_position_int", t + 2, 1, 1, 1, 1, 30000, 0, 0, 0),  # 300 m/s
        v.encode("highres_imu", 2**63, 0.0, 0.0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
    ]
    for f in frames:
        r.vehicle_end.write(f)
    r.idle(0.3)
    h = r.link.health()
    assert h.counters["implausible"] - n0 == 7
    assert h.invalid_messages - h0.invalid_messages == 7
    bounds = SensorBounds()
    prev = None
    fresh = r.samples[n_samples:]
    for s in fresh:
        if isinstance(s, AttitudeSample | ImuSample | VelocitySample | PositionSample):
            assert implausible(s, bounds, prev) is None, s
        if isinstance(s, PositionSample):
            prev = s
    assert sum(isinstance(s, ImuSample) for s in fresh) >= 4  # still flowing
    assert sum(isinstance(s, AttitudeSample) for s in fresh) >= 4


def test_attitude_angles_out_of_their_range_are_dropped(r):
    """Any finite Euler angles make a unit quaternion: a roll of 3e9 rad (the fault campaign's
    mutated frames) once passed every check and pointed the flow window off the image. Angles
    beyond the message's range are dropped; the range's edges are kept."""
    v = MavCodec(1, 1)
    t = int(r.emu.time_boot_s * 1000) + 1
    n0 = r.link.health().counters["implausible"]
    n_samples = len(r.samples)
    bad = [(3.0e9, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1e38), (-3.3, 0.0, 0.0), (0.0, 0.0, -4.0)]
    edge = [(-3.1415, 0.0, 0.0), (0.0, 1.5707, 0.0), (0.0, 0.0, 6.2)]  # yaw in [0, 2π] is kept
    for k, (roll, pitch, yaw) in enumerate(bad + edge):
        r.vehicle_end.write(v.encode("attitude", t + k, roll, pitch, yaw, 0.0, 0.0, 0.0))
    r.idle(0.3)
    assert r.link.health().counters["implausible"] - n0 == len(bad)
    kept = [s for s in r.samples[n_samples:] if isinstance(s, AttitudeSample)]
    for roll, pitch, yaw in edge:
        q = euler_to_quat(roll, pitch, yaw)
        assert any(min(np.abs(s.q_ned_frd - q).max(), np.abs(s.q_ned_frd + q).max()) < 1e-6
                   for s in kept), (roll, pitch, yaw)
