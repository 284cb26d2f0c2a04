"""The emulated autopilot's flight core: arming, spool-up, land detection, auto-disarm, and the
execution of a demand (external attitude target, altitude hold, position hold, take-off, land) as a
command to the world.

Personalities (ArduPilot, PX4) decide from their mode and their rules (GUID_TIMEOUT, offboard loss)
which :class:`Demand` to fly; this module flies it. Throttle is normalised; newtons come from the
world's TRUE thrust curve (``thrust_n = throttle * thrust_max_n``).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.sim.autopilot.control import (
    HorizontalHold,
    HoverLearner,
    VerticalController,
    angle_boost,
    level_quat,
    yaw_of_quat,
)
from drivers.sim.world import VehicleCommand
from groundstation.core.frames import quat_slerp

log = logging.getLogger(__name__)

IDLE_THROTTLE = 0.01
"""motors armed at minimum (MOT_SPIN_ARM): a negligible thrust"""
TOUCHDOWN_S = 0.5
"""on the ground this long while descending or at low thrust = landed"""


class DemandKind(enum.Enum):
    ATT_THRUST = "attitude+thrust"
    ATT_CLIMB = "attitude+climb rate"
    ALT_HOLD = "altitude hold"
    POS_HOLD = "position hold"
    TAKEOFF = "take-off"
    LAND = "land"


@dataclass(frozen=True)
class Demand:
    kind: DemandKind
    q: np.ndarray | None = None
    """attitude (ATT_*); None = level at the current yaw"""
    value: float = 0.0
    """normalised thrust (ATT_THRUST) or climb rate m/s up (ATT_CLIMB)"""
    h_goal_m: float = 0.0
    """take-off height above the start (TAKEOFF)"""

    @property
    def positive(self) -> bool:
        """A demand that lifts the vehicle off the ground (ArduPilot's
        positive_thrust_or_climbrate)."""
        if self.kind is DemandKind.ATT_THRUST or self.kind is DemandKind.ATT_CLIMB:
            return self.value > 0.0
        return self.kind is DemandKind.TAKEOFF


@dataclass
class FlightState:
    armed: bool = False
    arm_time_s: float = 0.0
    landed: bool = True
    throttle_out: float = 0.0
    q_cmd: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    ground_idle_s: float = 0.0
    """armed, landed and without a positive demand for this long (auto-disarm timer)"""
    touchdown_s: float = 0.0
    kind: DemandKind | None = None
    took_off: bool = False


class FlightCore:
    def __init__(self, world: Any, thrust_max_n: float, spool_up_s: float, gps: bool,
                 input_tc_s: float = 0.0):
        self.world = world
        self.input_tc_s = input_tc_s
        """attitude input shaping (ATC_INPUT_TC): first-order smoothing of the attitude target"""
        self.thrust_max_n = thrust_max_n
        self.spool_up_s = spool_up_s
        self.gps = gps
        self.s = FlightState()
        self.vert = VerticalController()
        self.horiz = HorizontalHold()
        self.learner = HoverLearner()
        self.events: list[str] = []
        """things the personality reports (e.g. "landed", "crash", "takeoff_done"); it pops them"""

    # --- arming -------------------------------------------------------------------------------

    def arm(self, t_s: float) -> None:
        self.s = FlightState(armed=True, arm_time_s=t_s, landed=bool(self.world.truth.on_ground))

    def disarm(self) -> None:
        self.s.armed = False
        self.s.throttle_out = 0.0
        self.world.set_command(None)

    # --- one control step ---------------------------------------------------------------------

    def step(self, t_s: float, dt_s: float, demand: Demand, *, hover_param: float, boost: bool,
             speed_up_mps: float, speed_dn_mps: float, land_speed_mps: float,
             land_alt_low_m: float, learn_hover: bool) -> float | None:
        """Fly ``demand`` for ``dt_s``; returns the new learned hover throttle (or None)."""
        s, w = self.s, self.world
        truth = w.truth
        if not s.armed:
            w.set_command(None)
            s.throttle_out = 0.0
            return None
        if truth.collided:
            self.events.append("crash")
            return None
        att = w.attitude()
        q_now = np.asarray(att.q_ned_frd, dtype=float)
        yaw = yaw_of_quat(q_now)
        v = np.asarray(w.velocity().v_ned, dtype=float)
        p = np.asarray(w.position().p_ned, dtype=float)
        h, vz_up = -float(p[2]), -float(v[2])
        if t_s - s.arm_time_s < self.spool_up_s:
            self._idle(yaw)
            s.ground_idle_s += dt_s if s.landed else 0.0
            return None
        if s.landed:
            if not demand.positive:
                self._idle(yaw)
                s.ground_idle_s += dt_s
                s.kind = None
                return None
            s.landed = False
            s.took_off = True
            s.touchdown_s = 0.0
            self.vert.reset(h, 0.0, hover_param, hover_param)
            self.horiz.reset(p if self.gps else None)
            s.kind = demand.kind
        s.ground_idle_s = 0.0

        kind = demand.kind
        if kind is not s.kind:
            if kind is not DemandKind.ATT_THRUST:
                self.vert.reset(h, vz_up, s.throttle_out, hover_param)
            if kind in (DemandKind.POS_HOLD, DemandKind.TAKEOFF, DemandKind.LAND):
                self.horiz.reset(p if self.gps else None)
            s.kind = kind

        q_cmd = demand.q if demand.q is not None else level_quat(yaw)
        lim = (speed_up_mps, speed_dn_mps)
        if kind is DemandKind.ATT_THRUST:
            thr = min(max(demand.value, 0.0), 1.0)
        elif kind is DemandKind.ATT_CLIMB:
            thr = self.vert.step_climb(dt_s, h, vz_up, demand.value, hover_param, *lim)
        elif kind is DemandKind.ALT_HOLD:
            thr = self.vert.step_climb(dt_s, h, vz_up, 0.0, hover_param, *lim)
        elif kind is DemandKind.POS_HOLD:
            q_cmd = self.horiz.attitude(p if self.gps else None, v, yaw)
            thr = self.vert.step_climb(dt_s, h, vz_up, 0.0, hover_param, *lim)
        elif kind is DemandKind.TAKEOFF:
            q_cmd = self.horiz.attitude(p if self.gps else None, v, yaw)
            thr = self.vert.step_to(dt_s, h, vz_up, demand.h_goal_m, speed_up_mps, speed_dn_mps,
                                    hover_param)
            if abs(h - demand.h_goal_m) < 0.1 and abs(vz_up) < 0.2:
                self.events.append("takeoff_done")
        else:  # LAND
            q_cmd = self.horiz.attitude(p if self.gps else None, v, yaw)
            speed = speed_dn_mps if h > land_alt_low_m else land_speed_mps
            thr = self.vert.step_climb(dt_s, h, vz_up, -speed, hover_param, *lim)
        if boost:
            thr = min(angle_boost(thr, q_now), 1.0)
        q_cmd = np.asarray(q_cmd, dtype=float)
        if self.input_tc_s > 0.0 and not s.landed:
            # like ArduPilot's input shaping: the target is approached with a time constant
            q_cmd = quat_slerp(s.q_cmd, q_cmd, 1.0 - math.exp(-dt_s / self.input_tc_s))
        s.q_cmd = q_cmd
        s.throttle_out = thr
        w.set_command(VehicleCommand(s.q_cmd, thr * self.thrust_max_n))

        if truth.on_ground and (kind is DemandKind.LAND or thr < 0.6 * hover_param
                                or not demand.positive):
            s.touchdown_s += dt_s
            if s.touchdown_s >= TOUCHDOWN_S:
                s.landed = True
                s.kind = None
                self.events.append("landed")
        else:
            s.touchdown_s = 0.0
        if learn_hover and not s.landed:
            return self.learner.update(hover_param, thr, q_now, vz_up, dt_s)
        return None

    def _idle(self, yaw: float) -> None:
        self.s.throttle_out = IDLE_THROTTLE
        self.s.q_cmd = level_quat(yaw)
        self.world.set_command(VehicleCommand(self.s.q_cmd, IDLE_THROTTLE * self.thrust_max_n))
