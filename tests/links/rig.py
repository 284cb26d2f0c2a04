"""The contract suite's rig: real World + emulator served over real UDP on loopback, stepped in real
time by the runner, and a real driver connected to it (ArduPilotLink or Px4Link).

The contract tests see a rig only through :class:`FlightRig`'s helpers and the few questions every
rig answers (``truth()``, ``hover_thrust_n``, ``true_clock_offset_s()``, ``estimator_ready()``,
``pilot_switch()``, ``cut_link()``): the same test bodies run against real PX4 SITL
(``tests/links/px4rig.py``)."""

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
from drivers.sim.world import PilotEvent, World
from drivers.transport import UdpTransport
from groundstation.config import Config, load_config
from groundstation.core.types import AttitudeCommand, FlightMode, PositionSample, VelocitySample
from groundstation.ports import LinkEvent

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


class FlightRig:
    """The helpers the contract tests fly with; a rig gives ``link``, ``clock``, ``events``,
    ``truth()`` (``p_ned``, ``v_ned``, ``on_ground``, ``R_ned_frd``) and ``hover_thrust_n``."""

    link: Any
    clock: MonotonicClock
    events: list[LinkEvent]
    learn_hover = False
    """settle_at also learns the hover throttle (a real autopilot's is not known exactly)"""
    calm_vz_mps = 0.02
    """settle_at: at rest below this climb rate (a real autopilot's estimate is noisier)"""

    @property
    def hover_thrust_n(self) -> float:
        raise NotImplementedError

    def truth(self) -> Any:
        raise NotImplementedError

    def poll(self) -> list[Any]:
        out = self.link.poll()
        self.events += [s for s in out if isinstance(s, LinkEvent)]
        return out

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
        mg = self.hover_thrust_n
        end = time.monotonic() + timeout_s
        calm_since = None
        bias, calm_ratios = 0.0, []  # the integral (learn_hover only)
        while time.monotonic() < end:
            tr = self.truth()
            e, vz = h_m + float(tr.p_ned[2]), -float(tr.v_ned[2])
            if self.learn_hover and abs(e) < 0.3:  # no wind-up in the climb
                bias = min(max(bias + 0.02 * 0.05 * e, -0.3), 0.3)
            ratio = 1.0 + min(max(0.4 * e - 0.3 * vz + bias, -0.4), 0.4)
            self.target(mg * ratio)
            self.poll()
            calm = abs(e) < 0.1 and abs(vz) < self.calm_vz_mps
            calm_since = (calm_since or time.monotonic()) if calm else None
            calm_ratios = calm_ratios + [ratio] if calm else []
            if calm_since is not None and time.monotonic() - calm_since > (
                    3.0 if self.learn_hover else 1.0):
                if self.learn_hover:
                    self.on_hover_learned(sum(calm_ratios) / len(calm_ratios))
                return
            time.sleep(0.05)
        raise AssertionError(f"did not settle at {h_m} m (h = {self.height():.2f} m)")

    def on_hover_learned(self, ratio: float) -> None:
        """settle_at found the vehicle at rest with ``ratio`` times the assumed hover thrust."""

    def wait(self, pred: Any, timeout_s: float, step_s: float = 0.02) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.poll()
            if pred():
                return True
            time.sleep(step_s)
        return False


@dataclass
class Rig(FlightRig):
    """The emulator's rig (the simulator's truth, its clock, its scripted pilot)."""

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
    system_id = 1
    firmware_prefix = ""
    real = False
    estimator_words = ("EKF3", "ekf2")
    """an arming refusal before the estimator is ready names it"""

    @property
    def estimator_streams(self) -> tuple[str, ...]:
        """streams the vehicle sends only once its estimator is ready (PX4)"""
        return ("ATTITUDE", "GLOBAL_POSITION_INT") if self.kind == "px4" else ()

    @property
    def estimator_wait_s(self) -> float:
        return self.cfg.sim.autopilot.estimator_ready_s + 2.0

    @property
    def autopilot(self) -> str:
        return self.kind

    @property
    def hover_thrust_n(self) -> float:
        return self.world.hover_thrust_n

    @property
    def hover_throttle(self) -> float:
        """the TRUE hover throttle"""
        return self.world.hover_throttle

    @property
    def hover_param(self) -> float:
        """MOT_THST_HOVER / MPC_THR_HOVER as the vehicle's parameters hold it"""
        return 0.39

    def truth(self) -> Any:
        with self.runner.lock:
            return self.world.truth

    def true_clock_offset_s(self) -> float:
        with self.runner.lock:
            return self.runner.realtime_epoch_s + self.world.t_s - self.emu.time_boot_s

    def estimator_ready(self) -> bool:
        return bool(self.emu.estimator_ready)

    def pilot_switch(self) -> tuple[FlightMode, float]:
        """The pilot's mode switch (ALT_HOLD on the RC): the mode, and when (monotonic)."""
        with self.runner.lock:
            self.emu.pilot_event(PilotEvent(self.world.t_s, "mode", "ALT_HOLD"))
            return FlightMode.ALT_HOLD, time.monotonic()

    def cut_link(self) -> None:
        self.runner.stop()
        self.transport.close()

    def close(self) -> None:
        self.link.close()
        self.runner.stop()
        self.transport.close()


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
    rig = Rig(kind, cfg, world, emu, runner, transport, link, clock)
    rig.firmware_prefix = "4.7" if kind == "ardupilot" else "1.15"
    return rig


def tolerate(x: float, want: float, rel: float) -> bool:
    return abs(x - want) <= rel * want


__all__ = ["FlightRig", "PositionSample", "VelocitySample", "Rig", "make_rig", "tolerate"]
