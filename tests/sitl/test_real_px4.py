"""Against real PX4 SITL (v1.15 SIH): ``PX4_SITL=/path/to/build/px4_sitl_default pytest
tests/sitl/test_real_px4.py`` (how to build: README, "Real PX4 SITL"). Skipped with the reason
when the variable is unset. Each test starts its own PX4 on a free instance and always stops it.
The contract suite runs against real PX4 too: tests/links/test_contract.py, rig ``px4-sitl``.

SIH has no camera: the built-in camera (drivers/px4/camera.py, its own process) renders the view
from SIH's true state (HIL_STATE_QUATERNION on SIH's display link), as the ArduPilot bridge renders
its physics' truth, so the ground station sees 25 fps video and the flow.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drivers.clock import MonotonicClock
from drivers.px4.camera import camera_process
from drivers.px4.observer import Px4Observer
from drivers.px4.sitl import Px4Sitl, Px4SitlOptions
from groundstation.cli.main import main as cli_main
from tests.links.px4rig import BUILD, skip_marks

pytestmark = [pytest.mark.slow, *skip_marks()]

FLY = ["flight.excite_before_engage=false", "flight.follow_time_s=3", "flight.settle_s=2",
       "flight.ready_wait_s=5"]


def test_px4_sitl_starts_and_stops_on_a_free_instance(tmp_path):
    """Two at once: the second takes the next instance (its own ports, MAV_SYS_ID 2)."""
    b = Path(BUILD)
    with Px4Sitl(Px4SitlOptions(b, log_dir=tmp_path)) as px4, Px4Sitl(Px4SitlOptions(b)) as other:
        assert other.instance == px4.instance + 1 and other.system_id == px4.system_id + 1
        assert other.offboard_port == px4.offboard_port + 1
        for p in (px4, other):
            obs = Px4Observer(p.gcs_url, MonotonicClock()).start()
            try:
                assert obs.wait(lambda o: o.target_system is not None
                                and o.last("LOCAL_POSITION_NED") is not None, 20.0), \
                    p.output()[-500:]
                assert obs.target_system == p.system_id
                assert obs.clock_offset_s() is not None
            finally:
                obs.stop()
        assert px4.running and other.running
    assert not px4.running and not other.running
    assert px4.returncode is not None and other.returncode is not None
    assert "Startup script returned successfully" in (tmp_path / "px4.log").read_text()


def test_fly_plan_auto_takes_off_hovers_and_lands_on_real_px4(tmp_path):
    """``groundstation fly --autopilot px4 --plan auto`` as a user runs it, with the built-in
    camera fed by SIH's true state: the pre-flight passes (attitude rate, clock sync, video), PX4
    arms, takes off (its Takeoff, then Hold), hovers, lands and disarms; the flight log has its
    tlog. The follow on flat ground may end in a flow failsafe (then LAND; README "Real PX4
    SITL"): the test asserts the take-off, hover and landing."""
    report = tmp_path / "report.json"
    with Px4Sitl(Px4SitlOptions(Path(BUILD))) as px4, \
            camera_process(px4.sih_url, "flat", FLY, log_dir=tmp_path, truth=True) as cam:
        argv = ["fly", "--autopilot", "px4", "--vehicle", px4.offboard_url,
                "--video", cam.ready["mjpeg_url"], "--config", "configs/scenarios/flat.toml",
                "--plan", "auto", "--no-web", "--duration", "100", "--report", str(report),
                "--log-dir", str(tmp_path)]
        for o in FLY:
            argv += ["--set", o]
        code = cli_main(argv)
    rep = json.loads(report.read_text())
    states = [tr["to"] for tr in rep["transitions"]]
    assert code in (0, 1), (code, rep["exit_reason"])  # 1: a failsafe ended the follow
    for want in ("READY", "ARMED", "TAKEOFF", "HOVER", "LANDING", "DISARMED"):
        assert want in states, (want, rep["transitions"])
    assert "ABORTED" not in states, rep["transitions"]  # no pilot take-over, no refused mode
    assert states.index("HOVER") < states.index("LANDING") < states.index("DISARMED")
    assert not [f for f in rep["failsafes"] if "pilot" in str(f)], rep["failsafes"]
    tlogs = sorted(tmp_path.glob("*-flight/flight.tlog"))
    assert tlogs and tlogs[0].stat().st_size > 100_000  # PX4's side of the offboard link
