"""Velocity-source integrity in closed loop (issue 13 §1): a velocity that reads 10 % slow, with
the position checking it (de-biased) and without (lockstep, seeded: deterministic)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_config, load_scenario
from groundstation.core import velocity_bias as vb
from groundstation.flight.preflight import velocity_integrity_check

pytestmark = pytest.mark.slow

BIASED = ["sim.sensors.velocity_scale_error=-0.1", "sim.sensors.velocity_bias_mps=0.0",
          "flight.follow_time_s=20", "flight.settle_s=1", "camera.width_px=160",
          "camera.height_px=120", "flight.excite_before_engage=false"]
"""(the figures below were measured without the latency excitation, which this is not about)"""


def _fly(on: bool) -> dict:
    cfg = load_scenario("flat", [*BIASED, f"estimator.velocity_bias={str(on).lower()}"])
    rep, run, sim = fly_sim(cfg, lockstep=True)
    close_run(run, sim)
    return rep


OFF_STEADY = 0.113
"""d_final_rel_error of the flight without de-biasing (measured, lockstep seed 1)"""


def test_without_debiasing_d_settles_as_high_as_the_velocity_is_slow():
    """Flown 10 % too fast (the velocity reads 10 % slow), d settles about 10 % high: d = v/ω*."""
    off = _fly(False)
    assert off["exit_reason"] == "completed" and off["collided"] is False, off
    assert off["d_final_rel_error"] == pytest.approx(OFF_STEADY, abs=0.01)
    assert off["velocity_bias"]["source"] == "off"


def test_debiasing_brings_the_steady_clearance_to_d_star():
    """The same flight de-biased from the position: the remaining error is what the bias filter
    has not learnt yet after 20 s of following, less than half of the error without."""
    on = _fly(True)
    assert on["exit_reason"] == "completed" and on["collided"] is False, on
    assert [f["kind"] for f in on["failsafes"]] == []
    assert on["d_final_rel_error"] == pytest.approx(0.049, abs=0.01)
    assert abs(on["d_final_rel_error"]) < 0.5 * OFF_STEADY
    assert on["velocity_bias"]["source"] == "position"
    assert on["velocity_bias"]["bias_ned_mps"][0] == pytest.approx(-0.022, abs=0.005)


def test_preflight_says_what_checks_the_velocity():
    cfg = load_config()
    none = velocity_integrity_check(None, cfg)
    assert none.ok is False and not none.critical and "no position source" in none.detail
    young = velocity_integrity_check(None, cfg, waiting=True)
    assert young.ok is None and "waiting for a position" in young.detail
    off = velocity_integrity_check(None, load_config(None, ["estimator.velocity_bias=false"]))
    assert off.ok is False and "off" in off.detail
    p = cfg.estimator.params().bias
    s = vb.start(0.0, np.zeros(3), np.zeros(3), 0.0, p)
    for k in range(1, 50):  # at rest, agreeing: PASS with the bias shown
        s = vb.on_position(vb.on_velocity(s, 0.1 * k, np.zeros(3), p), 0.1 * k, np.zeros(3), p)
    good = velocity_integrity_check(s, cfg)
    assert good.ok is True and "bias n +0.000" in good.detail
    s = vb.on_position(s, 5.0, np.array([3.0, 0.0, 0.0]), p)  # a 3 m disagreement
    bad = velocity_integrity_check(s, cfg)
    assert bad.ok is False and not bad.critical and "disagree" in bad.detail
