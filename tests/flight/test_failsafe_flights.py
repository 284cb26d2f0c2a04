"""The failsafe matrix in closed loop (lockstep, seeded): one fault injected in the simulator in each
airborne state, the reaction read on the wire (issue 12 §5).

Faults come from the simulator's own side (``SimVehicle.inject_fault``: a video cut, the telemetry
streams stopping with the heartbeat alive, the radio out) when the flight reaches the state; the
outgoing MAVLink messages are decoded from the link (``drivers.mavlink.wiretap``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest

from drivers.mavlink.wiretap import WireTap
from groundstation.cli.session import close_run, start_sim_flight
from groundstation.config import load_scenario
from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode
from groundstation.flight.fsm import FlightState
from groundstation.flight.loop import FlightApp
from groundstation.flight.plan import PlanStep
from groundstation.flight.policy import Reaction

pytestmark = pytest.mark.slow

FAULT_OF = {"video": FailsafeKind.VIDEO_STALE, "telemetry": FailsafeKind.TELEMETRY_STALE,
            "silent": FailsafeKind.LINK_LOST}


@dataclass(frozen=True)
class Inject:
    state: FlightState
    after_s: float
    """time in the state before the fault"""
    kind: str
    duration_s: float


@dataclass(frozen=True)
class Case:
    name: str
    overrides: tuple[str, ...]
    faults: tuple[Inject, ...]
    expect: FailsafeKind
    reaction: Reaction
    watch_s: float = 1.0
    """how long the flight goes on after the expected failsafe"""
    end_after_fault_s: float | None = None
    """end the flight this long after the last fault began (a fault with no failsafe expected)"""


CASES = [
    Case("takeoff-ramp-telemetry", ("flight.takeoff_method=thrust_ramp",),
         (Inject(FlightState.TAKEOFF, 0.6, "telemetry", 30.0),), FailsafeKind.TELEMETRY_STALE,
         Reaction.LAND),
    Case("takeoff-guided-video", (), (Inject(FlightState.TAKEOFF, 0.6, "video", 1.0),),
         FailsafeKind.VIDEO_STALE, Reaction.ALARM),
    # the radio out: the telemetry failsafe's LAND first (0.5 s), then the link's (2 s)
    Case("hover-ramp-link", ("flight.takeoff_method=thrust_ramp", "flight.settle_s=4"),
         (Inject(FlightState.HOVER, 0.5, "silent", 2.5),), FailsafeKind.LINK_LOST, Reaction.STOP,
         watch_s=1.0),
    Case("hover-video", ("flight.settle_s=4",), (Inject(FlightState.HOVER, 0.5, "video", 3.0),),
         FailsafeKind.VIDEO_STALE, Reaction.HOLD),
    Case("following-telemetry", ("flight.settle_s=0.5",),
         (Inject(FlightState.FOLLOWING, 1.0, "telemetry", 3.0),),
         FailsafeKind.TELEMETRY_STALE, Reaction.FALLBACK),
    # d_min above d* = 1 m: the follow climbs at once
    Case("climb-telemetry", ("failsafe.d_min_m=1.2", "flight.settle_s=0.5"),
         (Inject(FlightState.CLIMB, 0.2, "telemetry", 3.0),), FailsafeKind.TELEMETRY_STALE,
         Reaction.FALLBACK),
    Case("hold-telemetry", ("failsafe.hold_s=4", "flight.settle_s=0.5"),
         (Inject(FlightState.FOLLOWING, 1.0, "video", 5.0), Inject(FlightState.HOLD, 0.3, "telemetry", 3.0)),
         FailsafeKind.TELEMETRY_STALE, Reaction.FALLBACK),
    Case("landing-telemetry", ("flight.follow_time_s=1", "flight.settle_s=0.5"),
         (Inject(FlightState.LANDING, 0.3, "telemetry", 2.0),), FailsafeKind.TELEMETRY_STALE,
         Reaction.ALARM, watch_s=1.0),
]


@dataclass
class Flown:
    case: Case
    app: FlightApp
    tap: WireTap
    t_faults: list[tuple[FlightState, float]] = field(default_factory=list)
    heartbeat_age_max_s: float = 0.0
    """the oldest heartbeat seen after the first fault"""


def _fly(case: Case) -> Flown:
    # without the plan's latency excitation before engage (~3.5 s a flight; its own tests:
    # tests/flight/test_latency_excitation.py)
    cfg = load_scenario("flat", ["sim.camera.dropouts=[]", "flight.excite_before_engage=false",
                                 *case.overrides])
    run, sim = start_sim_flight(cfg, lockstep=True)
    tap = WireTap(run.app.link)
    flown = Flown(case, run.app, tap)
    todo = list(case.faults)

    def on_tick(app: FlightApp) -> None:
        tap.drain()
        t = app.clock.now()
        if todo and app.fsm.state is todo[0].state and app.fsm.time_in_state(t) >= todo[0].after_s:
            f = todo.pop(0)
            flown.t_faults.append((app.fsm.state, sim.inject_fault(f.kind, f.duration_s)))
        if flown.t_faults:
            flown.heartbeat_age_max_s = max(flown.heartbeat_age_max_s,
                                            app.link.health().heartbeat_age_s)
            if case.end_after_fault_s is not None and not todo \
                    and t > flown.t_faults[-1][1] + case.end_after_fault_s:
                assert run.plan is not None
                run.plan.step_name = PlanStep.DONE
        hit = [f for f in app.supervisor.failsafes if f.kind is case.expect]
        # a "stop commanding" reaction is followed until the link is back (its LAND then)
        t_back = (flown.t_faults[-1][1] + case.faults[-1].duration_s
                  if case.reaction is Reaction.STOP and flown.t_faults else -math.inf)
        if not todo and hit and t > max(hit[0].t_s, t_back) + case.watch_s:
            assert run.plan is not None
            run.plan.step_name = PlanStep.DONE  # seen enough

    run.on_tick: Callable[[FlightApp], None] = on_tick
    try:
        run.run_lockstep(40.0)
        tap.drain()
    finally:
        close_run(run, sim)
    return flown


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault_in_each_state_gets_the_matrix_reaction_on_the_wire(case):
    flown = _fly(case)
    app, tap = flown.app, flown.tap
    cfg = app.cfg.failsafe
    assert len(flown.t_faults) == len(case.faults), (flown.t_faults, app.fsm.transitions)
    state, t_fault = flown.t_faults[-1]
    assert state is case.faults[-1].state
    hits = [f for f in app.supervisor.failsafes if f.kind is case.expect]
    assert hits, app.supervisor.failsafes
    fs = hits[0]
    assert fs.action == (cfg.fallback_mode.value.upper() if case.reaction is Reaction.FALLBACK
                         else Reaction.LAND.value.split()[0] if case.reaction is Reaction.LAND
                         else fs.action)
    # detected within its threshold (+ the video latency and a loop period)
    limit = {"video": cfg.video_stale_s + app.cfg.sim.camera.latency_s + 0.1,
             "telemetry": cfg.telemetry_stale_s + 0.1, "silent": cfg.link_lost_s + 0.1}
    assert 0.0 < fs.t_s - t_fault <= limit[case.faults[-1].kind], (fs, t_fault)
    land = tap.first_mode_request(FlightMode.LAND, t_fault)
    after = tap.targets(fs.t_s + 1e-9)
    if case.reaction in (Reaction.LAND, Reaction.FALLBACK):
        # the mode command is the reaction on the wire, and nothing is commanded after it
        assert land is not None and land.t_s - fs.t_s < 0.05, land
        assert not after, [m.t_s for m in after[:3]]
        assert app.fsm.state in (FlightState.LANDING, FlightState.DISARMED)
    elif case.reaction is Reaction.STOP:
        t_back = t_fault + case.faults[-1].duration_s
        assert not [m for m in after if m.t_s < t_back]
        assert app.fsm.transitions[-1].new in (FlightState.LANDING, FlightState.DISARMED)
        assert tap.first_mode_request(FlightMode.LAND, t_back) is not None  # LAND once it is back
        assert not tap.targets(t_fault + cfg.telemetry_stale_s + 0.1)
    elif case.reaction is Reaction.HOLD:
        assert FlightState.HOLD in [tr.new for tr in app.fsm.transitions]
        # the video does not come back within hold_s: the fallback mode after the hold
        assert land is not None and land.t_s - fs.t_s == pytest.approx(cfg.hold_s, abs=0.15)
    else:
        # nothing changes: no mode request, no target (the landing and the GUIDED climb are the
        # autopilot's), the state goes on
        assert case.reaction is Reaction.ALARM and fs.action == Reaction.ALARM.value
        assert land is None and not after and app.fsm.state is not FlightState.ABORTED
        assert [f.kind for f in app.supervisor.failsafes].count(case.expect) == 1
    assert not [f for f in app.supervisor.failsafes if f.kind is FailsafeKind.OUTPUT_GATE]


def test_heartbeat_alone_stopping_is_no_link_loss():
    """Only the vehicle's HEARTBEAT stops, 3 s (> link_lost_s), while FOLLOWING; every other
    message flows (20 % loss costs two heartbeats in a row about once in 25 s). The link's
    liveness is the newest valid message: no link_lost, the follow goes on commanded and the
    flight completes; the heartbeat's age is what showed the gap."""
    case = Case("following-heartbeat", ("flight.follow_time_s=20", "flight.settle_s=0.5"),
                (Inject(FlightState.FOLLOWING, 0.3, "heartbeat", 3.0),), FailsafeKind.LINK_LOST,
                Reaction.STOP, end_after_fault_s=3.2)
    flown = _fly(case)
    app, tap = flown.app, flown.tap
    assert len(flown.t_faults) == 1, app.fsm.transitions
    _, t_fault = flown.t_faults[0]
    assert flown.heartbeat_age_max_s > app.cfg.failsafe.link_lost_s + 0.5
    assert not [f for f in app.supervisor.failsafes if f.kind is FailsafeKind.LINK_LOST]
    stale = [f for f in app.supervisor.failsafes if f.kind is FailsafeKind.HEARTBEAT_STALE]
    assert len(stale) == 1 and stale[0].alarm, app.supervisor.failsafes  # the mode was not seen
    # commanded through the gap (20 Hz targets within its last second), following all along
    gap = [m for m in tap.targets(t_fault + 2.0) if m.t_s < t_fault + 3.0]
    assert len(gap) > 10, len(gap)
    before_end = [tr for tr in app.fsm.transitions if tr.t_s <= t_fault + 3.0]
    assert before_end[-1].new is FlightState.FOLLOWING, app.fsm.transitions[-3:]
    assert FlightState.ABORTED not in [tr.new for tr in app.fsm.transitions]
