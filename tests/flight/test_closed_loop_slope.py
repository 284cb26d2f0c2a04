"""paper-sim in closed loop (lockstep), in a file of its own: the longest flight of the suite
(about 70 s), so that `make test`'s per-file distribution can give it a worker of its own."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run
from groundstation.flight.types import ExitReason
from tests.flight.test_closed_loop import _fly

pytestmark = pytest.mark.slow


# The scenario's 15 m of flat ground (30 s) before the ramp shortened to 5 m, and its 90 s of
# following to 60 s: 50 s on the ramp, the last 10 s (the report's d_final) well after the slope's
# estimate settled (d_final 2.4 % off d*, against 5 % allowed).
SHORTER = (
    'sim.terrain.segments=[{kind="flat", length_m=5.0}, {kind="ramp", slope_pct=25.0, length_m=200.0}]',
    "flight.follow_time_s=60",
    "sim.duration_s=110",
)


def test_paper_simulation_follows_the_slope():
    """paper-sim: slope estimated, d* = 5 m: no collision, within 5 % of d*, clearance ≥ 0.5 d*."""
    cfg, rep, run, sim = _fly("paper-sim", SHORTER)
    close_run(run, sim)
    assert rep["collided"] is False and rep["exit_reason"] == ExitReason.COMPLETED.value, rep
    d_star = cfg.control.v_star_mps / cfg.control.omega_star
    assert abs(rep["d_final_mean_m"] - d_star) <= 0.05 * d_star, rep
    assert rep["min_clearance_following_m"] >= 0.5 * d_star
