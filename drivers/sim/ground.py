"""The vehicle resting on the terrain (issue 12 §5): one tick of its feet on a facet.

Pure given the vehicle and the terrain passed in (no clock, no randomness): the feet cannot go into
the terrain; Coulomb friction (one coefficient, static = sliding) holds them until the force along
the facet beats mu times the normal force, then they slide against it; the net force pointing away
from the terrain is a lift-off. With thrust above ``TILT_THRUST_RATIO`` of the weight's normal
component the vehicle's inner loop can tilt it on its feet (a tilted thrust then pushes it along the
ground); below that the weight puts the feet back flat (the attitude is otherwise left as it is:
the SITL bridge shows ArduPilot the world's snaps as rotations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.sim.terrain import Terrain
from drivers.sim.vehicle import Vehicle
from groundstation.core.frames import GRAVITY_MPS2, frame_from_normal_and_heading

Arr = NDArray[np.float64]

TILT_THRUST_RATIO = 0.5


@dataclass(frozen=True, slots=True)
class GroundStep:
    lifted: bool
    """the net force lifts it off: free flight from the next tick"""
    normal_ned: Arr
    """the facet under the feet now"""
    tilt_deg: float
    """body z against the facet's normal"""
    tilting: bool = False
    """the inner loop had the attitude this tick (the feet go back flat when it stops)"""


def feet_flat(R_ned_frd: Arr, normal_ned: Arr) -> Arr:
    """Feet flat on the facet of normal ``normal_ned``, the heading of ``R_ned_frd`` kept."""
    return frame_from_normal_and_heading(normal_ned, np.array([R_ned_frd[0, 0], R_ned_frd[1, 0], 0.0]))


def coulomb(force_n: Arr, v_ned: Arr, n: Arr, mu: float, mass_kg: float, dt_s: float) -> tuple[Arr, Arr]:
    """The velocity along the facet after ``dt_s`` and the acceleration, under ``force_n`` (NED,
    newtons, everything but the terrain's reaction) with Coulomb friction on the normal force."""
    f_n = float(force_n @ n)
    f_t = force_n - f_n * n
    v_t = v_ned - float(v_ned @ n) * n
    speed = float(np.linalg.norm(v_t))
    grip = mu * max(f_n, 0.0)
    if speed < 1e-6:
        push = float(np.linalg.norm(f_t))
        a = np.zeros(3) if push <= grip else (f_t - grip * f_t / push) / mass_kg
        return v_t + a * dt_s, a
    a = (f_t - grip * v_t / speed) / mass_kg
    v1 = v_t + a * dt_s
    if float(v1 @ v_t) <= 0.0:  # friction stops it within the tick
        return np.zeros(3), -v_t / dt_s
    return v1, a


def ground_step(veh: Vehicle, terrain: Terrain, n: Arr, R_d: Arr | None, thrust_cmd_n: float,
                wind_ned: Arr, mu: float, gear_height_m: float, dt_s: float,
                tilting: bool = False) -> GroundStep:
    """Advance ``veh`` one tick resting on the facet of normal ``n`` (into the terrain);
    ``tilting``: the previous tick's :attr:`GroundStep.tilting`."""
    body = veh.body
    m = body.params.mass_kg
    p0, v0 = body.p_ned.copy(), body.v_ned.copy()
    weight_n = m * GRAVITY_MPS2 * float(n[2])
    tilt_now = R_d is not None and veh.motors.thrust_n > TILT_THRUST_RATIO * weight_n
    if tilt_now:
        veh.step(R_d, thrust_cmd_n, wind_ned, dt_s)  # attitude free; the translation is redone below
        force = m * body.accel_ned
    else:
        thrust = veh.motors.step(thrust_cmd_n if R_d is not None else 0.0, dt_s)
        veh.attitude.reset()
        if tilting:
            body.R_ned_frd = feet_flat(body.R_ned_frd, n)
            body.omega_frd = np.zeros(3)
        force = body.force_ned(thrust, wind_ned)
    if R_d is not None and float(force @ n) < 0.0:
        return GroundStep(True, n, 0.0, tilt_now)
    v1, a = coulomb(force, v0, n, mu, m, dt_s)
    R, omega = body.R_ned_frd, body.omega_frd
    n1 = n
    if v0 @ v0 > 0.0 or v1.any():  # moving along the terrain: onto the facet where it is now
        p1 = p0 + 0.5 * (v0 - float(v0 @ n) * n + v1) * dt_s
        n1 = terrain.normal_below(p1)
        p1 = p1 + (terrain.clearance(p1) - gear_height_m) * n1
        if not np.allclose(n1, n):
            R, omega = feet_flat(R, n1), np.zeros(3)
    else:
        p1 = p0
    body.set_state(p1, v1, R, omega)
    body.accel_ned = a
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(R[:, 2] @ n1)))))
    return GroundStep(False, n1, tilt, tilt_now)
