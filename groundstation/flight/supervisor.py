"""The flight state machine: operator requests, failsafes and the vehicle's own mode (issue 6 §3).

Deterministic and free of I/O: each loop iteration the flight application hands it an
:class:`Observations` value; it returns what to command (:class:`CommandMode`) and the link actions
to run (mode changes, arming, take-off). Action results come back through :meth:`on_result`.

Safety rules, in order of precedence:
1. The RC pilot's mode change always wins: a mode we did not ask for stops commanding at once.
2. Link lost, telemetry stale, video stale, bad flow: the failsafe matrix of policy.py, the same in
   every airborne state it names (take-off by either method, hover, follow, climb, hold, landing).
3. Clearance below d_min or the Lyapunov function rising (following): climb (or abort), then resume.

Ground contact (core.contact, :meth:`Supervisor._contact`) comes right after the matrix: the
clearance estimate cannot be trusted to recover from it, so the climb it starts does not resume
following.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from groundstation.config import Config
from groundstation.config.flight import ClearanceAction, ContactAction, FallbackMode, TakeoffMethod
from groundstation.config.sections import SpeedSource
from groundstation.core.safety import (
    FailsafeKind,
    LyapunovMonitor,
    SafetyInputs,
    SafetyLimits,
    detect_failsafes,
)
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.flight.excitation import Excitation
from groundstation.flight.fsm import AIRBORNE, FlightState, Fsm
from groundstation.flight.operator import (
    Disengage,
    Engage,
    Excite,
    LandNow,
    NewSetpoints,
    RunAction,
    StartArming,
    TakeOff,
    decide,
)
from groundstation.flight.policy import FAULTS, Reaction, phase_of, reaction
from groundstation.flight.records import Setpoints
from groundstation.flight.requests import Request, RequestResult
from groundstation.flight.types import (
    Action,
    ActionKind,
    CommandMode,
    FailsafeEvent,
    Observations,
    Pending,
)

TAKEOFF_REACHED = 0.95
"""the take-off is done at this fraction of its target height"""

PX4_MODE_ALIASES: dict[FlightMode, frozenset[FlightMode]] = {
    FlightMode.GUIDED: frozenset({FlightMode.HOLD, FlightMode.TAKEOFF}),
    FlightMode.GUIDED_NOGPS: frozenset({FlightMode.OFFBOARD}),
}
"""PX4's modes for the roles the supervisor names ArduPilot's way: the vehicle's own guidance
(GUIDED: PX4's Takeoff, then Hold) and ours (GUIDED_NOGPS: Offboard attitude). The PX4 driver
switches to these for the role (drivers/px4/commands.py); they are not the pilot's."""


@dataclass
class Supervisor:
    cfg: Config
    fsm: Fsm
    setpoints: Setpoints = Setpoints(0.0, 0.0, 1.0, 0.0)
    failsafes: list[FailsafeEvent] = field(default_factory=list)
    prearm_reasons: tuple[str, ...] = ()
    expected_mode: FlightMode | None = None
    pending: list[Pending] = field(default_factory=list)
    engaged_at_s: float | None = None
    lyap: LyapunovMonitor | None = None
    _arm_deadline: float | None = None
    _arm_next_try: float = 0.0
    _land_after_link: bool = False
    _pilot: bool = False
    _mode_confirmed: bool = False
    _mode_requested_s: float = 0.0
    _takeoff_height: float = 0.0
    _preflight_bad_since: float | None = None
    _gate_fault: bool = False
    _contact_climb_since: float | None = None
    _alarms: set[FailsafeKind] = field(default_factory=set)
    flow_only_since_s: float | None = None
    """when following went on on flow alone after a velocity loss (None: on the velocity)"""
    excitation: Excitation = field(init=False)
    """the latency excitation in HOVER (RequestKind.EXCITE)"""

    mode_aliases: dict[FlightMode, frozenset[FlightMode]] = field(default_factory=dict)
    """modes that show an expected mode's role (PX4_MODE_ALIASES with PX4; none with ArduPilot)"""

    _outbox: list[Action] = field(default_factory=list)

    def __post_init__(self) -> None:
        c = self.cfg.control
        self.setpoints = Setpoints(c.kp, c.kd, c.omega_star, c.v_star_mps)
        self.excitation = Excitation(self.cfg.flight.excitation())

    def take_actions(self) -> list[Action]:
        """The link actions decided since the last call, in order, for the loop to run (results come
        back through :meth:`on_result`)."""
        out, self._outbox = self._outbox, []
        return out

    # --- operator requests ------------------------------------------------------------------------

    def request(self, req: Request, obs: Observations) -> RequestResult:
        """Decide (:func:`~groundstation.flight.operator.decide`), then carry out the effect."""
        d = decide(req, self.fsm.state, obs, self.setpoints, self.cfg)
        t = obs.t_s
        e = d.effect
        if isinstance(e, LandNow):
            self._fallback(t, FallbackMode.LAND, e.reason, FlightState.LANDING)
        elif isinstance(e, RunAction):
            self._do(t, e.action)
        elif isinstance(e, StartArming):
            self._arm_deadline = t + self.cfg.flight.arm_timeout_s
            self._arm_next_try = t
            self._set_mode(t, e.mode, "arming")
        elif isinstance(e, TakeOff):
            self._takeoff_height = e.height_m
            if e.guided:
                self._do(t, Action(ActionKind.TAKEOFF, value=e.height_m, reason="operator take-off"))
            self.fsm.go(t, FlightState.TAKEOFF,
                        f"take-off to {e.height_m:.2f} m ({self.cfg.flight.takeoff_method.value})")
        elif isinstance(e, Engage):
            self._engage(t, e.reason)
        elif isinstance(e, Disengage):
            self.engaged_at_s = None
            self.fsm.go(t, FlightState.HOVER, "operator disengage: holding level")
        elif isinstance(e, NewSetpoints):
            self.setpoints = e.setpoints
            self._reset_lyapunov(t)
        elif isinstance(e, Excite):
            if self.expected_mode is FlightMode.GUIDED:  # the vehicle's own hold: ours from now on
                self._set_mode(t, FlightMode.GUIDED_NOGPS, "latency excitation")
            self.excitation.start(t)
        return d.result

    # --- the periodic step ------------------------------------------------------------------------

    def step(self, obs: Observations) -> CommandMode:
        t = obs.t_s
        s = self.fsm.state
        st = obs.status
        fs = self.cfg.failsafe
        link_up = obs.message_age_s <= fs.link_lost_s and st is not None
        # the latency excitation runs in HOVER only: whatever leaves HOVER ends it
        exciting = self.excitation.update(t, obs.latency_measured_at_s, s is FlightState.HOVER, s.value)

        if s is FlightState.DISCONNECTED:
            if link_up:
                self.fsm.go(t, FlightState.CONNECTED, "autopilot heartbeat received")
            return CommandMode.NONE
        if not link_up:
            if s in AIRBORNE or (s is FlightState.ABORTED and not (self._land_after_link or self._pilot)):
                # whatever we last sent may not have arrived: the vehicle's own GUID_TIMEOUT hold
                # is in charge until the link returns, then LAND
                self._failsafe(t, FailsafeKind.LINK_LOST, Reaction.STOP.value,
                               f"nothing from the vehicle for {obs.message_age_s:.1f} s")
                self._land_after_link = True
                self.fsm.go(t, FlightState.ABORTED, "link lost")
            elif s in (FlightState.CONNECTED, FlightState.READY):
                self.fsm.go(t, FlightState.DISCONNECTED, "link lost")
            return CommandMode.NONE
        assert st is not None
        if self._land_after_link:
            self._land_after_link = False
            self._fallback(t, FallbackMode.LAND, "link back after a loss", FlightState.LANDING)
            return CommandMode.NONE

        # the pilot's switch always wins; a mode change that comes with the disarm is the landing's
        # end (PX4 goes from Land to Hold as it disarms), handled below
        if st.armed and self._pilot_override(st, t) and s in AIRBORNE | {FlightState.ARMED}:
            self._pilot = True
            self._failsafe(t, FailsafeKind.PILOT_OVERRIDE, "stop commanding",
                           f"vehicle switched to {st.mode.value}, expected "
                           f"{self.expected_mode.value if self.expected_mode else '-'}")
            self.expected_mode = None
            self.engaged_at_s = None
            self.fsm.go(t, FlightState.ABORTED, f"pilot took over ({st.mode.value})")
            return CommandMode.NONE

        if not st.armed and s in AIRBORNE | {FlightState.ARMED, FlightState.ABORTED}:
            self.engaged_at_s = None
            self.fsm.go(t, FlightState.DISARMED,
                        "vehicle disarmed" + (" after landing" if s is FlightState.LANDING else ""))
            return CommandMode.NONE

        if s is FlightState.CONNECTED:
            if obs.preflight_ok:
                self.fsm.go(t, FlightState.READY, "pre-flight checks passed")
            return CommandMode.NONE
        if s is FlightState.READY:
            self._preflight_bad_since = None if obs.preflight_ok else (self._preflight_bad_since or t)
            if not obs.preflight_ok and t - (self._preflight_bad_since or t) >= 3.0:
                # sustained, not a momentary dip in a measured rate
                self.fsm.go(t, FlightState.CONNECTED, "pre-flight checks no longer pass")
            elif st.armed:
                self._arm_deadline = None
                self.fsm.go(t, FlightState.ARMED, "vehicle armed")
            elif self._arm_deadline is not None:
                if t > self._arm_deadline:
                    self._arm_deadline = None
                    why = "; ".join(self.prearm_reasons[-3:]) or "the vehicle gave no reason"
                    self._failsafe(t, FailsafeKind.VEHICLE_DISARMED, "gave up arming",
                                   f"arm: not armed after {self.cfg.flight.arm_timeout_s:g} s ({why})")
                elif t >= self._arm_next_try and not self._has_pending(ActionKind.ARM):
                    self._arm_next_try = t + self.cfg.flight.arm_retry_s
                    self._do(t, Action(ActionKind.ARM, reason="arm"))
            return CommandMode.NONE
        if s is FlightState.DISARMED:
            if obs.preflight_ok and not self._pilot:
                self.fsm.go(t, FlightState.READY, "disarmed; pre-flight checks pass")
            return CommandMode.NONE
        if s is FlightState.ARMED:
            return CommandMode.NONE
        if s is FlightState.ABORTED:
            return CommandMode.NONE

        # airborne: the failsafe matrix (policy.py), then each state's own rules
        found = dict(detect_failsafes(self._safety_inputs(obs), self._limits()))
        if FailsafeKind.HEARTBEAT_STALE in found:  # in every airborne state: an alarm only
            self._alarm(t, FailsafeKind.HEARTBEAT_STALE, found[FailsafeKind.HEARTBEAT_STALE])
        if obs.velocity_integrity is not None:  # reported only (issue 13): the flight goes on
            found[FailsafeKind.VELOCITY_SOURCE] = obs.velocity_integrity
            self._alarm(t, FailsafeKind.VELOCITY_SOURCE, obs.velocity_integrity)
        if self.flow_only_since_s is not None and FailsafeKind.VELOCITY_LOST not in found:
            self.failsafes.append(FailsafeEvent(
                t, FailsafeKind.VELOCITY_LOST, "following on the velocity again",
                f"velocity back after {t - self.flow_only_since_s:.1f} s on flow alone", alarm=True))
            self.flow_only_since_s = None
        acted = self._apply_matrix(t, s, found)
        if acted is not None:
            return acted
        if s is FlightState.LANDING:
            return CommandMode.NONE
        if s is FlightState.TAKEOFF:
            return self._takeoff(obs)
        contact = self._contact(obs)
        if contact is not None:
            return contact
        video = found.get(FailsafeKind.VIDEO_STALE) or found.get(FailsafeKind.FLOW_QUALITY)
        if s is FlightState.FOLLOWING:
            if self._follow_mode() is CommandMode.FOLLOW_FLOW:
                return CommandMode.FOLLOW_FLOW  # d is not known: no clearance or Lyapunov check
            kind = next((k for k in (FailsafeKind.CLEARANCE_LOW, FailsafeKind.LYAPUNOV_RISING)
                         if k in found), None)
            if kind is not None:
                danger = found[kind]
                if fs.clearance_action is ClearanceAction.CLIMB:
                    self._failsafe(t, kind, f"climb at {fs.climb_rate_mps:g} m/s", danger)
                    self.fsm.go(t, FlightState.CLIMB, danger)
                    return CommandMode.CLIMB
                self._failsafe(t, kind, self._fallback_name(), danger)
                self._fallback(t, fs.fallback_mode, danger)
                return CommandMode.NONE
            self._track_lyapunov(obs)
            return CommandMode.FOLLOW
        if s is FlightState.HOLD:
            if not video:
                engaged = self.engaged_at_s is not None
                self.fsm.go(t, FlightState.FOLLOWING if engaged else FlightState.HOVER, "flow back")
                return self._follow_mode() if self.engaged_at_s is not None else self._hover_mode()
            if self.fsm.time_in_state(t) >= fs.hold_s:
                self._fallback(t, fs.fallback_mode, f"video/flow not back after {fs.hold_s:g} s")
                return CommandMode.NONE
            return self._hold_mode()
        if s is FlightState.CLIMB:
            clear = obs.clearance_m is not None and obs.clearance_m >= 1.5 * fs.d_min_m
            if clear and self.fsm.time_in_state(t) >= 1.0:
                self._reset_lyapunov(t)
                self.fsm.go(t, FlightState.FOLLOWING, "clearance recovered")
                return self._follow_mode()
            if self.fsm.time_in_state(t) > 6.0:
                self._fallback(t, fs.fallback_mode, "climb did not recover the clearance")
                return CommandMode.NONE
            return CommandMode.CLIMB
        if s is FlightState.HOVER:
            return CommandMode.EXCITE if exciting else self._hover_mode()
        return CommandMode.NONE

    def _apply_matrix(self, t: float, s: FlightState, found: dict[FailsafeKind, str]) -> CommandMode | None:
        """Carry out the matrix's reaction to the first fault that holds (link loss is handled
        before, with the link's state); None when the state's own rules decide."""
        phase = phase_of(s, self.cfg.flight.takeoff_method)
        if phase is None:
            return None
        self._alarms &= set(found)  # an alarm is raised again once its fault has cleared
        for kind in FAULTS[1:]:
            why = found.get(kind)
            if why is None:
                continue
            r = reaction(phase, kind)
            if r is Reaction.IGNORE:
                continue
            if r is Reaction.ALARM:
                self._alarm(t, kind, why)
                continue
            if r is Reaction.FLOW_ONLY:
                fs = self.cfg.failsafe
                if self.flow_only_since_s is None:  # the flight goes on (a plan too): an alarm
                    self.flow_only_since_s = t
                    self.failsafes.append(FailsafeEvent(t, kind, Reaction.FLOW_ONLY.value.replace(
                        "flow_only_s", f"{fs.flow_only_s:g} s"), why, alarm=True))
                elif t - self.flow_only_since_s >= fs.flow_only_s:
                    self._failsafe(t, kind, "LAND", f"{why}; followed on flow alone for "
                                   f"{t - self.flow_only_since_s:.1f} s")
                    self._fallback(t, FallbackMode.LAND, f"{kind.value} in {phase.value}")
                    return CommandMode.NONE
                continue  # the follow's own rules, on flow alone
            if r is Reaction.HOLD:
                if s is FlightState.HOLD:
                    return None  # the hold's own clock decides (hold_s)
                self._failsafe(t, kind, f"hold level {self.cfg.failsafe.hold_s:g} s, then "
                               f"{self._fallback_name()}", why)
                self.fsm.go(t, FlightState.HOLD, why)
                return self._hold_mode()
            mode = FallbackMode.LAND if r is Reaction.LAND else self.cfg.failsafe.fallback_mode
            self._failsafe(t, kind, mode.value.upper(), why)
            self._fallback(t, mode, f"{kind.value} in {phase.value}")
            return CommandMode.NONE
        return None

    # --- results of link actions ------------------------------------------------------------------

    def on_result(self, t_s: float, action: Action, accepted: bool, reasons: tuple[str, ...]) -> None:
        self.pending = [p for p in self.pending if p.action is not action]
        if action.kind is ActionKind.ARM and not accepted:
            self.prearm_reasons = tuple(reasons) or ("arming refused",)
        if action.kind is ActionKind.ARM and accepted:
            self.prearm_reasons = ()
        if action.kind is ActionKind.SET_MODE and not accepted and action.mode is self.expected_mode:
            self.expected_mode = None
            self.fsm.go(
                t_s, FlightState.ABORTED, f"vehicle refused mode {action.mode.value if action.mode else ''}"
            )
        if action.kind is ActionKind.TAKEOFF and not accepted:
            self._fallback(t_s, FallbackMode.LAND, "take-off refused: " + "; ".join(reasons))

    # --- helpers ----------------------------------------------------------------------------------

    def _takeoff(self, obs: Observations) -> CommandMode:
        t = obs.t_s
        h = self._takeoff_height or self.cfg.flight.takeoff_height_m
        if obs.height_m is not None and obs.height_m >= TAKEOFF_REACHED * h:
            self.fsm.go(t, FlightState.HOVER, f"reached {obs.height_m:.2f} m")
            return self._hover_mode()
        if self.fsm.time_in_state(t) > self.cfg.flight.takeoff_timeout_s:
            self._fallback(t, FallbackMode.LAND, takeoff_timeout_reason(
                obs.height_m, h, self.cfg.flight.takeoff_timeout_s))
            return CommandMode.NONE
        return (
            CommandMode.RAMP
            if self.cfg.flight.takeoff_method is TakeoffMethod.THRUST_RAMP
            else CommandMode.NONE
        )

    def _hover_mode(self) -> CommandMode:
        """After a GUIDED take-off the vehicle holds itself; otherwise our level hold."""
        return CommandMode.NONE if self.expected_mode is FlightMode.GUIDED else CommandMode.HOLD_LEVEL

    def _hold_mode(self) -> CommandMode:
        """The video failsafe's hold: level at hover thrust (the vehicle's own hold while it is
        still in GUIDED after its take-off)."""
        return CommandMode.HOLD_LEVEL if self.engaged_at_s is not None else self._hover_mode()

    def _engage(self, t: float, reason: str) -> None:
        self.engaged_at_s = t
        self._reset_lyapunov(t)
        self._set_mode(t, FlightMode.GUIDED_NOGPS, "terrain following")
        self.fsm.go(t, FlightState.FOLLOWING, reason)

    def _reset_lyapunov(self, t: float) -> None:
        scale = max(self.setpoints.kp * abs(self.setpoints.v_star_mps), 1e-9)
        self.lyap = LyapunovMonitor(t, self.cfg.failsafe.lyapunov_grace_s, scale)

    def _track_lyapunov(self, obs: Observations) -> None:
        if self.lyap is not None and obs.lyapunov is not None:
            self.lyap, _ = self.lyap.update(obs.t_s, obs.lyapunov)

    def _safety_inputs(self, obs: Observations) -> SafetyInputs:
        excess = None
        if self.fsm.state is FlightState.FOLLOWING and self.lyap is not None and obs.lyapunov is not None:
            _, excess = self.lyap.update(obs.t_s, obs.lyapunov)
        flow_age = obs.valid_flow_age_s
        if self.fsm.state is FlightState.HOVER:  # the take-off's flow (camera near the ground) is no
            flow_age = min(flow_age, self.fsm.time_in_state(obs.t_s))  # test: counted from HOVER on
        return SafetyInputs(
            obs.t_s,
            obs.frame_age_s,
            flow_age,
            obs.telemetry_age_s,
            obs.message_age_s,
            obs.clearance_m if self.fsm.state is FlightState.FOLLOWING else None,
            excess,
            obs.heartbeat_age_s,
            obs.velocity_age_s if self.cfg.control.speed_source is SpeedSource.VELOCITY else 0.0,
        )

    def _limits(self) -> SafetyLimits:
        f = self.cfg.failsafe
        return SafetyLimits(
            f.video_stale_s, f.telemetry_stale_s, f.link_lost_s, f.d_min_m, f.lyapunov_rise_tol,
            f.heartbeat_stale_s, f.velocity_lost_s,
        )

    def _follow_mode(self) -> CommandMode:
        """Law (11) on the velocity, or on flow alone (no velocity source, or it was lost)."""
        if self.cfg.control.speed_source is SpeedSource.NONE or self.flow_only_since_s is not None:
            return CommandMode.FOLLOW_FLOW
        return CommandMode.FOLLOW

    def _pilot_override(self, st: VehicleStatus, t: float) -> bool:
        """A mode we did not ask for, once our own last mode change has shown in the heartbeat."""
        if self.expected_mode is None:
            return False
        if st.mode is self.expected_mode or st.mode in self.mode_aliases.get(self.expected_mode,
                                                                              frozenset()):
            self._mode_confirmed = True
            return False
        if not self._mode_confirmed:
            # our change is still on its way (ACK, then the next heartbeat): not the pilot yet
            if t - self._mode_requested_s > 3.0 and not self._has_pending(ActionKind.SET_MODE):
                return True
            return False
        return True

    def _has_pending(self, kind: ActionKind) -> bool:
        return any(p.action.kind is kind for p in self.pending)

    def _do(self, t: float, action: Action) -> None:
        self.pending.append(Pending(action, t))
        self._outbox.append(action)

    def _set_mode(self, t: float, mode: FlightMode, reason: str) -> None:
        self.expected_mode = mode
        self._mode_confirmed = False
        self._mode_requested_s = t
        self._do(t, Action(ActionKind.SET_MODE, mode=mode, reason=reason))

    def _fallback_name(self) -> str:
        return self.cfg.failsafe.fallback_mode.value.upper()

    def _fallback(self, t: float, mode: FallbackMode, reason: str, state: FlightState | None = None) -> None:
        self.engaged_at_s = None
        fm = FlightMode.LAND if mode is FallbackMode.LAND else FlightMode.ALT_HOLD
        self._set_mode(t, fm, reason)
        target = state or (FlightState.LANDING if fm is FlightMode.LAND else FlightState.ABORTED)
        self.fsm.go(t, target, f"{reason}: vehicle to {fm.value}")

    def _contact(self, obs: Observations) -> CommandMode | None:
        """Ground contact in FOLLOWING, HOVER, HOLD or CLIMB: the failsafe once, then
        ``failsafe.contact_action``: climb straight up for ``contact_climb_s`` then hover level (LAND
        if still on the ground), or LAND at once. The command mode when it takes the step, else None.
        """
        t, fs, v = obs.t_s, self.cfg.failsafe, obs.contact
        if self._contact_climb_since is not None:
            if self.fsm.state is not FlightState.CLIMB:
                self._contact_climb_since = None
            elif t - self._contact_climb_since < fs.contact_climb_s:
                return CommandMode.CLIMB_LEVEL
            else:
                self._contact_climb_since = None
                if v is not None and v.suspected:
                    self._fallback(t, FallbackMode.LAND, "still on the ground after the contact climb: "
                                   + v.reason, FlightState.LANDING)
                    return CommandMode.NONE
                self.fsm.go(t, FlightState.HOVER,
                            f"climbed {fs.contact_climb_s:g} s off the ground contact: holding level")
                return CommandMode.HOLD_LEVEL
        if v is None or not v.contact or self.fsm.state not in (
                FlightState.FOLLOWING, FlightState.HOVER, FlightState.HOLD, FlightState.CLIMB):
            return None
        if fs.contact_action is ContactAction.LAND:
            self._failsafe(t, FailsafeKind.CONTACT, "LAND (the autopilot levels, lands, disarms)", v.reason)
            self._fallback(t, FallbackMode.LAND, "ground contact", FlightState.LANDING)
            return CommandMode.NONE
        self._failsafe(t, FailsafeKind.CONTACT,
                       f"climb at {fs.climb_rate_mps:g} m/s for {fs.contact_climb_s:g} s, then hover",
                       v.reason)
        self._contact_climb_since = t
        self.engaged_at_s = None
        self.fsm.go(t, FlightState.CLIMB, "ground contact: " + v.reason)
        return CommandMode.CLIMB_LEVEL

    def on_gate_violation(self, t: float, violations: tuple[str, ...]) -> None:
        """The driver's output gate replaced a target by the safe hold: a fault, recorded once per
        run of consecutive violations (the next target that passes ends the run)."""
        if not violations:
            self._gate_fault = False
            return
        if self._gate_fault:
            return
        self._gate_fault = True
        self._failsafe(t, FailsafeKind.OUTPUT_GATE, "safe hold sent (level, hover thrust)",
                       "target failed the output gate: " + ", ".join(violations))

    def _alarm(self, t: float, kind: FailsafeKind, reason: str) -> None:
        """A fault the matrix only reports (no command): one event per episode."""
        if kind not in self._alarms:
            self._alarms.add(kind)
            self.failsafes.append(FailsafeEvent(t, kind, Reaction.ALARM.value, reason, alarm=True))

    def _failsafe(self, t: float, kind: FailsafeKind, action: str, reason: str) -> None:
        self.failsafes.append(FailsafeEvent(t, kind, action, reason))


def takeoff_timeout_reason(height_m: float | None, target_m: float, timeout_s: float) -> str:
    """The take-off timeout in words: "take-off: reached 0.96 m of 1.00 m in 30 s"."""
    got = "no height known" if height_m is None else f"reached {height_m:.2f} m"
    need = TAKEOFF_REACHED * target_m
    return f"take-off: {got} of {target_m:.2f} m in {timeout_s:g} s (needs {need:.2f} m)"
