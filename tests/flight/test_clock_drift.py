"""A vehicle clock that runs at another rate than the ground's (issue 14 §6, issue 13 §4): real
ArduPilot SITL on a saturated machine ran at half real time for 12 s, its clock falling 0.5 s
behind ours every second; with the offset held between 1 Hz TIMESYNC replies the attitude stamps
lagged up to 0.5 s, then stepped, the flow went ``no_attitude`` and the flight ended in the
flow-quality failsafe. Here the emulated autopilot reports its clock at half the world's rate
(lockstep, so the physics is exact and only the clock is off)."""

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.flight.types import ExitReason

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("rate", [0.5])  # a fast clock: tests/links/test_clocksync.py
def test_a_vehicle_clock_at_another_rate_flies_without_a_flow_failsafe(rate):
    cfg = load_scenario("flat", [f"sim.autopilot.clock_rate={rate}", "flight.follow_time_s=6",
                                 "flight.settle_s=1", "flight.excite_before_engage=false"])
    rep, run, sim = fly_sim(cfg, lockstep=True)
    try:
        sync = run.app.link.session.sync
        assert sync.drifting and sync.drift_rate == pytest.approx(1.0 - rate, abs=0.02)
        assert sync.reboots == 0
    finally:
        close_run(run, sim)
    assert rep["exit_reason"] == ExitReason.COMPLETED.value, (rep["exit_reason"], rep["failsafes"])
    assert rep["failsafes"] == [] and rep["collided"] is False
    assert rep["following_s"] >= 5.0
