"""Immutable snapshot of the flight application for the dashboard and the CLI (read-only view)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.app.fsm import FlightState
from groundstation.app.preflight import PreflightReport
from groundstation.app.supervisor_types import CommandMode, FailsafeEvent, Observations
from groundstation.app.validation import region_for
from groundstation.core.frames import quat_to_rot, tilt_of
from groundstation.core.types import AttitudeCommand, FlightMode
from groundstation.ports import LinkHealth, VideoHealth

if TYPE_CHECKING:
    from groundstation.app.flightapp import FlightApp


@dataclass(frozen=True, eq=False)
class EstimateView:
    d_m: float
    d_dot_mps: float
    w_x: float
    """forward flow w_xt, 1/s"""
    w_z: float
    """divergent flow w_zt, 1/s"""
    slope_deg: float
    slope_sigma_deg: float
    normal_ned: np.ndarray
    lyapunov: float | None
    clearance_margin_m: float
    """d − d_min"""
    valid: bool


@dataclass(frozen=True, eq=False)
class AppSnapshot:
    t_s: float
    state: FlightState
    state_reason: str
    command_mode: CommandMode
    vehicle_mode: FlightMode | None
    armed: bool
    link: LinkHealth
    video: VideoHealth
    video_latency_s: float
    video_latency_confidence: float | None
    estimate: EstimateView | None
    command: AttitudeCommand | None
    thrust_n: float | None
    tilt_deg: float | None
    failsafes: tuple[FailsafeEvent, ...]
    prearm_reasons: tuple[str, ...]
    statustexts: tuple[str, ...]
    preflight: PreflightReport
    kp: float
    kd: float
    omega_star: float
    v_star_mps: float
    d_star_m: float
    region_lower: float
    region_upper: float
    region_ok: bool
    hover_throttle: float
    attitude_q: np.ndarray | None
    position_ned: np.ndarray | None
    velocity_ned: np.ndarray | None
    battery: Any
    frame: np.ndarray | None
    """latest image"""
    flow_uv0: np.ndarray | None
    flow_uv1: np.ndarray | None
    flow_inliers: np.ndarray | None
    frames_processed: int
    truth: Any
    """simulator truth (None on a real vehicle)"""
    observations: Observations


def build_snapshot(app: FlightApp, t: float, obs: Observations, mode: CommandMode) -> AppSnapshot:
    p = app.pipeline
    sup = app.supervisor
    st = app.link.status
    cmd = p.last_command
    region = region_for(app.cfg.control, app.cfg.window)
    est = p.latest_estimate
    view = None
    if est is not None:
        L = obs.lyapunov
        view = EstimateView(
            d_m=float(est.d_m), d_dot_mps=float(est.d_dot_mps), w_x=float(est.w_t[0]),
            w_z=float(est.w_t[2]), slope_deg=float(np.degrees(p.slope_rad(est))),
            slope_sigma_deg=float(np.degrees(p.slope_sigma_rad(est))),
            normal_ned=np.asarray(est.normal_ned), lyapunov=L,
            clearance_margin_m=float(est.d_m - app.cfg.failsafe.d_min_m), valid=bool(p.estimate_valid(est)))
    fl = p.last_flow
    trs = app.fsm.transitions
    truth = None
    if app.truth_fn is not None:
        try:
            truth = app.truth_fn()
        except Exception:  # truth is a nicety
            truth = None
    return AppSnapshot(
        t_s=t, state=app.fsm.state, state_reason=trs[-1].reason if trs else "",
        command_mode=mode, vehicle_mode=None if st is None else st.mode,
        armed=bool(st is not None and st.armed), link=app.link.health(), video=app.video.health(),
        video_latency_s=p.video_latency_s, video_latency_confidence=p.video_latency_confidence,
        estimate=view, command=cmd, thrust_n=None if cmd is None else cmd.thrust_n,
        tilt_deg=None if cmd is None else float(np.degrees(tilt_of(quat_to_rot(cmd.q_ned_frd)))),
        failsafes=tuple(sup.failsafes[-20:]), prearm_reasons=tuple(sup.prearm_reasons),
        statustexts=tuple(s.text for s in app.statustexts[-10:]), preflight=app.preflight,
        kp=sup.kp, kd=sup.kd, omega_star=sup.omega_star, v_star_mps=sup.v_star_mps,
        d_star_m=sup.v_star_mps / sup.omega_star, region_lower=region.lower,
        region_upper=region.upper, region_ok=region.contains(sup.kd / sup.kp),
        hover_throttle=p.hover_throttle, attitude_q=p.last_attitude_q, position_ned=p.last_position_ned,
        velocity_ned=p.last_velocity_ned, battery=p.last_battery, frame=p.last_image,
        flow_uv0=None if fl is None else fl.uv0_px, flow_uv1=None if fl is None else fl.uv1_px,
        flow_inliers=None if fl is None else fl.inlier_px, frames_processed=app.stats.frames_processed,
        truth=truth, observations=obs)
