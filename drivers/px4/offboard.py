"""The PX4 driver's offboard stream: attitude setpoints through MAVSDK's offboard plugin, and the
watchdog that stops offboard when the application stops sending.

MAVSDK repeats the last setpoint at 20 Hz by itself, which would hide a stalled application from
PX4's COM_OF_LOSS_T failsafe; so when no target came for ``cfg.px4_target_stale_s`` while offboard is
active, :meth:`Px4Offboard.watchdog` calls ``Offboard.stop()`` (PX4 switches to Hold; the HEARTBEAT
then reports the uncommanded mode change).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING

from groundstation.config.link import LinkConfig
from groundstation.core.types import FlightMode
from groundstation.ports import Clock, CommandRejected

if TYPE_CHECKING:
    from mavsdk.plugins.offboard.offboard import Offboard

log = logging.getLogger("drivers.px4.link")


class Px4Offboard:
    """Owns the offboard plugin, the time of the last target and whether offboard is active."""

    def __init__(self, offboard: Offboard, clock: Clock, cfg: LinkConfig):
        self._offboard = offboard
        self._clock = clock
        self._cfg = cfg
        self._lock = threading.Lock()
        self._last_target_s: float | None = None
        self._active = False
        self.watchdog_stops = 0

    @property
    def streaming(self) -> bool:
        """At least one setpoint was sent (PX4 needs the stream before switching to OFFBOARD)."""
        return self._last_target_s is not None

    def set_attitude(self, roll_deg: float, pitch_deg: float, yaw_deg: float,
                     thrust: float) -> float:
        """One setpoint (normalised thrust 0..1); returns how long handing it to MAVSDK took."""
        from mavsdk.plugins.offboard.offboard import Attitude

        sp = Attitude(roll_deg, pitch_deg, yaw_deg, thrust)
        t0 = time.perf_counter()
        try:
            self._offboard.set_attitude(sp)
        except Exception as exc:  # OffboardError
            raise CommandRejected(f"offboard set_attitude: {exc}") from None
        write_s = time.perf_counter() - t0
        self._last_target_s = self._clock.now()
        return write_s

    def start(self) -> None:
        """``Offboard.start()`` (raises MAVSDK's OffboardError); the watchdog is armed."""
        self._offboard.start()
        with self._lock:
            self._active = True
            self._last_target_s = self._clock.now()

    @property
    def active(self) -> bool:
        with self._lock:
            return self._active

    def stop(self) -> None:
        """``Offboard.stop()`` (PX4 goes to Hold; raises MAVSDK's OffboardError): before any other
        mode change, or MAVSDK's stop, sent later by the watchdog, overrides that mode."""
        with self._lock:
            self._active = False
        self._offboard.stop()

    def keep_alive(self) -> None:
        """While waiting for PX4 to show OFFBOARD: MAVSDK keeps the stream, no watchdog stop."""
        self._last_target_s = self._clock.now()

    def on_mode_change(self, mode: FlightMode) -> None:
        """The vehicle left OFFBOARD (the pilot, a failsafe, the watchdog): disarm the watchdog."""
        if mode is not FlightMode.OFFBOARD:
            with self._lock:
                self._active = False

    def watchdog(self, now: float) -> None:
        with self._lock:
            last = self._last_target_s
            stale = (self._active and last is not None
                     and now - last > self._cfg.px4_target_stale_s)
            if stale:
                self._active = False
                self.watchdog_stops += 1
        if not stale:
            return
        log.warning("no attitude target for %.2f s: stopping offboard", now - (last or now))
        try:
            self._offboard.stop()
        except Exception as exc:  # OffboardError: the vehicle decides (COM_OF_LOSS_T)
            log.warning("offboard stop: %s", exc)
