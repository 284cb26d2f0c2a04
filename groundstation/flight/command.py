"""From the estimate to one attitude command: law (11) (or a baseline), the level hold, the failsafe
climb and the thrust-ramp take-off, all through the same limits; and the hover-throttle estimate
that maps newtons to the throttle the autopilot wants, learnt from the targets sent and the IMU."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from groundstation.config import Config
from groundstation.config.sections import HeightLaw, SlopeMode
from groundstation.core.baselines import LinearFlowRegulator, RangefinderPD
from groundstation.core.control import (
    ControlInput,
    ControllerConfig,
    ControlLimits,
    Reference,
    TerrainFollowingController,
    attitude_from_thrust_vector,
    limit_thrust_vector,
    velocity_hold_thrust_vector,
)
from groundstation.core.estimator import TerrainEstimate
from groundstation.core.excitation import ExcitationAxis
from groundstation.core.frames import GRAVITY_MPS2, frame_from_normal_and_heading
from groundstation.core.thrust import HoverEstimate, HoverEstimatorConfig, update_hover_estimate
from groundstation.core.types import AttitudeCommand, ImuSample
from groundstation.flight.records import Setpoints
from groundstation.flight.types import CommandMode
from groundstation.ports import TruthSample

Controller = TerrainFollowingController | LinearFlowRegulator | RangefinderPD

EXCITE_HEIGHT_GAIN_PER_S = 1.0
"""EXCITE: vertical speed target per metre off the starting height. Taking over from the vehicle's
own hold with the parameter's hover throttle (8 % off in the simulator, until the in-flight
estimate has learnt it) climbs 0.7 m on the velocity hold alone; this pulls it back"""


@dataclass(frozen=True, slots=True, eq=False)
class CommandInputs:
    """What a command is computed from, at the command time ``t_s``."""

    t_s: float
    mode: CommandMode
    estimate: TerrainEstimate | None
    v_filt_ned: NDArray[np.float64] | None
    """the low-passed velocity (None before the first velocity sample)"""
    setpoints: Setpoints
    truth: TruthSample | None = None
    """simulation only: the rangefinder baseline and the KNOWN slope mode read it"""
    hold_integrators: bool = False
    """ground contact suspected: the law's integrators stay where they are"""
    excitation_rad: float = 0.0
    """EXCITE: the latency excitation's angle now (on ``flight.excite_axis``)"""
    height_m: float | None = None
    """height above the arming point (positive up; None when unknown): EXCITE holds the height
    it started at"""


