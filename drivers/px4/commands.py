"""The PX4 driver's commands: arm/disarm (MAVSDK action, or COMMAND_LONG for a forced disarm),
mode changes confirmed by the HEARTBEAT (OFFBOARD through MAVSDK's offboard plugin), take-off.
Refusals carry PX4's STATUSTEXT reasons.

A mixin of :class:`drivers.px4.link.Px4Link` (its clock, lock, MAVSDK plugins and status), kept
apart so that each module stays one concept.
"""

from __future__ import annotations

from typing import Any

from drivers.mavlink.modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MODES
from groundstation.core.types import FlightMode
from groundstation.ports import CommandResult


class Px4Commands:
    """``arm``, ``disarm``, ``set_mode``, ``takeoff`` (see the module docstring)."""

    # state provided by Px4Link
    cfg: Any
    clock: Any
    action: Any
    offboard: Any
    _lock: Any
    _texts: Any
    _status: Any
    _pending_mode: Any
    _pending_arm: Any
    _last_target_s: float | None
    _offboard_active: bool

    def _need(self) -> None: ...

    def _command_long(self, command: int, params: list[float], timeout_s: float) -> int | None: ...

    # --- commands -----------------------------------------------------------------------------

    def _reasons(self, t0: float) -> tuple[str, ...]:
        self.clock.sleep(self.cfg.statustext_grace_s)
        with self._lock:
            return tuple(s.text for s in self._texts if s.t_recv_s >= t0 and s.severity <= 4)

    def arm(self, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(True, False, timeout_s)

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(False, force, timeout_s)

    def _arm_disarm(self, arm: bool, force: bool, timeout_s: float) -> CommandResult:
        self._need()
        t0 = self.clock.now()
        with self._lock:
            self._pending_arm = (arm, t0 + timeout_s + 2.0)
        if force:
            res = self._command_long(400, [1.0 if arm else 0.0, 21196.0], timeout_s)
            ok = res == 0
            code = res
        else:
            try:
                (self.action.arm if arm else self.action.disarm)()
                ok, code = True, 0
            except Exception as exc:  # ActionError with an ActionResult
                ok, code = False, int(getattr(exc, "result", -1))
        if ok:
            deadline = t0 + timeout_s
            while ((self._status is None or self._status.armed != arm)
                   and self.clock.now() < deadline):
                self.clock.sleep(0.02)
            return CommandResult(True, 0)
        reasons = self._reasons(t0) or (f"{'arm' if arm else 'disarm'} refused (result {code})",)
        return CommandResult(False, code, reasons)

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        self._need()
        if mode not in PX4_MODES:
            return CommandResult(False, None, (f"{mode.value} is not a PX4 mode",))
        t0 = self.clock.now()
        if self._status is not None and self._status.mode is mode:
            return CommandResult(True, 0)
        with self._lock:
            self._pending_mode = (mode, t0 + max(timeout_s, self.cfg.mode_confirm_timeout_s) + 1.0)
        if mode is FlightMode.OFFBOARD:
            if self._last_target_s is None:
                return CommandResult(False, None, ("offboard needs the setpoint stream first: send "
                                                   "attitude targets before set_mode(OFFBOARD)",))
            try:
                self.offboard.start()
            except Exception as exc:  # OffboardError
                return CommandResult(False, int(getattr(exc, "result", -1)),
                                     self._reasons(t0) or (f"offboard start: {exc}",))
            self._offboard_active = True
            self._last_target_s = self.clock.now()
        else:
            main, sub = PX4_MODES[mode]
            res = self._command_long(176, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(main), int(sub)],
                                     timeout_s)
            if res != 0:
                return CommandResult(False, res, self._reasons(t0) or
                                     (f"mode {mode.value}: result {res}",))
        deadline = self.clock.now() + self.cfg.mode_confirm_timeout_s
        while self.clock.now() < deadline:
            if self._status is not None and self._status.mode is mode:
                return CommandResult(True, 0)
            if mode is FlightMode.OFFBOARD:  # MAVSDK keeps the stream: no watchdog stop meanwhile
                self._last_target_s = self.clock.now()
            self.clock.sleep(0.02)
        return CommandResult(False, 0, (f"mode {mode.value} not shown by the HEARTBEAT",))

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        self._need()
        t0 = self.clock.now()
        try:
            self.action.set_takeoff_altitude(float(height_m))
            self.action.takeoff()
        except Exception as exc:  # ActionError
            return CommandResult(False, int(getattr(exc, "result", -1)),
                                 self._reasons(t0) or (f"take-off: {exc}",))
        return CommandResult(True, 0)
