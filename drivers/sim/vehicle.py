"""The vehicle model (paper eq. 1-4): a rigid body, its motors and its own inner attitude loop.

Three separate parts, so that other drivers reuse the rigid body alone (the ArduPilot SITL bridge
drives it with the torques of a quad-X motor mix):

- :class:`RigidBody`: ``xi_dot = v`` (1), ``m v_dot = -T R e3 + m g e3 + F_drag`` (2), ``R_dot = R
  [Omega]x`` (3), ``I Omega_dot = -Omega x I Omega + Gamma`` (4), with a linear drag on the
  airspeed ``F_drag = -R D Rᵀ (v - wind)``. Inputs: collective thrust (N, along -body z) and
  torque.
- :class:`MotorLag`: first-order lag of the collective thrust, exactly discretised.
- :class:`AttitudeController`: the vehicle's own high-gain attitude loop (paper §VII: 166 Hz on the
  DSP; here >= 200 Hz): desired attitude → torque, a geometric PD on SO(3) with gyroscopic
  compensation, time-scale separated from the ground station's loop.

Pure: no clock, no I/O, no randomness; time advances by the ``dt_s`` passed in. Integration per
tick: semi-implicit, exact for constant acceleration (trapezoidal position update) and exact on
SO(3) (so3_exp), deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.sim.fastmath import quat_to_rot_fast, rot_to_quat_fast, so3_exp_fast
from groundstation.config.sim import SimVehicleConfig
from groundstation.core.frames import GRAVITY_MPS2

Arr = NDArray[np.float64]

#: standard gravity (m/s²); the paper's g, +e3 in NED


@dataclass(frozen=True, slots=True)
class RigidBodyParams:
    mass_kg: float
    inertia_kg_m2: Arr
    """(3,) principal moments, FRD"""
    drag_n_s_per_m: Arr
    """(3,) linear drag coefficients along the body axes"""

    @staticmethod
    def from_config(cfg: SimVehicleConfig, mass_kg: float) -> RigidBodyParams:
        return RigidBodyParams(mass_kg, np.array(cfg.inertia_kg_m2, dtype=float),
                               np.array(cfg.drag_n_s_per_m, dtype=float))


@dataclass(frozen=True, slots=True)
class RigidBodyState:
    p_ned: Arr
    v_ned: Arr
    R_ned_frd: Arr
    omega_frd: Arr

    @property
    def q_ned_frd(self) -> Arr:
        return rot_to_quat_fast(self.R_ned_frd)


class RigidBody:
    """Eq. (1)-(4) with linear drag; state held here, advanced by :meth:`step`."""

    def __init__(self, params: RigidBodyParams, p_ned: ArrayLike = (0, 0, 0),
                 R_ned_frd: ArrayLike | None = None) -> None:
        self.params = params
        self.p_ned = np.array(p_ned, dtype=float)
        self.v_ned = np.zeros(3)
        self.R_ned_frd = np.eye(3) if R_ned_frd is None else np.array(R_ned_frd, dtype=float)
        self.omega_frd = np.zeros(3)
        self.accel_ned = np.zeros(3)
        """acceleration over the last step"""
        self._Ic = tuple(float(x) for x in params.inertia_kg_m2)
        self._drag = tuple(float(x) for x in params.drag_n_s_per_m)
        self._steps = 0

    def state(self) -> RigidBodyState:
        return RigidBodyState(self.p_ned.copy(), self.v_ned.copy(), self.R_ned_frd.copy(),
                              self.omega_frd.copy())

    def set_state(self, p_ned: ArrayLike, v_ned: ArrayLike, R_ned_frd: ArrayLike,
                  omega_frd: ArrayLike) -> None:
        self.p_ned = np.array(p_ned, dtype=float)
        self.v_ned = np.array(v_ned, dtype=float)
        self.R_ned_frd = np.array(R_ned_frd, dtype=float)
        self.omega_frd = np.array(omega_frd, dtype=float)
        self.accel_ned = np.zeros(3)

    def force_ned(self, thrust_n: float, wind_ned: Arr) -> Arr:
        """Total force: thrust along -body z, gravity, drag on the airspeed (eq. 2 + drag)."""
        R = self.R_ned_frd
        m = self.params.mass_kg
        air_frd = (self.v_ned - wind_ned) @ R
        f = -thrust_n * R[:, 2] - R @ (self.params.drag_n_s_per_m * air_frd)
        f[2] += m * GRAVITY_MPS2
        return f

    def step(self, thrust_n: float, torque_frd: Arr, wind_ned: Arr, dt_s: float) -> None:
        """One tick (the same arithmetic as :meth:`force_ned` + the updates below, on floats:
        NumPy's call overhead would dominate on 3-vectors)."""
        R = self.R_ned_frd.tolist()
        r00, r01, r02 = R[0]
        r10, r11, r12 = R[1]
        r20, r21, r22 = R[2]
        vx, vy, vz = self.v_ned.tolist()
        wx, wy, wz = np.asarray(wind_ned, dtype=float).tolist()
        ax_, ay_, az_ = vx - wx, vy - wy, vz - wz
        # airspeed in FRD (Rᵀ (v - wind)), drag, back to NED
        bx = r00 * ax_ + r10 * ay_ + r20 * az_
        by = r01 * ax_ + r11 * ay_ + r21 * az_
        bz = r02 * ax_ + r12 * ay_ + r22 * az_
        kx, ky, kz = self._drag
        dx, dy, dz = kx * bx, ky * by, kz * bz
        m = self.params.mass_kg
        fx = -thrust_n * r02 - (r00 * dx + r01 * dy + r02 * dz)
        fy = -thrust_n * r12 - (r10 * dx + r11 * dy + r12 * dz)
        fz = -thrust_n * r22 - (r20 * dx + r21 * dy + r22 * dz) + m * GRAVITY_MPS2
        a = np.array([fx / m, fy / m, fz / m])
        v0 = self.v_ned
        v1 = v0 + a * dt_s
        self.p_ned = self.p_ned + 0.5 * (v0 + v1) * dt_s
        self.v_ned = v1
        self.accel_ned = a
        # Euler's equation (4) and the exact attitude update (3) with the mean rate
        w0, w1_, w2 = self.omega_frd.tolist()
        i0, i1, i2 = self._Ic
        t0, t1, t2 = np.asarray(torque_frd, dtype=float).tolist()
        h0, h1, h2 = i0 * w0, i1 * w1_, i2 * w2
        n0 = w0 + dt_s * (t0 - (w1_ * h2 - w2 * h1)) / i0
        n1 = w1_ + dt_s * (t1 - (w2 * h0 - w0 * h2)) / i1
        n2 = w2 + dt_s * (t2 - (w0 * h1 - w1_ * h0)) / i2
        h = 0.5 * dt_s
        rot = so3_exp_fast(((w0 + n0) * h, (w1_ + n1) * h, (w2 + n2) * h))
        self.R_ned_frd = self.R_ned_frd @ rot
        self.omega_frd = np.array([n0, n1, n2])
        self._steps += 1
        if self._steps % 256 == 0:  # keep R on SO(3) against round-off
            self.R_ned_frd = quat_to_rot_fast(rot_to_quat_fast(self.R_ned_frd))

    def specific_force_frd(self) -> Arr:
        """What a perfect accelerometer at the centre of mass reads: Rᵀ (a - g e3)."""
        a = self.accel_ned.copy()
        a[2] -= GRAVITY_MPS2
        return a @ self.R_ned_frd


class MotorLag:
    """First-order thrust response ``T_dot = (T_cmd - T)/tau``, discretised exactly."""

    def __init__(self, tau_s: float, thrust_max_n: float) -> None:
        self.tau_s = tau_s
        self.thrust_max_n = thrust_max_n
        self.thrust_n = 0.0
        self._alpha_dt: tuple[float, float] = (-1.0, 1.0)

    def step(self, thrust_cmd_n: float, dt_s: float) -> float:
        cmd = min(max(thrust_cmd_n, 0.0), self.thrust_max_n)
        if self.tau_s <= 0.0:
            self.thrust_n = cmd
            return cmd
        if self._alpha_dt[0] != dt_s:
            self._alpha_dt = (dt_s, 1.0 - math.exp(-dt_s / self.tau_s))
        self.thrust_n += self._alpha_dt[1] * (cmd - self.thrust_n)
        return self.thrust_n


class AttitudeController:
    """Inner attitude loop: ``Gamma = -K_R e_R - K_w Omega + Omega x I Omega`` (clipped), with
    ``e_R = vee(R_dᵀ R - Rᵀ R_d)/2`` (Lee et al. 2010), per-axis gains from a natural frequency
    and damping: ``K_R = I w_n²``, ``K_w = 2 zeta w_n I``. Runs every ``period_ticks`` physics ticks
    and holds its torque in between (zero-order hold)."""

    def __init__(self, inertia_kg_m2: ArrayLike, bandwidth_rad_s: float, damping: float,
                 yaw_bandwidth_rad_s: float, torque_max_nm: ArrayLike,
                 period_ticks: int = 1) -> None:
        I = np.asarray(inertia_kg_m2, dtype=float)
        wn = np.array([bandwidth_rad_s, bandwidth_rad_s, yaw_bandwidth_rad_s])
        self.k_R = I * wn**2
        self.k_w = 2.0 * damping * wn * I
        self.torque_max_nm = np.asarray(torque_max_nm, dtype=float)
        self._Ic = tuple(float(x) for x in I)
        self._kRc = tuple(float(x) for x in self.k_R)
        self._kwc = tuple(float(x) for x in self.k_w)
        self._limc = tuple(float(x) for x in self.torque_max_nm)
        self.period_ticks = max(1, int(period_ticks))
        self._count = 0
        self.torque_frd = np.zeros(3)

    def reset(self) -> None:
        self._count = 0
        self.torque_frd = np.zeros(3)

    def update(self, R_d: Arr, R: Arr, omega_frd: Arr) -> Arr:
        """Torque for this tick (recomputed every ``period_ticks`` calls)."""
        if self._count % self.period_ticks == 0:
            self.torque_frd = self.torque(R_d, R, omega_frd)
        self._count += 1
        return self.torque_frd

    def torque(self, R_d: Arr, R: Arr, omega_frd: Arr) -> Arr:
        A = R_d.T @ R
        # e_R = vee(R_dᵀR - RᵀR_d)/2 (floats: this runs at the inner-loop rate)
        e = (0.5 * float(A[2, 1] - A[1, 2]), 0.5 * float(A[0, 2] - A[2, 0]),
             0.5 * float(A[1, 0] - A[0, 1]))
        w0, w1, w2 = float(omega_frd[0]), float(omega_frd[1]), float(omega_frd[2])
        i0, i1, i2 = self._Ic
        h0, h1, h2 = i0 * w0, i1 * w1, i2 * w2
        gyro = (w1 * h2 - w2 * h1, w2 * h0 - w0 * h2, w0 * h1 - w1 * h0)
        out = []
        for j, w in enumerate((w0, w1, w2)):
            t = -self._kRc[j] * e[j] - self._kwc[j] * w + gyro[j]
            lim = self._limc[j]
            out.append(lim if t > lim else (-lim if t < -lim else t))
        return np.array(out)


class Vehicle:
    """Rigid body + motors + inner attitude loop, as flown by the simulator's autopilot."""

    def __init__(self, cfg: SimVehicleConfig, mass_kg: float, physics_rate_hz: float) -> None:
        self.cfg = cfg
        self.mass_kg = mass_kg
        self.thrust_max_n = mass_kg * GRAVITY_MPS2 / cfg.hover_throttle
        self.body = RigidBody(RigidBodyParams.from_config(cfg, mass_kg))
        self.motors = MotorLag(cfg.motor_tau_s, self.thrust_max_n)
        period = max(1, round(physics_rate_hz / cfg.attitude_rate_hz))
        self.attitude = AttitudeController(cfg.inertia_kg_m2, cfg.attitude_bandwidth_rad_s,
                                           cfg.attitude_damping, cfg.yaw_bandwidth_rad_s,
                                           cfg.torque_max_nm, period)

    def step(self, R_d: Arr | None, thrust_cmd_n: float, wind_ned: Arr, dt_s: float) -> None:
        """One physics tick; ``R_d`` None = motors stopped (no thrust, no torque)."""
        thrust = self.motors.step(thrust_cmd_n if R_d is not None else 0.0, dt_s)
        if R_d is None:
            self.attitude.reset()
            torque = np.zeros(3)
        else:
            torque = self.attitude.update(R_d, self.body.R_ned_frd, self.body.omega_frd)
        self.body.step(thrust, torque, wind_ned, dt_s)
