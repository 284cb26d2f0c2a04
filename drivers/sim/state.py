"""Value types of the simulated world (notes/WORLD_API.md); re-exported by drivers.sim.world."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class VehicleCommand:
    q_ned_frd: Arr
    """(4,) desired attitude wxyz, tracked by the vehicle's inner attitude loop"""
    thrust_n: float
    """desired collective thrust, newtons (first-order motor lag applies)"""


@dataclass(frozen=True, slots=True)
class TruthState:
    t_s: float
    p_ned: Arr
    v_ned: Arr
    q_ned_frd: Arr
    omega_frd: Arr
    accel_ned: Arr
    """true acceleration"""
    specific_force_frd: Arr
    """what a perfect accelerometer reads"""
    thrust_n: float
    """actual collective thrust (after the lag)"""
    clearance_m: float
    """orthogonal distance d from the vehicle to the plane of the facet below it"""
    normal_ned: Arr
    """unit normal eta' of that plane, into the terrain"""
    w_ned: Arr
    """v / d, the true translational flow"""
    height_above_terrain_m: float
    """vertical distance to the terrain below"""
    on_ground: bool
    landed: bool
    collided: bool
    wind_ned: Arr = field(default_factory=lambda: np.zeros(3))
    R_ned_frd: Arr = field(default_factory=lambda: np.eye(3))


@dataclass(frozen=True, slots=True, eq=False)
class SimFrame:
    seq: int
    """capture number (gaps = dropped frames)"""
    t_capture_s: float
    t_deliver_s: float
    image: NDArray[np.uint8]
    """(H, W) grey"""
    truth: TruthState
    """the truth at the capture tick"""


@dataclass(frozen=True, slots=True)
class PilotEvent:
    t_s: float
    kind: str
    """"mode", "arm", "disarm" (groundstation.config.sim.PilotEventKind values)"""
    value: str = ""


@dataclass(frozen=True, slots=True)
class CollisionRecord:
    t_s: float
    p_ned: Arr
    v_ned: Arr
    speed_mps: float
    reason: str
