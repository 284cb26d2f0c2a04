"""Configuration of the flight application: take-off, the scripted plan, and failsafes."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from groundstation.config.spec import param
from groundstation.core.excitation import ExcitationAxis, ExcitationParams


class TakeoffMethod(enum.Enum):
    GUIDED = "guided"
    """the vehicle's own take-off (ArduPilot NAV_TAKEOFF in GUIDED); needs a position estimate"""
    THRUST_RAMP = "thrust_ramp"
    """the ground station climbs in GUIDED_NOGPS on the velocity estimate"""


class FallbackMode(enum.Enum):
    LAND = "land"
    ALT_HOLD = "alt_hold"


class ContactAction(enum.Enum):
    CLIMB = "climb"
    """straight up at climb_rate_mps for contact_climb_s, then hover level (the operator decides)"""
    LAND = "land"
    """stop commanding (the autopilot levels), LAND mode: it disarms once landed"""


class ClearanceAction(enum.Enum):
    CLIMB = "climb"
    """climb at climb_rate_mps until the clearance is back above 1.5 d_min, then resume"""
    ABORT = "abort"
    """hand the vehicle to the fallback mode"""


@dataclass(frozen=True)
class FlightConfig:
    takeoff_height_m: float = param(1.0, lo=0.2, hi=50.0, unit="m", doc="initial height")
    takeoff_method: TakeoffMethod = param(TakeoffMethod.GUIDED, choices=tuple(TakeoffMethod))
    takeoff_climb_mps: float = param(0.5, lo=0.1, hi=3.0, unit="m/s")
    takeoff_timeout_s: float = param(30.0, lo=2.0, hi=300.0, unit="s")
    arm_timeout_s: float = param(
        60.0, lo=1.0, hi=600.0, unit="s", doc="keep retrying arming (pre-arm checks) this long"
    )
    arm_retry_s: float = param(2.5, lo=0.5, hi=30.0, unit="s")
    settle_s: float = param(2.0, lo=0.0, hi=60.0, unit="s", doc="plan: hover this long before engaging")
    engage_flow_valid_s: float = param(
        1.0, lo=0.0, hi=30.0, unit="s",
        doc="engage is refused until the flow has been usable this long without a gap (readiness)",
    )
    ready_wait_s: float = param(
        15.0, lo=0.0, hi=600.0, unit="s",
        doc="plan: wait this long for take-off and engage readiness, then give up with the reasons",
    )
    preflight_wait_s: float = param(
        60.0, lo=0.0, hi=600.0, unit="s",
        doc="fly --plan: wait this long for the pre-flight checks to pass before giving up (PX4 "
            "streams its attitude only once its EKF is aligned, 30-40 s after boot on SIH)",
    )
    follow_time_s: float = param(45.0, lo=1.0, hi=3600.0, unit="s", doc="plan: follow this long")
    follow_distance_m: float = param(
        0.0, lo=0.0, hi=10000.0, unit="m", doc="plan: or until this distance is flown (0 = time only)"
    )
    land_timeout_s: float = param(60.0, lo=5.0, hi=600.0, unit="s")
    excite_before_engage: bool = param(
        True, doc="plan: oscillate in the hover before engaging until the online video-latency "
                  "estimate is confident (core/excitation.py; the dashboard can request it too)")
    excite_axis: ExcitationAxis = param(
        ExcitationAxis.ROLL, choices=tuple(ExcitationAxis),
        doc="roll (a sideways tilt, within control.tilt_max_deg like every tilt) or yaw (no tilt; "
            "a slow yaw response may leave it under video.latency_min_excitation_rad_s)")
    excite_amplitude_deg: float = param(4.0, lo=0.5, hi=10.0, unit="deg",
                                        doc="peak angle of the latency excitation")
    excite_frequency_hz: float = param(1.0, lo=0.2, hi=3.0, unit="Hz",
                                       doc="frequency of the latency excitation")
    excite_duration_s: float = param(
        10.0, lo=1.0, hi=60.0, unit="s",
        doc="longest latency excitation (it ends at the next zero of its sine once the estimate "
            "is confident)")
    hold_k_vel_per_s: float = param(
        1.0, lo=0.1, hi=10.0, unit="1/s", doc="velocity gain of the ground station's level hold"
    )
    command_rate_min_hz: float = param(
        10.0, lo=2.0, hi=100.0, unit="Hz", doc="targets are sent at least this often, frames or not"
    )
    log_min_free_mb: float = param(
        500.0, lo=0.0, hi=1e7, unit="MB",
        doc="the flight log's file system needs this much free space to start and to arm",
    )
    log_fsync_interval_s: float = param(
        1.0, lo=0.1, hi=2.0, unit="s", doc="the flight log is fsync'd at least this often while writing"
    )


    def excitation(self) -> ExcitationParams:
        """The latency excitation's parameters (core units)."""
        return ExcitationParams(self.excite_axis, float(np.radians(self.excite_amplitude_deg)),
                                self.excite_frequency_hz, self.excite_duration_s)


