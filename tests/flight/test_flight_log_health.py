"""A flight log that fails mid-flight (issue 12 §6): the loop goes on at its rate and the loss shows
at once in the snapshot the dashboard reads, in its alerts and in the pre-flight check."""

from __future__ import annotations

import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from tests.logs.faultyfiles import FullDisk

pytestmark = pytest.mark.slow


def test_write_errors_mid_flight_show_in_the_snapshot_and_the_flight_goes_on(tmp_path):
    from web.panels import alerts_html

    cfg = load_scenario("flat", [])
    seen: dict[str, int] = {}

    def on_tick(app):
        rec = app.flight_log
        if "frames_at_fault" not in seen and app.clock.now() - app.t_start_s > 1.0:
            seen["frames_at_fault"] = app.stats.frames_processed
            rec._signals, rec._tlog = FullDisk(rec._signals), FullDisk(rec._tlog)  # the disk fills up

    rep, run, sim = fly_sim(cfg, lockstep=True, log_dir=tmp_path / "log", on_tick=on_tick,
                            duration_s=4.0)
    try:
        app = run.app
        assert app.stats.frames_processed >= seen["frames_at_fault"] + 50  # 25 fps after the fault
        snap = app.snapshot()
        assert snap is not None and snap.flight_log is not None
        assert snap.flight_log.write_errors > 0 and "No space" in (snap.flight_log.last_error or "")
        assert "flight log" in alerts_html(snap) and "No space" in alerts_html(snap)
        check = {c.name: c for c in snap.preflight.checks}["flight log"]
        assert check.ok is False  # and arming is refused from here on
        assert rep["flight_log"]["write_errors"] > 0
    finally:
        close_run(run, sim)
    assert run.app.flight_log.health().closed
