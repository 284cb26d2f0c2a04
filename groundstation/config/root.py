"""The whole configuration of one run, and loading it from TOML with overrides.

A scenario or config file is a partial TOML document over these defaults; ``--set dotted.key=value``
overrides apply last. Every error names the file, the key and the allowed range.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.config.flight import FailsafeConfig, FlightConfig
from groundstation.config.link import LinkConfig
from groundstation.config.sections import CameraConfig, ControlConfig, VehicleConfig, WindowConfig
from groundstation.config.sim import SimConfig
from groundstation.config.spec import (
    ConfigError,
    apply_overrides,
    from_dict,
    merge,
    param,
    validate,
)
from groundstation.config.vision import EstimatorConfig, FrontEndConfig, VideoConfig
from groundstation.config.web import WebConfig

#: configs/ at the top of the repository
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
SCENARIO_DIR = CONFIG_DIR / "scenarios"


@dataclass(frozen=True)
class Config:
    name: str = param("default", doc="scenario or configuration name")
    description: str = param("")
    vehicle: VehicleConfig = param(VehicleConfig())
    camera: CameraConfig = param(CameraConfig())
    window: WindowConfig = param(WindowConfig())
    control: ControlConfig = param(ControlConfig())
    frontend: FrontEndConfig = param(FrontEndConfig())
    estimator: EstimatorConfig = param(EstimatorConfig())
    video: VideoConfig = param(VideoConfig())
    link: LinkConfig = param(LinkConfig())
    flight: FlightConfig = param(FlightConfig())
    failsafe: FailsafeConfig = param(FailsafeConfig())
    web: WebConfig = param(WebConfig())
    sim: SimConfig = param(SimConfig())


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _resolve_camera_file(data: dict[str, Any], base: Path) -> dict[str, Any]:
    cam = data.get("camera")
    if isinstance(cam, Mapping) and cam.get("file"):
        p = Path(cam["file"])
        if not p.is_absolute():
            p = (base / p) if (base / p).exists() else CONFIG_DIR / p
        cam_data = read_toml(p)
        cam_table = cam_data.get("camera", cam_data)
        unknown = set(cam_table) - set(CameraConfig.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"{p}: unknown key 'camera.{sorted(unknown)[0]}'")
        rest = {k: v for k, v in cam.items() if k != "file"}
        data = merge(data, {"camera": merge(cam_table, rest) | {"file": str(p)}})
    return data


def build_config(data: Mapping[str, Any], overrides: Sequence[str] = (), *,
                 source: str = "<config>", base: Path | None = None) -> Config:
    """Validated :class:`Config` from a parsed mapping plus ``--set`` overrides."""
    merged = apply_overrides(Config, data, overrides)
    merged = _resolve_camera_file(merged, base or CONFIG_DIR)
    cfg = from_dict(Config, merged, source=source)
    validate(cfg, source=source)
    return cfg


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load a config file (or the defaults when ``path`` is None) with overrides."""
    if path is None:
        return build_config({}, overrides, source="<defaults>")
    p = Path(path)
    return build_config(read_toml(p), overrides, source=str(p), base=p.parent)


def scenario_path(name: str) -> Path:
    """configs/scenarios/NAME.toml, or NAME itself when it is a path to a file."""
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    q = SCENARIO_DIR / f"{name}.toml"
    if not q.exists():
        known = ", ".join(sorted(s.stem for s in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(f"unknown scenario {name!r} (known: {known or 'none'})")
    return q


def load_scenario(name: str, overrides: Sequence[str] = ()) -> Config:
    cfg = load_config(scenario_path(name), overrides)
    if cfg.name == "default":
        from dataclasses import replace

        cfg = replace(cfg, name=Path(name).stem)
    return cfg
