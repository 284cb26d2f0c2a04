"""Take-off and engage readiness (groundstation/flight/readiness.py), pure: every check and its
reason, the flow's valid-run tracking, the estimate's display validity, the supervisor's refusal and
the plan's wait (issue 14 §1, §2)."""

from __future__ import annotations

import dataclasses

import pytest

from groundstation.config import load_config
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.flight.fsm import FlightState
from groundstation.flight.operator import Engage, TakeOff, decide
from groundstation.flight.plan import Plan, PlanStep
from groundstation.flight.readiness import (
    CheckName,
    blocking,
    engage_readiness,
    estimate_validity,
    flow_valid_for_s,
    refusal,
    takeoff_readiness,
    update_flow_streak,
)
from groundstation.flight.records import Setpoints
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.types import ExitReason, Observations

CFG = load_config()
SP = Setpoints(CFG.control.kp, CFG.control.kd, CFG.control.omega_star, CFG.control.v_star_mps)
HOVER, ARMED = FlightState.HOVER, FlightState.ARMED


def good(**kw) -> Observations:
    """Everything ready (hovering at 1 m, flow usable for 5 s); ``kw`` spoils one thing."""
    base = dict(
        t_s=100.0, status=VehicleStatus(100.0, FlightMode.GUIDED, True, 0, 3), heartbeat_age_s=0.3,
        message_age_s=0.02,
        telemetry_age_s=0.05, frame_age_s=0.04, valid_flow_age_s=0.04, height_m=1.0,
        clearance_m=1.0, lyapunov=0.0, preflight_ok=True, flow_valid_for_s=5.0, estimate_valid=True)
    base.update(kw)
    return Observations(**base)


def failing(checks) -> dict[CheckName, str]:
    return {c.name: c.reason for c in blocking(checks)}


def test_all_pass_when_ready():
    eng = engage_readiness(HOVER, good(), SP, CFG)
    tko = takeoff_readiness(ARMED, good(height_m=0.0), CFG)
    assert [c.name for c in eng] == [CheckName.STATE, CheckName.GAINS, CheckName.FLOW, CheckName.ESTIMATE,
                                     CheckName.CLEARANCE, CheckName.LINK, CheckName.TELEMETRY,
                                     CheckName.VIDEO]
    assert all(c.ok for c in eng) and all(c.ok for c in tko)
    assert refusal("engage", eng) is None and refusal("take-off", tko) is None


@pytest.mark.parametrize(("state", "obs", "setpoints", "name", "words"), [
    (FlightState.READY, good(), SP, CheckName.STATE, "READY (take off first)"),
    (FlightState.FOLLOWING, good(), SP, CheckName.STATE, "already following"),
    (HOVER, good(), dataclasses.replace(SP, kd=0.001), CheckName.GAINS, "(23)"),
    (HOVER, good(), dataclasses.replace(SP, kp=-1.0), CheckName.GAINS, "kp"),
    (HOVER, good(flow_valid_for_s=0.33), SP, CheckName.FLOW, "usable for 0.33 s of the 1 s needed"),
    (HOVER, good(valid_flow_age_s=4.07, flow_valid_for_s=0.0), SP, CheckName.FLOW,
     "no usable flow for 4.07 s"),
    (HOVER, good(valid_flow_age_s=1e18, flow_valid_for_s=0.0), SP, CheckName.FLOW, "no usable flow yet"),
    (HOVER, good(estimate_valid=False), SP, CheckName.ESTIMATE, "no valid estimate"),
    (HOVER, good(clearance_m=0.25), SP, CheckName.CLEARANCE, "0.25 m, not above d_min 0.3 m"),
    (HOVER, good(clearance_m=None), SP, CheckName.CLEARANCE, "unknown"),
    (HOVER, good(message_age_s=2.5), SP, CheckName.LINK, "last message 2.50 s ago (limit 2 s)"),
    (HOVER, good(heartbeat_age_s=3.5), SP, CheckName.LINK, "heartbeat 3.50 s ago (limit 3 s: "),
    (HOVER, good(telemetry_age_s=0.62), SP, CheckName.TELEMETRY, "attitude 0.62 s ago (limit 0.5 s)"),
    (HOVER, good(frame_age_s=0.45), SP, CheckName.VIDEO, "last frame 0.45 s ago (limit 0.3 s)"),
])
def test_each_engage_check_refuses_with_its_reason(state, obs, setpoints, name, words):
    checks = engage_readiness(state, obs, setpoints, CFG)
    bad = failing(checks)
    assert name in bad and words in bad[name], bad
    if name is not CheckName.CLEARANCE:  # an invalid estimate also makes the clearance unknown
        assert len(bad) == 1 or name is CheckName.ESTIMATE, bad
    why = refusal("engage", checks)
    assert why is not None and why.startswith("engage refused: ") and f"{name.value}: " in why


