"""Validated configuration (TOML → frozen dataclasses). Imports only the core."""

from groundstation.config.root import (
    CONFIG_DIR,
    SCENARIO_DIR,
    Config,
    build_config,
    load_config,
    load_scenario,
    scenario_path,
)
from groundstation.config.spec import ConfigError, from_dict, to_dict

__all__ = [
    "CONFIG_DIR",
    "SCENARIO_DIR",
    "Config",
    "ConfigError",
    "build_config",
    "from_dict",
    "load_config",
    "load_scenario",
    "scenario_path",
    "to_dict",
]
