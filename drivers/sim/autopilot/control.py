"""The emulated autopilot's own controllers (altitude hold, take-off, land, position hold).

They stand for ArduPilot's AC_PosControl / PX4's position controller, simplified but with the same
structure: an altitude target shaped from a climb-rate demand (limited acceleration), a velocity PI
loop whose feed-forward is the autopilot's hover-throttle *parameter* (MOT_THST_HOVER /
MPC_THR_HOVER)
and whose integrator absorbs the difference to the true hover throttle, and horizontal position or
velocity hold by tilting. Outputs are normalised throttle; the emulator converts throttle to newtons
with the world's TRUE thrust curve.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.core.frames import GRAVITY_MPS2, euler_to_quat, quat_to_euler, quat_to_rot


def level_quat(yaw_rad: float) -> np.ndarray:
    return euler_to_quat(0.0, 0.0, yaw_rad)


def yaw_of_quat(q: np.ndarray) -> float:
    return quat_to_euler(q)[2]


def cos_tilt(q: np.ndarray) -> float:
    """cos of the angle between body z and NED down (ArduPilot: cos_pitch * cos_roll)."""
    return float(quat_to_rot(q)[2, 2])


def angle_boost(throttle: float, q_current: np.ndarray) -> float:
    """ArduPilot's AC_AttitudeControl_Multi::get_throttle_boosted: ``throttle * inverted_factor /
    max(cos(tilt), 0.1)`` with ``inverted_factor = clamp(10 cos(tilt), 0, 1)`` and the tilt of the
    CURRENT attitude (thrust_vector_rotation_angles' thrust_angle)."""
    c = cos_tilt(q_current)
    inverted = min(max(10.0 * c, 0.0), 1.0)
    return throttle * inverted / min(max(c, 0.1), 1.0)


class VerticalController:
    """Altitude/climb-rate controller. Up is positive here (``h = -p_ned[2]``)."""

    def __init__(self, kp_pos: float = 1.0, kp_vel: float = 3.0, ki_vel: float = 2.0,
                 accel_max: float = 2.5):
        self.kp_pos, self.kp_vel, self.ki_vel = kp_pos, kp_vel, ki_vel
        self.accel_max = accel_max
        self.h_target = 0.0
        self.vz_target = 0.0
        self.integ = 0.0

    def reset(self, h: float, vz_up: float, throttle_now: float, hover_param: float) -> None:
        """Bumpless start at the current state (ArduPilot's init_U_controller)."""
        self.h_target = h
        self.vz_target = vz_up
        # the integrator (an acceleration) makes the output equal the throttle flying now
        self.integ = (throttle_now / max(hover_param, 1e-3) - 1.0) * GRAVITY_MPS2

    def step_climb(self, dt: float, h: float, vz_up: float, climb_mps: float,
                   hover_param: float) -> float:
        """Follow a climb-rate demand (0 = brake and hold); returns throttle before boost."""
        dv = climb_mps - self.vz_target
        step = self.accel_max * dt
        self.vz_target += min(max(dv, -step), step)
        self.h_target += self.vz_target * dt
        return self._output(dt, h, vz_up, hover_param)

    def step_to(self, dt: float, h: float, vz_up: float, h_goal: float, speed_up: float,
                speed_dn: float, hover_param: float) -> float:
        """Move the target towards ``h_goal`` at the given speeds, then hold it."""
        err = h_goal - self.h_target
        want = min(max(self.kp_pos * err * 2.0, -speed_dn), speed_up)
        return self.step_climb(dt, h, vz_up, want, hover_param) if abs(err) > 1e-3 else \
            self.step_climb(dt, h, vz_up, 0.0, hover_param)

    def _output(self, dt: float, h: float, vz_up: float, hover_param: float) -> float:
        v_cmd = self.vz_target + self.kp_pos * (self.h_target - h)
        e_v = v_cmd - vz_up
        self.integ += self.ki_vel * e_v * dt
        self.integ = min(max(self.integ, -GRAVITY_MPS2), GRAVITY_MPS2)
        a_up = self.kp_vel * e_v + self.integ
        return min(max(hover_param * (1.0 + a_up / GRAVITY_MPS2), 0.0), 1.0)


class HorizontalHold:
    """Position (or velocity) hold by tilting: PD on position in NED, limited lean angle."""

    def __init__(self, kp: float = 0.8, kd: float = 1.6, lean_max_rad: float = math.radians(20.0)):
        self.kp, self.kd, self.lean_max = kp, kd, lean_max_rad
        self.target: np.ndarray | None = None

    def reset(self, p_ned: np.ndarray | None) -> None:
        self.target = None if p_ned is None else np.array(p_ned[:2], dtype=float)

    def attitude(self, p_ned: np.ndarray | None, v_ned: np.ndarray, yaw: float) -> np.ndarray:
        """Desired attitude: accelerate towards the target (or brake when there is none)."""
        if self.target is not None and p_ned is not None:
            a = self.kp * (self.target - p_ned[:2]) - self.kd * v_ned[:2]
        else:
            a = -self.kd * v_ned[:2]
        lim = GRAVITY_MPS2 * math.tan(self.lean_max)
        n = float(np.linalg.norm(a))
        if n > lim:
            a = a * (lim / n)
        # NED accel (a_n, a_e) from tilt: pitch forward (negative pitch) accelerates along body x
        cy, sy = math.cos(yaw), math.sin(yaw)
        a_fwd = cy * a[0] + sy * a[1]
        a_right = -sy * a[0] + cy * a[1]
        pitch = -math.atan2(a_fwd, GRAVITY_MPS2)
        roll = math.atan2(a_right * math.cos(pitch), GRAVITY_MPS2)
        return euler_to_quat(roll, pitch, yaw)


class HoverLearner:
    """MOT_HOVER_LEARN = 2: the hover throttle follows the vertical-thrust throttle in steady flight
    with a 10 s time constant (AP_MotorsMulticopter::update_throttle_hover)."""

    TC_S = 10.0

    def update(self, hover: float, throttle_out: float, q: np.ndarray, vz_up: float,
               dt: float) -> float:
        if abs(vz_up) > 0.5 or throttle_out <= 0.0:
            return hover
        vertical = throttle_out * cos_tilt(q)
        return min(max(hover + dt / (dt + self.TC_S) * (vertical - hover), 0.125), 0.6875)
