"""ArduPilot SITL plus our physics, started together and always stopped together.

    with SitlStack(SitlStackOptions(binary, "paper-experiment", overrides)) as stack:
        stack.mavlink_url     # tcp:127.0.0.1:5760 (+10 N): connect the ground station here
        stack.video_url       # http://127.0.0.1:PORT/video.mjpg: the simulated camera
        stack.truth()         # latest TruthState, stack.truth_history() for the report

Order: pick a free SITL instance (its MAVLink and JSON ports), start the physics process on the JSON
port, then ``arducopter --model JSON:127.0.0.1 --speedup 1 -I N --defaults <run parm>`` (which SITL
waits for nothing but a MAVLink client; the physics answers its first servo packet). Stopping in the
reverse order: ArduPilot first (SIGTERM is still honoured while the physics answers), then the
physics.

The run's parameter file is configs/ardupilot/x4-flyer.parm plus, from the scenario:
``MOT_THST_HOVER = sim.autopilot.hover_throttle_param`` (what the autopilot believes at boot, as for
the built-in emulator; 0 = the model's true hover throttle ``sim.vehicle.hover_throttle``), the
rangefinder lines when requested, and any ``--ap-param NAME=VALUE``. ``--home`` comes from
``sim.autopilot.home_*`` and ``sim.vehicle.start_yaw_deg``; the physics uses the same home altitude
for its air density.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from drivers.sim.world import TruthState
from drivers.sitl.bridge import JSON_PORT
from drivers.sitl.process import (
    DEFAULT_PARM,
    ArduPilotOptions,
    ArduPilotProcess,
    SitlError,
    free_instance,
)
from drivers.sitl.remote import BridgeProcess, BridgeProcessOptions, TimedTruth
from groundstation.config import Config

log = logging.getLogger(__name__)

RANGEFINDER_PARAMS: dict[str, float] = {
    "RNGFND1_TYPE": 100.0,  # SITL: the distance comes from the physics' rng_1
    "RNGFND1_ORIENT": 25.0,  # pointing down
    "RNGFND1_MIN": 0.05,
    "RNGFND1_MAX": 40.0,
}


@dataclass(frozen=True)
class SitlStackOptions:
    binary: Path
    scenario: str
    overrides: Sequence[str] = ()
    parm: Path = DEFAULT_PARM
    ap_params: Mapping[str, float] = field(default_factory=dict)
    instance: int | None = None
    """None = the first free one"""
    rangefinder: bool = False
    video: bool = True
    log_dir: Path | None = None
    speedup: float = 1.0
    start_timeout_s: float = 60.0


def scenario_params(cfg: Config, rangefinder: bool = False) -> dict[str, float]:
    """The parameter lines a scenario adds to the parameter file."""
    ap = cfg.sim.autopilot
    hover = ap.hover_throttle_param or cfg.sim.vehicle.hover_throttle
    out = {"MOT_THST_HOVER": float(hover)}
    if rangefinder:
        out.update(RANGEFINDER_PARAMS)
    return out


def home_arg(cfg: Config) -> str:
    ap = cfg.sim.autopilot
    return (f"{ap.home_lat_deg:.7f},{ap.home_lon_deg:.7f},{ap.home_alt_m:g},"
            f"{cfg.sim.vehicle.start_yaw_deg:g}")


class SitlStack:
    def __init__(self, cfg: Config, options: SitlStackOptions) -> None:
        self.cfg = cfg
        self.options = options
        self.bridge: BridgeProcess | None = None
        self.ardupilot: ArduPilotProcess | None = None
        self.instance: int | None = None

    def start(self) -> None:
        o = self.options
        try:
            self.instance = free_instance() if o.instance is None else o.instance
            log_dir = Path(o.log_dir) if o.log_dir else None
            self.bridge = BridgeProcess(BridgeProcessOptions(
                o.scenario, tuple(o.overrides), udp_port=JSON_PORT + 10 * self.instance,
                parm=o.parm, rangefinder=o.rangefinder, video=o.video, log_dir=log_dir,
                start_timeout_s=o.start_timeout_s))
            self.bridge.start()
            params = scenario_params(self.cfg, o.rangefinder)
            params.update({k.upper(): float(v) for k, v in o.ap_params.items()})
            self.ardupilot = ArduPilotProcess(ArduPilotOptions(
                Path(o.binary), defaults=o.parm, extra_params=params, instance=self.instance,
                speedup=o.speedup, home=home_arg(self.cfg), log_dir=log_dir,
                start_timeout_s=o.start_timeout_s))
            self.ardupilot.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """ArduPilot first, then the physics; safe to call repeatedly and after a failed start."""
        if self.ardupilot is not None:
            self.ardupilot.stop()
        if self.bridge is not None:
            self.bridge.stop()

    def __enter__(self) -> SitlStack:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- for the flight application ---------------------------------------------------------------

    @property
    def mavlink_url(self) -> str:
        if self.ardupilot is None:
            raise SitlError("SITL is not running")
        return self.ardupilot.mavlink_url

    @property
    def video_url(self) -> str:
        url = None if self.bridge is None else self.bridge.mjpeg_url
        if url is None:
            raise SitlError("the physics process serves no video")
        return url

    def truth(self) -> TruthState | None:
        return None if self.bridge is None else self.bridge.latest_truth()

    def truth_history(self) -> list[TimedTruth]:
        return [] if self.bridge is None else self.bridge.history()
