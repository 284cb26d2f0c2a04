"""Scenario and simulator configuration: every file loads; bad values name file, key and range."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.sim.world import load_true_camera
from groundstation.config import CONFIG_DIR, SCENARIO_DIR, ConfigError, load_config, load_scenario
from groundstation.config.sections import SlopeMode
from groundstation.core.camera import CameraKind

SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def test_the_required_scenarios_exist():
    required = {"paper-sim", "paper-experiment", "flat", "step", "wind", "video-dropout"}
    assert required <= set(SCENARIOS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_loads(name):
    cfg = load_scenario(name)
    assert cfg.name == name
    assert cfg.sim.terrain.segments
    d_star = cfg.control.v_star_mps / cfg.control.omega_star
    assert 0.5 <= d_star <= 10.0


def test_paper_scenarios_match_the_paper():
    sim = load_scenario("paper-sim")
    assert (sim.control.v_star_mps, sim.control.omega_star) == (0.5, 0.1)
    assert sim.window.theta0_deg == 20.0 and sim.window.n_points == 384
    assert sim.control.slope_mode is SlopeMode.ESTIMATED
    ramp = [s for s in sim.sim.terrain.segments if s.kind.value == "ramp"][0]
    assert ramp.slope == 0.25
    # the last 10+ s of a 90 s follow at 0.5 m/s are on the ramp
    flat_m = sum(s.length_m for s in sim.sim.terrain.segments[:1])
    assert flat_m / 0.5 < sim.flight.follow_time_s - 10.0
    exp = load_scenario("paper-experiment")
    assert (exp.control.v_star_mps, exp.control.omega_star) == (0.3, 0.3)
    assert exp.control.slope_mode is SlopeMode.IDENTITY
    assert 0.0073 < exp.control.kd / exp.control.kp < 2.67  # eq. (28)
    assert exp.sim.camera.rate_hz == 25.0 and exp.sim.camera.latency_s == 0.08
    assert exp.link.imu_rate_hz == 15.0
    flat_m = exp.sim.terrain.segments[0].length_m
    ramp_m = exp.sim.terrain.segments[1].length_m
    assert 1.0 <= flat_m <= 3.0 and flat_m + ramp_m > 0.3 * exp.flight.follow_time_s + 2.0
    step = load_scenario("step")
    assert any(s.kind.value == "step" and s.height_m > 0 for s in step.sim.terrain.segments)
    assert load_scenario("video-dropout").sim.camera.dropouts[0].duration_s == 2.0
    assert load_scenario("wind").sim.wind.gusts


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def test_unknown_sim_key_names_file_and_key(tmp_path):
    p = _write(tmp_path, "[sim.camera]\nlatency_ms = 80\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(p) in str(e.value) and "sim.camera.latency_ms" in str(e.value)


def test_out_of_range_values_name_file_key_and_range(tmp_path):
    p = _write(tmp_path, "[[sim.terrain.segments]]\nkind = \"ramp\"\nslope_pct = 400\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert str(p) in msg and "sim.terrain.segments[0].slope_pct" in msg and "[-200.0, 200.0]" in msg
    p = _write(tmp_path, "[sim]\nphysics_rate_hz = 100\n")
    msg = r"sim.physics_rate_hz = 100.0 is out of range: allowed \[200.0, 4000.0\]"
    with pytest.raises(ConfigError, match=msg):
        load_config(p)
    p = _write(tmp_path, "[[sim.terrain.segments]]\nkind = \"cliff\"\n")
    with pytest.raises(ConfigError,
                       match="sim.terrain.segments\\[0\\].kind = 'cliff': allowed one of"):
        load_config(p)
    p = _write(tmp_path,
               "[[sim.terrain.segments]]\nkind = \"ramp\"\nslope_pct = 25\nslope_deg = 14\n")
    with pytest.raises(ConfigError, match="either slope_pct or slope_deg"):
        load_config(p)
    with pytest.raises(ConfigError, match="unknown key 'sim.wind.speed'"):
        load_scenario("wind", ["sim.wind.speed=3"])


def test_camera_files_load_and_the_sim_camera_can_differ(tmp_path):
    for p in sorted((CONFIG_DIR / "cameras").glob("*.toml")):
        cfg = load_config(None, [f"camera.file={p}"])
        assert cfg.camera.model_at().width_px > 0
    cfg = load_scenario("flat", ["sim.camera.file=cameras/fisheye-160.toml"])
    true_cam = load_true_camera(cfg)
    assert true_cam.kind is CameraKind.FISHEYE
    assert cfg.camera.model_at().kind is CameraKind.PINHOLE  # what the ground station believes
    bad = _write(tmp_path, "[camera]\nfx = -3\n")
    with pytest.raises(ConfigError, match="camera.fx"):
        load_true_camera(load_config(None, [f"sim.camera.file={bad}"]))


def test_vehicle_file_loads():
    cfg = load_config(CONFIG_DIR / "vehicles" / "x4-flyer.toml")
    assert cfg.vehicle.mass_kg == 0.85 and cfg.sim.vehicle.hover_throttle == 0.36
