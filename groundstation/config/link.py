"""Configuration of the vehicle link (MAVLink rates, timeouts, parameters)."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class LinkConfig:
    imu_rate_hz: float = param(15.0, lo=1.0, hi=250.0, unit="Hz", doc="IMU path rate (paper: 15 Hz)")
