"""The emulated autopilot's own controllers (altitude hold, take-off, land, position hold).

They stand for ArduPilot's AC_PosControl / PX4's position controller, simplified but with the same
structure: an altitude target shaped from a climb-rate demand (jerk- and acceleration-limited, with
AC_PosControl's overspeed gain), a velocity PI loop with the desired acceleration fed forward, whose
base is the autopilot's hover-throttle *parameter* (MOT_THST_HOVER / MPC_THR_HOVER) and whose
integrator absorbs the difference to the true hover throttle, and horizontal position or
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


DECEL_MAX_MPS2 = 7.5
"""AC_PosControl: the shaped vertical trajectory never asks for more than 7.5 m/s² against the
direction of travel, however fast the vehicle is (``-constrain_float(accel_max, 0, 7.5)``)"""
OVERSPEED_GAIN = 2.0
"""AC_PosControl's POSCONTROL_OVERSPEED_GAIN_U: above the speed limits the acceleration and jerk
limits grow with ``2 * speed / limit``, so a vehicle faster than its limits is brought back quickly"""


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """AP_Math's sqrt_controller: linear (``p * error``) near zero, ``sqrt(2 * lim * |error|)``
    beyond ``lim / p**2``, and never more than the error in one step."""
    linear = second_ord_lim / (p * p)
    if error > linear:
        out = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear))
    elif error < -linear:
        out = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear))
    else:
        out = p * error
    if dt > 0.0:
        out = min(max(out, -abs(error) / dt), abs(error) / dt)
    return out


def shape_vel_accel(vel_input: float, vel: float, accel: float, accel_min: float,
                    accel_max: float, jerk_max: float, dt: float) -> float:
    """AP_Math's shape_vel_accel (no acceleration input): the acceleration that brings ``vel`` to
    ``vel_input`` within ``[accel_min, accel_max]``, changed by at most ``jerk_max * dt``."""
    err = vel_input - vel
    kpa = jerk_max / (accel_max if err > 0.0 else -accel_min)
    want = min(max(sqrt_controller(err, kpa, jerk_max, dt), accel_min), accel_max)
    step = jerk_max * dt
    return accel + min(max(want - accel, -step), step)


class VerticalController:
    """Altitude/climb-rate controller after ArduPilot's AC_PosControl U axis. Up is positive here
    (``h = -p_ned[2]``).

    A climb-rate demand shapes a desired trajectory (``h_target``, ``vz_target``, ``a_target``):
    jerk- and acceleration-limited (WPNAV_ACCEL_Z, PSC_JERK_Z), with the overspeed gain above the
    speed limits. A position P and a velocity PI close the loop on it with the desired
    acceleration fed forward; the throttle is the hover-throttle *parameter* scaled by the demanded
    acceleration, the integrator absorbing the difference to the true hover throttle."""

    def __init__(self, kp_pos: float = 1.0, kp_vel: float = 3.0, ki_vel: float = 2.0,
                 accel_max: float = 2.5, jerk_max: float = 5.0):
        self.kp_pos, self.kp_vel, self.ki_vel = kp_pos, kp_vel, ki_vel
        self.accel_max = accel_max
        self.jerk_max = jerk_max
        self.h_target = 0.0
        self.vz_target = 0.0
        self.a_target = 0.0
        self.integ = 0.0

    def reset(self, h: float, vz_up: float, throttle_now: float, hover_param: float) -> None:
        """Bumpless start at the current state (ArduPilot's init_U_controller): the trajectory
        starts at the current height, climb rate and (limited) acceleration, and the integrator
        makes the output equal the throttle flying now."""
        self.h_target = h
        self.vz_target = vz_up
        a_now = (throttle_now / max(hover_param, 1e-3) - 1.0) * GRAVITY_MPS2
        self.a_target = min(max(a_now, -self.accel_max), self.accel_max)
        self.integ = a_now - self.a_target

    def overspeed_gain(self, speed_up: float, speed_dn: float) -> float:
        """AC_PosControl::calculate_overspeed_gain on the desired climb rate."""
        if speed_dn > 0.0 and self.vz_target < -speed_dn:
            return OVERSPEED_GAIN * -self.vz_target / speed_dn
        if speed_up > 0.0 and self.vz_target > speed_up:
            return OVERSPEED_GAIN * self.vz_target / speed_up
        return 1.0

    def step_climb(self, dt: float, h: float, vz_up: float, climb_mps: float,
                   hover_param: float, speed_up: float, speed_dn: float) -> float:
        """Follow a climb-rate demand (0 = brake and hold; clamped to ``[-speed_dn, speed_up]``
        as ModeGuided does); returns throttle before boost."""
        # update_pos_vel_accel: advance the desired trajectory, then shape its acceleration
        self.h_target += self.vz_target * dt + 0.5 * self.a_target * dt * dt
        self.vz_target += self.a_target * dt
        gain = self.overspeed_gain(speed_up, speed_dn)
        a_max = self.accel_max * gain
        climb = min(max(climb_mps, -speed_dn), speed_up)
        self.a_target = shape_vel_accel(climb, self.vz_target, self.a_target,
                                        -min(a_max, DECEL_MAX_MPS2), a_max,
                                        self.jerk_max * gain, dt)
        return self._output(dt, h, vz_up, hover_param)

    def step_to(self, dt: float, h: float, vz_up: float, h_goal: float, speed_up: float,
                speed_dn: float, hover_param: float) -> float:
        """Move the target towards ``h_goal`` at the given speeds, then hold it."""
        err = h_goal - self.h_target
        want = min(max(self.kp_pos * err * 2.0, -speed_dn), speed_up) if abs(err) > 1e-3 else 0.0
        return self.step_climb(dt, h, vz_up, want, hover_param, speed_up, speed_dn)

    def _output(self, dt: float, h: float, vz_up: float, hover_param: float) -> float:
        v_cmd = self.vz_target + self.kp_pos * (self.h_target - h)
        e_v = v_cmd - vz_up
        self.integ += self.ki_vel * e_v * dt
        self.integ = min(max(self.integ, -GRAVITY_MPS2), GRAVITY_MPS2)
        a_up = self.a_target + self.kp_vel * e_v + self.integ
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
