"""Telemetry messages of the emulated autopilot, built from the world's sensor readings.

Units as ArduPilot sends them: SCALED_IMU and RAW_IMU in milli-g and mrad/s (ArduPilot's RAW_IMU
uses the scaled units too), GLOBAL_POSITION_INT in degE7 / mm / cm/s (all zeros without a position
source, as ArduPilot before an origin), LOCAL_POSITION_NED only with a position source.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers.mavlink.codec import mav
from groundstation.core.frames import GRAVITY_MPS2, quat_to_euler

if TYPE_CHECKING:
    from drivers.sim.autopilot.base import EmulatorBase

EARTH_R = 6378137.0


def _i16(v: float) -> int:
    return int(min(max(round(v), -32768), 32767))


def _tb_ms(emu: EmulatorBase) -> int:
    return int(emu.clock_s * 1000.0) & 0xFFFFFFFF


def _tb_us(emu: EmulatorBase) -> int:
    return int(emu.clock_s * 1e6)


def attitude(emu: EmulatorBase) -> Any:
    a = emu.world.attitude()
    r, p, y = quat_to_euler(a.q_ned_frd)
    w = a.omega_frd
    return emu.ep.mav.attitude_encode(_tb_ms(emu), r, p, y, w[0], w[1], w[2])


def attitude_quaternion(emu: EmulatorBase) -> Any:
    a = emu.world.attitude()
    q, w = a.q_ned_frd, a.omega_frd
    return emu.ep.mav.attitude_quaternion_encode(_tb_ms(emu), q[0], q[1], q[2], q[3], w[0], w[1],
                                                 w[2])


def highres_imu(emu: EmulatorBase) -> Any:
    m = emu.world.imu()
    f, g = m.accel_frd, m.gyro_frd
    h = emu.height_m()
    return emu.ep.mav.highres_imu_encode(_tb_us(emu), f[0], f[1], f[2], g[0], g[1], g[2],
                                         0.2, 0.0, 0.4, 1013.25 - h * 0.12, 0.0, h, 25.0,
                                         0b1111111111111, 0)


def scaled_imu(emu: EmulatorBase) -> Any:
    m = emu.world.imu()
    f, g = m.accel_frd * 1000.0 / GRAVITY_MPS2, m.gyro_frd * 1000.0
    return emu.ep.mav.scaled_imu_encode(_tb_ms(emu), _i16(f[0]), _i16(f[1]), _i16(f[2]),
                                        _i16(g[0]), _i16(g[1]), _i16(g[2]), 200, 0, 400, 2500)


def raw_imu(emu: EmulatorBase) -> Any:
    m = emu.world.imu()
    f, g = m.accel_frd * 1000.0 / GRAVITY_MPS2, m.gyro_frd * 1000.0
    return emu.ep.mav.raw_imu_encode(_tb_us(emu), _i16(f[0]), _i16(f[1]), _i16(f[2]),
                                     _i16(g[0]), _i16(g[1]), _i16(g[2]), 200, 0, 400, 0, 2500)


def local_position_ned(emu: EmulatorBase) -> Any | None:
    if not emu.apc.gps:
        return None  # ArduPilot without a horizontal position never sends it
    p = emu.world.position().p_ned
    v = emu.world.velocity().v_ned
    return emu.ep.mav.local_position_ned_encode(_tb_ms(emu), p[0], p[1], p[2], v[0], v[1], v[2])


def global_position_int(emu: EmulatorBase) -> Any:
    if not emu.apc.gps:
        return emu.ep.mav.global_position_int_encode(_tb_ms(emu), 0, 0, 0, 0, 0, 0, 0, 0)
    p = emu.world.position().p_ned
    v = emu.world.velocity().v_ned
    lat0 = math.radians(emu.apc.home_lat_deg)
    lat = emu.apc.home_lat_deg + math.degrees(p[0] / EARTH_R)
    lon = emu.apc.home_lon_deg + math.degrees(p[1] / (EARTH_R * math.cos(lat0)))
    yaw = emu.yaw_rad()
    hdg = int(round(math.degrees(yaw) % 360.0 * 100.0)) % 36000
    return emu.ep.mav.global_position_int_encode(
        _tb_ms(emu), int(round(lat * 1e7)), int(round(lon * 1e7)),
        int(round((emu.apc.home_alt_m - p[2]) * 1000.0)), int(round(-p[2] * 1000.0)),
        _i16(v[0] * 100.0), _i16(v[1] * 100.0), _i16(v[2] * 100.0), hdg)


def vfr_hud(emu: EmulatorBase) -> Any:
    v = emu.world.velocity().v_ned
    hdg = int(round(math.degrees(emu.yaw_rad()))) % 360
    thr = int(round(100.0 * emu.throttle_out))
    return emu.ep.mav.vfr_hud_encode(float(np.hypot(v[0], v[1])), float(np.hypot(v[0], v[1])),
                                     hdg, thr, emu.apc.home_alt_m + emu.height_m(), -float(v[2]))


_SENSORS = 0b1_0000_0000_0010_0010_1111_1111_1111  # gyro, accel, mag, baro, gps, ahrs, battery


def sys_status(emu: EmulatorBase) -> Any:
    b = emu.world.battery()
    health = _SENSORS if emu.estimator_ready else _SENSORS & ~(1 << 21)
    return emu.ep.mav.sys_status_encode(_SENSORS, _SENSORS, health, 150,
                                        int(round(b.voltage_v * 1000.0)),
                                        int(round(b.current_a * 100.0)),
                                        int(round(b.remaining_pct)), 0, 0, 0, 0, 0, 0)


def battery_status(emu: EmulatorBase) -> Any:
    b = emu.world.battery()
    cells = [min(int(round(b.voltage_v * 1000.0)), 65534)] + [65535] * 9
    return emu.ep.mav.battery_status_encode(0, 1, 1, 32767, cells, int(round(b.current_a * 100.0)),
                                            -1, -1, int(round(b.remaining_pct)))


def extended_sys_state(emu: EmulatorBase) -> Any:
    return emu.ep.mav.extended_sys_state_encode(0, emu.landed_state())


def system_time(emu: EmulatorBase) -> Any:
    return emu.ep.mav.system_time_encode(0, _tb_ms(emu))


def attitude_target(emu: EmulatorBase) -> Any:
    q = emu.q_target
    return emu.ep.mav.attitude_target_encode(_tb_ms(emu), 0b111, list(map(float, q)), 0.0, 0.0, 0.0,
                                             float(emu.throttle_out))


def home_position(emu: EmulatorBase) -> Any | None:
    if not emu.apc.gps:
        return None
    return emu.ep.mav.home_position_encode(int(emu.apc.home_lat_deg * 1e7),
                                           int(emu.apc.home_lon_deg * 1e7),
                                           int(emu.apc.home_alt_m * 1000), 0.0, 0.0, 0.0,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


def altitude(emu: EmulatorBase) -> Any:
    h = emu.height_m()
    amsl = emu.apc.home_alt_m + h
    return emu.ep.mav.altitude_encode(_tb_us(emu), amsl, amsl, h, h, float("nan"), float("nan"))


#: message id → builder (None from a builder = not available now, nothing sent)
BUILDERS: dict[int, Callable[[EmulatorBase], Any | None]] = {
    mav.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
    mav.MAVLINK_MSG_ID_SCALED_IMU: scaled_imu,
    mav.MAVLINK_MSG_ID_RAW_IMU: raw_imu,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mav.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mav.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    mav.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mav.MAVLINK_MSG_ID_ALTITUDE: altitude,
}
