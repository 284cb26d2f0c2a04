"""Operator requests: the one path by which the dashboard and the CLI act on the flight."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class RequestKind(enum.Enum):
    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"
    ENGAGE = "engage"
    DISENGAGE = "disengage"
    ABORT = "abort"
    """abort to LAND: always accepted while the link is up"""
    LAND = "land"
    SET_SETPOINTS = "set_setpoints"
    SET_GAINS = "set_gains"
    EXCITE = "excite"
    """in HOVER: the latency excitation (core/excitation.py) until the online latency estimate is
    confident or ``flight.excite_duration_s`` is over"""


@dataclass(frozen=True)
class Request:
    kind: RequestKind
    values: dict[str, float] = field(default_factory=dict)
    """SET_SETPOINTS: omega_star, v_star_mps; SET_GAINS: kp, kd; TAKEOFF: height_m"""
    override: bool = False
    """ENGAGE / SET_GAINS: accept kD/kP outside region (23) (expert override)"""
    source: str = "cli"


@dataclass(frozen=True)
class RequestResult:
    accepted: bool
    reason: str = ""