class Commander:
    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.mass_kg = cfg.vehicle.mass_kg
        self.hover_thrust_n = self.mass_kg * GRAVITY_MPS2
        c = cfg.control
        self.limits = ControlLimits(
            np.radians(c.tilt_max_deg),
            c.thrust_min_ratio * self.hover_thrust_n,
            c.thrust_max_ratio * self.hover_thrust_n,
        )
        law = {
            HeightLaw.HERISSE: TerrainFollowingController,
            HeightLaw.LINEAR_FLOW: LinearFlowRegulator,
            HeightLaw.RANGEFINDER: RangefinderPD,
        }[c.law]
        self.controller: Controller = law(
            ControllerConfig(
                mass_kg=self.mass_kg,
                kp=c.kp,
                kd=c.kd,
                k_vel_per_s=c.k_vel_per_s,
                k_vel_int_per_s2=c.k_vel_int_per_s2,
                limits=self.limits,
            )
        )
        self.course_ned = np.array([np.cos(np.radians(c.course_deg)), np.sin(np.radians(c.course_deg)), 0.0])
        self.hover_cfg = HoverEstimatorConfig(time_constant_s=1.0)
        self.hover = HoverEstimate(0.4)
        self.yaw_hold_rad: float | None = None
        self.active_mode = CommandMode.NONE
        self._excite_h_ref_m: float | None = None
        """EXCITE: the height it started at"""
        self._throttles: deque[tuple[float, float]] = deque(maxlen=16)
        """(t, throttle) of the recent targets, for the hover-throttle estimate"""
        self.hold_hover_learning = False
        """set while ground contact is suspected: the ground, not the thrust, carries the weight"""
        self.flow_fwd_accel_mps2 = 0.0
        """the travel axis's constant acceleration command on flow alone (negative: forward)"""

    @property
    def hover_throttle(self) -> float:
        return self.hover.hover_throttle

    def set_hover_throttle(self, h: float) -> None:
        self.hover = HoverEstimate(float(h))

    def enter(self, mode: CommandMode) -> bool:
        """Switch to ``mode``; True when law (11) starts afresh (its integrators reset).

        On flow alone the travel axis keeps a constant acceleration: the velocity loop's integrator
        (the drag and wind it compensated) when coming from law (11) on the velocity, else the
        configured forward tilt."""
        fresh = mode.following and not self.active_mode.following
        if mode is CommandMode.FOLLOW_FLOW:
            if self.active_mode is CommandMode.FOLLOW and self.controller.state.t_last_s is not None:
                self.flow_fwd_accel_mps2 = float(self.controller.state.int_x)
            elif fresh:
                tilt = np.radians(self.cfg.control.flow_only_tilt_deg)
                self.flow_fwd_accel_mps2 = -GRAVITY_MPS2 * float(np.tan(tilt))
        if fresh:
            self.controller.reset()
        if mode is not self.active_mode:
            self._excite_h_ref_m = None
        self.active_mode = mode
        return fresh

    def on_imu(self, s: ImuSample, tilt_rad: float) -> None:
        """The thrust the IMU feels now follows the throttle sent about one motor lag earlier."""
        if not self._throttles or self.active_mode is CommandMode.NONE or self.hold_hover_learning:
            return
        t_want = s.t_meas_s - self.cfg.vehicle.thrust_lag_s
        t_cmd, throttle = self._throttles[0]
        for tc, th in self._throttles:
            if tc > t_want:
                break
            t_cmd, throttle = tc, th
        if s.t_meas_s - t_cmd > 0.3:
            return
        self.hover = update_hover_estimate(
            self.hover, self.hover_cfg, s.t_meas_s, throttle, float(s.accel_frd[2]), tilt_rad
        )

    def command(self, x: CommandInputs) -> AttitudeCommand | None:
        """The target for ``x.t_s`` in ``x.mode`` (entered with :meth:`enter`); None for NONE."""
        yaw = self.yaw_hold_rad if self.yaw_hold_rad is not None else 0.0
        v = x.v_filt_ned
        sp = x.setpoints
        if x.mode is CommandMode.NONE:
            return None
        if x.mode is CommandMode.FOLLOW_FLOW:
            return self._follow_flow(x, yaw)
        if x.mode is CommandMode.FOLLOW:
            est = x.estimate
            if est is None or not est.valid or v is None:
                return self._hold(x.t_s, yaw, v, np.zeros(3))
            if self.controller.config.kp != sp.kp or self.controller.config.kd != sp.kd:
                self.controller.config = replace(self.controller.config, kp=sp.kp, kd=sp.kd)
            R_t, w_t = self._target_frame(est, x.truth)
            d_true = d_dot = None
            if self.cfg.control.law is HeightLaw.RANGEFINDER and x.truth is not None:
                d_true = float(x.truth.clearance_m)
                d_dot = -float(np.asarray(x.truth.normal_ned) @ np.asarray(x.truth.v_ned))
            inp = ControlInput(
                t_s=x.t_s,
                w_t=w_t,
                v_ned=np.asarray(v, dtype=float),
                R_ned_t=R_t,
                hover_thrust_n=self.hover_thrust_n,
                clearance_m=d_true,
                clearance_rate_mps=d_dot,
                hold_integrators=x.hold_integrators,
            )
            ref = Reference(
                omega_star=sp.omega_star, v_star_mps=sp.v_star_mps, yaw_rad=yaw, course_ned=self.course_ned
            )
            return self._sent(self.controller.step(inp, ref))
        if v is None:
            return self._hold(x.t_s, yaw, v, None)
        if x.mode is CommandMode.HOLD_LEVEL:
            return self._hold(x.t_s, yaw, v, np.zeros(3))
        if x.mode is CommandMode.EXCITE:
            a = float(x.excitation_rad)
            target = np.zeros(3)
            if x.height_m is not None:
                if self._excite_h_ref_m is None:
                    self._excite_h_ref_m = float(x.height_m)
                target[2] = EXCITE_HEIGHT_GAIN_PER_S * (float(x.height_m) - self._excite_h_ref_m)
            if self.cfg.flight.excite_axis is ExcitationAxis.YAW:
                return self._hold(x.t_s, yaw + a, v, target)
            return self._hold(x.t_s, yaw, v, target, roll_rad=a)
        if x.mode is CommandMode.CLIMB:
            target = sp.v_star_mps * self.course_ned + np.array([0.0, 0.0, -self.cfg.failsafe.climb_rate_mps])
            return self._hold(x.t_s, yaw, v, target)
        if x.mode is CommandMode.CLIMB_LEVEL:
            return self._hold(x.t_s, yaw, v, np.array([0.0, 0.0, -self.cfg.failsafe.climb_rate_mps]))
        if x.mode is CommandMode.RAMP:
            return self._hold(x.t_s, yaw, v, np.array([0.0, 0.0, -self.cfg.flight.takeoff_climb_mps]))
        return None

    def _follow_flow(self, x: CommandInputs, yaw: float) -> AttitudeCommand:
        """Law (11) on flow alone: the estimate's w = v/d is what the flow measures (its d and v
        alone are not observable without a velocity); level at hover thrust without an estimate."""
        est, sp = x.estimate, x.setpoints
        ctl = self.controller
        if est is None or not est.valid:
            return self._hold(x.t_s, yaw, None, None)
        if ctl.config.kp != sp.kp or ctl.config.kd != sp.kd:
            ctl.config = replace(ctl.config, kp=sp.kp, kd=sp.kd)
        R_t, w_t = self._target_frame(est, x.truth)
        inp = ControlInput(t_s=x.t_s, w_t=w_t, v_ned=np.zeros(3), R_ned_t=R_t,
                           hover_thrust_n=self.hover_thrust_n, hold_integrators=True)
        ref = Reference(omega_star=sp.omega_star, v_star_mps=sp.v_star_mps, yaw_rad=yaw,
                        course_ned=self.course_ned)
        return self._sent(ctl.step_flow_only(inp, ref, self.flow_fwd_accel_mps2))

    def _target_frame(
        self, est: TerrainEstimate, truth: TruthSample | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        mode = self.cfg.control.slope_mode
        if mode is SlopeMode.IDENTITY:
            w = est.w_ned if est.w_window_ned is None else est.w_window_ned
            return np.eye(3), np.asarray(w, dtype=float)
        if mode is SlopeMode.KNOWN and truth is not None:
            R_t = frame_from_normal_and_heading(np.asarray(truth.normal_ned), self.course_ned)
            return R_t, R_t.T @ np.asarray(est.w_ned, dtype=float)
        return np.asarray(est.R_ned_t, dtype=float), np.asarray(est.w_t, dtype=float)

    def _hold(
        self,
        t_s: float,
        yaw: float,
        v: NDArray[np.float64] | None,
        v_target: NDArray[np.float64] | None,
        roll_rad: float = 0.0,
    ) -> AttitudeCommand:
        """Level hold (or a velocity target) through the same limits as the law. ``roll_rad``:
        a roll about the held heading added to the hold (the latency excitation), as the sideways
        part of the thrust vector that it takes: the tilt limit below bounds it like any tilt."""
        if v is None or v_target is None:
            u = np.array([0.0, 0.0, self.hover_thrust_n])
        else:
            u = velocity_hold_thrust_vector(
                v, v_target, self.cfg.flight.hold_k_vel_per_s, self.mass_kg, self.hover_thrust_n
            )
        if roll_rad != 0.0:
            # body z (FRD) rolled by φ about the heading leans against body y: u_h -= tan φ u_z y_h
            y_h = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
            u = u - np.tan(roll_rad) * float(u[2]) * y_h
        u, active = limit_thrust_vector(u, self.limits)
        q, T = attitude_from_thrust_vector(u, yaw)
        return self._sent(AttitudeCommand(t_s=t_s, q_ned_frd=q, thrust_n=T, saturated=active))

    def _sent(self, cmd: AttitudeCommand) -> AttitudeCommand:
        self._throttles.append((cmd.t_s, self.hover.hover_throttle * cmd.thrust_n / self.hover_thrust_n))
        return cmd
