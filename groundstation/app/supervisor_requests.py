"""Operator requests to the flight state machine: each is checked against the state, the theory
(gains inside region (23), set-points) and the vehicle, and either starts its actions or is refused
with a reason the operator sees (dashboard and CLI take this same path).

A mixin of :class:`groundstation.app.supervisor.Supervisor` (its state machine, configuration,
gains and action helpers), kept apart so that each module stays one concept.
"""

from __future__ import annotations

from typing import Any

from groundstation.app.fsm import AIRBORNE, FlightState
from groundstation.app.requests import Request, RequestKind, RequestResult
from groundstation.app.supervisor_types import Action, ActionKind, Observations
from groundstation.app.validation import check_gains, check_setpoints
from groundstation.config.flight import FallbackMode, TakeoffMethod
from groundstation.core.types import FlightMode


class SupervisorRequests:
    """``request``: ARM, DISARM, TAKEOFF, ENGAGE, DISENGAGE, LAND/ABORT, SET_GAINS, SET_SETPOINTS."""

    # state and helpers provided by Supervisor
    cfg: Any
    fsm: Any
    kp: float
    kd: float
    omega_star: float
    v_star_mps: float
    engaged_at_s: float | None
    _arm_deadline: float | None
    _arm_next_try: float
    _takeoff_height: float

    def _do(self, t: float, action: Action) -> None: ...

    def _set_mode(self, t: float, mode: FlightMode, reason: str) -> None: ...

    def _fallback(self, t: float, mode: FallbackMode, reason: str,
                  state: FlightState | None = None) -> None: ...

    def _engage(self, t: float, reason: str) -> None: ...

    def _reset_lyapunov(self, t: float) -> None: ...

    def request(self, req: Request, obs: Observations) -> RequestResult:
        s = self.fsm.state
        k = req.kind
        if k in (RequestKind.ABORT, RequestKind.LAND):
            if s in AIRBORNE or (obs.status is not None and obs.status.armed and s is not FlightState.ARMED):
                self._fallback(obs.t_s, FallbackMode.LAND, f"operator {k.value}", FlightState.LANDING)
                return RequestResult(True, "landing")
            if s is FlightState.ARMED:
                self._do(obs.t_s, Action(ActionKind.DISARM, reason=f"operator {k.value} on the ground"))
                return RequestResult(True, "disarming (on the ground)")
            return RequestResult(False, f"nothing to abort in state {s.value}")
        if k is RequestKind.ARM:
            if s is not FlightState.READY:
                why = (
                    "pre-flight checks have not passed"
                    if s is FlightState.CONNECTED
                    else f"state is {s.value}"
                )
                return RequestResult(False, f"cannot arm: {why}")
            self._arm_deadline = obs.t_s + self.cfg.flight.arm_timeout_s
            self._arm_next_try = obs.t_s
            mode = (
                FlightMode.GUIDED
                if self.cfg.flight.takeoff_method is TakeoffMethod.GUIDED
                else FlightMode.GUIDED_NOGPS
            )
            self._set_mode(obs.t_s, mode, "arming")
            return RequestResult(True, "arming (retrying while the vehicle reports pre-arm failures)")
        if k is RequestKind.DISARM:
            airborne = s in AIRBORNE and not (obs.height_m is not None and obs.height_m < 0.15)
            if airborne and not req.override:
                return RequestResult(False, "vehicle is airborne: land first (or force)")
            self._do(obs.t_s, Action(ActionKind.DISARM, force=req.override, reason="operator disarm"))
            return RequestResult(True, "disarming")
        if k is RequestKind.TAKEOFF:
            if s is not FlightState.ARMED:
                return RequestResult(False, f"cannot take off in state {s.value} (arm first)")
            h = float(req.values.get("height_m", self.cfg.flight.takeoff_height_m))
            if not 0.2 <= h <= 50.0:
                return RequestResult(False, f"take-off height {h} m outside [0.2, 50] m")
            self._takeoff_height = h
            if self.cfg.flight.takeoff_method is TakeoffMethod.GUIDED:
                self._do(obs.t_s, Action(ActionKind.TAKEOFF, value=h, reason="operator take-off"))
            self.fsm.go(
                obs.t_s,
                FlightState.TAKEOFF,
                f"take-off to {h:.2f} m ({self.cfg.flight.takeoff_method.value})",
            )
            return RequestResult(True, f"taking off to {h:.2f} m")
        if k is RequestKind.ENGAGE:
            if s is not FlightState.HOVER:
                return RequestResult(False, f"cannot engage in state {s.value} (take off first)")
            why = check_gains(self.kp, self.kd, self.cfg.control, self.cfg.window, req.override)
            if why:
                return RequestResult(False, f"engage refused: {why}")
            self._engage(obs.t_s, "operator engage" + (" (override of region (23))" if req.override else ""))
            return RequestResult(True, "terrain following")
        if k is RequestKind.DISENGAGE:
            if s not in (FlightState.FOLLOWING, FlightState.CLIMB, FlightState.HOLD):
                return RequestResult(False, f"not following (state {s.value})")
            self.engaged_at_s = None
            self.fsm.go(obs.t_s, FlightState.HOVER, "operator disengage: holding level")
            return RequestResult(True, "holding")
        if k is RequestKind.SET_GAINS:
            kp = float(req.values.get("kp", self.kp))
            kd = float(req.values.get("kd", self.kd))
            why = check_gains(kp, kd, self.cfg.control, self.cfg.window, req.override)
            if why:
                return RequestResult(False, why)
            self.kp, self.kd = kp, kd
            self._reset_lyapunov(obs.t_s)
            return RequestResult(True, f"kP = {kp:g}, kD = {kd:g}")
        if k is RequestKind.SET_SETPOINTS:
            w = float(req.values.get("omega_star", self.omega_star))
            v = float(req.values.get("v_star_mps", self.v_star_mps))
            why = check_setpoints(w, v)
            if why:
                return RequestResult(False, why)
            self.omega_star, self.v_star_mps = w, v
            self._reset_lyapunov(obs.t_s)
            return RequestResult(True, f"ω* = {w:g} 1/s, v* = {v:g} m/s (d* = {v / w:.2f} m)")
        return RequestResult(False, f"unknown request {k}")