@dataclass(frozen=True)
class FailsafeConfig:
    video_stale_s: float = param(
        0.3,
        lo=0.05,
        hi=5.0,
        unit="s",
        doc="no valid flow measurement for this long triggers the video failsafe",
    )
    hold_s: float = param(
        0.5, lo=0.0, hi=10.0, unit="s", doc="hold level at hover thrust this long before the fallback mode"
    )
    fallback_mode: FallbackMode = param(FallbackMode.LAND, choices=tuple(FallbackMode))
    min_inliers: int = param(30, lo=3, hi=4096, doc="fewest inlier flow points of a usable measurement")
    min_coverage: float = param(0.25, lo=0.0, hi=1.0, doc="smallest visible fraction of the window")
    telemetry_stale_s: float = param(
        0.5, lo=0.1, hi=10.0, unit="s", doc="no attitude/IMU for this long: fallback mode at once"
    )
    link_lost_s: float = param(2.0, lo=0.5, hi=30.0, unit="s",
                               doc="nothing valid from the vehicle (any message) this long: link lost")
    heartbeat_stale_s: float = param(
        3.0, lo=0.5, hi=60.0, unit="s",
        doc="no HEARTBEAT this long while other messages arrive: an alarm (the mode is not seen)")
    velocity_lost_s: float = param(
        1.0, lo=0.1, hi=30.0, unit="s",
        doc="no velocity sample this long while airborne: the velocity source is lost (following "
            "goes on on flow alone for flow_only_s, then LAND; see the failsafe matrix)")
    flow_only_s: float = param(
        10.0, lo=0.0, hi=600.0, unit="s",
        doc="after a velocity loss while following: follow on flow alone this long, then LAND")
    d_min_m: float = param(0.3, lo=0.05, hi=100.0, unit="m", doc="smallest allowed estimated clearance")
    clearance_action: ClearanceAction = param(ClearanceAction.CLIMB, choices=tuple(ClearanceAction))
    climb_rate_mps: float = param(0.5, lo=0.1, hi=5.0, unit="m/s")
    contact_action: ContactAction = param(
        ContactAction.CLIMB, choices=tuple(ContactAction),
        doc="what to do when the vehicle rests on the terrain while commanded (core.contact)")
    contact_climb_s: float = param(
        3.0, lo=0.5, hi=30.0, unit="s", doc="contact_action = climb: climb this long, then hover")
    lyapunov_rise_tol: float = param(
        0.3,
        lo=0.01,
        hi=100.0,
        doc="allowed rise of L (eq. 15) above its running minimum, in units of kP |v*x|",
    )
    lyapunov_grace_s: float = param(
        5.0,
        lo=0.0,
        hi=120.0,
        unit="s",
        doc="no Lyapunov failsafe this long after engaging or a set-point change",
    )
