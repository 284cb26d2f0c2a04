"""Engage readiness in a closed-loop flight (lockstep simulator, seeded; issue 14 §1): an engage asked
for before the flow has been usable for ``flight.engage_flow_valid_s`` (1 s) is refused with that
reason, and the same request is accepted once it has."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, start_sim_flight
from groundstation.config import load_scenario
from groundstation.flight.fsm import FlightState
from groundstation.flight.plan import PlanStep
from groundstation.flight.readiness import flow_valid_for_s
from groundstation.flight.requests import Request, RequestKind

pytestmark = pytest.mark.slow

CUT_S = 0.6
"""a video cut in HOVER, longer than failsafe.video_stale_s (0.3 s): the flow's valid run is over"""


def test_engage_before_one_second_of_valid_flow_is_refused_then_accepted():
    # the plan settles long (it does not engage here: the test does); the HOLD that the cut
    # causes waits for the flow long enough not to hand over to LAND
    cfg = load_scenario("flat", ["flight.settle_s=30", "failsafe.hold_s=3"])
    assert cfg.flight.engage_flow_valid_s == 1.0
    run, sim = start_sim_flight(cfg, lockstep=True)
    assert run.plan is not None
    run.plan.ride_out_failsafes = True  # the HOLD of the cut resolves itself: the plan goes on
    tries: list[tuple[float, float, bool, str]] = []
    cut: list[float] = []

    def tick(app) -> None:
        t_world = sim.world.t_s
        state = app.fsm.state
        if state is FlightState.HOVER and not cut and app.fsm.time_in_state(app.clock.now()) > 0.5:
            cut.append(sim.inject_fault("video", CUT_S))
            return
        if not cut or t_world < cut[0] + CUT_S or state not in (FlightState.HOVER, FlightState.FOLLOWING):
            return
        if tries and tries[-1][2]:
            if state is FlightState.FOLLOWING:
                run.plan.step_name = PlanStep.DONE  # seen following: the flight may end here
            return  # engaged
        now = app.clock.now()
        valid_for = flow_valid_for_s(app.flow_valid_since_s, now, now - app.last_valid_flow_recv_s,
                                     cfg.failsafe.video_stale_s)
        if state is not FlightState.HOVER:
            return
        res = app.request(Request(RequestKind.ENGAGE, source="test"))
        tries.append((t_world, valid_for, res.accepted, res.reason))

    run.on_tick = tick
    try:
        run.run_lockstep(14.0)
        transitions = list(run.app.fsm.transitions)
        failsafes = list(run.app.supervisor.failsafes)
    finally:
        close_run(run, sim)

    assert cut, "the flight never hovered"
    assert any(tr.new is FlightState.HOLD for tr in transitions)  # the cut was seen
    refused = [x for x in tries if not x[2]]
    accepted = [x for x in tries if x[2]]
    assert refused and accepted, tries
    # every request before 1 s of usable flow was refused, naming the flow
    early = [x for x in refused if x[1] < 1.0]
    assert early and len(early) == len(refused), refused
    assert all("engage refused: " in r and "flow: " in r for *_, r in refused)
    assert any("flow: usable for" in r and "of the 1 s needed" in r for *_, r in refused), refused
    # the first request after it was accepted, and terrain following began
    assert len(accepted) == 1 and accepted[0][1] >= 1.0 and accepted[0] is tries[-1]
    assert accepted[0][1] - 1.0 < 0.2  # asked every iteration: accepted on the first one after 1 s
    assert any(tr.new is FlightState.FOLLOWING for tr in transitions)
    assert not [f for f in failsafes if not f.alarm and f.kind.value not in ("video_stale", "flow_quality")]
