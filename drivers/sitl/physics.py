"""The built-in simulator's world, driven by ArduPilot's motor outputs instead of its own autopilot.

:class:`SitlPhysics` builds the same :class:`drivers.sim.world.World` as ``groundstation sim``
(terrain, contact and collisions, camera with its latency, wind, battery) from the same
configuration, with the physics tick set to SITL's frame rate, and swaps the world's vehicle for
:class:`MixedVehicle`: the same :class:`~drivers.sim.vehicle.RigidBody`, but thrust and torque come
from a quad-X motor mix of the PWM values (:mod:`drivers.sitl.mixer`, one
:class:`~drivers.sim.vehicle.MotorLag` per motor) instead of the world's inner attitude loop:
ArduPilot is the attitude controller now.

The world keeps its rules: it starts landed (resting on the terrain: zero velocity, zero rates,
accelerometer = -g in body axes, so ArduPilot sees a vehicle at rest), lifts off once the thrust
beats the weight, lands on a slow upright contact and records any other contact as a collision
(vehicle stopped). "Motors on" for the world means any motor above MOT_PWM_MIN.

One :meth:`SitlPhysics.step` per SITL frame; :meth:`state` is the reply's content. Pure apart from
the world's seeded generators; no sockets, no clock.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from drivers.sim.fastmath import rot_to_quat_fast, so3_exp_fast
from drivers.sim.vehicle import RigidBody
from drivers.sim.world import SimFrame, TruthState, VehicleCommand, World
from drivers.sitl.mixer import MotorCurve, QuadXMixer, isa_density_ratio
from drivers.sitl.protocol import PhysicsState
from groundstation.config import Config
from groundstation.core.frames import so3_log

Arr = NDArray[np.float64]
log = logging.getLogger(__name__)

_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True, slots=True)
class SitlModel:
    """What the physics needs beyond ``cfg.sim`` (must agree with the ArduPilot parameter file)."""

    curve: MotorCurve = MotorCurve()
    yaw_moment_m: float = 0.016
    """rotor drag torque per newton of thrust (N m / N); typical of 9-10 inch propellers"""
    home_alt_m: float = 584.0
    """altitude of home above mean sea level (SITL's --home), for the air density"""
    density: bool = True
    """thrust scales with the ISA air density (ArduPilot compensates it from its barometer)"""
    rangefinder: bool = False
    """send rng_1: the distance along body +z (down) to the terrain plane below"""
    rangefinder_max_m: float = 40.0
    settle_rate_rad_s: float = 1.5
    """an attitude jump of the world (it snaps a landed vehicle onto the facet) is shown to
    ArduPilot as a rotation at this rate, with the matching gyro and accelerometer"""


class _MotorsView:
    """The world reads and resets ``vehicle.motors``: here, the four motor lags of the mixer."""

    def __init__(self, veh: MixedVehicle) -> None:
        self._veh = veh

    def step(self, thrust_cmd_n: float, dt_s: float) -> float:
        """The world passes a positive value while motors are on (then the PWM counts), 0 when it
        stops them (disarmed, crashed)."""
        veh = self._veh
        if thrust_cmd_n > 0.0:
            return veh.mixer.step(veh.pwm_us, veh.density_ratio(), dt_s)
        return veh.mixer.stop(dt_s)

    @property
    def thrust_n(self) -> float:
        return self._veh.mixer.thrust_n

    @thrust_n.setter
    def thrust_n(self, value: float) -> None:
        if value == 0.0:
            self._veh.mixer.reset()


class _NoAttitudeLoop:
    """The world resets its vehicle's attitude loop on the ground; ArduPilot has its own."""

    def reset(self) -> None:
        pass


class MixedVehicle:
    """Stands in for :class:`drivers.sim.vehicle.Vehicle` inside the world (same attributes the
    world uses: ``body``, ``motors``, ``attitude``, ``thrust_max_n``, ``step``)."""

    def __init__(self, body: RigidBody, thrust_max_n: float, mixer: QuadXMixer, model: SitlModel):
        self.body = body
        self.thrust_max_n = thrust_max_n
        self.mixer = mixer
        self.model = model
        self.motors = _MotorsView(self)
        self.attitude = _NoAttitudeLoop()
        self.pwm_us: Sequence[int] = (0, 0, 0, 0)
        self._rho: tuple[float, float] = (math.nan, 1.0)

    def density_ratio(self) -> float:
        """ρ/ρ₀ at the vehicle (recomputed when the altitude changed by more than 1 m: ρ changes
        by 1e-4 per metre)."""
        if not self.model.density:
            return 1.0
        z = float(self.body.p_ned[2])
        if not abs(z - self._rho[0]) < 1.0:
            self._rho = (z, isa_density_ratio(self.model.home_alt_m - z))
        return self._rho[1]

    def step(self, R_d: Arr | None, thrust_cmd_n: float, wind_ned: Arr, dt_s: float) -> None:
        thrust = self.motors.step(thrust_cmd_n if R_d is not None else 0.0, dt_s)
        self.body.step(thrust, self.mixer.torque_frd, wind_ned, dt_s)


def config_at_rate(cfg: Config, frame_rate_hz: float) -> Config:
    """``cfg`` with the physics tick at SITL's frame rate."""
    return replace(cfg, sim=replace(cfg.sim, physics_rate_hz=float(frame_rate_hz)))


class SitlPhysics:
    """The world stepped once per SITL frame by the PWM of channels 1-4."""

    def __init__(self, cfg: Config, frame_rate_hz: float, model: SitlModel = SitlModel()) -> None:
        self.cfg = config_at_rate(cfg, frame_rate_hz)
        self.model = model
        self.frame_rate_hz = float(frame_rate_hz)
        self.world = World(self.cfg)
        w = self.world
        vc = self.cfg.sim.vehicle
        base = w.vehicle
        mixer = QuadXMixer(model.curve, base.thrust_max_n, vc.arm_m, model.yaw_moment_m,
                           vc.motor_tau_s)
        self.vehicle = MixedVehicle(base.body, base.thrust_max_n, mixer, model)
        w.vehicle = self.vehicle  # type: ignore[assignment]
        self._motors_on = False
        self._D = np.eye(3)
        """R_reported = R_true D: the part of an attitude jump not yet shown to ArduPilot"""
        self._D_angle = 0.0
        self._R_last: Arr | None = None
        self._pwm_on_us = model.curve.pwm_min_us + 1.0
        self.steps = 0

    @property
    def t_s(self) -> float:
        return self.world.t_s

    def warm_up(self, heights_m: Sequence[float] = (3.0, 2.0, 1.5, 1.0, 0.6, 0.3, 0.0)) -> None:
        """Render once at these heights above the start (highest first, so the levels near the
        ground are the most recently used of the texture's cache): builds the texture levels a
        take-off needs now, instead of stalling the lock-step physics mid-flight (a stall puts
        SITL's clock behind the wall clock). A throwaway generator keeps the run's noise stream."""
        body = self.vehicle.body
        rng = np.random.default_rng(0)
        for h in heights_m:
            p = body.p_ned - np.array([0.0, 0.0, h])
            self.world.renderer.render(p, body.R_ned_frd, rng)

    @property
    def hover_throttle(self) -> float:
        """The TRUE hover thrust in ArduPilot's units (m g / sea-level thrust_max)."""
        return float(self.world.hover_throttle)

    def step(self, pwm_us: Sequence[int]) -> None:
        """One SITL frame with these servo outputs."""
        veh = self.vehicle
        veh.pwm_us = pwm_us
        on = max(pwm_us[0], pwm_us[1], pwm_us[2], pwm_us[3]) >= self._pwm_on_us
        if on != self._motors_on:
            self._motors_on = on
            self.world.set_command(VehicleCommand(_LEVEL, 1.0) if on else None)
        body = veh.body
        R0 = self._R_last if self._R_last is not None else body.R_ned_frd
        w0 = float(np.abs(body.omega_frd).max())
        self.world.step(1)
        self.steps += 1
        R1 = body.R_ned_frd  # the rigid body replaces, never mutates, its rotation matrix
        self._R_last = R1
        # rotation angle since the last tick from the trace; a rigid-body step turns by at most
        # |w| dt (the bound below is generous: |w|_2 <= sqrt(3) max|w_i|)
        c = 0.5 * (float(np.einsum("ij,ij->", R0, R1)) - 1.0)
        limit = 2.0 * max(w0, float(np.abs(body.omega_frd).max())) * 1.8 * self.world.dt_s + 1e-4
        if c < math.cos(limit):
            self._absorb_jump(R0, R1)
        elif self._D_angle > 0.0:
            self._settle()

    def _absorb_jump(self, R_before: Arr, R_after: Arr) -> None:
        """The world moved the attitude without a rotation rate (landing snap): keep reporting the
        old attitude and rotate the report onto the new one at ``settle_rate_rad_s``."""
        R_rep = R_before @ self._D
        self._D = R_after.T @ R_rep
        self._D_angle = float(np.linalg.norm(so3_log(self._D)))
        log.debug("attitude jump of %.1f deg absorbed", math.degrees(self._D_angle))

    def _settle(self) -> None:
        step = self.model.settle_rate_rad_s * self.world.dt_s
        if self._D_angle <= step:
            self._D = np.eye(3)
            self._D_angle = 0.0
            return
        u = so3_log(self._D) / self._D_angle
        self._D = self._D @ so3_exp_fast(-u * step)
        self._D_angle -= step

    def state(self, no_time_sync: bool = False) -> PhysicsState:
        body = self.vehicle.body
        p, v, w = body.p_ned, body.v_ned, body.omega_frd
        f = body.specific_force_frd()
        if self._D_angle > 0.0:  # reporting R D while it settles onto R
            D = self._D
            u = so3_log(D) / self._D_angle
            w = D.T @ w - u * self.model.settle_rate_rad_s
            f = D.T @ f
            q = rot_to_quat_fast(body.R_ned_frd @ D)
        else:
            q = rot_to_quat_fast(body.R_ned_frd)
        rng = self.rangefinder_m() if self.model.rangefinder else None
        return PhysicsState(
            self.world.t_s, (float(w[0]), float(w[1]), float(w[2])),
            (float(f[0]), float(f[1]), float(f[2])), (float(p[0]), float(p[1]), float(p[2])),
            (float(v[0]), float(v[1]), float(v[2])),
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])), rng, no_time_sync)

    def rangefinder_m(self) -> float:
        """Distance along body +z (down) to the plane of the terrain facet below, clipped to the
        range (the sensor's beam axis; a facet edge in between is ignored)."""
        body = self.vehicle.body
        plane = self.world.terrain.plane_below(body.p_ned)
        d = plane.distance(body.p_ned)
        c = float(body.R_ned_frd[:, 2] @ plane.normal_ned)
        r = d / c if c > 1e-3 else math.inf
        return float(min(max(r, 0.0), self.model.rangefinder_max_m))

    def pop_frames(self) -> list[SimFrame]:
        return self.world.pop_frames()

    @property
    def truth(self) -> TruthState:
        return self.world.truth
