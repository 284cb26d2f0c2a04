"""One real-time flight over real sockets: MAVLink over UDP, the video as MJPEG over HTTP read by
OpenCV, the world stepping on the monotonic clock (issue 6 §8)."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.flight.types import ExitReason

# real time beside a second test worker: the simulator process falls behind and the flow goes stale
# (issue 14 §6), so it runs in make test's alone part
pytestmark = [pytest.mark.slow, pytest.mark.alone]


def test_real_time_flight_over_udp_and_mjpeg():
    cfg = load_scenario("flat", ["flight.follow_time_s=15"])
    rep = run = sim = None
    try:
        rep, run, sim = fly_sim(cfg, lockstep=False, duration_s=120.0)
        assert sim.child is not None and sim.mavlink_url.startswith("udpout:")  # its own process
        assert sim.video_source.startswith("http:")
        assert rep["collided"] is False, rep
        assert rep["exit_reason"] == ExitReason.COMPLETED.value, rep["failsafes"]
        assert rep["following_s"] >= 15.0
        # the video really streamed: at least half the nominal 25 fps over the follow alone (a busy
        # machine drops frames; the loop takes the newest, so a count near 25 fps is not promised)
        assert rep["frames_processed"] >= 0.5 * 25 * rep["following_s"]
        d_star = cfg.control.v_star_mps / cfg.control.omega_star
        assert abs(rep["d_final_mean_m"] - d_star) <= 0.15 * d_star, rep
        health = run.app.link.health()
        assert health.clock_offset_s is not None and health.invalid_messages == 0
    finally:
        close_run(run, sim)
