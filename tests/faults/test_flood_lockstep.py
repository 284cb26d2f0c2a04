"""10^5 mutated frames' lockstep twin (issue 12 §8; the real-time case is bench_faults.py,
"100000 mutated frames"): a lockstep flight on the simulator with 1000 mutated frames per simulated
second mixed into the vehicle's stream from arming on completes, every frame processed (but one
that waited for an attitude the flood took and was overtaken by a newer frame) and
every attitude target within the output gate. Lockstep: what is tested is the data path (no
absurd value, forged id or broken frame derails the flight), not the machine's speed."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, plan_duration_s, start_sim_flight
from groundstation.config import load_scenario
from groundstation.flight.fsm import FlightState
from tests.faults.mutating_end import MutatingEnd

pytestmark = pytest.mark.slow


def test_a_lockstep_flight_through_a_flood_of_mutated_frames_completes():
    cfg = load_scenario("flat", ["flight.follow_time_s=1.0", "flight.excite_before_engage=false"])
    ends: list[MutatingEnd] = []

    def via(link, video):
        ends.append(MutatingEnd(link, lambda: sim.clock.now(), rate_hz=1000.0, seed=2,
                                tilt_max_deg=cfg.control.tilt_max_deg))
        ends[0].active = False
        return ends[0], video

    def on_tick(app):  # from arming on: a forged heartbeat before it fails the pre-flight check
        if app.fsm.state not in (FlightState.DISCONNECTED, FlightState.CONNECTED, FlightState.READY):
            ends[0].active = True

    run = sim = None
    try:
        run, sim = start_sim_flight(cfg, lockstep=True, via=via, on_tick=on_tick)
        run.run_lockstep(plan_duration_s(cfg))
        rep = run.report()
        app = run.app
        end = ends[0]
        assert sum(end.injected.values()) >= 5000, end.injected
        assert set(end.injected) == {"bitflip", "truncate", "badcrc", "wrong_ids", "absurd"}
        assert rep["exit_reason"] == "completed", (rep["exit_reason"], rep.get("failsafes"))
        assert rep["failsafes"] == []
        # a frame is skipped only when it waited for its attitude (a mutated ATTITUDE dropped) and a
        # newer one was ready first (flight/loop.py, the attitude wait)
        assert app.stats.frames_skipped <= app.stats.frames_held and app.stats.frames_processed > 100
        assert end.targets > 20 and end.invalid_targets == [], end.invalid_targets[:5]
        c = app.link.health().counters
        assert c["bad_frames"] > 1000 and c["foreign_system"] + c["other_component"] > 500
        assert c["nonfinite"] + c["implausible"] > 200
    finally:
        close_run(run, sim)
