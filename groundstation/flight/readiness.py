"""Readiness of take-off and engage, like QGroundControl's pre-arm blocking (issue 14 §1 and §2).

One pure function per operator request that moves the vehicle: :func:`engage_readiness` and
:func:`takeoff_readiness` list every check, passed or not, with its reason in words. The supervisor
refuses a request while a check fails (:mod:`groundstation.flight.operator`), the scripted plan waits
for them (:mod:`groundstation.flight.plan`), the dashboard shows them live and disables its buttons
with the reason, the terminal prints them. :func:`estimate_validity` says whether the estimate may
be shown as a number at all.

Pure: everything comes in as arguments (the observations of one loop iteration); no clock reads.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

from groundstation.config import Config
from groundstation.config.sections import ControlConfig, WindowConfig
from groundstation.flight.fsm import FlightState
from groundstation.flight.records import Setpoints
from groundstation.flight.types import Observations
from groundstation.flight.validation import check_gains

#: the states in which the vehicle sits on the ground (an estimate there is not a clearance)
ON_GROUND = frozenset({FlightState.DISCONNECTED, FlightState.CONNECTED, FlightState.READY,
                       FlightState.ARMED, FlightState.DISARMED})


class CheckName(enum.Enum):
    STATE = "state"
    GAINS = "gains"
    """kD/kP inside region (23) (the expert override may pass it)"""
    FLOW = "flow"
    ESTIMATE = "estimate"
    CLEARANCE = "clearance"
    LINK = "link"
    TELEMETRY = "telemetry"
    VIDEO = "video"
    ARMED = "armed"
    HEIGHT = "height"


@dataclass(frozen=True, slots=True)
class Check:
    name: CheckName
    ok: bool
    reason: str
    """what was found, in words (why it fails, or the value that passes)"""
    overridable: bool = False
    """a failure the request's expert override accepts (region (23) only)"""

    def text(self) -> str:
        return f"{self.name.value}: {self.reason}"


Readiness = tuple[Check, ...]


def blocking(checks: Readiness, override: bool = False) -> Readiness:
    """The checks that refuse the request (``override``: the overridable ones do not)."""
    return tuple(c for c in checks if not c.ok and not (override and c.overridable))


def refusal(what: str, checks: Readiness, override: bool = False) -> str | None:
    """``"engage refused: flow: ...; clearance: ..."``, or None when nothing blocks."""
    bad = blocking(checks, override)
    if not bad:
        return None
    return f"{what} refused: " + "; ".join(c.text() for c in bad)


def update_flow_streak(since_s: float | None, t_recv_s: float, usable: bool, last_usable_s: float,
                       stale_s: float) -> float | None:
    """When the current run of usable flow started (None: no usable flow now), after one frame
    received at ``t_recv_s``. ``last_usable_s``: the previous usable frame's arrival. The run is
    broken when the usable flow is older than ``stale_s`` (``failsafe.video_stale_s``), the same
    age at which the flow failsafe acts; an unusable frame alone does not break it."""
    if not usable:
        return since_s if since_s is not None and t_recv_s - last_usable_s <= stale_s else None
    if since_s is None or t_recv_s - last_usable_s > stale_s:
        return t_recv_s
    return since_s


def flow_valid_for_s(since_s: float | None, t_s: float, valid_flow_age_s: float, stale_s: float) -> float:
    """How long the usable flow has been continuous at ``t_s`` (0 when it is not usable now)."""
    if since_s is None or valid_flow_age_s > stale_s:
        return 0.0
    return max(t_s - since_s, 0.0)


def estimate_validity(state: FlightState, obs: Observations, cfg: Config) -> tuple[bool, str]:
    """May the estimate be shown as a number? (valid, why not). Not on the ground, not without a
    usable flow or a fresh attitude, not when the estimator itself says it is not valid."""
    fs = cfg.failsafe
    if state in ON_GROUND or (obs.status is not None and not obs.status.armed):
        return False, "on the ground"
    if obs.telemetry_age_s > fs.telemetry_stale_s:
        return False, _none_for("attitude", obs.telemetry_age_s)
    if obs.valid_flow_age_s > fs.video_stale_s:
        return False, _none_for("usable flow", obs.valid_flow_age_s)
    if not obs.estimate_valid:
        return False, "estimator not valid"
    return True, "valid"


