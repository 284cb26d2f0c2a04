"""The scripted flight through the PX4 driver (MAVSDK 4.x) against the emulator's PX4 personality,
in real time over UDP and MJPEG: the application's roles on PX4's modes (Hold after PX4's Takeoff,
Offboard for the terrain following; flight.supervisor.PX4_MODE_ALIASES), the pre-flight's attitude
rate and clock sync (TIMESYNC replies addressed as PX4 v1.15 addresses them, read from the driver's
tap), and the emulator withholding the attitude until its estimator is ready, as PX4 does. Real
PX4: tests/sitl/test_real_px4.py (PX4_SITL)."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.flight.types import ExitReason

pytestmark = [pytest.mark.slow, pytest.mark.alone]  # real time: as tests/flight/test_realtime.py


def test_px4_plan_flies_through_the_px4_driver_in_real_time():
    cfg = load_scenario("flat", ["sim.autopilot.personality=px4", "link.autopilot=px4",
                                 "flight.follow_time_s=3", "flight.excite_before_engage=false"])
    rep = run = sim = None
    try:
        rep, run, sim = fly_sim(cfg, lockstep=False, duration_s=60.0)
        states = [t["to"] for t in rep["transitions"]]
        assert rep["exit_reason"] == ExitReason.COMPLETED.value, (rep["failsafes"], states)
        assert states[:8] == ["CONNECTED", "READY", "ARMED", "TAKEOFF", "HOVER", "FOLLOWING",
                              "LANDING", "DISARMED"], states
        assert rep["following_s"] >= 3.0 and rep["collided"] is False
        health = run.app.link.health()
        assert health.clock_offset_s is not None and health.rtt_s is not None
        assert health.rates_hz.get("ATTITUDE", 0.0) >= 0.8 * cfg.link.attitude_rate_hz
        assert health.counters["raw_dropped"] == 0
    finally:
        close_run(run, sim)
