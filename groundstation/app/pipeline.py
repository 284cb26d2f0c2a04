"""The deterministic processing chain of one flight: samples and frames in, targets out.

Used by the live flight loop and by replay, so that a recorded run is reproduced exactly: for the
same sequence of ``on_sample`` / ``on_frame`` / ``command`` calls it computes the same values.

- samples → attitude history, terrain estimator, hover-throttle estimate, dead-reckoned height;
- frames  → capture time (arrival − video latency) → flow front-end → estimator (at capture time);
- command → estimate predicted to the command time → law (11) (or the level hold / climb) →
  limits → attitude + thrust.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from groundstation.app.supervisor_types import CommandMode
from groundstation.app.vision import build_vision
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
from groundstation.core.frames import GRAVITY_MPS2, frame_from_normal_and_heading, quat_to_rot, yaw_of
from groundstation.core.theory import lyapunov
from groundstation.core.thrust import (
    AccelBias,
    HoverEstimate,
    HoverEstimatorConfig,
    update_hover_estimate,
)
from groundstation.core.types import (
    AttitudeCommand,
    AttitudeSample,
    BatterySample,
    ImuSample,
    PositionSample,
    VehicleStatus,
    VelocitySample,
)
from groundstation.ports import LinkSample, VideoFrame

NEVER = -1e18


class Pipeline:
    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.mass_kg = cfg.vehicle.mass_kg
        self.hover_thrust_n = self.mass_kg * GRAVITY_MPS2
        self.vision = build_vision(cfg)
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
        self.controller = law(
            ControllerConfig(
                mass_kg=self.mass_kg,
                kp=c.kp,
                kd=c.kd,
                k_vel_per_s=c.k_vel_per_s,
                k_vel_int_per_s2=c.k_vel_int_per_s2,
                limits=self.limits,
            )
        )
        self.truth_fn: Any = None
        """simulation only: the truth now (the ideal-rangefinder baseline, the KNOWN slope mode)"""
        self.course_ned = np.array([np.cos(np.radians(c.course_deg)), np.sin(np.radians(c.course_deg)), 0.0])
        self.hover_cfg = HoverEstimatorConfig(time_constant_s=1.0)
        self.hover = HoverEstimate(0.4)
        self.accel_bias = AccelBias()
        self.yaw_hold_rad: float | None = None
        # latest values and ages
        self.last_attitude_recv_s = NEVER
        self.last_frame_recv_s = NEVER
        self.last_valid_flow_recv_s = NEVER
        self.last_velocity_recv_s = NEVER
        self.last_capture_s = NEVER
        self.last_attitude_q: np.ndarray | None = None
        self.last_velocity_ned: np.ndarray | None = None
        self.last_position_ned: np.ndarray | None = None
        self.last_battery: BatterySample | None = None
        self.last_status: VehicleStatus | None = None
        self.last_image: np.ndarray | None = None
        self.last_flow: Any = None
        self.last_flow_ok = False
        self.latest_estimate: Any = None
        self.last_command: AttitudeCommand | None = None
        self._throttles: deque[tuple[float, float]] = deque(maxlen=16)
        """(t, throttle) of the recent targets, for the hover-throttle estimate"""
        self._start_pos: np.ndarray | None = None
        self._height_dr = 0.0
        self._t_vel: float | None = None
        self._v_filt: np.ndarray | None = None
        """the velocity measurement, low-passed (control.velocity_filter_s) for the control loops"""
        self._armed = False
        self.distance_since_engage_m = 0.0
        self._engaged = False
        self._active_mode = CommandMode.NONE

    # --- inputs ---------------------------------------------------------------------------------

    def set_hover_throttle(self, h: float) -> None:
        self.hover = HoverEstimate(float(h))

    @property
    def hover_throttle(self) -> float:
        return self.hover.hover_throttle

    def capture_yaw(self) -> None:
        if self.last_attitude_q is not None:
            self.yaw_hold_rad = yaw_of(quat_to_rot(self.last_attitude_q))

    def on_sample(self, s: LinkSample) -> None:
        v = self.vision
        if isinstance(s, AttitudeSample):
            v.add_attitude(s)
            self.last_attitude_recv_s = s.t_recv_s
            self.last_attitude_q = s.q_ned_frd
            if self.yaw_hold_rad is None:
                self.capture_yaw()
        elif isinstance(s, ImuSample):
            self.last_attitude_recv_s = max(self.last_attitude_recv_s, s.t_recv_s)
            if self.last_attitude_q is not None:
                R = quat_to_rot(self.last_attitude_q)
                if self._armed:
                    self.accel_bias.add_specific_force(s.t_meas_s, R @ s.accel_frd)
                # the estimator and the hover estimate get the accelerometer without its bias
                s = replace(s, accel_frd=s.accel_frd - R.T @ self.accel_bias.bias_ned())
            v.add_imu(s)
            self._update_hover(s)
        elif isinstance(s, VelocitySample):
            v.add_velocity(s)
            if self._armed:
                self.accel_bias.add_velocity(s.t_meas_s, s.v_ned)
            if self._t_vel is not None and self._armed:
                dt = min(max(s.t_meas_s - self._t_vel, 0.0), 0.5)
                self._height_dr += -float(s.v_ned[2]) * dt
                if self._engaged:
                    self.distance_since_engage_m += float(np.hypot(s.v_ned[0], s.v_ned[1])) * dt
            tau = self.cfg.control.velocity_filter_s
            if self._v_filt is None or self._t_vel is None or tau <= 0.0:
                self._v_filt = np.array(s.v_ned, dtype=float)
            else:
                a = 1.0 - np.exp(-max(s.t_meas_s - self._t_vel, 0.0) / tau)
                self._v_filt = self._v_filt + a * (np.asarray(s.v_ned) - self._v_filt)
            self._t_vel = s.t_meas_s
            self.last_velocity_recv_s = s.t_recv_s
            self.last_velocity_ned = s.v_ned
        elif isinstance(s, PositionSample):
            self.last_position_ned = s.p_ned
        elif isinstance(s, BatterySample):
            self.last_battery = s
        elif isinstance(s, VehicleStatus):
            if s.armed and not self._armed:
                self._start_pos = None if self.last_position_ned is None else self.last_position_ned.copy()
                self._height_dr = 0.0
            self._armed = s.armed
            self.last_status = s

    def _update_hover(self, s: ImuSample) -> None:
        """The thrust the IMU feels now follows the throttle sent about one motor lag earlier."""
        if not self._throttles or self._active_mode is CommandMode.NONE:
            return
        t_want = s.t_meas_s - self.cfg.vehicle.thrust_lag_s
        t_cmd, throttle = self._throttles[0]
        for tc, th in self._throttles:
            if tc > t_want:
                break
            t_cmd, throttle = tc, th
        if s.t_meas_s - t_cmd > 0.3:
            return
        tilt = 0.0
        if self.last_attitude_q is not None:
            R = quat_to_rot(self.last_attitude_q)
            tilt = float(np.arccos(np.clip(R[2, 2], -1, 1)))
        self.hover = update_hover_estimate(
            self.hover, self.hover_cfg, s.t_meas_s, throttle, float(s.accel_frd[2]), tilt
        )

    @property
    def height_above_start_m(self) -> float | None:
        if not self._armed:
            return None
        if self._start_pos is not None and self.last_position_ned is not None:
            return float(self._start_pos[2] - self.last_position_ned[2])
        return self._height_dr

    def on_frame(self, frame: VideoFrame) -> None:
        self.last_frame_recv_s = frame.t_recv_s
        self.last_image = frame.image
        meas, ok, t_cap = self.vision.add_frame(frame, self.last_velocity_ned)
        self.last_capture_s = t_cap
        self.last_flow = meas
        self.last_flow_ok = ok
        if ok:
            self.last_valid_flow_recv_s = frame.t_recv_s
        self.latest_estimate = self.vision.estimate(frame.t_recv_s, self.course_ned)

    @property
    def video_latency_s(self) -> float:
        return self.vision.latency_s

    @property
    def video_latency_confidence(self) -> float | None:
        return self.vision.latency_confidence

    # --- outputs --------------------------------------------------------------------------------

    def lyapunov(self, kp: float, v_star: float, omega_star: float) -> float | None:
        est = self.latest_estimate
        if est is None or not self.estimate_valid(est):
            return None
        return lyapunov(float(est.d_m), float(est.d_dot_mps), self.mass_kg, kp, v_star, v_star / omega_star)

    def estimate_valid(self, est: Any) -> bool:
        return bool(getattr(est, "valid", True))

    def slope_rad(self, est: Any) -> float:
        return float(getattr(est, "slope_rad", 0.0))

    def slope_sigma_rad(self, est: Any) -> float:
        cov = getattr(est, "slope_cov", None)
        return float(np.sqrt(max(cov[0][0], 0.0))) if cov is not None else float("nan")

    def command(self, t_s: float, mode: CommandMode, sup: Any) -> AttitudeCommand | None:
        """The target for ``t_s`` in ``mode``; None when there is nothing usable to command."""
        if mode is not self._active_mode:
            if mode is CommandMode.FOLLOW and self._active_mode is not CommandMode.FOLLOW:
                self.controller.reset()
                self.distance_since_engage_m = 0.0
            self._active_mode = mode
        self._engaged = mode is CommandMode.FOLLOW
        if mode is CommandMode.NONE:
            return None
        yaw = self.yaw_hold_rad if self.yaw_hold_rad is not None else 0.0
        v = self._v_filt
        if mode is CommandMode.FOLLOW:
            est = self.vision.estimate(t_s, self.course_ned)
            self.latest_estimate = est
            if est is None or not self.estimate_valid(est) or v is None:
                return self._hold(t_s, yaw, np.zeros(3))
            self.controller.config = _with_gains(self.controller.config, sup.kp, sup.kd)
            R_t, w_t = self._target_frame(est)
            v_now = np.asarray(v, dtype=float)
            d_true = d_dot = None
            if self.cfg.control.law is HeightLaw.RANGEFINDER and self.truth_fn is not None:
                tr = self.truth_fn()
                d_true = float(tr.clearance_m)
                d_dot = -float(np.asarray(tr.normal_ned) @ np.asarray(tr.v_ned))
            inp = ControlInput(
                t_s=t_s,
                w_t=w_t,
                v_ned=v_now,
                R_ned_t=R_t,
                hover_thrust_n=self.hover_thrust_n,
                clearance_m=d_true,
                clearance_rate_mps=d_dot,
            )
            ref = Reference(
                omega_star=sup.omega_star, v_star_mps=sup.v_star_mps, yaw_rad=yaw, course_ned=self.course_ned
            )
            return self._sent(self.controller.step(inp, ref))
        if v is None:
            return self._hold(t_s, yaw, None)
        if mode is CommandMode.HOLD_LEVEL:
            return self._hold(t_s, yaw, np.zeros(3))
        if mode is CommandMode.CLIMB:
            target = sup.v_star_mps * self.course_ned + np.array(
                [0.0, 0.0, -self.cfg.failsafe.climb_rate_mps]
            )
            return self._hold(t_s, yaw, target)
        if mode is CommandMode.RAMP:
            return self._hold(t_s, yaw, np.array([0.0, 0.0, -self.cfg.flight.takeoff_climb_mps]))
        return None

    def _target_frame(self, est: Any) -> tuple[np.ndarray, np.ndarray]:
        mode = self.cfg.control.slope_mode
        if mode is SlopeMode.IDENTITY:
            w = getattr(est, "w_window_ned", None)
            w = np.asarray(est.w_ned if w is None else w, dtype=float)
            return np.eye(3), w
        if mode is SlopeMode.KNOWN and self.truth_fn is not None:
            R_t = frame_from_normal_and_heading(np.asarray(self.truth_fn().normal_ned), self.course_ned)
            return R_t, R_t.T @ np.asarray(est.w_ned, dtype=float)
        return np.asarray(est.R_ned_t, dtype=float), np.asarray(est.w_t, dtype=float)

    def _hold(self, t_s: float, yaw: float, v_target: np.ndarray | None) -> AttitudeCommand:
        """Level hold (or a velocity target) through the same limits as the law."""
        v = self._v_filt
        if v is None or v_target is None:
            u = np.array([0.0, 0.0, self.hover_thrust_n])
        else:
            u = velocity_hold_thrust_vector(
                v, v_target, self.cfg.flight.hold_k_vel_per_s, self.mass_kg, self.hover_thrust_n
            )
        u, active = limit_thrust_vector(u, self.limits)
        q, T = attitude_from_thrust_vector(u, yaw)
        return self._sent(AttitudeCommand(t_s=t_s, q_ned_frd=q, thrust_n=T, saturated=active))

    def _sent(self, cmd: AttitudeCommand) -> AttitudeCommand:
        self.last_command = cmd
        self._throttles.append((cmd.t_s, self.hover.hover_throttle * cmd.thrust_n / self.hover_thrust_n))
        return cmd

    # --- records for the flight log ---------------------------------------------------------------

    def flow_record(self) -> dict[str, Any]:
        return self.vision.flow_record(self.last_flow, self.last_flow_ok, self.last_capture_s)

    def estimate_record(self) -> dict[str, Any]:
        est = self.latest_estimate
        if est is None:
            return {}
        keys = (
            "t_s",
            "d_m",
            "d_sigma_m",
            "d_dot_mps",
            "w_ned",
            "w_t",
            "normal_ned",
            "slope_rad",
            "nis",
            "valid",
            "w_window_ned",
            "v_ned",
        )
        return {k: getattr(est, k) for k in keys if hasattr(est, k)} | {"hover_throttle": self.hover_throttle}


def _with_gains(c: ControllerConfig, kp: float, kd: float) -> ControllerConfig:
    if c.kp == kp and c.kd == kd:
        return c
    return replace(c, kp=kp, kd=kd)
