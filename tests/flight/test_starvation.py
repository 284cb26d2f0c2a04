"""A real-time flight on a saturated machine (issue 14 §6): a CPU hog per core beside the ground
station and the simulator's process. The station keeps flying or fails safe with the reason, and
the attitude that comes late is still used: the flow does not go ``no_attitude``.

What used to happen: the simulator fell behind real time and slipped its schedule, its vehicle
clock with it, so the attitude came stamped a quarter second and more in the past (the clock sync
held the old offset, and took a second's slip for a reboot); frames then found no attitude at their
capture time. Now the simulated vehicle's clock keeps to the wall clock through a slip
(drivers/sim/runner.py), the clock sync follows a proven step at once (drivers/clocksync.py), and a
frame the attitude has not reached yet waits for it (VisionChain.attitude_pending).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.flight.fsm import FlightState
from groundstation.flight.types import ExitReason

# it saturates the machine itself: beside another test worker it would starve that one too
pytestmark = [pytest.mark.slow, pytest.mark.alone]

WAITING = (FlightState.DISCONNECTED, FlightState.CONNECTED, FlightState.READY)
SAFE_ENDS = {ExitReason.COMPLETED.value, ExitReason.FAILSAFE.value, ExitReason.PREFLIGHT_FAILED.value}


def test_a_flight_beside_cpu_hogs_keeps_flying_or_fails_safe_with_the_reason():
    cfg = load_scenario("flat", ["flight.follow_time_s=4", "flight.settle_s=1"])
    hogs: list[subprocess.Popen] = []

    def saturate(app) -> None:
        """From the arming on: the airborne part is under test (starved, the set-up and the
        pre-flight checks only take long, or fail with their reason)."""
        if not hogs and app.fsm.state not in WAITING:
            hogs.extend(subprocess.Popen([sys.executable, "-c", "while True: pass"])
                        for _ in range(os.cpu_count() or 2))

    rep = run = sim = None
    try:
        rep, run, sim = fly_sim(cfg, lockstep=False, duration_s=40.0, on_tick=saturate)
        assert hogs and all(h.poll() is None for h in hogs), "the hogs ran through the flight"
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        close_run(run, sim)
    assert rep["exit_reason"] in SAFE_ENDS, rep
    assert rep["collided"] is False, rep
    if rep["exit_reason"] == ExitReason.FAILSAFE.value:
        assert rep["failsafes"] and all(f["reason"] for f in rep["failsafes"]), rep["failsafes"]
    health = run.app.link.health()
    assert health.reboots_detected == 0, "a slip of the simulator passed for a vehicle reboot"
    fe = run.app.pipeline.vision.frontend
    if fe is None:  # no frame at all: only a stated pre-flight failure may end so
        assert rep["exit_reason"] == ExitReason.PREFLIGHT_FAILED.value, rep
        return
    by = dict(fe.stats.by_status)
    n = sum(by.values())
    # frames before the first attitude go no_attitude whatever the load: a few at most
    assert by.get("no_attitude", 0) <= max(3, 0.05 * n), (by, rep["failsafes"])
    if rep["exit_reason"] == ExitReason.COMPLETED.value:
        assert by.get("ok", 0) >= 0.5 * n, by
        assert rep["following_s"] >= 4.0, rep
