"""Physical bounds on every telemetry field the ground station uses, in one place (issue 12 §2).

NaN and inf are rejected by the samples' constructors (``core.types``); this rejects the absurd
finite values: the decoders (``drivers/mavlink/session.py``, ``drivers/px4/telemetry.py``) drop a
sample that fails and count it in ``health().counters["implausible"]`` (like ``"nonfinite"``), and the
flight pipeline checks again whatever reaches it by other means (replay, another driver). The
estimator gates what passes by its innovation (``terrain_filter``).

The defaults are wide: a sample beyond them cannot come from a flying quadrotor, whatever its tune.
Pure: the position-jump check keeps its reference in a :class:`PositionTrack` value passed in and
returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.core.frames import GRAVITY_MPS2
from groundstation.core.types import (
    AttitudeSample,
    BatterySample,
    ImuSample,
    LandedStateSample,
    PositionSample,
    VelocitySample,
)

Checked = (AttitudeSample | ImuSample | VelocitySample | PositionSample | BatterySample
           | LandedStateSample)
"""(a landed state has no physical bound: its enum is checked where it is decoded)"""


@dataclass(frozen=True, slots=True)
class SensorBounds:
    """The largest plausible magnitude of each field (SI units)."""

    accel_mps2: float = 16.0 * GRAVITY_MPS2
    """each accelerometer axis, m/s² (the usual ±16 g full scale)"""
    gyro_rad_s: float = math.radians(2000.0)
    """each gyro axis and each attitude body rate, rad/s (±2000 °/s full scale)"""
    quat_norm_tol: float = 0.1
    """| |q| − 1 | of an attitude quaternion before normalisation"""
    speed_mps: float = 60.0
    """velocity magnitude, m/s"""
    position_m: float = 1.0e5
    """each local position coordinate, m (100 km from the origin)"""
    position_jump_m: float = 10.0
    """position change beyond ``speed_mps`` × Δt between two consecutive samples, m"""
    vehicle_time_s: float = 1.0e10
    """vehicle timestamps (since boot, or a Unix time) within [0, this], s"""
    voltage_v: float = 100.0
    """battery voltage, V"""

    def __post_init__(self) -> None:
        for name in self.__slots__:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"SensorBounds.{name} must be finite and > 0, got {v!r}")


def _max_abs(a: object) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float))))


def implausible(s: Checked, b: SensorBounds, previous: PositionSample | None = None) -> str | None:
    """Why ``s`` cannot be a real measurement (None when plausible). ``previous``: the position
    sample received before ``s`` (position jumps)."""
    if isinstance(s, ImuSample):
        if _max_abs(s.accel_frd) > b.accel_mps2:
            return f"accelerometer {_max_abs(s.accel_frd):.3g} m/s² beyond {b.accel_mps2:.3g}"
        if _max_abs(s.gyro_frd) > b.gyro_rad_s:
            return f"gyro {_max_abs(s.gyro_frd):.3g} rad/s beyond {b.gyro_rad_s:.3g}"
    elif isinstance(s, AttitudeSample):
        n = float(np.linalg.norm(s.q_ned_frd))
        if abs(n - 1.0) > b.quat_norm_tol:
            return f"attitude |q| = {n:.3g}"
        if _max_abs(s.omega_frd) > b.gyro_rad_s:
            return f"body rate {_max_abs(s.omega_frd):.3g} rad/s beyond {b.gyro_rad_s:.3g}"
    elif isinstance(s, VelocitySample):
        v = float(np.linalg.norm(s.v_ned))
        if v > b.speed_mps:
            return f"speed {v:.3g} m/s beyond {b.speed_mps:.3g}"
    elif isinstance(s, PositionSample):
        if _max_abs(s.p_ned) > b.position_m:
            return f"position {_max_abs(s.p_ned):.3g} m beyond {b.position_m:.3g}"
        if previous is not None:
            dt = abs(s.t_meas_s - previous.t_meas_s)
            jump = float(np.linalg.norm(np.asarray(s.p_ned) - np.asarray(previous.p_ned)))
            if jump > b.speed_mps * dt + b.position_jump_m:
                return f"position jumped {jump:.3g} m in {dt:.3g} s"
    elif isinstance(s, BatterySample):
        if not 0.0 <= s.voltage_v <= b.voltage_v:
            return f"battery {s.voltage_v:.3g} V"
    return None


def implausible_time(t_vehicle_s: float, b: SensorBounds) -> str | None:
    """Why a vehicle timestamp cannot be real (None when it can)."""
    if not (math.isfinite(t_vehicle_s) and 0.0 <= t_vehicle_s <= b.vehicle_time_s):
        return f"vehicle time {t_vehicle_s!r} s outside [0, {b.vehicle_time_s:.3g}]"
    return None


@dataclass(frozen=True, slots=True)
class PositionTrack:
    """What the position-jump check compares with: the last accepted position, and how many
    samples in a row jumped from it (``RESET_AFTER_JUMPS`` in a row = the source reset its origin:
    accepted, so one outlier costs one sample and a real reset a few)."""

    last: PositionSample | None = None
    jumps: int = 0


RESET_AFTER_JUMPS = 3


def check_sample(s: Checked, b: SensorBounds, track: PositionTrack) -> tuple[str | None, PositionTrack]:
    """:func:`implausible` with the position track kept: (why or None, the new track)."""
    if not isinstance(s, PositionSample):
        return implausible(s, b), track
    why = implausible(s, b, track.last)
    if why is None:
        return None, PositionTrack(s, 0)
    if implausible(s, b) is None:  # a jump only
        if track.jumps + 1 >= RESET_AFTER_JUMPS:
            return None, PositionTrack(s, 0)
        return why, PositionTrack(track.last, track.jumps + 1)
    return why, track
