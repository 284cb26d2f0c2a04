"""Operator requests (dashboard, CLI, plan), decided: each is checked against the flight state, the
theory (gains inside region (23), set-points) and the vehicle, and either refused with a reason the
operator sees or accepted with the one effect the supervisor then carries out. Take-off and engage
are refused while a check of their readiness fails (:mod:`groundstation.flight.readiness`).

Pure: :func:`decide` reads the state it is given and returns a :class:`Decision`; it changes
nothing. :meth:`groundstation.flight.supervisor.Supervisor.request` applies the effect.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config import Config
from groundstation.config.flight import TakeoffMethod
from groundstation.core.types import FlightMode
from groundstation.flight.fsm import AIRBORNE, FlightState
from groundstation.flight.readiness import engage_readiness, refusal, takeoff_readiness
from groundstation.flight.records import Setpoints
from groundstation.flight.requests import Request, RequestKind, RequestResult
from groundstation.flight.types import Action, ActionKind, Observations
from groundstation.flight.validation import check_gains, check_setpoints


@dataclass(frozen=True)
class LandNow:
    """The vehicle to LAND (the fallback), the state to LANDING."""

    reason: str


@dataclass(frozen=True)
class RunAction:
    action: Action


@dataclass(frozen=True)
class StartArming:
    """Switch to ``mode`` and arm, retrying until ``flight.arm_timeout_s``."""

    mode: FlightMode


@dataclass(frozen=True)
class TakeOff:
    height_m: float
    guided: bool
    """the vehicle's own take-off (NAV_TAKEOFF) rather than our thrust ramp"""


@dataclass(frozen=True)
class Engage:
    reason: str


@dataclass(frozen=True)
class Disengage:
    pass


@dataclass(frozen=True)
class NewSetpoints:
    setpoints: Setpoints


@dataclass(frozen=True)
class Excite:
    """Start the latency excitation (in HOVER)."""


Effect = LandNow | RunAction | StartArming | TakeOff | Engage | Disengage | NewSetpoints | Excite


@dataclass(frozen=True)
class Decision:
    result: RequestResult
    effect: Effect | None = None


def _refuse(reason: str) -> Decision:
    return Decision(RequestResult(False, reason))


def _accept(reason: str, effect: Effect) -> Decision:
    return Decision(RequestResult(True, reason), effect)


def decide(req: Request, state: FlightState, obs: Observations, sp: Setpoints, cfg: Config) -> Decision:
    """ARM, DISARM, TAKEOFF, ENGAGE, DISENGAGE, LAND/ABORT, SET_GAINS, SET_SETPOINTS, EXCITE."""
    s = state
    k = req.kind
    if k in (RequestKind.ABORT, RequestKind.LAND):
        if s in AIRBORNE or (obs.status is not None and obs.status.armed and s is not FlightState.ARMED):
            return _accept("landing", LandNow(f"operator {k.value}"))
        if s is FlightState.ARMED:
            return _accept(
                "disarming (on the ground)",
                RunAction(Action(ActionKind.DISARM, reason=f"operator {k.value} on the ground")),
            )
        return _refuse(f"nothing to abort in state {s.value}")
    if k is RequestKind.ARM:
        if s is not FlightState.READY:
            because = (
                "pre-flight checks have not passed" if s is FlightState.CONNECTED else f"state is {s.value}"
            )
            return _refuse(f"cannot arm: {because}")
        guided = cfg.flight.takeoff_method is TakeoffMethod.GUIDED
        return _accept(
            "arming (retrying while the vehicle reports pre-arm failures)",
            StartArming(FlightMode.GUIDED if guided else FlightMode.GUIDED_NOGPS),
        )
    if k is RequestKind.DISARM:
        airborne = s in AIRBORNE and not (obs.height_m is not None and obs.height_m < 0.15)
        if airborne and not req.override:
            return _refuse("vehicle is airborne: land first (or force)")
        return _accept(
            "disarming", RunAction(Action(ActionKind.DISARM, force=req.override, reason="operator disarm"))
        )
    if k is RequestKind.TAKEOFF:
        if s is not FlightState.ARMED:
            return _refuse(f"cannot take off in state {s.value} (arm first)")
        why = refusal("take-off", takeoff_readiness(s, obs, cfg))
        if why:
            return _refuse(why)
        h = float(req.values.get("height_m", cfg.flight.takeoff_height_m))
        if not 0.2 <= h <= 50.0:
            return _refuse(f"take-off height {h} m outside [0.2, 50] m")
        return _accept(
            f"taking off to {h:.2f} m", TakeOff(h, cfg.flight.takeoff_method is TakeoffMethod.GUIDED)
        )
    if k is RequestKind.ENGAGE:
        if s is not FlightState.HOVER:
            return _refuse(f"cannot engage in state {s.value} (take off first)")
        why = refusal("engage", engage_readiness(s, obs, sp, cfg, req.override), req.override)
        if why:
            return _refuse(why)
        return _accept(
            "terrain following",
            Engage("operator engage" + (" (override of region (23))" if req.override else "")),
        )
    if k is RequestKind.EXCITE:
        if s is not FlightState.HOVER:
            return _refuse(f"cannot run the latency excitation in state {s.value} (only in HOVER)")
        if not cfg.video.latency_online:
            return _refuse("the online latency estimate is off (video.latency_online = false): "
                           "an excitation would change nothing")
        f = cfg.flight
        return _accept(f"latency excitation: {f.excite_axis.value} ±{f.excite_amplitude_deg:g}° at "
                       f"{f.excite_frequency_hz:g} Hz, at most {f.excite_duration_s:g} s", Excite())
    if k is RequestKind.DISENGAGE:
        if s not in (FlightState.FOLLOWING, FlightState.CLIMB, FlightState.HOLD):
            return _refuse(f"not following (state {s.value})")
        return _accept("holding", Disengage())
    if k is RequestKind.SET_GAINS:
        kp = float(req.values.get("kp", sp.kp))
        kd = float(req.values.get("kd", sp.kd))
        why = check_gains(kp, kd, cfg.control, cfg.window, req.override)
        if why:
            return _refuse(why)
        return _accept(
            f"kP = {kp:g}, kD = {kd:g}", NewSetpoints(Setpoints(kp, kd, sp.omega_star, sp.v_star_mps))
        )
    if k is RequestKind.SET_SETPOINTS:
        w = float(req.values.get("omega_star", sp.omega_star))
        v = float(req.values.get("v_star_mps", sp.v_star_mps))
        why = check_setpoints(w, v)
        if why:
            return _refuse(why)
        return _accept(
            f"ω* = {w:g} 1/s, v* = {v:g} m/s (d* = {v / w:.2f} m)",
            NewSetpoints(Setpoints(sp.kp, sp.kd, w, v)),
        )
    return _refuse(f"unknown request {k}")
