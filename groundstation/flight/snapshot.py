"""Immutable snapshot of the flight application for the dashboard and the CLI (read-only view)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from groundstation.config import Config
from groundstation.core.frames import quat_to_rot, tilt_of
from groundstation.core.types import AttitudeCommand, BatterySample, FlightMode, StatusText
from groundstation.core.velocity_bias import BiasState, describe
from groundstation.flight.fsm import COMMANDING, FlightState, Transition
from groundstation.flight.preflight import PreflightReport
from groundstation.flight.readiness import (
    Readiness,
    engage_readiness,
    estimate_validity,
    takeoff_readiness,
)
from groundstation.flight.records import LogHealth, Setpoints
from groundstation.flight.types import CommandMode, FailsafeEvent, Observations
from groundstation.flight.validation import region_for
from groundstation.ports import LinkHealth, TerrainFacet, TruthSample, VideoHealth

if TYPE_CHECKING:
    from groundstation.flight.loop import FlightApp


COMMAND_SHOWN_S = 0.5
"""a command older than this is not shown as the one in force"""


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
    """may be shown as a number: the estimator's flag, airborne, a usable flow and a fresh attitude
    (readiness.estimate_validity); when False every value here is to be shown as absent"""
    invalid_reason: str = ""
    """why not valid, in words ("on the ground", "no usable flow for 2.10 s", ...)"""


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
    battery: BatterySample | None
    frame: np.ndarray | None
    """latest image"""
    flow_uv0: np.ndarray | None
    flow_uv1: np.ndarray | None
    flow_inliers: np.ndarray | None
    frames_processed: int
    truth: TruthSample | None
    """simulator truth (None on a real vehicle)"""
    terrain: tuple[TerrainFacet, ...]
    """the true terrain (simulation only; empty on a real vehicle)"""
    observations: Observations
    flight_log: LogHealth | None = None
    """the recorder's health (None: no flight log)"""
    velocity_bias: str = ""
    """the velocity source's estimated bias against the position (status line, issue 13)"""
    cfg: Config | None = None
    """the configuration the readiness is checked against (None: no readiness, every check absent)"""
    video_latency_measured: bool = False
    """the video latency in use (``video_latency_s``) is the online estimate, measured (True), or
    the configured value only (False) (issue 13 §6)"""
    video_latency_status: str = ""
    """that in words: "measured 151 ms ± 1.2 ms (configured 80 ms)" or "configured only: 80 ms
    (why not measured)" (core.latency.LatencyStatus.text)"""
    excitation: str = ""
    """the latency excitation: "not run", "running ..." or "done after ... s: confident" (a
    RequestKind.EXCITE in HOVER runs it)"""
    started_at_s: float | None = None
    """ground time the flight application started (times on the page are relative to it, or to
    the arming)"""
    armed_at_s: float | None = None
    """ground time of the latest transition to ARMED (None: not armed in this run)"""
    transitions: tuple[Transition, ...] = ()
    """the latest state transitions, oldest first (the message log)"""
    vehicle_messages: tuple[StatusText, ...] = ()
    """the vehicle's latest STATUSTEXTs with their severity, oldest first"""

    @functools.cached_property
    def engage_ready(self) -> Readiness:
        """Every check of an engage request now (readiness.engage_readiness, without override);
        computed when first read (the loop builds a snapshot every iteration, few are read)."""
        if self.cfg is None:
            return ()
        sp = Setpoints(self.kp, self.kd, self.omega_star, self.v_star_mps)
        return engage_readiness(self.state, self.observations, sp, self.cfg)

    @functools.cached_property
    def takeoff_ready(self) -> Readiness:
        """Every check of a take-off request now (readiness.takeoff_readiness)."""
        if self.cfg is None:
            return ()
        return takeoff_readiness(self.state, self.observations, self.cfg)


def bias_status(bias: BiasState | None, enabled: bool) -> str:
    return describe(bias) if enabled else "off: velocity flown as measured"


