"""The failsafe matrix (issue 12 §5): for each airborne phase and each fault, what the supervisor does.

Pure and in one place: :data:`MATRIX` is the table, :func:`reaction` looks a cell up,
:func:`markdown_table` renders it for README.md ("Failsafes by state"; a test keeps the two equal).
The supervisor (supervisor.py) detects with :func:`groundstation.core.safety.detect_failsafes` and
carries out the reaction; the clearance and Lyapunov failsafes of the follow are its own (climb).

Why the cells are what they are:

- Link lost: whatever we send may not arrive, so we stop commanding and leave the vehicle to its own
  GUID_TIMEOUT / GCS failsafe; LAND once the link returns (while LANDING too: the LAND we sent may
  not have arrived). A radio outage shows as stale telemetry first (0.5 s against the heartbeat's
  2 s), so its fallback mode is usually on its way already.
- Telemetry stale (no attitude/IMU): our controller flies blind, so the fallback mode at once. In
  TAKEOFF we are low and climbing: LAND (the ramp stops). While LANDING: an alarm only.
- Video stale or bad flow in TAKEOFF: the take-off does not use the video (the vehicle's GUIDED
  climb, or the ramp on the measured velocity), so an alarm only; the check acts from HOVER on, a
  metre up, where a video still missing is a HOLD and then the fallback mode. (Aborting the take-off
  on it landed real-time flights on a loaded machine after a 0.35 s stall of the video stream.)
- Video stale or bad flow when up (HOVER, FOLLOWING, CLIMB): hold level (HOLD, at most
  ``failsafe.hold_s``), back where we were when the flow returns, else the fallback mode. While
  LANDING the video plays no part: ignored.
- Velocity lost (no velocity sample, attitude and IMU arriving: a GPS loss): law (11) needs only the
  flow (the paper's Remark 4.2: with the speed roughly constant, d stays positive and converges to
  an unknown constant), so FOLLOWING goes on on flow alone (the velocity loop's integrator kept as
  a constant forward tilt, the lateral drift held on the lateral flow, the clearance and Lyapunov
  checks off: they need d) for ``failsafe.flow_only_s``, then LAND; back to the velocity when it
  returns. Every other airborne state holds on the velocity: LAND (the vehicle's own descent). In
  the guided take-off the vehicle climbs by itself: an alarm. Not checked at all with
  ``control.speed_source = "none"``.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from types import MappingProxyType

from groundstation.config.flight import TakeoffMethod
from groundstation.core.safety import FailsafeKind
from groundstation.flight.fsm import FlightState


class Phase(enum.Enum):
    """An airborne state, take-off split by its method (they command differently)."""

    TAKEOFF_GUIDED = "TAKEOFF (guided)"
    TAKEOFF_RAMP = "TAKEOFF (thrust ramp)"
    HOVER = "HOVER"
    FOLLOWING = "FOLLOWING"
    CLIMB = "CLIMB"
    HOLD = "HOLD"
    LANDING = "LANDING"


class Reaction(enum.Enum):
    STOP = "stop commanding; LAND when the link returns"
    LAND = "LAND now"
    FALLBACK = "fallback mode now"
    HOLD = "hold level up to hold_s, then the fallback mode"
    FLOW_ONLY = "follow on flow alone up to flow_only_s, then LAND"
    ALARM = "alarm event, no command"
    IGNORE = "-"


#: the faults of the matrix, in precedence order (the first that holds decides)
FAULTS: tuple[FailsafeKind, ...] = (
    FailsafeKind.LINK_LOST,
    FailsafeKind.TELEMETRY_STALE,
    FailsafeKind.VIDEO_STALE,
    FailsafeKind.FLOW_QUALITY,
    FailsafeKind.VELOCITY_LOST,
)

_L, _T, _V, _F, _S = FAULTS
_R = Reaction
MATRIX: Mapping[Phase, Mapping[FailsafeKind, Reaction]] = MappingProxyType({
    Phase.TAKEOFF_GUIDED: {_L: _R.STOP, _T: _R.LAND, _V: _R.ALARM, _F: _R.ALARM, _S: _R.ALARM},
    Phase.TAKEOFF_RAMP: {_L: _R.STOP, _T: _R.LAND, _V: _R.ALARM, _F: _R.ALARM, _S: _R.LAND},
    Phase.HOVER: {_L: _R.STOP, _T: _R.FALLBACK, _V: _R.HOLD, _F: _R.HOLD, _S: _R.LAND},
    Phase.FOLLOWING: {_L: _R.STOP, _T: _R.FALLBACK, _V: _R.HOLD, _F: _R.HOLD, _S: _R.FLOW_ONLY},
    Phase.CLIMB: {_L: _R.STOP, _T: _R.FALLBACK, _V: _R.HOLD, _F: _R.HOLD, _S: _R.LAND},
    Phase.HOLD: {_L: _R.STOP, _T: _R.FALLBACK, _V: _R.HOLD, _F: _R.HOLD, _S: _R.LAND},
    Phase.LANDING: {_L: _R.STOP, _T: _R.ALARM, _V: _R.IGNORE, _F: _R.IGNORE, _S: _R.IGNORE},
})

_PHASE_OF = {
    FlightState.HOVER: Phase.HOVER,
    FlightState.FOLLOWING: Phase.FOLLOWING,
    FlightState.CLIMB: Phase.CLIMB,
    FlightState.HOLD: Phase.HOLD,
    FlightState.LANDING: Phase.LANDING,
}


def phase_of(state: FlightState, takeoff_method: TakeoffMethod) -> Phase | None:
    """The matrix row of a flight state (None: not airborne under our control)."""
    if state is FlightState.TAKEOFF:
        return Phase.TAKEOFF_RAMP if takeoff_method is TakeoffMethod.THRUST_RAMP else Phase.TAKEOFF_GUIDED
    return _PHASE_OF.get(state)


def reaction(phase: Phase, kind: FailsafeKind) -> Reaction:
    """One cell; a fault outside the matrix is a programming error."""
    try:
        return MATRIX[phase][kind]
    except KeyError:
        raise ValueError(f"no failsafe reaction for {kind.value} in {phase.value}") from None


def markdown_table() -> str:
    """The matrix as the README's table (rows: phases; columns: faults in precedence order)."""
    head = "| state | " + " | ".join(k.value for k in FAULTS) + " |"
    rule = "|" + "---|" * (len(FAULTS) + 1)
    rows = [f"| {p.value} | " + " | ".join(MATRIX[p][k].value for k in FAULTS) + " |" for p in Phase]
    return "\n".join([head, rule, *rows])
