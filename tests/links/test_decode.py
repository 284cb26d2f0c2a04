"""MAVLink telemetry → typed samples: units, frames, absent data, and the scalar quaternion path."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.mavlink import decode
from drivers.mavlink.codec import MavCodec
from drivers.mavlink.modes import (
    COPTER_MODES,
    PX4_MODES,
    copter_mode,
    px4_custom_mode,
    px4_mode,
    px4_split,
)
from groundstation.core.frames import euler_to_quat, quat_to_euler


def roundtrip(name, *args):
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    (m,) = rx.decode(tx.encode(name, *args))
    return m


@settings(max_examples=300, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_scalar_euler_quat_matches_the_core(r, p, y):
    a, b = np.array(decode.euler_quat(r, p, y)), euler_to_quat(r, p, y)
    assert np.allclose(a, b, atol=1e-12) or np.allclose(a, -b, atol=1e-12)
    assert np.allclose(quat_to_euler(a), quat_to_euler(b), atol=1e-9)


def test_attitude_and_imu_units():
    m = roundtrip("attitude", 1500, 0.1, -0.2, 1.0, 0.01, 0.02, 0.03)
    (s,) = decode.attitude(m, 1.0, 1.1)
    assert np.allclose(quat_to_euler(s.q_ned_frd), (0.1, -0.2, 1.0), atol=1e-6)
    assert np.allclose(s.omega_frd, (0.01, 0.02, 0.03), atol=1e-6)
    assert decode.vehicle_time_s(m) == pytest.approx(1.5)
    m = roundtrip("scaled_imu", 10, 0, 0, -1000, 100, 0, -50, 0, 0, 0)
    (i,) = decode.scaled_imu(m, 0, 0)
    assert np.allclose(i.accel_frd, (0, 0, -9.80665)) and np.allclose(i.gyro_frd, (0.1, 0, -0.05))
    m = roundtrip("highres_imu", 2_000_000, 0, 0, -9.8, 0.1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert decode.vehicle_time_s(m) == pytest.approx(2.0)


def test_position_velocity_battery():
    m = roundtrip("local_position_ned", 10, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)
    p, v = decode.local_position_ned(m, 0, 0)
    assert np.allclose(p.p_ned, (1, 2, -3)) and np.allclose(v.v_ned, (0.1, 0.2, -0.3), atol=1e-6)
    m = roundtrip("global_position_int", 10, 0, 0, 0, 0, 0, 0, 0, 65535)
    assert decode.global_position_int(m, 0, 0) == []  # ArduPilot without an origin: all zeros
    m = roundtrip("global_position_int", 10, 1, 1, 1, 1, 150, -20, 30, 0)
    (v,) = decode.global_position_int(m, 0, 0)
    assert np.allclose(v.v_ned, (1.5, -0.2, 0.3))
    m = roundtrip("sys_status", 0, 0, 0, 0, 12600, -1, -1, 0, 0, 0, 0, 0, 0)
    (b,) = decode.sys_status(m, 0, 5.0)
    assert (b.voltage_v, b.current_a, b.remaining_pct) == (12.6, -1.0, -1.0)
    m = roundtrip("battery_status", 0, 0, 0, 0, [4100, 4100, 4100] + [65535] * 7, 1234, 0, 0, 77)
    (b,) = decode.battery_status(m, 0, 5.0)
    assert b.voltage_v == pytest.approx(12.3) and b.current_a == pytest.approx(12.34)
    assert b.remaining_pct == 77


def test_nonfinite_fields_rejected():
    m = roundtrip("attitude", 1, float("nan"), 0, 0, 0, 0, 0)
    with pytest.raises(ValueError):
        decode.attitude(m, 0, 0)
    m = roundtrip("highres_imu", 1, 0, float("inf"), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(ValueError):
        decode.highres_imu(m, 0, 0)


def test_mode_encodings():
    assert COPTER_MODES[copter_mode(20)] == 20 and copter_mode(99).value == "UNKNOWN"
    for mode, (main, sub) in PX4_MODES.items():
        c = px4_custom_mode(main, sub)
        assert px4_split(c) == (main, sub) and px4_mode(c) is mode
    assert px4_custom_mode(6, 0) == 0x60000  # OFFBOARD


def test_a_truncated_datagram_does_not_swallow_the_next_one():
    """On UDP a frame never spans datagrams: a cut frame is dropped at its datagram's end and the
    next datagram's HEARTBEAT still arrives (it was lost, and with it the link, under mutated
    frames); a byte stream keeps joining its pieces."""
    tx = MavCodec(1, 1)
    hb = tx.encode("heartbeat", 2, 3, 0, 0, 4)
    att = tx.encode("attitude", 1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    for cut in (1, 3, 5, 8, 12, len(att) - 1):
        rx = MavCodec(255, 190)
        assert rx.decode_datagram(att[:cut]) == []
        assert [m.get_type() for m in rx.decode_datagram(hb)] == ["HEARTBEAT"]
        assert [m.get_type() for m in rx.decode_datagram(att)] == ["ATTITUDE"]
        assert rx.bad_frames >= 1 and rx.bad_bytes >= 1
    stream = MavCodec(255, 190)  # a byte stream: the two halves of one frame are one frame
    assert stream.decode(att[:7]) == [] and [m.get_type() for m in stream.decode(att[7:])] == ["ATTITUDE"]
