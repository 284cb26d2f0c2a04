"""Flight states and the record of every transition with its reason (issue: state machine)."""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

log = logging.getLogger(__name__)


class FlightState(enum.Enum):
    DISCONNECTED = "DISCONNECTED"
    CONNECTED = "CONNECTED"
    """link and video up, pre-flight checks not (yet) passed"""
    READY = "READY"
    """pre-flight checks pass: may arm"""
    ARMED = "ARMED"
    TAKEOFF = "TAKEOFF"
    HOVER = "HOVER"
    """airborne at the initial height, not following (after take-off or disengage)"""
    FOLLOWING = "FOLLOWING"
    """terrain following: law (11) in GUIDED_NOGPS"""
    HOLD = "HOLD"
    """failsafe: level at hover thrust, waiting for video/flow (at most failsafe.hold_s)"""
    CLIMB = "CLIMB"
    """failsafe: climbing away from the terrain (clearance or Lyapunov)"""
    LANDING = "LANDING"
    ABORTED = "ABORTED"
    """the ground station stopped commanding (pilot took over, fallback mode, link lost)"""
    DISARMED = "DISARMED"


#: states in which the ground station streams attitude targets
COMMANDING = frozenset({FlightState.HOVER, FlightState.FOLLOWING, FlightState.HOLD,
                        FlightState.CLIMB, FlightState.TAKEOFF})
#: states in which the vehicle is (or may be) airborne under our control
AIRBORNE = frozenset({FlightState.TAKEOFF, FlightState.HOVER, FlightState.FOLLOWING,
                      FlightState.HOLD, FlightState.CLIMB, FlightState.LANDING})


@dataclass(frozen=True)
class Transition:
    t_s: float
    old: FlightState
    new: FlightState
    reason: str


class Fsm:
    """Current state plus the append-only list of transitions."""

    def __init__(self, t_s: float) -> None:
        self.state = FlightState.DISCONNECTED
        self.since_s = t_s
        self.transitions: list[Transition] = []

    def go(self, t_s: float, new: FlightState, reason: str) -> Transition | None:
        if new is self.state:
            return None
        tr = Transition(t_s, self.state, new, reason)
        log.info("%.3f %s -> %s: %s", t_s, self.state.value, new.value, reason)
        self.transitions.append(tr)
        self.state = new
        self.since_s = t_s
        return tr

    def time_in_state(self, t_s: float) -> float:
        return t_s - self.since_s
