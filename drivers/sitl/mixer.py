"""Quad-X motors: PWM → per-motor thrust → collective thrust and body torque (FRD).

ArduPilot (AP_MotorsMatrix, FRAME_CLASS 1 / FRAME_TYPE 1) orders the motors M1 front-right CCW, M2
rear-left CCW, M3 front-left CW, M4 rear-right CW (angles 45°, -135°, -45°, 135° from the nose,
clockwise seen from above). Each motor's thrust acts along -body z at ``r_i = arm (cos a_i, sin a_i,
0)``: torque ``r_i x (0, 0, -T_i) = (-y_i T_i, x_i T_i, 0)``; its drag torque on the body is ``+k
T_i`` about +z (down) for a CCW rotor (the body turns clockwise seen from above = positive yaw) and
``-k T_i`` for a CW rotor, as AP_MOTORS_MATRIX_YAW_FACTOR_CCW = +1.

Thrust curve: the inverse of ArduPilot's linearisation (AP_Motors_Thrust_Linearization: ``actuator =
spin_min + (spin_max - spin_min) * throttle_ratio(thrust)``, ``thrust = (1 - expo) x + expo x²`` for
``x = throttle_ratio``), with ``actuator = (pwm - pwm_min) / (pwm_max - pwm_min)``. So a thrust
demand ``f`` (0..1, ArduPilot's units, the units of MOT_THST_HOVER) gives ``f * thrust_max_motor``
newtons, exactly, when the parameter file and this model agree (configs/ardupilot/x4-flyer.parm;
battery-voltage compensation off). Air density: thrust scales with ρ/ρ₀ of the ISA atmosphere at the
vehicle's altitude, which ArduPilot compensates with 1/(ρ/ρ₀) from its barometer
(Thrust_Linearization::get_compensation_gain), so the two cancel and the hover thrust in ArduPilot's
units is the model's ``hover_throttle``.

Each motor has its own first-order lag (drivers.sim.vehicle.MotorLag). Pure; per-call work is a few
float operations (this runs ~1200 times per simulated second).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.sim.vehicle import MotorLag
from groundstation.core.frames import GRAVITY_MPS2

Arr = NDArray[np.float64]

#: (angle from the nose in degrees, clockwise seen from above; +1 CCW / -1 CW), M1..M4
QUAD_X: tuple[tuple[float, int], ...] = ((45.0, +1), (-135.0, +1), (-45.0, -1), (135.0, -1))

#: ISA troposphere
_T0_K = 288.15
_LAPSE_K_PER_M = 0.0065
_DENSITY_EXP = GRAVITY_MPS2 / (_LAPSE_K_PER_M * 287.05287) - 1.0  # 4.2559


def isa_density_ratio(alt_amsl_m: float) -> float:
    """ρ/ρ₀ of the ISA troposphere at a geometric altitude (m above mean sea level)."""
    t = max(_T0_K - _LAPSE_K_PER_M * alt_amsl_m, 150.0)
    return (t / _T0_K) ** _DENSITY_EXP


@dataclass(frozen=True, slots=True)
class MotorCurve:
    """The ArduPilot motor parameters the physics must agree with."""

    pwm_min_us: float = 1000.0
    """MOT_PWM_MIN"""
    pwm_max_us: float = 2000.0
    """MOT_PWM_MAX"""
    spin_min: float = 0.15
    """MOT_SPIN_MIN: actuator (0..1 of the PWM range) where thrust starts"""
    spin_max: float = 0.95
    """MOT_SPIN_MAX: actuator where thrust saturates"""
    expo: float = 0.65
    """MOT_THST_EXPO"""

    def __post_init__(self) -> None:
        if not self.pwm_max_us > self.pwm_min_us:
            raise ValueError(f"MOT_PWM_MAX {self.pwm_max_us} must exceed "
                             f"MOT_PWM_MIN {self.pwm_min_us}")
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ValueError(f"need 0 <= MOT_SPIN_MIN {self.spin_min} < "
                             f"MOT_SPIN_MAX {self.spin_max} <= 1")
        if not -1.0 <= self.expo <= 1.0:
            raise ValueError(f"MOT_THST_EXPO {self.expo} outside [-1, 1]")

    @staticmethod
    def from_params(params: Mapping[str, float]) -> MotorCurve:
        """From ArduPilot parameters (missing ones: ArduPilot's defaults)."""
        d = MotorCurve()
        g = params.get
        return MotorCurve(g("MOT_PWM_MIN", d.pwm_min_us), g("MOT_PWM_MAX", d.pwm_max_us),
                          g("MOT_SPIN_MIN", d.spin_min), g("MOT_SPIN_MAX", d.spin_max),
                          g("MOT_THST_EXPO", d.expo))

    def thrust_fraction(self, pwm_us: float) -> float:
        """Thrust (0..1 of the motor's maximum at sea level) for one PWM value."""
        a = (pwm_us - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)
        x = (a - self.spin_min) / (self.spin_max - self.spin_min)
        if x <= 0.0:
            return 0.0
        if x >= 1.0:
            x = 1.0
        e = self.expo
        return (1.0 - e) * x + e * x * x

    def pwm_for(self, thrust_fraction: float) -> float:
        """ArduPilot's side (thrust_to_actuator, lift_max = 1, then output_to_pwm): the PWM that
        asks for a thrust fraction; the inverse of :meth:`thrust_fraction` on (0, 1]."""
        f = min(max(thrust_fraction, 0.0), 1.0)
        e = self.expo
        x = f if e == 0.0 else ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * f)) / (2.0 * e)
        a = self.spin_min + (self.spin_max - self.spin_min) * x
        return self.pwm_min_us + (self.pwm_max_us - self.pwm_min_us) * a