def test_flow_valid_for_exactly_the_configured_time_passes():
    need = CFG.flight.engage_flow_valid_s
    assert need == 1.0  # the default of issue 14
    assert CheckName.FLOW not in failing(engage_readiness(HOVER, good(flow_valid_for_s=need), SP, CFG))
    assert CheckName.FLOW in failing(engage_readiness(HOVER, good(flow_valid_for_s=need - 0.01), SP, CFG))
    longer = load_config(None, ["flight.engage_flow_valid_s=3"])
    bad = failing(engage_readiness(HOVER, good(flow_valid_for_s=2.0), SP, longer))
    assert "of the 3 s needed" in bad[CheckName.FLOW]


def test_engage_flow_time_is_a_validated_config_param():
    from groundstation.config.spec import ConfigError

    with pytest.raises(ConfigError, match="engage_flow_valid_s"):
        load_config(None, ["flight.engage_flow_valid_s=-1"])
    with pytest.raises(ConfigError, match="ready_wait_s"):
        load_config(None, ["flight.ready_wait_s=1e9"])


def test_only_the_region_check_is_overridable():
    outside = dataclasses.replace(SP, kd=0.001)
    checks = engage_readiness(HOVER, good(), outside, CFG)
    assert blocking(checks) and not blocking(checks, override=True)
    assert all(c.ok for c in engage_readiness(HOVER, good(), outside, CFG, override=True))
    bad_range = engage_readiness(HOVER, good(), dataclasses.replace(SP, kp=-1.0), CFG)
    assert blocking(bad_range, override=True)  # a gain out of its range is never overridden
    stale = engage_readiness(HOVER, good(frame_age_s=1.0), outside, CFG, override=True)
    assert [c.name for c in blocking(stale, override=True)] == [CheckName.VIDEO]


@pytest.mark.parametrize(("state", "obs", "name", "words"), [
    (FlightState.READY, good(), CheckName.STATE, "READY (arm first)"),
    (ARMED, good(status=VehicleStatus(100.0, FlightMode.GUIDED, False, 0, 3)), CheckName.ARMED,
     "does not report armed"),
    (ARMED, good(heartbeat_age_s=3.5), CheckName.LINK, "heartbeat 3.50 s ago"),
    (ARMED, good(message_age_s=3.0), CheckName.LINK, "last message 3.00 s ago"),
    (ARMED, good(telemetry_age_s=1e18), CheckName.TELEMETRY, "no attitude yet"),
    (ARMED, good(height_m=None), CheckName.HEIGHT, "no height above the start"),
])
def test_each_takeoff_check_refuses_with_its_reason(state, obs, name, words):
    bad = failing(takeoff_readiness(state, obs, CFG))
    assert list(bad) == [name] and words in bad[name], bad


def test_a_pre_flight_check_failing_after_arming_does_not_hold_the_take_off():
    """The flight log's write error (or a rate dip) after arming: the take-off goes on (the
    lockstep disk-full flight sat armed until the vehicle disarmed itself)."""
    assert failing(takeoff_readiness(ARMED, good(preflight_ok=False), CFG)) == {}