def build_snapshot(app: FlightApp, t: float, obs: Observations, mode: CommandMode,
                   truth: TruthSample | None, link: LinkHealth, video: VideoHealth) -> AppSnapshot:
    """From the loop's typed records: cheap (references to immutable values), built every iteration."""
    p = app.pipeline
    tel = p.telemetry
    sup = app.supervisor
    sp = sup.setpoints
    st = app.link.status
    cur = app.current
    cmd = cur.command
    region = region_for(app.cfg.control, app.cfg.window)
    est = cur.estimate
    state = app.fsm.state
    view = None
    if est is not None:
        valid, why = estimate_validity(state, obs, app.cfg)
        view = EstimateView(
            d_m=float(est.d_m), d_dot_mps=float(est.d_dot_mps), w_x=float(est.w_t[0]),
            w_z=float(est.w_t[2]), slope_deg=float(np.degrees(est.slope_rad)),
            slope_sigma_deg=float(np.degrees(np.sqrt(max(float(est.slope_cov[0][0]), 0.0)))),
            normal_ned=np.asarray(est.normal_ned), lyapunov=obs.lyapunov,
            clearance_margin_m=float(est.d_m - app.cfg.failsafe.d_min_m), valid=valid,
            invalid_reason="" if valid else why)
    # the command only while one is streamed: not the last one sent, long after
    commanding = (state in COMMANDING and mode is not CommandMode.NONE and cmd is not None
                  and t - cmd.t_s <= COMMAND_SHOWN_S)
    shown = cmd if commanding else None
    fl = None if cur.flow is None else cur.flow.measurement
    trs = app.fsm.transitions
    lat = p.vision.latency_status
    armed_at = next((tr.t_s for tr in reversed(trs) if tr.new is FlightState.ARMED), None)
    texts = app.statustexts[-10:]
    return AppSnapshot(
        t_s=t, state=state, state_reason=trs[-1].reason if trs else "",
        command_mode=mode, vehicle_mode=None if st is None else st.mode,
        armed=bool(st is not None and st.armed), link=link, video=video,
        video_latency_s=p.vision.latency_s, video_latency_confidence=p.vision.latency_confidence,
        estimate=view, command=shown, thrust_n=None if shown is None else shown.thrust_n,
        tilt_deg=None if shown is None else float(np.degrees(tilt_of(quat_to_rot(shown.q_ned_frd)))),
        failsafes=tuple(sup.failsafes[-20:]), prearm_reasons=tuple(sup.prearm_reasons),
        statustexts=tuple(s.text for s in texts), preflight=app.preflight,
        kp=sp.kp, kd=sp.kd, omega_star=sp.omega_star, v_star_mps=sp.v_star_mps,
        d_star_m=sp.d_star_m, region_lower=region.lower,
        region_upper=region.upper, region_ok=region.contains(sp.kd / sp.kp),
        hover_throttle=p.hover_throttle, attitude_q=tel.attitude_q, position_ned=tel.position_ned,
        velocity_ned=tel.velocity_ned, battery=tel.battery,
        frame=None if cur.frame is None else cur.frame.image,
        flow_uv0=None if fl is None else fl.uv0_px, flow_uv1=None if fl is None else fl.uv1_px,
        flow_inliers=None if fl is None else fl.inlier_px, frames_processed=app.stats.frames_processed,
        truth=truth, terrain=app.truth.terrain() if app.truth is not None else (), observations=obs,
        flight_log=app.flight_log.health() if app.flight_log is not None else None,
        velocity_bias=bias_status(p.vision.bias, app.cfg.estimator.velocity_bias), cfg=app.cfg,
        video_latency_measured=lat.measured, video_latency_status=lat.text(),
        excitation=sup.excitation.text(t),
        started_at_s=app.t_start_s, armed_at_s=armed_at, transitions=tuple(trs[-20:]),
        vehicle_messages=tuple(texts))
