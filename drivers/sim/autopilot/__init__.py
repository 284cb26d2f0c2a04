"""MAVLink autopilot emulators for the simulated world: ArduPilot Copter-like and PX4-like.

``make_emulator(world, cfg, transport)`` picks the personality from ``cfg.sim.autopilot``;
``emulator.update()`` is called by the runner after every physics tick (drivers/sim/runner.py).
"""

from __future__ import annotations

from typing import Any

from drivers.mavlink.signing import load_key, wall_timestamp
from drivers.sim.autopilot.ardupilot import ArduPilotEmulator
from drivers.sim.autopilot.base import EmulatorBase
from drivers.transport import ByteTransport
from groundstation.config import Config
from groundstation.config.sim import AutopilotPersonality


def make_emulator(world: Any, cfg: Config, transport: ByteTransport) -> EmulatorBase:
    """The emulator of ``cfg.sim.autopilot.personality``. With ``link.signing_key_file`` set and
    ``link.signing_setup`` off, the simulated vehicle already holds the ground station's key (it
    signs and verifies from boot); with ``signing_setup`` on it waits for SETUP_SIGNING."""
    emu: EmulatorBase
    if cfg.sim.autopilot.personality is AutopilotPersonality.PX4:
        from drivers.sim.autopilot.px4 import Px4Emulator

        emu = Px4Emulator(world, cfg, transport)
    else:
        emu = ArduPilotEmulator(world, cfg, transport)
    if cfg.link.signing_key_file and not cfg.link.signing_setup:
        emu.provision_signing(load_key(cfg.link.signing_key_file), wall_timestamp())
    return emu


__all__ = ["ArduPilotEmulator", "EmulatorBase", "make_emulator"]