def test_flow_run_starts_at_the_first_usable_frame_and_breaks_on_a_gap():
    stale = CFG.failsafe.video_stale_s  # 0.3 s
    since, last = None, -1e18
    for t, usable in ((0.00, False), (0.04, True), (0.08, True), (0.12, False), (0.16, True)):
        since = update_flow_streak(since, t, usable, last, stale)
        last = t if usable else last
    assert since == 0.04  # one unusable frame inside the failsafe's age does not break it
    assert flow_valid_for_s(since, 1.04, 0.04, stale) == pytest.approx(1.0)
    # usable flow older than video_stale_s: the run is over, whatever comes next starts anew
    since = update_flow_streak(since, 0.50, False, last, stale)
    assert since is None and flow_valid_for_s(since, 0.5, 0.34, stale) == 0.0
    since = update_flow_streak(since, 0.54, True, last, stale)
    assert since == 0.54
    # a gap in the frames themselves (a video cut): the next usable frame starts a new run
    assert update_flow_streak(0.54, 1.20, True, 0.58, stale) == 1.20
    # no usable flow now (its age past the limit): 0 even with a run start known
    assert flow_valid_for_s(0.54, 0.9, 0.31, stale) == 0.0


@pytest.mark.parametrize(("state", "obs", "words"), [
    (FlightState.READY, good(), "on the ground"),
    (FlightState.DISARMED, good(), "on the ground"),
    (HOVER, good(status=VehicleStatus(100.0, FlightMode.GUIDED, False, 0, 3)), "on the ground"),
    (HOVER, good(telemetry_age_s=0.8), "no attitude for 0.80 s"),
    (HOVER, good(valid_flow_age_s=2.1), "no usable flow for 2.10 s"),
    (HOVER, good(estimate_valid=False), "estimator not valid"),
])
def test_estimate_is_not_shown_as_valid(state, obs, words):
    ok, why = estimate_validity(state, obs, CFG)
    assert not ok and words in why


def test_estimate_is_valid_airborne_with_flow_and_attitude():
    for state in (FlightState.TAKEOFF, HOVER, FlightState.FOLLOWING, FlightState.LANDING):
        assert estimate_validity(state, good(), CFG) == (True, "valid")


def test_supervisor_decision_refuses_with_the_readiness_reasons():
    d = decide(Request(RequestKind.ENGAGE), HOVER, good(flow_valid_for_s=0.33), SP, CFG)
    assert not d.result.accepted and d.effect is None
    assert d.result.reason == "engage refused: flow: usable for 0.33 s of the 1 s needed"
    assert isinstance(decide(Request(RequestKind.ENGAGE), HOVER, good(), SP, CFG).effect, Engage)
    d = decide(Request(RequestKind.TAKEOFF), ARMED, good(telemetry_age_s=0.9, height_m=None), SP, CFG)
    assert not d.result.accepted
    assert "telemetry: attitude 0.90 s ago" in d.result.reason and "height" in d.result.reason
    assert isinstance(decide(Request(RequestKind.TAKEOFF), ARMED, good(), SP, CFG).effect, TakeOff)


def _plan_to(step: PlanStep, plan: Plan) -> float:
    """Walk a plan to ``step`` with readiness passing; returns the time."""
    ok_t = takeoff_readiness(ARMED, good(), CFG)
    assert plan.step(0.0, FlightState.READY, 0, 0.0).kind is RequestKind.ARM
    t = 0.1
    if step is PlanStep.TAKEOFF_READY:
        return t  # the next step sees ARMED
    assert plan.step(t, ARMED, 0, 0.0, takeoff_ready=ok_t).kind is RequestKind.TAKEOFF
    plan.step(t, HOVER, 0, 0.0)
    assert plan.step_name is PlanStep.SETTLING
    t += CFG.flight.settle_s + 0.1
    # settled: the latency excitation first (issue 13 §6), the engage readiness once it is over
    req = plan.step(t, HOVER, 0, 0.0)
    assert req is not None and req.kind is RequestKind.EXCITE and plan.step_name is PlanStep.EXCITING
    assert plan.step(t, HOVER, 0, 0.0, exciting=True) is None and plan.step_name is PlanStep.EXCITING
    return t


