"""The contract suite's rig against real PX4 SITL (v1.15 SIH): ``PX4_SITL`` names the build
directory (``build/px4_sitl_default``; how to build it: README, "Real PX4 SITL").

PX4 runs on a free instance (drivers/px4/sitl.py) and is always stopped; Px4Link connects to its
offboard link as a user would (``udpin://0.0.0.0:14540 + N``), and a plain pymavlink observer on
its GCS link (drivers/px4/observer.py) answers what the emulator's rig reads from the simulator:

- ``truth()``: PX4's own estimate (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, EXTENDED_SYS_STATE at
  up to 50 Hz on that link): SIH keeps its true state inside PX4;
- ``true_clock_offset_s()``: from the observer's stream stamps, without TIMESYNC;
- ``estimator_ready()``: SYS_STATUS's pre-arm bit (what MAVSDK's ``is_armable`` reads);
- ``pilot_switch()``: a second GCS switches to Hold (MAV_CMD_DO_SET_MODE): SIH has no RC, and PX4
  refuses the manual modes (ALTCTL, POSCTL) without one;
- ``cut_link()``: PX4 is stopped (SIGTERM).

The hover throttle is SIH's physics, ``SIH_MASS g / (4 SIH_T_MAX)`` (thrust linear in the
command), refined by ``settle_at`` (``learn_hover``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink.modes import Px4AutoSub, Px4Main
from drivers.px4 import Px4Link
from drivers.px4.observer import Px4Observer
from drivers.px4.sitl import Px4Sitl, Px4SitlOptions, check_build
from groundstation.config import Config, load_config
from groundstation.core.frames import GRAVITY_MPS2
from groundstation.core.types import FlightMode
from groundstation.ports import LinkEvent
from tests.links.rig import FlightRig

BUILD = os.environ.get("PX4_SITL", "")
SKIP_REASON = ("PX4_SITL is not set (a PX4 SITL build directory, e.g. "
               "PX4-Autopilot/build/px4_sitl_default; build: README 'Real PX4 SITL')")


def skip_marks() -> list[Any]:
    """``px4`` + skipped with the reason unless PX4_SITL names a usable build."""
    why = SKIP_REASON if not BUILD else check_build(Path(BUILD))
    marks = [pytest.mark.px4]
    if why is not None:
        marks.append(pytest.mark.skip(reason=why if not BUILD else f"PX4_SITL={BUILD}: {why}"))
    return marks


PX4_SITL_PARAM = pytest.param("px4-sitl", marks=skip_marks(), id="px4-sitl")


@dataclass
class Px4SitlRig(FlightRig):
    cfg: Config
    px4: Px4Sitl
    observer: Px4Observer
    link: Any
    clock: MonotonicClock
    mass_kg: float
    hover_throttle: float
    """SIH's hover throttle (physics), then as settle_at learned it"""
    hover_param: float
    """MPC_THR_HOVER as read by the observer"""
    events: list[LinkEvent] = field(default_factory=list)
    t_rates_s: float = 0.0
    kind = "px4-sitl"
    autopilot = "px4"
    real = True
    learn_hover = True
    calm_vz_mps = 0.1
    firmware_prefix = "1.15"
    estimator_words = ("Preflight Fail", "ekf2", "EKF", "health failures")
    estimator_wait_s = 60.0
    estimator_streams = ("ATTITUDE", "GLOBAL_POSITION_INT")

    @property
    def system_id(self) -> int:
        return self.px4.system_id

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_MPS2

    def on_hover_learned(self, ratio: float) -> None:
        self.hover_throttle *= ratio
        self.link.set_hover_throttle(self.hover_throttle, self.hover_thrust_n)

    def truth(self) -> Any:
        pose = self.observer.pose()
        if pose is None:
            raise AssertionError("no LOCAL_POSITION_NED / ATTITUDE_QUATERNION from PX4 yet")
        return pose

    def true_clock_offset_s(self) -> float:
        off = self.observer.clock_offset_s()
        if off is None:
            raise AssertionError("the observer has no stamped message from PX4")
        return off

    def estimator_ready(self) -> bool:
        return self.observer.armable()

    def pilot_switch(self) -> tuple[FlightMode, float]:
        t = time.monotonic()
        self.observer.set_mode(int(Px4Main.AUTO), int(Px4AutoSub.LOITER))
        return FlightMode.HOLD, t

    def cut_link(self) -> None:
        self.px4.stop()

    def close(self) -> None:
        self.link.close()
        self.observer.stop()
        self.px4.stop()


def make_px4_sitl_rig(overrides: tuple[str, ...] = ()) -> Px4SitlRig:
    """PX4 started, the observer seeing its stream; Px4Link made, not connected."""
    cfg = load_config(None, ["link.autopilot=px4", *overrides])
    px4 = Px4Sitl(Px4SitlOptions(Path(BUILD))).start()
    clock = MonotonicClock()
    observer = None
    try:
        observer = Px4Observer(px4.gcs_url, clock).start()
        # no attitude before the EKF is aligned (30-40 s): the heartbeat and parameters only
        if not observer.wait(lambda o: o.target_system is not None, 30.0):
            raise AssertionError(f"no HEARTBEAT from PX4 on {px4.gcs_url}: {px4.output()[-800:]}")
        mass = observer.param("SIH_MASS")
        t_max = observer.param("SIH_T_MAX")
        hover_param = observer.param("MPC_THR_HOVER")
    except BaseException:
        if observer is not None:
            observer.stop()
        px4.stop()
        raise
    link = Px4Link(px4.offboard_url, clock, cfg.link)
    return Px4SitlRig(cfg, px4, observer, link, clock, mass, mass * GRAVITY_MPS2 / (4 * t_max),
                      hover_param)
