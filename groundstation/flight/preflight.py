"""Pre-flight checks: printed before anything moves (issue 6 §3-4) and shown on the dashboard.

Two parts: the parameter checks run once after connecting (they talk to the vehicle, so they may
block), and the live checks re-evaluated every loop from the link and video health.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

from groundstation.config import Config
from groundstation.config.sections import SpeedSource
from groundstation.core.latency import LatencyStatus
from groundstation.core.velocity_bias import BiasState, describe, integrity
from groundstation.flight.records import LogHealth
from groundstation.ports import (
    AutopilotKind,
    LinkError,
    LinkHealth,
    SigningState,
    VehicleIdentity,
    VehicleLink,
    VideoHealth,
)

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Check:
    name: str
    ok: bool | None
    """None: not decided yet"""
    detail: str
    critical: bool = True


@dataclass(frozen=True)
class PreflightReport:
    checks: tuple[Check, ...] = ()
    hover_throttle: float = 0.4
    """starting hover throttle (vehicle parameter unless configured)"""

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks if c.critical)

    def failing(self) -> list[Check]:
        return [c for c in self.checks if c.critical and not c.ok]

    def text(self) -> str:
        rows = []
        for c in self.checks:
            mark = "PASS" if c.ok else ("...." if c.ok is None else ("FAIL" if c.critical else "WARN"))
            rows.append(f"  [{mark}] {c.name:<22} {c.detail}")
        verdict = "READY" if self.ok else "NOT READY"
        return "pre-flight checks:\n" + "\n".join(rows) + f"\n  => {verdict}"

    def with_checks(self, new: list[Check]) -> PreflightReport:
        names = {c.name for c in new}
        return replace(self, checks=tuple([c for c in self.checks if c.name not in names] + new))


def _param(link: VehicleLink, name: str) -> float | None:
    try:
        # as long as prepare_attitude_control's reads: 3 s (3 requests) failed ANGLE_MAX under
        # 20 % loss each way (a request and its answer get through 64 % of the time)
        return float(link.params.get(name, timeout_s=10.0))
    except (LinkError, TimeoutError, KeyError, ValueError) as exc:
        log.warning("parameter %s: %s", name, exc)
        return None


def run_parameter_checks(link: VehicleLink, ident: VehicleIdentity, cfg: Config) -> PreflightReport:
    """Read and set the parameters the attitude-target path depends on (the driver's
    ``prepare_attitude_control``: GUID_OPTIONS bit 3, angle boost, hover throttle, target timeout,
    GCS failsafe), plus the tilt limit."""
    checks: list[Check] = []
    try:
        setup = link.params.prepare_attitude_control()
    except LinkError as exc:
        return PreflightReport(checks=(Check("vehicle parameters", False, f"could not be set up: {exc}"),),
                               hover_throttle=cfg.vehicle.hover_throttle or 0.4)
    px4 = ident.autopilot is AutopilotKind.PX4
    hover_name = "MPC_THR_HOVER" if px4 else "MOT_THST_HOVER"
    timeout_name = "COM_OF_LOSS_T" if px4 else "GUID_TIMEOUT"
    if not px4:
        checks.append(Check("thrust as thrust", setup.thrust_is_thrust,
                            f"GUID_OPTIONS = {setup.options_raw} (bit 3 must be set)"))
        boost = ("off" if not setup.angle_boost else
                 "on, compensated by the driver" if setup.angle_boost_compensated else "on, NOT compensated")
        checks.append(Check("angle boost", not setup.angle_boost or setup.angle_boost_compensated,
                            f"ATC_ANGLE_BOOST {boost}"))
    hover = setup.hover_throttle_param
    checks.append(Check("hover thrust", 0.05 < hover < 0.9,
                        f"{hover_name} = {hover:.3f} (starting value; estimated in flight)"))
    checks.append(Check("target timeout", setup.target_timeout_ok,
                        f"{timeout_name} = {setup.target_timeout_s:g} s"))
    checks.append(Check("GCS failsafe", True, f"{'NAV_DLL_ACT' if px4 else 'FS_GCS_ENABLE'} = "
                        f"{setup.gcs_failsafe} ({'off' if setup.gcs_failsafe == 0 else 'on'})",
                        critical=False))
    if not px4:
        am = _param(link, "ANGLE_MAX")
        need = cfg.control.tilt_max_deg * 100.0
        checks.append(Check("angle limit", am is not None and am >= need,
                            f"ANGLE_MAX = {am} cdeg (control.tilt_max_deg needs >= {need:.0f})"))
    for w in setup.warnings:
        checks.append(Check("vehicle warning", False, w, critical=False))
    return PreflightReport(checks=tuple(checks), hover_throttle=float(cfg.vehicle.hover_throttle or hover))


def live_checks(report: PreflightReport, health: LinkHealth, video: VideoHealth,
                last_velocity_recv_s: float, cfg: Config, t_s: float) -> PreflightReport:
    """Update the live checks (link, rates, clock sync, velocity source, video)."""
    need = 0.8
    rates = dict(health.rates_hz)
    att = rates.get("ATTITUDE", 0.0)
    imu = max((rates.get(n, 0.0) for n in ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU")), default=0.0)
    imu_req = cfg.link.imu_rate_hz
    att_req = cfg.link.attitude_rate_hz if hasattr(cfg.link, "attitude_rate_hz") else imu_req
    fps_req = 25.0
    vel_age = t_s - last_velocity_recv_s
    checks = [
        Check("link", health.connected and health.message_age_s < cfg.failsafe.link_lost_s,
              f"last message {health.message_age_s:.1f} s ago, heartbeat "
              f"{health.heartbeat_age_s:.1f} s ago"),
        Check("attitude rate", att >= need * att_req, f"{att:.1f} Hz (requested {att_req:g})"),
        Check("IMU rate", imu >= need * imu_req, f"{imu:.1f} Hz (requested {imu_req:g})"),
        Check("clock sync", health.clock_offset_s is not None,
              "offset unknown" if health.clock_offset_s is None else
              f"offset {health.clock_offset_s:.3f} s, RTT "
              f"{(health.rtt_s or 0) * 1e3:.1f} ms"),
        velocity_source_check(vel_age, cfg),
        Check("video", video.connected and video.fps >= need * fps_req,
              f"{video.fps:.1f} fps, {video.dropped} dropped, last frame {video.last_frame_age_s:.2f} s ago"),
    ]
    checks += link_identity_checks(health, cfg)
    return report.with_checks(checks)


def velocity_source_check(vel_age_s: float, cfg: Config) -> Check:
    """A velocity within the last second; with ``control.speed_source = "none"`` not needed
    (the law flies on flow alone) and said so."""
    seen = f"last velocity {vel_age_s:.1f} s ago" if vel_age_s < 1e6 else "no velocity received"
    if cfg.control.speed_source is SpeedSource.NONE:
        return Check("velocity source", True, f"not used (control.speed_source = none: law (11) on "
                     f"flow alone, a {cfg.control.flow_only_tilt_deg:g} deg forward tilt); {seen}")
    return Check("velocity source", vel_age_s < 1.0, seen)


def link_identity_checks(health: LinkHealth, cfg: Config) -> list[Check]:
    """One autopilot on the link, no spoofed heartbeat, and the signing state (a FAIL when a key
    is configured but the vehicle's traffic is not signed with it)."""
    others = health.other_autopilots
    c = health.counters
    checks = [
        Check("single autopilot", not others,
              "only the vehicle" if not others else
              f"{len(others)} other autopilot(s) on the link: {'; '.join(others[:3])}"),
        Check("spoofed heartbeat", health.spoofed == 0,
              "none" if health.spoofed == 0 else
              f"{health.spoofed} message(s) with the vehicle's ids from another address refused"),
    ]
    refused = (f"{c.get('unsigned_refused', 0)} unsigned, {c.get('bad_signature', 0)} badly signed "
               "refused")
    if health.signing is SigningState.ON:
        checks.append(Check("signing", True,
                            f"on: {c.get('signed_accepted', 0)} signed accepted, {refused}"))
    elif health.signing is SigningState.WAITING:
        checks.append(Check("signing", False,
                            f"key set, nothing correctly signed from the vehicle yet ({refused})"))
    else:
        keyed = bool(cfg.link.signing_key_file)
        checks.append(Check("signing", False,
                            "off (set link.signing_key_file to authenticate the link)" if not keyed else
                            "key configured but this driver does not sign", critical=keyed))
    return checks


def velocity_integrity_check(bias: BiasState | None, cfg: Config, waiting: bool = False) -> Check:
    """The velocity source against the position (issue 13): a WARN, never a FAIL. ``waiting``:
    the link is young, no position yet is not yet "no position source"."""
    name = "velocity integrity"
    if not cfg.estimator.velocity_bias:
        return Check(name, False, "off (estimator.velocity_bias = false): velocity flown as measured, "
                     "unchecked", critical=False)
    if bias is None and waiting:
        return Check(name, None, "waiting for a position to check the velocity against (none "
                     "yet: flown as measured until one comes)", critical=False)
    if bias is None:
        return Check(name, False, "no position source: velocity flown as measured, unchecked",
                     critical=False)
    why = integrity(bias, cfg.estimator.velocity_bias_limit_mps)
    if why is not None:
        return Check(name, False, why, critical=False)
    return Check(name, True, describe(bias) + "; flown de-biased", critical=False)


def flight_log_check(health: LogHealth, cfg: Config) -> Check:
    """The flight log can be written: no write error or dropped record so far, and at least
    ``flight.log_min_free_mb`` free on its file system (the recorder measures it about once a second)."""
    need_b = cfg.flight.log_min_free_mb * 1e6
    free = health.free_bytes
    space = "free space unknown" if free is None else f"{free / 1e6:.0f} MB free"
    if not health.ok:
        return Check("flight log", False, f"{health.text()} ({space})")
    if free is not None and free < need_b:
        return Check("flight log", False,
                     f"{space}, below flight.log_min_free_mb = {cfg.flight.log_min_free_mb:g} MB")
    return Check("flight log", True, f"writable, {space}")


def video_latency_check(status: LatencyStatus, cfg: Config) -> Check:
    """The video latency in use (issue 13 §6): PASS "measured ..." once the online estimate has
    been confident; "configured only" before that, undecided (....) while it may still be
    measured (the online estimate on), a WARN when it never will (video.latency_online = false).
    Never critical: the configured latency flies, only less accurately when it is wrong."""
    text = status.text()
    if status.measured:
        return Check("video latency", True, text, critical=False)
    if not status.online:
        return Check("video latency", False, text, critical=False)
    how = ("the excitation in the hover before engage measures it" if cfg.flight.excite_before_engage
           else "needs rotation to be measured: request the latency excitation in the hover")
    return Check("video latency", None, f"{text}; {how}", critical=False)