def engage_readiness(state: FlightState, obs: Observations, sp: Setpoints, cfg: Config,
                     override: bool = False) -> Readiness:
    """Every check of an engage request: hovering, gains inside region (23), the flow usable for
    ``flight.engage_flow_valid_s``, a valid estimate, the clearance above ``failsafe.d_min_m``,
    heartbeat, telemetry and video fresh."""
    fs = cfg.failsafe
    need = cfg.flight.engage_flow_valid_s
    checks = [_state(state, FlightState.HOVER,
                     "already following" if state is FlightState.FOLLOWING else "take off first")]
    checks.append(_gains(sp.kp, sp.kd, cfg.control, cfg.window, override))
    if obs.valid_flow_age_s > fs.video_stale_s:
        checks.append(Check(CheckName.FLOW, False, _none_for("usable flow", obs.valid_flow_age_s)))
    elif obs.flow_valid_for_s < need:
        checks.append(Check(CheckName.FLOW, False,
                            f"usable for {obs.flow_valid_for_s:.2f} s of the {need:g} s needed"))
    else:
        checks.append(Check(CheckName.FLOW, True, f"usable for {obs.flow_valid_for_s:.1f} s"))
    checks.append(Check(CheckName.ESTIMATE, obs.estimate_valid,
                        "valid" if obs.estimate_valid else "the estimator has no valid estimate"))
    d = obs.clearance_m
    if not obs.estimate_valid or d is None:
        checks.append(Check(CheckName.CLEARANCE, False, "unknown (no valid estimate)"))
    elif d <= fs.d_min_m:
        checks.append(Check(CheckName.CLEARANCE, False, f"{d:.2f} m, not above d_min {fs.d_min_m:g} m"))
    else:
        checks.append(Check(CheckName.CLEARANCE, True, f"{d:.2f} m > d_min {fs.d_min_m:g} m"))
    checks += [_link(obs, cfg), _telemetry(obs, cfg)]
    ok = obs.frame_age_s <= fs.video_stale_s
    checks.append(Check(CheckName.VIDEO, ok, _ago("last frame", obs.frame_age_s)
                        + ("" if ok else f" (limit {fs.video_stale_s:g} s)")))
    return tuple(checks)


def takeoff_readiness(state: FlightState, obs: Observations, cfg: Config) -> Readiness:
    """Every check of a take-off request: armed (state and vehicle), heartbeat and telemetry fresh,
    a height above the start to climb to. Not the pre-flight report again: it was required to arm
    (the supervisor refuses ARM until it passes), and a live check that flips after arming (a
    flight-log write error, which must never stop a flight; a message rate dipping on a busy
    machine) held the vehicle armed on the ground until it disarmed itself."""
    armed = obs.status is not None and obs.status.armed
    return (
        _state(state, FlightState.ARMED, "arm first"),
        Check(CheckName.ARMED, armed, "the vehicle reports armed" if armed
              else "the vehicle does not report armed"),
        _link(obs, cfg),
        _telemetry(obs, cfg),
        Check(CheckName.HEIGHT, obs.height_m is not None,
              f"{obs.height_m:+.2f} m above the start" if obs.height_m is not None
              else "no height above the start (no position or velocity)"),
    )


@functools.lru_cache(maxsize=32)
def _gains(kp: float, kd: float, control: ControlConfig, window: WindowConfig, override: bool) -> Check:
    """Region (23) for the gains in use (cached: the snapshot asks every loop iteration and the
    gains rarely change)."""
    ranges = check_gains(kp, kd, control, window, override=True)
    if ranges:
        return Check(CheckName.GAINS, False, ranges)
    region = check_gains(kp, kd, control, window, override=override)
    if region:
        return Check(CheckName.GAINS, False, region, overridable=True)
    return Check(CheckName.GAINS, True, f"kD/kP = {kd / kp:.3g}" + (" (override)" if override else ""))


def _state(state: FlightState, want: FlightState, hint: str) -> Check:
    if state is want:
        return Check(CheckName.STATE, True, state.value)
    return Check(CheckName.STATE, False, f"{state.value} ({hint})")


def _link(obs: Observations, cfg: Config) -> Check:
    """The link is alive (a valid message within ``link_lost_s``) and the vehicle's mode is seen
    (a HEARTBEAT within ``heartbeat_stale_s``: the pilot's switch must be visible to engage)."""
    f = cfg.failsafe
    alive = obs.message_age_s <= f.link_lost_s
    mode_seen = obs.status is not None and obs.heartbeat_age_s <= f.heartbeat_stale_s
    text = _ago("heartbeat", obs.heartbeat_age_s)
    if not alive:
        text = _ago("last message", obs.message_age_s) + f" (limit {f.link_lost_s:g} s)"
    elif not mode_seen:
        text += f" (limit {f.heartbeat_stale_s:g} s: the vehicle's mode is not seen)"
    return Check(CheckName.LINK, alive and mode_seen, text)


def _telemetry(obs: Observations, cfg: Config) -> Check:
    lim = cfg.failsafe.telemetry_stale_s
    ok = obs.telemetry_age_s <= lim
    return Check(CheckName.TELEMETRY, ok, _ago("attitude", obs.telemetry_age_s)
                 + ("" if ok else f" (limit {lim:g} s)"))


def _none_for(what: str, age_s: float) -> str:
    return f"no {what} yet" if age_s > 1e6 else f"no {what} for {age_s:.2f} s"


def _ago(what: str, age_s: float) -> str:
    return f"no {what} yet" if age_s > 1e6 else f"{what} {age_s:.2f} s ago"
