"""Failsafe rules (pure): what is wrong now, given the ages and estimates the application measures.

The flight loop decides the actions (groundstation/flight/supervisor.py); this module only detects. The
Lyapunov monitor implements the live no-collision check: along the closed loop L (eq. 15) should not
increase (eq. 16); a sustained rise above its running minimum means the assumptions are broken
(terrain, gains or estimates) and the guarantee d(t) > 0 no longer holds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class FailsafeKind(enum.Enum):
    VIDEO_STALE = "video_stale"
    FLOW_QUALITY = "flow_quality"
    TELEMETRY_STALE = "telemetry_stale"
    LINK_LOST = "link_lost"
    CLEARANCE_LOW = "clearance_low"
    LYAPUNOV_RISING = "lyapunov_rising"
    PILOT_OVERRIDE = "pilot_override"
    VEHICLE_DISARMED = "vehicle_disarmed"
    OUTPUT_GATE = "output_gate"
    """a target failed the output gate (core.gate): the driver sent the safe hold instead"""
    CONTACT = "contact"
    """the vehicle rests on the terrain while commanded (core.contact)"""
    HEARTBEAT_STALE = "heartbeat_stale"
    """no HEARTBEAT for a while, other messages arriving: the link is up, but the vehicle's mode
    (the pilot's switch) and armed state are not seen; an alarm only"""
    VELOCITY_SOURCE = "velocity_source"
    """the velocity disagrees with the position's rate (core.velocity_bias): an alarm only"""
    VELOCITY_LOST = "velocity_lost"
    """no velocity sample for a while, attitude and IMU arriving (a GPS loss): following goes on
    on flow alone (the paper's Remark 4.2) for a bounded time, elsewhere LAND"""


@dataclass(frozen=True)
class SafetyInputs:
    t_s: float
    frame_age_s: float
    """since the last frame arrived"""
    valid_flow_age_s: float
    """since the last flow measurement that passed the quality checks"""
    telemetry_age_s: float
    """since the last attitude or IMU sample"""
    message_age_s: float
    """since the last valid message from the vehicle, of any type (the HEARTBEAT is one of them)"""
    clearance_m: float | None
    """estimated orthogonal clearance d (None when not estimated)"""
    lyapunov_excess: float | None
    """L − min L since engage, in units of kP |v*x| (None outside the grace period / not following)"""
    heartbeat_age_s: float = 0.0
    """since the last HEARTBEAT"""
    velocity_age_s: float = 0.0
    """since the last velocity sample (0: not checked, e.g. following without a velocity source)"""


@dataclass(frozen=True)
class SafetyLimits:
    video_stale_s: float
    telemetry_stale_s: float
    link_lost_s: float
    d_min_m: float
    lyapunov_rise_tol: float
    heartbeat_stale_s: float = math.inf
    velocity_lost_s: float = math.inf


def detect_failsafes(x: SafetyInputs, lim: SafetyLimits) -> list[tuple[FailsafeKind, str]]:
    """Every failsafe condition that holds now, with a human-readable reason."""
    out: list[tuple[FailsafeKind, str]] = []
    if x.message_age_s > lim.link_lost_s:
        out.append((FailsafeKind.LINK_LOST, f"nothing from the vehicle for {x.message_age_s:.1f} s"))
    elif x.heartbeat_age_s > lim.heartbeat_stale_s:
        out.append((FailsafeKind.HEARTBEAT_STALE,
                    f"no heartbeat for {x.heartbeat_age_s:.1f} s (other messages arrive): the "
                    f"vehicle's mode and armed state are not seen"))
    if x.telemetry_age_s > lim.telemetry_stale_s:
        out.append((FailsafeKind.TELEMETRY_STALE, f"no attitude/IMU for {x.telemetry_age_s:.2f} s"))
    if x.velocity_age_s > lim.velocity_lost_s and x.telemetry_age_s <= lim.telemetry_stale_s:
        out.append((FailsafeKind.VELOCITY_LOST, f"no velocity for {x.velocity_age_s:.1f} s"))
    if x.frame_age_s > lim.video_stale_s:
        out.append((FailsafeKind.VIDEO_STALE, f"no video frame for {x.frame_age_s:.2f} s"))
    elif x.valid_flow_age_s > lim.video_stale_s:
        out.append((FailsafeKind.FLOW_QUALITY, f"no usable flow for {x.valid_flow_age_s:.2f} s"))
    if x.clearance_m is not None and x.clearance_m < lim.d_min_m:
        out.append((FailsafeKind.CLEARANCE_LOW,
                    f"estimated clearance {x.clearance_m:.2f} m below d_min {lim.d_min_m:.2f} m"))
    if x.lyapunov_excess is not None and x.lyapunov_excess > lim.lyapunov_rise_tol:
        out.append((FailsafeKind.LYAPUNOV_RISING,
                    f"Lyapunov function rose by {x.lyapunov_excess:.2f} kP|v*| above its minimum"))
    return out


@dataclass(frozen=True)
class LyapunovMonitor:
    """Running minimum of L since the reference time (engage or set-point change)."""

    t_ref_s: float
    grace_s: float
    scale: float
    """kP |v*x|: L is compared in these units"""
    l_min: float = float("inf")

    def update(self, t_s: float, L: float) -> tuple[LyapunovMonitor, float | None]:
        """New monitor and the excess of L over its minimum (None during the grace period)."""
        if not (L < float("inf")):
            return self, None
        if t_s - self.t_ref_s < self.grace_s:
            return self, None
        m = LyapunovMonitor(self.t_ref_s, self.grace_s, self.scale, min(self.l_min, L))
        return m, (L - m.l_min) / self.scale
