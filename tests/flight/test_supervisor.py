"""The flight state machine on synthetic observations: requests, failsafes, the pilot's switch."""

import dataclasses

import pytest

from groundstation.config import load_config
from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.flight.fsm import FlightState, Fsm
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.supervisor import PX4_MODE_ALIASES, Supervisor
from groundstation.flight.types import ActionKind, CommandMode, Observations


class Vehicle:
    """Executes the supervisor's actions like an obliging autopilot (mode and armed state)."""

    def __init__(self):
        self.mode = FlightMode.STABILIZE
        self.armed = False
        self.actions = []
        self.sup = None
        self.refuse_arm = 0

    def settle(self, t):
        self.actions += self.sup.take_actions()
        while self.actions:
            a = self.actions.pop(0)
            ok, reasons = True, ()
            if a.kind is ActionKind.SET_MODE:
                self.mode = a.mode
            elif a.kind is ActionKind.ARM:
                if self.refuse_arm:
                    self.refuse_arm -= 1
                    ok, reasons = False, ("PreArm: EKF attitude is bad",)
                else:
                    self.armed = True
            elif a.kind is ActionKind.DISARM:
                self.armed = False
            self.sup.on_result(t, a, ok, reasons)

    def status(self, t):
        return VehicleStatus(t, self.mode, self.armed, 0, 3)


def obs(veh, t, **kw):
    base = dict(
        t_s=t,
        status=veh.status(t),
        heartbeat_age_s=0.2,
        message_age_s=0.02,
        telemetry_age_s=0.05,
        frame_age_s=0.04,
        valid_flow_age_s=0.04,
        height_m=0.0,
        clearance_m=1.0,
        lyapunov=0.0,
        preflight_ok=True,
        flow_valid_for_s=5.0,
        estimate_valid=True,
    )
    base.update(kw)
    return Observations(**base)


@pytest.fixture
def rig():
    cfg = load_config()
    fsm = Fsm(0.0)
    veh = Vehicle()
    sup = Supervisor(cfg, fsm)
    veh.sup = sup
    return cfg, fsm, veh, sup


def fly_to_following(cfg, fsm, veh, sup, guided_mode=FlightMode.GUIDED):
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    assert fsm.state is FlightState.READY
    assert sup.request(Request(RequestKind.ARM), obs(veh, t)).accepted
    for _ in range(5):
        sup.step(obs(veh, t))
        veh.settle(t)
        t += 0.1
    assert fsm.state is FlightState.ARMED and veh.mode is guided_mode
    assert sup.request(Request(RequestKind.TAKEOFF), obs(veh, t)).accepted
    veh.settle(t)
    sup.step(obs(veh, t, height_m=0.5))
    assert fsm.state is FlightState.TAKEOFF
    t += 0.1
    assert sup.step(obs(veh, t, height_m=1.0)) is CommandMode.NONE
    assert fsm.state is FlightState.HOVER
    assert sup.request(Request(RequestKind.ENGAGE), obs(veh, t, height_m=1.0)).accepted
    veh.settle(t)
    t += 0.04
    assert sup.step(obs(veh, t, height_m=1.0)) is CommandMode.FOLLOW
    return t


