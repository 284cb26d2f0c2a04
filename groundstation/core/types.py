"""Immutable value types that travel between the parts of the system (DESIGN.md data flow).

Every sample carries the time it was measured (``t_meas_s``) and the time it arrived
(``t_recv_s``), both float seconds on the ground's monotonic clock; vehicle timestamps are converted at
the driver boundary. Construction rejects wrong shapes and non-finite values, so a NaN from a link
never reaches the estimator.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


def as_vector(name: str, value: object, shape: tuple[int, ...]) -> Arr:
    """``value`` as a read-only float array of ``shape``; ``ValueError`` naming ``name`` otherwise."""
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        # the values as a list: numpy's repr costs ~0.4 ms, per message of a flood of NaNs
        raise ValueError(f"{name}: non-finite value {a.tolist()}")
    a.setflags(write=False)
    return a


def check_finite(name: str, *values: float) -> None:
    for v in values:
        if not np.isfinite(v):
            raise ValueError(f"{name}: non-finite value {v!r}")


def _set(obj: object, name: str, shape: tuple[int, ...]) -> None:
    object.__setattr__(obj, name, as_vector(name, getattr(obj, name), shape))


class FlightMode(enum.Enum):
    """Autopilot flight modes the ground station distinguishes (drivers map custom modes to these)."""

    STABILIZE = "STABILIZE"
    ACRO = "ACRO"
    ALT_HOLD = "ALT_HOLD"
    AUTO = "AUTO"
    GUIDED = "GUIDED"
    LOITER = "LOITER"
    RTL = "RTL"
    LAND = "LAND"
    POSHOLD = "POSHOLD"
    BRAKE = "BRAKE"
    GUIDED_NOGPS = "GUIDED_NOGPS"
    FLOWHOLD = "FLOWHOLD"
    # PX4
    MANUAL = "MANUAL"
    POSCTL = "POSCTL"
    OFFBOARD = "OFFBOARD"
    HOLD = "HOLD"
    TAKEOFF = "TAKEOFF"
    UNKNOWN = "UNKNOWN"


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU reading in the body frame."""

    t_meas_s: float
    t_recv_s: float
    gyro_frd: Arr
    """(3,) body rate Omega, rad/s, FRD"""
    accel_frd: Arr
    """(3,) specific force, m/s², FRD (level at rest ≈ (0, 0, -9.81))"""

    def __post_init__(self) -> None:
        check_finite("ImuSample.t", self.t_meas_s, self.t_recv_s)
        _set(self, "gyro_frd", (3,))
        _set(self, "accel_frd", (3,))


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Attitude of the body in NED with the body rate."""

    t_meas_s: float
    t_recv_s: float
    q_ned_frd: Arr
    """(4,) unit quaternion wxyz mapping FRD vectors to NED"""
    omega_frd: Arr
    """(3,) body rate, rad/s"""

    def __post_init__(self) -> None:
        check_finite("AttitudeSample.t", self.t_meas_s, self.t_recv_s)
        _set(self, "q_ned_frd", (4,))
        _set(self, "omega_frd", (3,))
        n = float(np.linalg.norm(self.q_ned_frd))
        if abs(n - 1.0) > 1e-3:
            raise ValueError(f"AttitudeSample.q_ned_frd: not unit length (|q| = {n})")


@dataclass(frozen=True, slots=True)
class VelocitySample:
    """Velocity of the vehicle in NED (GPS, EKF or another velocity source)."""

    t_meas_s: float
    t_recv_s: float
    v_ned: Arr
    """(3,) m/s"""

    def __post_init__(self) -> None:
        check_finite("VelocitySample.t", self.t_meas_s, self.t_recv_s)
        _set(self, "v_ned", (3,))


@dataclass(frozen=True, slots=True)
class PositionSample:
    """Local position in NED from the vehicle's origin (when the vehicle has one)."""

    t_meas_s: float
    t_recv_s: float
    p_ned: Arr
    """(3,) m"""

    def __post_init__(self) -> None:
        check_finite("PositionSample.t", self.t_meas_s, self.t_recv_s)
        _set(self, "p_ned", (3,))


@dataclass(frozen=True, slots=True)
class BatterySample:
    t_recv_s: float
    voltage_v: float
    current_a: float
    """negative when unknown"""
    remaining_pct: float
    """0..100, negative when unknown"""

    def __post_init__(self) -> None:
        check_finite("BatterySample", self.t_recv_s, self.voltage_v, self.current_a,
                     self.remaining_pct)


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """From the autopilot's HEARTBEAT."""

    t_recv_s: float
    mode: FlightMode
    armed: bool
    custom_mode: int
    """the autopilot's raw custom mode number"""
    system_status: int
    """MAV_STATE"""


class LandedState(enum.Enum):
    """The autopilot's own land detector (MAV_LANDED_STATE, from EXTENDED_SYS_STATE or MAVSDK)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True, slots=True)
class LandedStateSample:
    """What the autopilot's land detector says now (it carries no vehicle time: stamped on receipt)."""

    t_recv_s: float
    state: LandedState

    def __post_init__(self) -> None:
        check_finite("LandedStateSample.t", self.t_recv_s)
        if not isinstance(self.state, LandedState):
            raise ValueError(f"LandedStateSample.state: not a LandedState: {self.state!r}")


@dataclass(frozen=True, slots=True)
class StatusText:
    t_recv_s: float
    severity: int
    """MAV_SEVERITY (0 emergency .. 7 debug)"""
    text: str


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """Desired attitude and collective thrust for the vehicle (the paper's R_d and T, §IV)."""

    t_s: float
    """ground time the command was computed for"""
    q_ned_frd: Arr
    """(4,) desired attitude, wxyz"""
    thrust_n: float
    """desired collective thrust T, newtons (>= 0)"""
    saturated: tuple[str, ...] = field(default=())
    """names of the limits that were active ("tilt", "thrust_max", "thrust_min")"""

    def __post_init__(self) -> None:
        check_finite("AttitudeCommand", self.t_s, self.thrust_n)
        _set(self, "q_ned_frd", (4,))
        if self.thrust_n < 0.0:
            raise ValueError(f"AttitudeCommand.thrust_n: negative thrust {self.thrust_n}")
