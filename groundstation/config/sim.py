"""Configuration of the built-in simulator (world, vehicle physics, sensors, camera stream).

Owned by the simulator (drivers/sim); the ground station never reads it, except to fill the truth
fields of a report.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.config.spec import param


@dataclass(frozen=True)
class SimConfig:
    seed: int = param(1, lo=0, doc="seed of every random generator in the simulator")
