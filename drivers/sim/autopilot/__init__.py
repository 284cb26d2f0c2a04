"""MAVLink autopilot emulators for the simulated world: ArduPilot Copter-like and PX4-like.

``make_emulator(world, cfg, transport)`` picks the personality from ``cfg.sim.autopilot``;
``emulator.update()`` is called by the runner after every physics tick (drivers/sim/runner.py).
"""

from __future__ import annotations

from typing import Any

from drivers.sim.autopilot.ardupilot import ArduPilotEmulator
from drivers.sim.autopilot.base import EmulatorBase
from drivers.transport import ByteTransport
from groundstation.config import Config
from groundstation.config.sim import AutopilotPersonality


def make_emulator(world: Any, cfg: Config, transport: ByteTransport) -> EmulatorBase:
    if cfg.sim.autopilot.personality is AutopilotPersonality.PX4:
        from drivers.sim.autopilot.px4 import Px4Emulator

        return Px4Emulator(world, cfg, transport)
    return ArduPilotEmulator(world, cfg, transport)


__all__ = ["ArduPilotEmulator", "EmulatorBase", "make_emulator"]
