"""The contract suite's rig: real World + emulator served over real UDP on loopback, stepped in real
time by the runner, and a real driver connected to it (ArduPilotLink or Px4Link)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.px4 import Px4Link
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import UdpTransport
from groundstation.config import Config, load_config
from groundstation.core.types import AttitudeCommand, PositionSample, VelocitySample
from groundstation.ports import LinkEvent

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class Rig:
    kind: str
    cfg: Config
    world: World
    emu: Any
    runner: SimRunner
    transport: UdpTransport
    link: Any
    clock: MonotonicClock
    events: list[LinkEvent] = field(default_factory=list)
    t_rates_s: float = 0.0

    def poll(self) -> list[Any]:
        out = self.link.poll()
        self.events += [s for s in out if isinstance(s, LinkEvent)]
        return out

    def truth(self) -> Any:
        with self.runner.lock:
            return self.world.truth

    def height(self) -> float:
        return -float(self.truth().p_ned[2])

    def target(self, thrust_n: float, q: np.ndarray = LEVEL) -> None:
        self.link.send_attitude_target(AttitudeCommand(self.clock.now(), q, thrust_n))

    def fly(self, seconds: float, thrust_fn: Any, rate_hz: float = 20.0) -> None:
        """Send targets at ``rate_hz`` for ``seconds`` (thrust from ``thrust_fn()``), polling."""
        end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < end:
            self.target(thrust_fn())
            self.poll()
            nxt += 1.0 / rate_hz
            time.sleep(max(0.0, nxt - time.monotonic()))

    def settle_at(self, h_m: float, timeout_s: float = 25.0) -> None:
        """Climb to ``h_m`` and come to rest there (a PD on the true state: the initial
        condition)."""
        mg = self.world.hover_thrust_n
        end = time.monotonic() + timeout_s
        calm_since = None
        while time.monotonic() < end:
            tr = self.truth()
            e, vz = h_m + float(tr.p_ned[2]), -float(tr.v_ned[2])
            self.target(mg * (1.0 + min(max(0.4 * e - 0.3 * vz, -0.4), 0.4)))
            self.poll()
            calm = abs(e) < 0.1 and abs(vz) < 0.02
            calm_since = (calm_since or time.monotonic()) if calm else None
            if calm_since is not None and time.monotonic() - calm_since > 1.0:
                return
            time.sleep(0.05)
        raise AssertionError(f"did not settle at {h_m} m (h = {self.height():.2f} m)")

    def wait(self, pred: Any, timeout_s: float, step_s: float = 0.02) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.poll()
            if pred():
                return True
            time.sleep(step_s)
        return False


def make_rig(kind: str, overrides: tuple[str, ...] = ()) -> Rig:
    cfg = load_config(None, [f"sim.autopilot.personality={kind}", "sim.camera.rate_hz=5",
                             *overrides])
    world = World(cfg)
    transport = UdpTransport(bind=("127.0.0.1", 0))
    emu = make_emulator(world, cfg, transport)
    runner = SimRunner(world, emu)
    runner.start_realtime()
    clock = MonotonicClock()
    url = f"udpout:127.0.0.1:{transport.local_port}"
    link = ArduPilotLink(url, clock, cfg.link) if kind == "ardupilot" else Px4Link(url, clock,
                                                                                  cfg.link)
    return Rig(kind, cfg, world, emu, runner, transport, link, clock)


def tolerate(x: float, want: float, rel: float) -> bool:
    return abs(x - want) <= rel * want


__all__ = ["PositionSample", "VelocitySample", "Rig", "make_rig", "tolerate"]
