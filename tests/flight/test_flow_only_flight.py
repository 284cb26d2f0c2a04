"""Following without a velocity (issue 13 §5, the paper's Remark 4.2), in closed loop (lockstep,
seeded: deterministic): the whole follow on flow alone (``control.speed_source = "none"``), and a
velocity source lost mid-follow (a scripted GPS loss: the position messages stop)."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_config, load_scenario
from groundstation.flight.preflight import velocity_source_check

pytestmark = pytest.mark.slow

SHORT = ["flight.follow_time_s=10", "flight.settle_s=1", "camera.width_px=160", "camera.height_px=120",
         "flight.excite_before_engage=false"]  # the fault times below are from this timeline


def _fly(scenario: str, *sets: str) -> dict:
    cfg = load_scenario(scenario, [*SHORT, *sets])
    rep, run, sim = fly_sim(cfg, lockstep=True)
    close_run(run, sim)
    return rep


@pytest.mark.parametrize("scenario", ["paper-sim", "paper-experiment"])
def test_both_paper_scenarios_follow_on_flow_alone_without_a_collision(scenario):
    """No velocity used while following: a constant forward tilt, law (11) on the flow. d does not
    settle at d* (the speed is whatever the drag makes of the tilt) but stays positive."""
    rep = _fly(scenario, "control.speed_source=none", "flight.follow_time_s=6")
    assert rep["exit_reason"] == "completed" and rep["collided"] is False, rep
    assert rep["speed_source"] == "none" and rep["failsafes"] == []
    assert rep["following_s"] > 5.5 and rep["flow_only_s"] >= rep["following_s"] - 0.1
    assert rep["min_clearance_following_m"] > 0.3 * rep["d_star_nominal_m"]
    assert rep["d_final_mean_m"] > 0.3 * rep["d_star_nominal_m"]


def test_a_velocity_lost_mid_follow_flies_on_flow_then_lands():
    """Lost for 3 s (back on the velocity after 2 s on flow alone), then for good: LAND once
    failsafe.flow_only_s (3 s here) has passed on flow alone; never a collision."""
    rep = _fly("paper-sim", "flight.follow_time_s=14", "failsafe.flow_only_s=3",
               'sim.link_faults=[{kind="position", t_s=12.0, duration_s=3.0}, '
               '{kind="position", t_s=17.0, duration_s=60.0}]')
    assert rep["collided"] is False and rep["speed_source"] == "velocity"
    fs = [(f["kind"], f["action"]) for f in rep["failsafes"]]
    assert fs == [("velocity_lost", "follow on flow alone up to 3 s, then LAND"),
                  ("velocity_lost", "following on the velocity again"),
                  ("velocity_lost", "follow on flow alone up to 3 s, then LAND"),
                  ("velocity_lost", "LAND")], fs
    assert "flow alone for 3.0 s" in rep["failsafes"][-1]["reason"]
    assert rep["exit_reason"] == "failsafe"
    landing = [t for t in rep["transitions"] if t["to"] == "LANDING"]
    assert landing and "velocity_lost in FOLLOWING" in landing[0]["reason"]
    # 2 s (the first loss, less its 1 s detection) + 3 s (the second)
    assert rep["flow_only_s"] == pytest.approx(5.0, abs=0.3)


def test_preflight_says_the_velocity_is_not_used():
    none = velocity_source_check(1e18, load_config(None, ["control.speed_source=none"]))
    assert none.ok is True and "not used" in none.detail and "no velocity received" in none.detail
    assert velocity_source_check(1e18, load_config(None)).ok is False
    with pytest.raises(ValueError, match="speed_source"):
        load_config(None, ["control.speed_source=gps"])
