"""The sim report's figures from a known truth track (build_report is what `sim`, `sitl` and the
benchmarks print)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.cli.sim import summary_text
from groundstation.config import load_scenario
from groundstation.flight.types import ExitReason
from groundstation.logs.report import TruthPoint, build_report


def _report(truth, following):
    cfg = load_scenario("flat")
    c = cfg.control
    return build_report(
        cfg, scenario="flat", truth=truth, following=following,
        window_axis_at=lambda t, n: np.array([0.0, 0.0, 1.0]), failsafes=[],
        exit_reason=ExitReason.COMPLETED, frames_processed=10, frames_dropped=0, loop_ms=[1.0, 3.0],
        kp=c.kp, kd=c.kd, omega_star=c.omega_star, v_star_mps=c.v_star_mps, video_latency_s=0.0,
        imu_rate_hz=15.0), cfg


def _track(d_of_t, t, on_ground):
    return [TruthPoint(float(ti), float(d_of_t(ti)), (0.0, 0.0, 1.0), (0.0, 0.0, -float(d_of_t(ti))),
                       False, bool(g)) for ti, g in zip(t, on_ground, strict=True)]


def test_clearance_figures_leave_the_ground_out_and_follow_the_equilibrium():
    """Resting on the ground (0.05 m) is not a near miss; the following figures use only the
    FOLLOWING interval, and the equilibrium on flat ground is d* = v*/ω*."""
    cfg = load_scenario("flat")
    d_star = cfg.control.v_star_mps / cfg.control.omega_star
    t = np.arange(0.0, 60.0, 0.1)

    def d(ti):
        if ti < 5.0:
            return 0.05  # on the ground
        if ti < 10.0:
            return 0.05 + (0.8 * d_star - 0.05) * (ti - 5.0) / 5.0  # climb
        return d_star * (1.0 + 0.2 * np.exp(-(ti - 10.0)))  # following, settling from +20 %

    rep, _ = _report(_track(d, t, t < 5.0), [(10.0, 60.0)])
    assert rep["min_clearance_m"] == pytest.approx(d(5.0), abs=1e-9)
    assert rep["min_clearance_following_m"] == pytest.approx(d(59.9), rel=1e-6)
    assert rep["d_star_m"] == pytest.approx(d_star)
    assert abs(rep["d_final_rel_error"]) < 1e-3
    assert rep["settle_time_s"] == pytest.approx(np.log(0.2 / 0.1), abs=0.11)  # ±10 % tube
    text = summary_text(rep)
    assert f"min clearance {rep['min_clearance_following_m']:.3f} m while following" in text


def test_a_flight_that_never_left_the_ground_has_no_clearance_figures():
    t = np.arange(0.0, 5.0, 0.1)
    rep, _ = _report(_track(lambda ti: 0.05, t, np.ones(len(t), bool)), [])
    assert rep["min_clearance_m"] is None and rep["d_final_mean_m"] is None
    assert "min clearance - m while following" in summary_text(rep)
