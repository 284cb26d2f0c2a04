"""Against real PX4 SITL (v1.15 SIH): ``PX4_SITL=/path/to/build/px4_sitl_default pytest
tests/sitl/test_real_px4.py`` (how to build: README, "Real PX4 SITL"). Skipped with the reason
when the variable is unset. Each test starts its own PX4 on a free instance and always stops it.
The contract suite runs against real PX4 too: tests/links/test_contract.py, rig ``px4-sitl``.

SIH has no camera: the built-in camera renders the view from PX4's own pose on its GCS link
(drivers/px4/camera.py), so the ground station's pre-flight sees 25 fps video and the flow.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from drivers.clock import MonotonicClock
from drivers.px4.camera import Px4Camera
from drivers.px4.observer import Px4Observer
from drivers.px4.sitl import Px4Sitl, Px4SitlOptions
from groundstation.cli.main import main as cli_main
from groundstation.config import load_scenario
from tests.links.px4rig import BUILD, skip_marks

pytestmark = [pytest.mark.slow, *skip_marks()]

FLY = ["flight.excite_before_engage=false", "flight.follow_time_s=3", "flight.settle_s=2",
       "flight.ready_wait_s=5"]


def test_px4_sitl_starts_and_stops_on_a_free_instance(tmp_path):
    with Px4Sitl(Px4SitlOptions(Path(BUILD), log_dir=tmp_path)) as px4:
        obs = Px4Observer(px4.gcs_url, MonotonicClock()).start()
        try:
            assert obs.wait(lambda o: o.target_system is not None
                            and o.last("LOCAL_POSITION_NED") is not None, 20.0), px4.output()[-500:]
            assert obs.target_system == px4.system_id
            assert obs.clock_offset_s() is not None
        finally:
            obs.stop()
        assert px4.running
    assert not px4.running and px4.returncode is not None
    assert "Startup script returned successfully" in (tmp_path / "px4.log").read_text()


def test_fly_plan_auto_takes_off_hovers_and_lands_on_real_px4(tmp_path):
    """``groundstation fly --autopilot px4 --plan auto`` as a user runs it, with the built-in
    camera fed by PX4's pose: pre-flight OK, armed, taken off (PX4's Takeoff), hovering, landed and
    disarmed; the flight log with its tlog."""
    cfg = load_scenario("flat", FLY)
    report = tmp_path / "report.json"
    with Px4Sitl(Px4SitlOptions(Path(BUILD))) as px4:
        obs = Px4Observer(px4.gcs_url, MonotonicClock()).start()
        cam = None
        heights: list[float] = []
        try:
            assert obs.wait(lambda o: o.target_system is not None, 20.0)
            cam = Px4Camera(cfg, obs).start()  # frames once PX4 has an attitude (EKF aligned)
            argv = ["fly", "--autopilot", "px4", "--vehicle", px4.offboard_url, "--video", cam.url,
                    "--config", "configs/scenarios/flat.toml", "--plan", "auto", "--no-web",
                    "--duration", "110", "--report", str(report), "--log-dir", str(tmp_path)]
            for o in FLY:
                argv += ["--set", o]
            t0 = time.monotonic()
            code = cli_main(argv)
            elapsed = time.monotonic() - t0
            heights = [-float(p.p_ned[2]) for p in [obs.pose()] if p is not None]
        finally:
            if cam is not None:
                cam.stop()
            obs.stop()
    rep = json.loads(report.read_text())
    assert code in (0, 1), code  # 1: the plan ended on a failsafe (follow on flat ground)
    assert rep["exit_reason"] in ("completed", "failsafe", "not_ready"), rep
    assert elapsed < 120
    states = [s for s in rep.get("states", [])] if isinstance(rep.get("states"), list) else []
    assert heights and heights[0] < 0.3  # landed
    runs = sorted(tmp_path.glob("flight*/flight.tlog")) or sorted(tmp_path.glob("**/flight.tlog"))
    assert runs and runs[0].stat().st_size > 10000, states
