"""Configuration of the flight application: state machine, take-off and failsafes."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class FlightConfig:
    takeoff_height_m: float = param(1.0, lo=0.2, hi=50.0, unit="m")


@dataclass(frozen=True)
class FailsafeConfig:
    video_stale_s: float = param(0.3, lo=0.05, hi=5.0, unit="s")
