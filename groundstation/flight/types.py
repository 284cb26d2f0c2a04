"""The supervisor's vocabulary: what it observes, what it commands, what it asks the link to do."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from groundstation.core.contact import ContactVerdict
from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode, VehicleStatus


class CommandMode(enum.Enum):
    NONE = "none"
    HOLD_LEVEL = "hold_level"
    """level, hover thrust, horizontal and vertical velocity to zero"""
    CLIMB = "climb"
    """level-ish climb at the failsafe climb rate, keeping the forward speed"""
    CLIMB_LEVEL = "climb_level"
    """straight up at the failsafe climb rate, horizontal velocity to zero (off the ground after a
    contact)"""
    RAMP = "ramp"
    """thrust-ramp take-off: climb at the take-off climb rate"""
    FOLLOW = "follow"
    """law (11)"""
    FOLLOW_FLOW = "follow_flow"
    """law (11) on flow alone: a constant forward tilt, the lateral drift on the lateral flow (no
    velocity: control.speed_source = none, or the velocity source lost while following)"""
    EXCITE = "excite"
    """the level hold with the latency excitation's oscillation added (core/excitation.py)"""

    @property
    def following(self) -> bool:
        return self in (CommandMode.FOLLOW, CommandMode.FOLLOW_FLOW)


class ActionKind(enum.Enum):
    SET_MODE = "set_mode"
    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"


@dataclass(frozen=True)
class Action:
    kind: ActionKind
    mode: FlightMode | None = None
    value: float = 0.0
    force: bool = False
    reason: str = ""


@dataclass(frozen=True)
class Observations:
    t_s: float
    status: VehicleStatus | None
    heartbeat_age_s: float
    """since the vehicle's last HEARTBEAT (the mode and armed state in ``status``)"""
    message_age_s: float
    """since the last valid message from the vehicle, any type: the link is lost beyond
    ``failsafe.link_lost_s``"""
    telemetry_age_s: float
    frame_age_s: float
    valid_flow_age_s: float
    height_m: float | None
    """height above the arming point (positive up), None when unknown"""
    clearance_m: float | None
    lyapunov: float | None
    """L of eq. (15) from the estimate (None when not estimated)"""
    preflight_ok: bool
    distance_m: float = 0.0
    """distance flown since engaging"""
    contact: ContactVerdict | None = None
    """the ground-contact detector's verdict this iteration (None: not run)"""
    velocity_integrity: str | None = None
    """why the velocity source fails its check against the position (None: it passes, or no
    position source); an alarm in flight, never a failsafe"""
    flow_valid_for_s: float = 0.0
    """how long the usable flow has been continuous (no gap over failsafe.video_stale_s); 0 when
    there is no usable flow now (readiness.update_flow_streak)"""
    estimate_valid: bool = False
    """the estimator's own validity flag of the estimate (clearance_m is its d either way)"""
    velocity_age_s: float = 0.0
    """since the last velocity sample arrived"""
    latency_measured_at_s: float | None = None
    """when the video latency in use was measured (a confident online estimate); None while the
    configured latency is in use"""


@dataclass(frozen=True)
class FailsafeEvent:
    t_s: float
    kind: FailsafeKind
    action: str
    reason: str
    alarm: bool = False
    """reported only, nothing done (the failsafe matrix's alarm): a scripted plan goes on"""


@dataclass
class Pending:
    action: Action
    t_s: float


class ExitReason(enum.Enum):
    """How a run ended (the report's ``exit_reason``)."""

    COMPLETED = "completed"
    FAILSAFE = "failsafe"
    PILOT_OVERRIDE = "pilot_override"
    LINK_LOST = "link_lost"
    COLLISION = "collision"
    PREFLIGHT_FAILED = "preflight_failed"
    ARM_FAILED = "arm_failed"
    TIMEOUT = "timeout"
    NOT_READY = "not_ready"
    """the plan gave up waiting for take-off or engage readiness (the reasons in its detail)"""
    INTERRUPTED = "interrupted"
    ERROR = "error"