def test_plan_waits_for_engage_readiness_then_engages():
    plan = Plan(CFG.flight)
    t = _plan_to(PlanStep.ENGAGE_READY, plan)
    not_yet = engage_readiness(HOVER, good(flow_valid_for_s=0.2), SP, CFG)
    assert plan.step(t, HOVER, 0, 0.0, engage_ready=not_yet) is None
    assert plan.step_name is PlanStep.ENGAGE_READY and plan.exit_reason is None
    req = plan.step(t + 1.0, HOVER, 0, 0.0, engage_ready=engage_readiness(HOVER, good(), SP, CFG))
    assert req is not None and req.kind is RequestKind.ENGAGE and plan.step_name is PlanStep.FOLLOWING
    plan.on_refused(RequestKind.ENGAGE)  # refused meanwhile: back to waiting
    assert plan.step_name is PlanStep.ENGAGE_READY


def test_plan_gives_up_on_engage_with_the_reasons_and_lands():
    plan = Plan(CFG.flight)
    t = _plan_to(PlanStep.ENGAGE_READY, plan)
    never = engage_readiness(HOVER, good(valid_flow_age_s=4.07, flow_valid_for_s=0.0), SP, CFG)
    assert plan.step(t, HOVER, 0, 0.0, engage_ready=never) is None
    assert plan.step(t + CFG.flight.ready_wait_s - 0.1, HOVER, 0, 0.0, engage_ready=never) is None
    req = plan.step(t + CFG.flight.ready_wait_s + 0.1, HOVER, 0, 0.0, engage_ready=never)
    assert req is not None and req.kind is RequestKind.LAND
    assert plan.exit_reason is ExitReason.NOT_READY
    assert "engage refused: flow: no usable flow for 4.07 s" in plan.detail and "waited 15 s" in plan.detail


def test_plan_gives_up_on_takeoff_and_disarms():
    plan = Plan(CFG.flight)
    t = _plan_to(PlanStep.TAKEOFF_READY, plan)
    bad = takeoff_readiness(ARMED, good(height_m=None), CFG)
    assert plan.step(t, ARMED, 0, 0.0, takeoff_ready=bad) is None
    req = plan.step(t + CFG.flight.ready_wait_s + 0.2, ARMED, 0, 0.0, takeoff_ready=bad)
    assert req is not None and req.kind is RequestKind.DISARM and plan.step_name is PlanStep.DONE
    assert plan.exit_reason is ExitReason.NOT_READY and "height: no height" in plan.detail


def test_a_vehicle_that_disarms_itself_while_the_take_off_waits_is_not_ready_with_the_reason():
    """ArduCopter disarms an armed vehicle left on the ground (DISARM_DELAY, 10 s): the plan says
    what the take-off waited for, not a bare "disarmed" failsafe."""
    plan = Plan(CFG.flight)
    t = _plan_to(PlanStep.TAKEOFF_READY, plan)
    bad = takeoff_readiness(ARMED, good(telemetry_age_s=0.9), CFG)
    assert plan.step(t, ARMED, 0, 0.0, takeoff_ready=bad) is None
    gone = takeoff_readiness(FlightState.DISARMED, good(), CFG)
    assert plan.step(t + 10.0, FlightState.DISARMED, 0, 0.0, disarmed=True, takeoff_ready=gone) is None
    assert plan.exit_reason is ExitReason.NOT_READY and plan.step_name is PlanStep.DONE
    assert "take-off refused: telemetry: attitude 0.90 s ago" in plan.detail
    assert plan.detail.endswith("the vehicle disarmed while waiting")
