"""Lockstep rig: World + emulator + ArduPilotLink(threaded=False) in one process on simulated time,
still through MAVLink encode/decode over an in-memory pipe."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.mavlink import ArduPilotLink
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import RunnerClock, SimRunner
from drivers.sim.world import World
from drivers.transport import PipeEnd, pipe_pair
from groundstation.config import Config, build_config
from groundstation.core.types import AttitudeCommand, FlightMode
from groundstation.ports import LinkEvent

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class LockRig:
    cfg: Config
    world: World
    emu: Any
    runner: SimRunner
    clock: RunnerClock
    link: ArduPilotLink
    vehicle_end: PipeEnd
    samples: list[Any] = field(default_factory=list)

    @property
    def events(self) -> list[LinkEvent]:
        return [s for s in self.samples if isinstance(s, LinkEvent)]

    def poll(self) -> list[Any]:
        out = self.link.poll()
        self.samples += out
        return out

    def height(self) -> float:
        return -float(self.world.truth.p_ned[2])

    def target(self, thrust_n: float, q: np.ndarray = LEVEL) -> None:
        self.link.send_attitude_target(AttitudeCommand(self.clock.now(), q, thrust_n))

    def fly(self, seconds: float, thrust_fn: Any, period_s: float = 0.05) -> None:
        end = self.clock.now() + seconds
        while self.clock.now() < end - 1e-9:
            self.target(thrust_fn())
            self.clock.sleep(period_s)
            self.poll()

    def idle(self, seconds: float) -> None:
        end = self.clock.now() + seconds
        while self.clock.now() < end - 1e-9:
            self.clock.sleep(0.05)
            self.poll()

    def settle_at(self, h_m: float, max_s: float = 30.0) -> None:
        mg = self.world.hover_thrust_n

        def thrust() -> float:
            tr = self.world.truth
            e, vz = h_m + float(tr.p_ned[2]), -float(tr.v_ned[2])
            return mg * (1.0 + min(max(0.4 * e - 0.3 * vz, -0.4), 0.4))

        end = self.clock.now() + max_s
        while self.clock.now() < end:
            self.fly(0.5, thrust)
            tr = self.world.truth
            if abs(h_m + tr.p_ned[2]) < 0.05 and abs(tr.v_ned[2]) < 0.01:
                return
        raise AssertionError(f"did not settle at {h_m} m")

    def ready_to_fly(self) -> None:
        """GUIDED_NOGPS, thrust set-up, wait for the estimator, arm, spool up."""
        link = self.link
        assert link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
        setup = link.params.prepare_attitude_control()
        assert setup.thrust_is_thrust
        link.set_hover_throttle(self.world.hover_throttle, self.world.hover_thrust_n)
        wait = self.cfg.sim.autopilot.estimator_ready_s - self.emu.time_boot_s + 0.05
        if wait > 0:
            self.idle(wait)
        assert link.commands.arm().accepted
        self.fly(self.cfg.sim.autopilot.spool_up_s + 0.1, lambda: 0.2 * self.world.hover_thrust_n)


def make_lockrig(overrides: tuple[str, ...] = (), data: dict[str, Any] | None = None,
                 epoch_s: float = 1000.0, emulator_cls: Any = None) -> LockRig:
    cfg = build_config(data or {}, ["sim.camera.rate_hz=1", *overrides])
    world = World(cfg)
    gs_end, vehicle_end = pipe_pair()
    emu = (emulator_cls or make_emulator)(world, cfg, vehicle_end)
    runner = SimRunner(world, emu)
    clock = RunnerClock(runner, epoch_s)
    link = ArduPilotLink(gs_end, clock, cfg.link, threaded=False)
    return LockRig(cfg, world, emu, runner, clock, link, vehicle_end)
