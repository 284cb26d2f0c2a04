"""The ArduPilot driver's commands: COMMAND_LONG with resends until the final COMMAND_ACK, arm and
disarm (forced with the 21196 magic), mode changes confirmed by the HEARTBEAT, take-off. A refusal
carries the STATUSTEXT reasons ArduPilot printed after the command (its pre-arm checks say why).

A mixin of :class:`drivers.mavlink.ardupilot.ArduPilotLink` (its session, clock, configuration and
the COMMAND_ACK table filled by its reader), kept apart so that each module stays one concept.
"""

from __future__ import annotations

from typing import Any

from drivers.mavlink.codec import mav
from drivers.mavlink.modes import COPTER_MODES, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
from groundstation.core.types import FlightMode
from groundstation.ports import CommandResult

FORCE_DISARM = 21196.0
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}


class ArduPilotCommands:
    """``arm``, ``disarm``, ``set_mode``, ``takeoff`` (see the module docstring)."""

    # state provided by ArduPilotLink
    cfg: Any
    clock: Any
    session: Any
    _acks: dict[int, Any]
    _status: Any
    _pending_mode: Any
    _pending_arm: Any

    def _alive(self) -> None: ...

    def _command(self, cmd: int, params: list[float], timeout_s: float) -> int | None:
        """COMMAND_LONG with resends; the final MAV_RESULT, or None without an ACK."""
        s = self.session
        self._alive()
        deadline = self.clock.now() + timeout_s
        for attempt in range(self.cfg.command_retries + 1):
            t_sent = self.clock.now()
            with s.lock:
                self._acks.pop(cmd, None)
            s.command_long(cmd, params, attempt)
            wait = min(self.cfg.command_timeout_s, deadline - t_sent)
            got = s.wait_until(lambda: cmd in self._acks and self._acks[cmd][0] != 5, wait)
            if got:
                return self._acks[cmd][0]
            if self.clock.now() >= deadline:
                break
        self._alive()
        return None

    def _reasons_since(self, t0: float) -> tuple[str, ...]:
        s = self.session
        if self.cfg.statustext_grace_s > 0:
            s.wait_until(lambda: False, self.cfg.statustext_grace_s)
        return tuple(st.text for st in s.texts_since(t0) if st.severity <= mav.MAV_SEVERITY_WARNING)

    def _result(self, res: int | None, t0: float, what: str) -> CommandResult:
        if res == mav.MAV_RESULT_ACCEPTED:
            return CommandResult(True, res)
        if res is None:
            return CommandResult(False, None, (f"{what}: no COMMAND_ACK",))
        reasons = self._reasons_since(t0) or (f"{what}: {RESULT_NAMES.get(res, res)}",)
        return CommandResult(False, res, reasons)

    def arm(self, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(True, False, timeout_s)

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(False, force, timeout_s)

    def _arm_disarm(self, arm: bool, force: bool, timeout_s: float) -> CommandResult:
        s = self.session
        t0 = self.clock.now()
        with s.lock:
            self._pending_arm = (arm, t0 + timeout_s + 2.0)
        res = self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM,
                            [1.0 if arm else 0.0, FORCE_DISARM if force else 0.0], timeout_s)
        result = self._result(res, t0, "arm" if arm else "disarm")
        if result.accepted:
            s.command_long(mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_HEARTBEAT])
            s.wait_until(lambda: self._status is not None and self._status.armed == arm,
                         max(0.0, t0 + timeout_s - self.clock.now()))
        return result

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        number = COPTER_MODES.get(mode)
        if number is None:
            return CommandResult(False, None, (f"{mode.value} is not an ArduPilot Copter mode",))
        s = self.session
        t0 = self.clock.now()
        if self._status is not None and self._status.custom_mode == number:
            return CommandResult(True, mav.MAV_RESULT_ACCEPTED)
        with s.lock:
            self._pending_mode = (mode, t0 + max(timeout_s, self.cfg.mode_confirm_timeout_s) + 1.0)
        res = self._command(mav.MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number],
                            timeout_s)
        result = self._result(res, t0, f"mode {mode.value}")
        if not result.accepted:
            return result
        s.command_long(mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_HEARTBEAT])
        ok = s.wait_until(lambda: self._status is not None and self._status.custom_mode == number,
                          self.cfg.mode_confirm_timeout_s)
        if not ok:
            return CommandResult(False, res, (f"mode {mode.value} accepted but not shown by the "
                                              "HEARTBEAT",))
        return result

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        t0 = self.clock.now()
        res = self._command(mav.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, float(height_m)], timeout_s)
        return self._result(res, t0, "take-off")
