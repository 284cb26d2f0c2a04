"""What the autopilot measures: IMU, attitude estimate, GPS-like velocity and position, battery.

Each model draws from its own injected ``np.random.Generator`` when read, so readings are
deterministic given the seed and the order of calls. Slowly varying errors (biases, AHRS error,
GPS drift) are first-order Gauss-Markov processes advanced exactly over the time since the last
read (any read rate gives the same statistics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from groundstation.config.sim import SensorsConfig
from groundstation.core.frames import quat_from_rotvec, quat_multiply, quat_normalize, rot_to_quat

Arr = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ImuReading:
    t_s: float
    gyro_frd: Arr
    """(3,) rad/s"""
    accel_frd: Arr
    """(3,) specific force, m/s² (level at rest ≈ (0, 0, -9.81))"""


@dataclass(frozen=True, slots=True)
class AttitudeReading:
    t_s: float
    q_ned_frd: Arr
    """(4,) wxyz, the autopilot's estimate"""
    omega_frd: Arr
    """(3,) rad/s, bias-corrected gyro"""


@dataclass(frozen=True, slots=True)
class VelocityReading:
    t_s: float
    v_ned: Arr


@dataclass(frozen=True, slots=True)
class PositionReading:
    t_s: float
    p_ned: Arr
    """(3,) m from the take-off point"""


@dataclass(frozen=True, slots=True)
class BatteryReading:
    t_s: float
    voltage_v: float
    current_a: float
    remaining_pct: float


class GaussMarkov:
    """Vector first-order Gauss-Markov process with stationary std ``sigma`` and time constant
    ``tau_s``: ``x(t+D) = e^{-D/tau} x(t) + sigma sqrt(1 - e^{-2D/tau}) n``; starts stationary."""

    def __init__(self, n: int, sigma: float, tau_s: float, rng: np.random.Generator) -> None:
        self.sigma = sigma
        self.tau_s = tau_s
        self._rng = rng
        self.t_s = 0.0
        self.x = sigma * rng.standard_normal(n) if sigma > 0 else np.zeros(n)

    def at(self, t_s: float) -> Arr:
        dt = t_s - self.t_s
        if self.sigma > 0 and dt > 0:
            a = math.exp(-dt / self.tau_s)
            self.x = a * self.x + self.sigma * math.sqrt(1.0 - a * a) * self._rng.standard_normal(
                len(self.x))
        self.t_s = max(self.t_s, t_s)
        return self.x


class RandomWalk:
    """Vector random walk: initial std ``sigma0``, growth ``q`` per sqrt(second)."""

    def __init__(self, n: int, sigma0: float, q: float, rng: np.random.Generator) -> None:
        self.q = q
        self._rng = rng
        self.t_s = 0.0
        self.x = sigma0 * rng.standard_normal(n) if sigma0 > 0 else np.zeros(n)

    def at(self, t_s: float) -> Arr:
        dt = t_s - self.t_s
        if self.q > 0 and dt > 0:
            self.x = self.x + self.q * math.sqrt(dt) * self._rng.standard_normal(len(self.x))
        self.t_s = max(self.t_s, t_s)
        return self.x


class ImuModel:
    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.gyro_bias = RandomWalk(3, cfg.gyro_bias_rad_s, cfg.gyro_bias_walk_rad_s2, rng)
        self.accel_bias = (cfg.accel_bias_mps2 * rng.standard_normal(3)
                           if cfg.accel_bias_mps2 > 0 else np.zeros(3))

    def read(self, t_s: float, omega_frd: Arr, specific_force_frd: Arr) -> ImuReading:
        n = self._rng.standard_normal(6)
        gyro = omega_frd + self.gyro_bias.at(t_s) + self.cfg.gyro_noise_rad_s * n[:3]
        accel = specific_force_frd + self.accel_bias + self.cfg.accel_noise_mps2 * n[3:]
        return ImuReading(t_s, gyro, accel)


class AhrsModel:
    """The autopilot's attitude estimate: truth rotated by a small Gauss-Markov error, and a
    bias-corrected (noisy) body rate."""

    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.error = GaussMarkov(3, math.radians(cfg.attitude_error_deg), cfg.attitude_error_tau_s,
                                 rng)

    def read(self, t_s: float, R_ned_frd: Arr, omega_frd: Arr) -> AttitudeReading:
        q = rot_to_quat(R_ned_frd)
        err = self.error.at(t_s)
        if np.any(err):
            q = quat_normalize(quat_multiply(q, quat_from_rotvec(err)))
        omega = omega_frd + self.cfg.gyro_noise_rad_s * self._rng.standard_normal(3)
        return AttitudeReading(t_s, q, omega)


class VelocityModel:
    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.bias = GaussMarkov(3, cfg.velocity_bias_mps, cfg.velocity_bias_tau_s, rng)

    def read(self, t_s: float, v_ned: Arr) -> VelocityReading:
        v = (v_ned * (1.0 + self.cfg.velocity_scale_error) + self.bias.at(t_s)
             + self.cfg.velocity_noise_mps * self._rng.standard_normal(3))
        return VelocityReading(t_s, v)


class PositionModel:
    def __init__(self, cfg: SensorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.drift = GaussMarkov(3, cfg.position_drift_m, cfg.position_drift_tau_s, rng)

    def read(self, t_s: float, p_ned: Arr) -> PositionReading:
        p = p_ned + self.drift.at(t_s) + self.cfg.position_noise_m * self._rng.standard_normal(3)
        return PositionReading(t_s, p)


class BatteryModel:
    """A LiPo pack: open-circuit voltage linear in the state of charge (4.2 V to 3.5 V a cell),
    internal resistance 15 mOhm a cell; the current follows the thrust (momentum theory:
    I ∝ T^1.5, ``current_hover_a`` at hover) plus 0.3 A of avionics."""

    AVIONICS_A = 0.3

    def __init__(self, cells: int, capacity_mah: float, current_hover_a: float,
                 hover_thrust_n: float, noise_v: float, rng: np.random.Generator) -> None:
        self.cells = cells
        self.capacity_as = capacity_mah * 3.6
        self.current_hover_a = current_hover_a
        self.hover_thrust_n = hover_thrust_n
        self.noise_v = noise_v
        self._rng = rng
        self.used_as = 0.0
        self.current_a = self.AVIONICS_A

    def current_for(self, thrust_n: float) -> float:
        x = max(thrust_n, 0.0) / self.hover_thrust_n
        return self.AVIONICS_A + self.current_hover_a * x * math.sqrt(x)

    def integrate(self, thrust_n: float, dt_s: float) -> None:
        self.current_a = self.current_for(thrust_n)
        self.used_as += self.current_a * dt_s

    @property
    def soc(self) -> float:
        return max(0.0, 1.0 - self.used_as / self.capacity_as)

    def read(self, t_s: float) -> BatteryReading:
        v_cell = 3.5 + 0.7 * self.soc
        v = self.cells * v_cell - 0.015 * self.cells * self.current_a
        v += self.noise_v * float(self._rng.standard_normal())
        return BatteryReading(t_s, v, self.current_a, 100.0 * self.soc)
