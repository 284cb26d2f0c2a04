"""The stack (physics process + arducopter) and ``groundstation sitl`` without the real binary:
ports, parameter lines, ordering, and that nothing outlives a failure."""

from __future__ import annotations

import socket
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from drivers.sitl.mixer import read_parm_file
from drivers.sitl.process import ArduPilotProcess, SitlError, free_instance, port_free
from drivers.sitl.stack import SitlStack, SitlStackOptions, home_arg, scenario_params
from groundstation.cli import main
from groundstation.cli.sitl import parse_ap_params, sitl_overrides
from groundstation.config import ConfigError, load_scenario

from .test_process import FAKE, _alive


@pytest.fixture
def fake_binary(tmp_path: Path) -> Path:
    p = tmp_path / "arducopter"
    p.write_text(FAKE.format(python=sys.executable))
    p.chmod(0o755)
    return p


def test_scenario_parameter_lines():
    cfg = load_scenario("paper-experiment")
    assert scenario_params(cfg) == {"MOT_THST_HOVER": cfg.sim.autopilot.hover_throttle_param}
    cfg0 = load_scenario("paper-experiment", ["sim.autopilot.hover_throttle_param=0"])
    assert scenario_params(cfg0)["MOT_THST_HOVER"] == cfg0.sim.vehicle.hover_throttle
    assert scenario_params(cfg, rangefinder=True)["RNGFND1_TYPE"] == 100
    assert home_arg(cfg) == "-35.3632610,149.1652300,584,0"


def test_stack_starts_both_and_stops_both(fake_binary, tmp_path):
    cfg = load_scenario("flat")
    inst = free_instance(30)
    opts = SitlStackOptions(fake_binary, "flat", ("sim.camera.noise_std=0",), instance=inst,
                            ap_params={"sim_rate_hz": 800}, log_dir=tmp_path)
    with SitlStack(cfg, opts) as st:
        assert st.mavlink_url == f"tcp:127.0.0.1:{5760 + 10 * inst}"
        assert st.bridge.ready["udp_port"] == 9002 + 10 * inst
        # the MJPEG server is up; no SITL packet yet, so no frame delivered yet
        with pytest.raises(urllib.error.HTTPError, match="503"):
            urllib.request.urlopen(st.video_url.replace("video.mjpg", "snapshot.jpg"), timeout=5)
    pids = (st.ardupilot.proc.pid, st.bridge.proc.pid)
    assert not any(_alive(p) for p in pids)
    params = read_parm_file((tmp_path / "arducopter-defaults.parm").read_text())
    assert params["MOT_THST_HOVER"] == cfg.sim.autopilot.hover_throttle_param
    assert params["SIM_RATE_HZ"] == 800 and params["FRAME_TYPE"] == 1
    assert "--home -35.3632610,149.1652300,584,0" in (tmp_path / "arducopter.log").read_text()


def test_a_failing_arducopter_stops_the_physics_too(fake_binary, monkeypatch):
    # --fake-exit: the stand-in exits at once, like arducopter with a bad model string
    orig = ArduPilotProcess.command
    monkeypatch.setattr(ArduPilotProcess, "command",
                        lambda self, d: orig(self, d) + ["--fake-exit"])
    st = SitlStack(load_scenario("flat"), SitlStackOptions(fake_binary, "flat",
                                                           instance=free_instance(30)))
    with pytest.raises(SitlError, match="exited with code 3"):
        st.start()
    assert st.bridge is not None and not st.bridge.running and st.bridge.returncode == 0


def test_ap_param_parsing():
    assert parse_ap_params(["sim_rate_hz=800", "GUID_TIMEOUT = 0.5"]) == {
        "SIM_RATE_HZ": 800.0, "GUID_TIMEOUT": 0.5}
    for bad in (["NOVALUE"], ["=3"], ["X=abc"]):
        with pytest.raises(ConfigError, match="--ap-param"):
            parse_ap_params(bad)


def test_sitl_defaults_yield_to_the_users_overrides():
    assert sitl_overrides([]) == ["flight.arm_timeout_s=240"]
    assert sitl_overrides(["flight.arm_timeout_s=30", "x.y=1"]) == ["flight.arm_timeout_s=30",
                                                                   "x.y=1"]


def test_cli_without_a_binary_is_a_usage_error(monkeypatch, capsys):
    monkeypatch.delenv("ARDUPILOT_SITL", raising=False)
    assert main(["sitl", "--scenario", "flat", "--headless"]) == 2
    assert "ARDUPILOT_SITL" in capsys.readouterr().err


def test_cli_unknown_scenario_is_a_usage_error(fake_binary, capsys):
    assert main(["sitl", "--arducopter", str(fake_binary), "--scenario", "no-such"]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_cli_no_heartbeat_is_a_link_error_and_nothing_survives(fake_binary, capsys, tmp_path):
    """The stand-in opens the port but never speaks MAVLink: the flight application cannot
    connect; the command says so (exit 4) and stops both processes (their ports are free)."""
    inst = free_instance(30)
    rc = main(["sitl", "--arducopter", str(fake_binary), "--scenario", "flat", "--headless",
               "--instance", str(inst), "--set", "link.connect_timeout_s=1",
               "--log-dir", str(tmp_path / "logs")])
    assert rc == 4
    assert "HEARTBEAT" in capsys.readouterr().err
    (run,) = (tmp_path / "logs").iterdir()
    assert "fake arducopter" in (run / "arducopter.log").read_text()
    assert port_free(5760 + 10 * inst)
    assert port_free(9002 + 10 * inst, socket.SOCK_DGRAM)
