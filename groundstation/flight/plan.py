"""Scripted flights for repeatable tests (``--plan auto`` or a TOML plan): arm, take off, settle,
engage, follow for a time or distance, land, disarm; any failsafe ends the plan (issue 6 §4).

After the settle in the hover (``flight.settle_s``, the vehicle's own hold after a GUIDED take-off:
it ends the climb's overshoot), the latency excitation (``flight.excite_before_engage``, on by
default: RequestKind.EXCITE) runs until it is over, so that the online video-latency estimate is
measured before engaging (issue 13 §6).

Take-off and engage wait for their readiness (:mod:`groundstation.flight.readiness`, the checks the
supervisor refuses with) up to ``flight.ready_wait_s``; then the plan gives up with the reasons
(``ExitReason.NOT_READY``): on the ground it disarms, in the air it lands."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from groundstation.config.flight import FlightConfig
from groundstation.flight.fsm import FlightState
from groundstation.flight.readiness import Readiness, refusal
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.types import ExitReason


class PlanStep(enum.Enum):
    WAIT_READY = "wait_ready"
    ARMING = "arming"
    TAKEOFF_READY = "takeoff_ready"
    """armed: waiting for the take-off readiness"""
    TAKING_OFF = "taking_off"
    SETTLING = "settling"
    EXCITING = "exciting"
    """settled: the latency excitation runs"""
    ENGAGE_READY = "engage_ready"
    """settled: waiting for the engage readiness"""
    FOLLOWING = "following"
    LANDING = "landing"
    DONE = "done"


@dataclass
class Plan:
    """Decides the next operator request from the flight state (call :meth:`step` every loop)."""

    flight: FlightConfig
    ready_timeout_s: float = 60.0
    step_name: PlanStep = PlanStep.WAIT_READY
    exit_reason: ExitReason | None = None
    ride_out_failsafes: bool = False
    """a benchmark's plan: a failsafe that resolves itself (HOLD, then back) does not end the flight
    (one that stops it, ABORTED or a landing, still does)"""
    detail: str = ""
    _t0: float | None = None
    _t_step: float = 0.0
    _failsafe_seen: int = 0
    _t_following: float | None = None
    """when the state machine was first seen FOLLOWING in the follow step"""
    _t_wait: float = 0.0
    """when the current readiness wait began (a refused request goes back to it)"""
    _waiting_for: str | None = None
    """what the last readiness wait was refused for (None: ready)"""

    def _to(self, t: float, step: PlanStep) -> None:
        self.step_name = step
        self._t_step = t
        self._t_following = None

    def finish(self, reason: ExitReason, detail: str) -> None:
        if self.exit_reason is None:
            self.exit_reason = reason
            self.detail = detail

    def on_refused(self, kind: RequestKind) -> None:
        """The supervisor refused the plan's take-off or engage (readiness changed between the
        plan's look and the request): wait for it again, within the same time limit."""
        back = {RequestKind.TAKEOFF: (PlanStep.TAKING_OFF, PlanStep.TAKEOFF_READY),
                RequestKind.ENGAGE: (PlanStep.FOLLOWING, PlanStep.ENGAGE_READY)}.get(kind)
        if back is not None and self.step_name is back[0]:
            self.step_name = back[1]
            self._t_step = self._t_wait

    def _wait_ready(self, t: float, what: str, checks: Readiness) -> str | None:
        """None while waiting; "" when ready; the reasons when the wait is over."""
        why = refusal(what, checks)
        self._waiting_for = why
        if why is None:
            return ""
        if t - self._t_step > self.flight.ready_wait_s:
            return f"{why} (waited {self.flight.ready_wait_s:g} s)"
        return None

    def step(self, t: float, state: FlightState, n_failsafes: int, distance_m: float,
             last_failsafe: str = "", disarmed: bool = False, *, takeoff_ready: Readiness = (),
             engage_ready: Readiness = (), exciting: bool = False) -> Request | None:
        """``disarmed``: the vehicle has disarmed since the plan armed it (DISARMED may last a
        single loop before the state machine is READY again). ``takeoff_ready``/``engage_ready``:
        the readiness now (readiness.takeoff_readiness / engage_readiness). ``exciting``: the
        latency excitation is running (the supervisor's)."""
        if self._t0 is None:
            self._t0 = t
            self._t_step = t
            self._failsafe_seen = n_failsafes
        if self.step_name is PlanStep.DONE:
            return None
        if n_failsafes > self._failsafe_seen and self.exit_reason is None and not self.ride_out_failsafes:
            kind = ExitReason.PILOT_OVERRIDE if "pilot" in last_failsafe else (
                ExitReason.LINK_LOST if "link" in last_failsafe else ExitReason.FAILSAFE)
            self.finish(kind, last_failsafe)
            self._failsafe_seen = n_failsafes
        if (state is FlightState.DISARMED or disarmed) and self.step_name not in (
                PlanStep.WAIT_READY, PlanStep.ARMING):
            why = self._waiting_for if self.step_name is PlanStep.TAKEOFF_READY else None
            if why:  # it disarmed itself while the take-off waited: say what it waited for
                self.finish(ExitReason.NOT_READY, f"{why}; the vehicle disarmed while waiting")
            else:
                self.finish(ExitReason.COMPLETED if self.step_name is PlanStep.LANDING
                            else ExitReason.FAILSAFE, "disarmed")
            self._to(t, PlanStep.DONE)
            return None
        if state is FlightState.ABORTED:
            self.finish(ExitReason.FAILSAFE, "flight aborted")
            return None
        if self.exit_reason is not None and self.step_name not in (PlanStep.LANDING,):
            # a failsafe ended the plan: let its action (hold, then land) play out
            if state in (FlightState.LANDING, FlightState.HOLD, FlightState.CLIMB):
                return None
            if state in (FlightState.HOVER, FlightState.FOLLOWING):
                self._to(t, PlanStep.LANDING)
                return Request(RequestKind.LAND, source="plan")
            return None
        s = self.step_name
        if s is PlanStep.WAIT_READY:
            if state is FlightState.READY:
                self._to(t, PlanStep.ARMING)
                return Request(RequestKind.ARM, source="plan")
            if t - self._t_step > self.ready_timeout_s:
                self.finish(ExitReason.PREFLIGHT_FAILED, "pre-flight checks did not pass")
                self._to(t, PlanStep.DONE)
            return None
        if s is PlanStep.ARMING:
            if state is FlightState.ARMED:
                self._to(t, PlanStep.TAKEOFF_READY)
                self._t_wait = t
                s = PlanStep.TAKEOFF_READY
            elif t - self._t_step > self.flight.arm_timeout_s + 5.0:
                self.finish(ExitReason.ARM_FAILED, "vehicle did not arm")
                self._to(t, PlanStep.DONE)
                return None
            else:
                return None
        if s is PlanStep.TAKEOFF_READY:
            why = self._wait_ready(t, "take-off", takeoff_ready)
            if why == "":
                self._to(t, PlanStep.TAKING_OFF)
                return Request(RequestKind.TAKEOFF, {"height_m": self.flight.takeoff_height_m}, source="plan")
            if why:
                self.finish(ExitReason.NOT_READY, why)
                self._to(t, PlanStep.DONE)
                return Request(RequestKind.DISARM, source="plan")
            return None
        if s is PlanStep.TAKING_OFF:
            if state is FlightState.HOVER:
                self._to(t, PlanStep.SETTLING)
            return None
        if s is PlanStep.SETTLING:
            if t - self._t_step < self.flight.settle_s:
                return None
            if self.flight.excite_before_engage:
                self._to(t, PlanStep.EXCITING)
                return Request(RequestKind.EXCITE, source="plan")
            s = PlanStep.EXCITING
        if s is PlanStep.EXCITING:
            if exciting:
                return None
            self._to(t, PlanStep.ENGAGE_READY)
            self._t_wait = t
            s = PlanStep.ENGAGE_READY
        if s is PlanStep.ENGAGE_READY:
            why = self._wait_ready(t, "engage", engage_ready)
            if why == "":
                self._to(t, PlanStep.FOLLOWING)
                return Request(RequestKind.ENGAGE, source="plan")
            if why:
                self.finish(ExitReason.NOT_READY, why)
                self._to(t, PlanStep.LANDING)
                return Request(RequestKind.LAND, source="plan")
            return None
        if s is PlanStep.FOLLOWING:
            # the follow time counts from when the state machine reports FOLLOWING, not from the
            # request (the request may wait for the loop), so that it is really followed that long
            if self._t_following is None:
                if state is not FlightState.FOLLOWING:
                    return None
                self._t_following = t
            done_t = t - self._t_following >= self.flight.follow_time_s
            done_d = self.flight.follow_distance_m > 0 and distance_m >= self.flight.follow_distance_m
            if done_t or done_d:
                self._to(t, PlanStep.LANDING)
                return Request(RequestKind.LAND, source="plan")
            return None
        return None