def test_nominal_sequence_and_landing(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    assert veh.mode is FlightMode.GUIDED_NOGPS
    assert sup.request(Request(RequestKind.LAND), obs(veh, t)).accepted
    veh.settle(t)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND
    veh.armed = False
    sup.step(obs(veh, t + 5))
    assert fsm.state is FlightState.DISARMED
    names = [tr.new for tr in fsm.transitions]
    assert names[:8] == [
        FlightState.CONNECTED,
        FlightState.READY,
        FlightState.ARMED,
        FlightState.TAKEOFF,
        FlightState.HOVER,
        FlightState.FOLLOWING,
        FlightState.LANDING,
        FlightState.DISARMED,
    ]
    assert all(tr.reason for tr in fsm.transitions)


def test_arming_retries_and_reports_prearm_reasons(rig):
    cfg, fsm, veh, sup = rig
    veh.refuse_arm = 2
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    sup.request(Request(RequestKind.ARM), obs(veh, t))
    while fsm.state is not FlightState.ARMED and t < 20:
        sup.step(obs(veh, t))
        veh.settle(t)
        if veh.refuse_arm == 1 and not veh.armed:
            assert "EKF attitude is bad" in sup.prearm_reasons[0]
        t += 0.1
    assert fsm.state is FlightState.ARMED and t > 2 * cfg.flight.arm_retry_s


def test_pilot_mode_switch_stops_commanding_at_once(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    veh.mode = FlightMode.ALT_HOLD  # the RC switch
    assert sup.step(obs(veh, t + 0.04)) is CommandMode.NONE
    assert fsm.state is FlightState.ABORTED
    assert sup.failsafes[-1].kind is FailsafeKind.PILOT_OVERRIDE
    # and nothing is commanded afterwards, no automatic mode change back
    for k in range(10):
        assert sup.step(obs(veh, t + 0.1 * k)) is CommandMode.NONE
    assert not any(a.kind is ActionKind.SET_MODE for a in sup.take_actions())


def test_video_loss_holds_then_lands(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    stale = cfg.failsafe.video_stale_s
    assert (
        sup.step(obs(veh, t, frame_age_s=stale + 0.01, valid_flow_age_s=stale + 0.01))
        is CommandMode.HOLD_LEVEL
    )
    assert fsm.state is FlightState.HOLD
    assert sup.failsafes[-1].kind is FailsafeKind.VIDEO_STALE
    # video back within the hold time: resume following
    assert sup.step(obs(veh, t + 0.2)) is CommandMode.FOLLOW
    assert fsm.state is FlightState.FOLLOWING
    # lost for longer than hold_s: LAND
    t2 = t + 1.0
    sup.step(obs(veh, t2, frame_age_s=0.5, valid_flow_age_s=0.5))
    assert (
        sup.step(obs(veh, t2 + cfg.failsafe.hold_s + 0.01, frame_age_s=1.1, valid_flow_age_s=1.1))
        is CommandMode.NONE
    )
    veh.settle(t2 + 0.6)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND


def test_low_clearance_climbs_then_resumes(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    assert sup.step(obs(veh, t, clearance_m=cfg.failsafe.d_min_m * 0.5)) is CommandMode.CLIMB
    assert fsm.state is FlightState.CLIMB
    assert sup.step(obs(veh, t + 0.5, clearance_m=cfg.failsafe.d_min_m * 0.8)) is CommandMode.CLIMB
    assert sup.step(obs(veh, t + 1.5, clearance_m=cfg.failsafe.d_min_m * 2)) is CommandMode.FOLLOW


def test_lyapunov_rise_triggers_failsafe_after_grace(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    scale = sup.setpoints.kp * sup.setpoints.v_star_mps
    grace = cfg.failsafe.lyapunov_grace_s
    for k in range(int(grace / 0.1) + 5):
        assert sup.step(obs(veh, t + 0.1 * k, lyapunov=0.01)) is CommandMode.FOLLOW
    t += grace + 1
    mode = sup.step(obs(veh, t, lyapunov=0.01 + scale * (cfg.failsafe.lyapunov_rise_tol + 0.1)))
    assert mode is CommandMode.CLIMB and sup.failsafes[-1].kind is FailsafeKind.LYAPUNOV_RISING


def test_link_loss_aborts_and_lands_when_back(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    lost = cfg.failsafe.link_lost_s + 0.1
    assert sup.step(obs(veh, t, message_age_s=lost, heartbeat_age_s=lost)) is CommandMode.NONE
    assert fsm.state is FlightState.ABORTED and sup.failsafes[-1].kind is FailsafeKind.LINK_LOST
    sup.step(obs(veh, t + 3))
    veh.settle(t + 3)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND


def test_link_alive_on_any_message_while_heartbeats_are_lost(rig):
    """Two heartbeats lost in a row (20 % loss: 4 % of the seconds) with the streams arriving: the
    link is up; the heartbeat's age alone ends nothing."""
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    old_hb = cfg.failsafe.link_lost_s + 0.5
    assert sup.step(obs(veh, t, heartbeat_age_s=old_hb)) is CommandMode.FOLLOW
    assert fsm.state is FlightState.FOLLOWING
    assert not [f for f in sup.failsafes if f.kind is FailsafeKind.LINK_LOST]
    # beyond heartbeat_stale_s (3 s): an alarm, once (the mode is not seen), the follow goes on
    n = len(sup.failsafes)
    for k in range(3):
        stale = cfg.failsafe.heartbeat_stale_s + 0.1 * (k + 1)
        assert sup.step(obs(veh, t + 0.05 * k, heartbeat_age_s=stale)) is CommandMode.FOLLOW
    new = sup.failsafes[n:]
    assert [(f.kind, f.alarm) for f in new] == [(FailsafeKind.HEARTBEAT_STALE, True)], new
    # nothing valid for link_lost_s, though the last heartbeat is recent: lost
    assert sup.step(obs(veh, t + 0.1, message_age_s=cfg.failsafe.link_lost_s + 0.05,
                        heartbeat_age_s=0.5)) is CommandMode.NONE
    assert sup.failsafes[-1].kind is FailsafeKind.LINK_LOST and "nothing from the vehicle" in \
        sup.failsafes[-1].reason


def test_gains_outside_region_refused_with_reason(rig):
    cfg, fsm, veh, sup = rig
    o = obs(veh, 0.0)
    r = sup.request(Request(RequestKind.SET_GAINS, {"kp": 2.0, "kd": 0.001}), o)
    assert not r.accepted and "lower bound" in r.reason and "(23)" in r.reason
    r = sup.request(Request(RequestKind.SET_GAINS, {"kp": 1.0, "kd": 5.0}), o)
    assert not r.accepted and "upper bound" in r.reason
    r = sup.request(Request(RequestKind.SET_GAINS, {"kp": 2.0, "kd": 0.001}, override=True), o)
    assert r.accepted and sup.setpoints.kd == 0.001
    r = sup.request(Request(RequestKind.SET_SETPOINTS, {"omega_star": -1.0}), o)
    assert not r.accepted and "omega_star" in r.reason


def test_engage_refused_outside_region(rig):
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    sup.request(Request(RequestKind.DISENGAGE), obs(veh, t))
    assert fsm.state is FlightState.HOVER
    sup.setpoints = dataclasses.replace(sup.setpoints, kd=0.0001)  # e.g. from a config outside the region
    r = sup.request(Request(RequestKind.ENGAGE), obs(veh, t))
    assert not r.accepted and "refused" in r.reason
    assert sup.request(Request(RequestKind.ENGAGE, override=True), obs(veh, t)).accepted


def test_arm_refused_before_ready(rig):
    cfg, fsm, veh, sup = rig
    sup.step(obs(veh, 0.0, preflight_ok=False))
    sup.step(obs(veh, 0.1, preflight_ok=False))
    assert fsm.state is FlightState.CONNECTED
    r = sup.request(Request(RequestKind.ARM), obs(veh, 0.2, preflight_ok=False))
    assert not r.accepted and "pre-flight" in r.reason


def test_velocity_source_disagreement_is_an_alarm_not_a_failsafe(rig):
    """Issue 13 §1: the velocity failing its check against the position raises one alarm event
    per episode while following; the flight goes on (no command change)."""
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)
    why = "position and velocity disagree: NIS 80.0 > gate 21.1"
    for k in range(5):
        assert sup.step(obs(veh, t + 0.1 * k, velocity_integrity=why)) is CommandMode.FOLLOW
    alarms = [f for f in sup.failsafes if f.kind is FailsafeKind.VELOCITY_SOURCE]
    assert len(alarms) == 1 and alarms[0].alarm and alarms[0].reason == why
    assert fsm.state is FlightState.FOLLOWING
    assert sup.step(obs(veh, t + 1.0)) is CommandMode.FOLLOW  # cleared
    assert sup.step(obs(veh, t + 1.1, velocity_integrity=why)) is CommandMode.FOLLOW
    assert len([f for f in sup.failsafes if f.kind is FailsafeKind.VELOCITY_SOURCE]) == 2
    assert all(f.alarm for f in sup.failsafes)


def test_takeoff_timeout_says_the_height_reached_of_the_target(rig):
    """Issue 14 §3: the reason of a timeout is the numbers, not "timed out"."""
    cfg, fsm, veh, sup = rig
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    sup.request(Request(RequestKind.ARM), obs(veh, t))
    for _ in range(5):
        sup.step(obs(veh, t))
        veh.settle(t)
        t += 0.1
    assert sup.request(Request(RequestKind.TAKEOFF), obs(veh, t)).accepted
    veh.settle(t)
    t_end = t + cfg.flight.takeoff_timeout_s + 1.0
    while fsm.state is FlightState.TAKEOFF and t < t_end:
        sup.step(obs(veh, t, height_m=0.9))
        t += 0.5
    assert fsm.state is FlightState.LANDING
    limit = f"{cfg.flight.takeoff_timeout_s:g} s"
    assert fsm.transitions[-1].reason.startswith(
        f"take-off: reached 0.90 m of {cfg.flight.takeoff_height_m:.2f} m in {limit}"), fsm.transitions[-1]


def test_arm_give_up_names_the_time_and_no_invented_prearm_failure(rig):
    cfg, fsm, veh, sup = rig
    veh.refuse_arm = 10_000
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    sup.request(Request(RequestKind.ARM), obs(veh, t))
    while not sup.failsafes and t < cfg.flight.arm_timeout_s + 5.0:
        sup.step(obs(veh, t))
        veh.settle(t)
        t += 0.1
    f = sup.failsafes[-1]
    assert f.reason.startswith(f"arm: not armed after {cfg.flight.arm_timeout_s:g} s"), f
    assert "EKF attitude is bad" in f.reason


class Px4Vehicle(Vehicle):
    """Switches to PX4's mode for each role, as drivers/px4/commands.py does (GUIDED: Hold,
    GUIDED_NOGPS: Offboard)."""

    ROLE = {FlightMode.GUIDED: FlightMode.HOLD, FlightMode.GUIDED_NOGPS: FlightMode.OFFBOARD}

    def settle(self, t):
        super().settle(t)
        self.mode = self.ROLE.get(self.mode, self.mode)


def _px4_rig(aliases):
    cfg = load_config()
    fsm = Fsm(0.0)
    veh = Px4Vehicle()
    sup = Supervisor(cfg, fsm, mode_aliases=dict(PX4_MODE_ALIASES) if aliases else {})
    veh.sup = sup
    return cfg, fsm, veh, sup


def test_px4_modes_for_the_roles_are_not_the_pilot_and_land_ends_disarmed_in_hold():
    cfg, fsm, veh, sup = _px4_rig(aliases=True)
    t = fly_to_following(cfg, fsm, veh, sup, guided_mode=FlightMode.HOLD)
    assert veh.mode is FlightMode.OFFBOARD and fsm.state is FlightState.FOLLOWING
    assert sup.request(Request(RequestKind.LAND), obs(veh, t)).accepted
    veh.settle(t)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND
    veh.mode, veh.armed = FlightMode.HOLD, False  # PX4 after touchdown: Hold as it disarms
    sup.step(obs(veh, t + 5))
    assert fsm.state is FlightState.DISARMED
    assert not [f for f in sup.failsafes if f.kind is FailsafeKind.PILOT_OVERRIDE]


def test_px4_hold_without_the_aliases_is_the_pilot():
    cfg, fsm, veh, sup = _px4_rig(aliases=False)
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    assert sup.request(Request(RequestKind.ARM), obs(veh, t)).accepted
    for _ in range(50):  # armed in HOLD, expected GUIDED: the pilot once the grace is over
        sup.step(obs(veh, t))
        veh.settle(t)
        t += 0.1
    assert fsm.state is FlightState.ABORTED
    assert sup.failsafes[-1].kind is FailsafeKind.PILOT_OVERRIDE
