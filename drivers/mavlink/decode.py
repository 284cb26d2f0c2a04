"""MAVLink telemetry messages → the core's typed samples (units converted, frames named).

Each converter takes the decoded message and the ground times, and returns a sample or raises
``ValueError`` (non-finite or malformed fields: the core types reject them); the driver counts and
drops those. ``vehicle_time_s`` tells which field stamps a message.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from groundstation.core.frames import GRAVITY_MPS2
from groundstation.core.types import (
    Arr,
    AttitudeSample,
    BatterySample,
    ImuSample,
    LandedState,
    LandedStateSample,
    PositionSample,
    VelocitySample,
)

Sample = (AttitudeSample | ImuSample | VelocitySample | PositionSample | BatterySample
          | LandedStateSample)
Converter = Callable[[Any, float, float], list[Sample]]
"""``converter(msg, t_meas_s, t_recv_s)``"""


class UnknownEnum(ValueError):
    """A field holds a value its enum does not define (counted apart from non-finite fields)."""


class Implausible(ValueError):
    """A finite field outside the range its message defines (counted as "implausible")."""


_ANGLE_TOL_RAD = 1e-3


def _vec(*values: float) -> Arr:
    return np.array(values, dtype=float)


def vehicle_time_s(msg: Any) -> float | None:
    """The message's own vehicle timestamp (s since boot), None when it carries none."""
    t = getattr(msg, "time_boot_ms", None)
    if t is not None:
        return float(t) * 1e-3
    t = getattr(msg, "time_usec", None)
    if t is not None:
        return float(t) * 1e-6
    return None


def _finite(*values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"non-finite field {v!r}")


def euler_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """groundstation.core.frames.euler_to_quat in scalar math (the decode hot path; a test checks
    that they agree)."""
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


def attitude(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    """ATTITUDE: roll and yaw in [-π, π] (yaw [0, 2π] too: some autopilots send it so), pitch in
    [-π/2, π/2]. An angle beyond is no attitude, though any finite angles make a unit quaternion
    (a roll of 3e9 rad passed every later check and pointed the flow window off the image)."""
    _finite(msg.roll, msg.pitch, msg.yaw)
    tol = _ANGLE_TOL_RAD
    if (abs(msg.roll) > math.pi + tol or abs(msg.pitch) > 0.5 * math.pi + tol
            or not -math.pi - tol <= msg.yaw <= 2.0 * math.pi + tol):
        raise Implausible(f"ATTITUDE angles out of range: roll {msg.roll:.3g}, pitch "
                          f"{msg.pitch:.3g}, yaw {msg.yaw:.3g} rad")
    q = euler_quat(msg.roll, msg.pitch, msg.yaw)
    return [AttitudeSample(t_meas, t_recv, _vec(*q), _vec(msg.rollspeed, msg.pitchspeed,
                                                           msg.yawspeed))]


def attitude_quaternion(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
    _finite(*q)
    n = float(np.linalg.norm(q))
    if not 0.9 < n < 1.1:
        raise ValueError(f"ATTITUDE_QUATERNION: |q| = {n}")
    return [AttitudeSample(t_meas, t_recv, q / n, _vec(msg.rollspeed, msg.pitchspeed,
                                                       msg.yawspeed))]


def highres_imu(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    return [ImuSample(t_meas, t_recv, _vec(msg.xgyro, msg.ygyro, msg.zgyro),
                      _vec(msg.xacc, msg.yacc, msg.zacc))]


def scaled_imu(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    """SCALED_IMU / RAW_IMU as ArduPilot sends them: accel in milli-g, gyro in mrad/s."""
    return [ImuSample(t_meas, t_recv, _vec(msg.xgyro, msg.ygyro, msg.zgyro) * 1e-3,
                      _vec(msg.xacc, msg.yacc, msg.zacc) * 1e-3 * GRAVITY_MPS2)]


def local_position_ned(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    return [PositionSample(t_meas, t_recv, _vec(msg.x, msg.y, msg.z)),
            VelocitySample(t_meas, t_recv, _vec(msg.vx, msg.vy, msg.vz))]


def global_position_int(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    """Velocity only (cm/s); ArduPilot sends all zeros until it has an origin: nothing then."""
    if msg.lat == 0 and msg.lon == 0 and msg.alt == 0 and msg.vx == 0 and msg.vy == 0 \
            and msg.vz == 0:
        return []
    return [VelocitySample(t_meas, t_recv, _vec(msg.vx, msg.vy, msg.vz) * 1e-2)]


def sys_status(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    if msg.voltage_battery in (0, 65535):
        return []
    current = msg.current_battery * 1e-2 if msg.current_battery >= 0 else -1.0
    remaining = float(msg.battery_remaining) if msg.battery_remaining >= 0 else -1.0
    return [BatterySample(t_recv, msg.voltage_battery * 1e-3, current, remaining)]


def battery_status(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    cells = [v for v in msg.voltages if v != 65535]
    if not cells:
        return []
    voltage = sum(cells) * 1e-3 if len(cells) > 1 else cells[0] * 1e-3
    current = msg.current_battery * 1e-2 if msg.current_battery >= 0 else -1.0
    remaining = float(msg.battery_remaining) if msg.battery_remaining >= 0 else -1.0
    return [BatterySample(t_recv, voltage, current, remaining)]


def extended_sys_state(msg: Any, t_meas: float, t_recv: float) -> list[Sample]:
    """The autopilot's land detector (``landed_state``, MAV_LANDED_STATE); an undefined value
    raises :class:`UnknownEnum` (the session drops and counts it)."""
    try:
        state = LandedState(int(msg.landed_state))
    except ValueError as exc:
        raise UnknownEnum(f"EXTENDED_SYS_STATE.landed_state = {msg.landed_state!r}") from exc
    return [LandedStateSample(t_recv, state)]


#: message name → converter; the IMU family feeds one "IMU" stream
CONVERTERS: dict[str, Converter] = {
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "HIGHRES_IMU": highres_imu,
    "SCALED_IMU": scaled_imu,
    "RAW_IMU": scaled_imu,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "SYS_STATUS": sys_status,
    "BATTERY_STATUS": battery_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
}
