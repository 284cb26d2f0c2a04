"""Configuration: defaults validate, unknown keys and out-of-range values fail with file/key/range."""

import pytest

from groundstation.config import ConfigError, build_config, load_config, to_dict
from groundstation.config.spec import parse_override


def test_defaults_load_and_round_trip(tmp_path):
    cfg = load_config()
    assert cfg.control.kp > 0 and cfg.window.n_points == 384
    import tomllib

    # the resolved config, written as TOML-compatible data, loads back to the same thing
    data = to_dict(cfg)
    assert build_config(data) == cfg
    assert tomllib  # keep import used


def test_unknown_key_names_file_and_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[control]\nkpp = 2.0\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert str(p) in str(e.value) and "control.kpp" in str(e.value)


def test_out_of_range_names_range(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[window]\ntheta0_deg = 95.0\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert "window.theta0_deg" in msg and "[2.0, 60.0]" in msg and str(p) in msg


def test_wrong_type_and_enum_choice(tmp_path):
    with pytest.raises(ConfigError, match="control.kp must be a number"):
        build_config({"control": {"kp": "fast"}})
    with pytest.raises(ConfigError, match="slope_mode"):
        build_config({"control": {"slope_mode": "guess"}})
    with pytest.raises(ConfigError, match="must be a table"):
        build_config({"control": 3})


def test_overrides():
    cfg = load_config(None, ["control.kp=3.5", "control.slope_mode=estimated", "name=x"])
    assert cfg.control.kp == 3.5 and cfg.control.slope_mode.value == "estimated" and cfg.name == "x"
    with pytest.raises(ConfigError, match="unknown key 'control.nope'"):
        load_config(None, ["control.nope=1"])
    with pytest.raises(ConfigError, match="expected dotted.key=value"):
        load_config(None, ["control.kp"])
    assert parse_override("a.b=[1, 2]") == (["a", "b"], [1, 2])
    assert parse_override("a=hello") == (["a"], "hello")


def test_camera_file(tmp_path):
    cam = tmp_path / "cam.toml"
    cam.write_text("[camera]\nwidth_px = 640\nheight_px = 480\nfx = 400.0\ndist = [0.1, -0.02]\n")
    cfg = build_config({"camera": {"file": str(cam), "mount_pitch_deg": 5.0}})
    m = cfg.camera.model_at()
    assert m.width_px == 640 and m.fx == 400.0 and m.dist[:2] == (0.1, -0.02)
    assert cfg.camera.mount_pitch_deg == 5.0
    cam.write_text("[camera]\nfocal = 3\n")
    with pytest.raises(ConfigError, match="camera.focal"):
        build_config({"camera": {"file": str(cam)}})
