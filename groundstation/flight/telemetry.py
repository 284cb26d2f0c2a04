"""The vehicle as the ground station hears it: latest attitude, velocity, position, battery and
status with their receipt times, the velocity low-passed for the control loops, the accelerometer
bias learnt from the velocity, and the height and distance dead-reckoned since arming / engaging."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from groundstation.config import Config
from groundstation.core.frames import E3, GRAVITY_MPS2, quat_to_rot
from groundstation.core.thrust import AccelBias
from groundstation.core.types import (
    AttitudeSample,
    BatterySample,
    ImuSample,
    LandedStateSample,
    PositionSample,
    VehicleStatus,
    VelocitySample,
)
from groundstation.flight.records import NEVER, TelemetryView


class Telemetry:
    def __init__(self, cfg: Config) -> None:
        self._velocity_filter_s = cfg.control.velocity_filter_s
        self.accel_bias = AccelBias()
        self.attitude_q: NDArray[np.float64] | None = None
        self.velocity_ned: NDArray[np.float64] | None = None
        self.position_ned: NDArray[np.float64] | None = None
        self.battery: BatterySample | None = None
        self.landed: LandedStateSample | None = None
        """the autopilot's land detector, newest report"""
        self.accel_ned: NDArray[np.float64] | None = None
        """newest measured acceleration R f + g e3 (bias removed), NED, m/s²"""
        self.status: VehicleStatus | None = None
        self.last_attitude_recv_s = NEVER
        """newest attitude or IMU receipt"""
        self.last_velocity_recv_s = NEVER
        self.v_filt: NDArray[np.float64] | None = None
        """the velocity, low-passed (control.velocity_filter_s) for the control loops"""
        self.armed = False
        self.engaged = False
        """set by the pipeline while law (11) flies: the distance since engaging accumulates"""
        self.distance_since_engage_m = 0.0
        self._t_vel: float | None = None
        self._start_pos: NDArray[np.float64] | None = None
        self._height_dr = 0.0

    @property
    def R_ned_frd(self) -> NDArray[np.float64] | None:
        return None if self.attitude_q is None else quat_to_rot(self.attitude_q)

    @property
    def tilt_rad(self) -> float:
        R = self.R_ned_frd
        return 0.0 if R is None else float(np.arccos(np.clip(R[2, 2], -1, 1)))

    def on_attitude(self, s: AttitudeSample) -> None:
        self.last_attitude_recv_s = s.t_recv_s
        self.attitude_q = s.q_ned_frd

    def on_imu(self, s: ImuSample) -> ImuSample:
        """Learn the accelerometer bias while armed; the sample without its bias."""
        self.last_attitude_recv_s = max(self.last_attitude_recv_s, s.t_recv_s)
        R = self.R_ned_frd
        if R is None:
            return s
        if self.armed:
            self.accel_bias.add_specific_force(s.t_meas_s, R @ s.accel_frd)
        out = replace(s, accel_frd=s.accel_frd - R.T @ self.accel_bias.bias_ned())
        self.accel_ned = R @ out.accel_frd + GRAVITY_MPS2 * E3
        return out

    def on_velocity(self, s: VelocitySample) -> None:
        if self.armed:
            self.accel_bias.add_velocity(s.t_meas_s, s.v_ned)
        if self._t_vel is not None and self.armed:
            dt = min(max(s.t_meas_s - self._t_vel, 0.0), 0.5)
            self._height_dr += -float(s.v_ned[2]) * dt
            if self.engaged:
                self.distance_since_engage_m += float(np.hypot(s.v_ned[0], s.v_ned[1])) * dt
        tau = self._velocity_filter_s
        if self.v_filt is None or self._t_vel is None or tau <= 0.0:
            self.v_filt = np.array(s.v_ned, dtype=float)
        else:
            a = 1.0 - np.exp(-max(s.t_meas_s - self._t_vel, 0.0) / tau)
            self.v_filt = self.v_filt + a * (np.asarray(s.v_ned) - self.v_filt)
        self._t_vel = s.t_meas_s
        self.last_velocity_recv_s = s.t_recv_s
        self.velocity_ned = s.v_ned

    def on_position(self, s: PositionSample) -> None:
        self.position_ned = s.p_ned

    def on_landed(self, s: LandedStateSample) -> None:
        self.landed = s

    def on_battery(self, s: BatterySample) -> None:
        self.battery = s

    def on_status(self, s: VehicleStatus) -> None:
        if s.armed and not self.armed:
            self._start_pos = None if self.position_ned is None else self.position_ned.copy()
            self._height_dr = 0.0
        self.armed = s.armed
        self.status = s

    @property
    def height_above_start_m(self) -> float | None:
        if not self.armed:
            return None
        if self._start_pos is not None and self.position_ned is not None:
            return float(self._start_pos[2] - self.position_ned[2])
        return self._height_dr

    def view(self) -> TelemetryView:
        return TelemetryView(
            attitude_q=self.attitude_q,
            velocity_ned=self.velocity_ned,
            position_ned=self.position_ned,
            battery=self.battery,
            status=self.status,
            last_attitude_recv_s=self.last_attitude_recv_s,
            last_velocity_recv_s=self.last_velocity_recv_s,
            height_above_start_m=self.height_above_start_m,
            distance_since_engage_m=self.distance_since_engage_m,
        )