class QuadXMixer:
    """Motor outputs of a quad-X: thrust and torque from the PWM of channels 1-4."""

    def __init__(self, curve: MotorCurve, thrust_max_n: float, arm_m: float, yaw_moment_m: float,
                 motor_tau_s: float) -> None:
        """``thrust_max_n``: collective thrust at full throttle at sea level (4 motors);
        ``yaw_moment_m``: rotor drag torque per newton of its thrust (N m / N)."""
        self.curve = curve
        self.motor_thrust_max_n = thrust_max_n / 4.0
        self.arm_m = arm_m
        self.yaw_moment_m = yaw_moment_m
        self._x = tuple(arm_m * math.cos(math.radians(a)) for a, _ in QUAD_X)
        self._y = tuple(arm_m * math.sin(math.radians(a)) for a, _ in QUAD_X)
        self._dir = tuple(float(d) for _, d in QUAD_X)
        self.motors = [MotorLag(motor_tau_s, self.motor_thrust_max_n) for _ in QUAD_X]
        self.thrust_n = 0.0
        """collective thrust after the lag (last step)"""
        self.torque_frd = np.zeros(3)

    @property
    def geometry(self) -> tuple[tuple[float, float, float], ...]:
        """(x_m, y_m, spin) per motor in body FRD; spin +1 CCW, -1 CW (seen from above)."""
        return tuple(zip(self._x, self._y, self._dir, strict=True))

    def reset(self) -> None:
        for m in self.motors:
            m.thrust_n = 0.0
        self.thrust_n = 0.0
        self.torque_frd = np.zeros(3)

    def step(self, pwm_us: Sequence[int], density_ratio: float, dt_s: float) -> float:
        """Advance the motor lags with these PWM values; returns the collective thrust (N) and
        updates :attr:`torque_frd`."""
        curve = self.curve
        scale = self.motor_thrust_max_n * density_ratio
        T = 0.0
        tx = ty = tz = 0.0
        x, y, d = self._x, self._y, self._dir
        for i, m in enumerate(self.motors):
            t_i = m.step(curve.thrust_fraction(pwm_us[i]) * scale, dt_s)
            T += t_i
            tx -= y[i] * t_i
            ty += x[i] * t_i
            tz += d[i] * t_i
        self.thrust_n = T
        self.torque_frd = np.array([tx, ty, self.yaw_moment_m * tz])
        return T

    def stop(self, dt_s: float) -> float:
        """Motors commanded off (after a crash): spin down."""
        return self.step((0, 0, 0, 0), 1.0, dt_s)


def read_parm_file(text: str) -> dict[str, float]:
    """Parameters from an ArduPilot defaults file (``NAME value`` per line, ``#`` comments)."""
    out: dict[str, float] = {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise ValueError(f"bad parameter line {raw!r}")
        out[parts[0]] = float(parts[1])
    return out
