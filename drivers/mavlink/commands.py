"""The ArduPilot driver's commands (``link.commands``): COMMAND_LONG with resends until the final
COMMAND_ACK, arm and disarm (forced with the 21196 magic), mode changes confirmed by the HEARTBEAT,
take-off. A refusal carries the STATUSTEXT reasons ArduPilot printed after the command (its pre-arm
checks say why).

Owns the COMMAND_ACK table (registered with the session) and sets the mode and arming expectations
that the link's HEARTBEAT handler claims; reads the vehicle status through a callable. With a
second ground station forwarded (:mod:`drivers.mavlink.forward`), a mode change of the pilot's
there ends our own mode change: no resend, no wait for its HEARTBEAT (the pilot wins).
"""

from __future__ import annotations

from collections.abc import Callable

from drivers.mavlink.codec import MAVLinkMessage, mav
from drivers.mavlink.forward import PilotSwitch
from drivers.mavlink.modes import COPTER_MODES
from drivers.mavlink.session import MavlinkSession
from drivers.pending import PendingChange
from groundstation.config.link import LinkConfig
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.ports import Clock, CommandResult

FORCE_DISARM = 21196.0
"""COMPONENT_ARM_DISARM param2 that forces a disarm (ArduPilot and PX4)"""


def result_name(result: int) -> str:
    """``DENIED`` for MAV_RESULT 2 (pymavlink's enum names); the number when unknown."""
    entry = mav.enums["MAV_RESULT"].get(result)
    return str(result) if entry is None else str(entry.name).removeprefix("MAV_RESULT_")


class ArduPilotCommands:
    """``arm``, ``disarm``, ``set_mode``, ``takeoff``, and :meth:`command` for the link's own
    COMMAND_LONGs (see the module docstring)."""

    def __init__(self, session: MavlinkSession, clock: Clock, cfg: LinkConfig, *,
                 status: Callable[[], VehicleStatus | None],
                 pending_mode: PendingChange[FlightMode], pending_arm: PendingChange[bool],
                 pilot: PilotSwitch | None = None):
        self._s = session
        self._clock = clock
        self._cfg = cfg
        self._status = status
        self._pending_mode = pending_mode
        self._pending_arm = pending_arm
        self._pilot = pilot
        self._acks: dict[int, tuple[int, float]] = {}
        """MAV_CMD → (MAV_RESULT, ground time) of the latest COMMAND_ACK for us"""
        session.register("COMMAND_ACK", self._on_ack)

    def _on_ack(self, m: MAVLinkMessage, t: float) -> None:
        if m.target_system not in (0, self._cfg.system_id):
            return
        self._acks[int(m.command)] = (int(m.result), t)

    def command(self, cmd: int, params: list[float], timeout_s: float,
                give_up: Callable[[], bool] | None = None) -> int | None:
        """COMMAND_LONG with resends; the final MAV_RESULT, or None without an ACK (or once
        ``give_up()``, checked before each resend)."""
        s = self._s
        s.ensure_alive()
        deadline = self._clock.now() + timeout_s
        for attempt in range(self._cfg.command_retries + 1):
            if attempt and give_up is not None and give_up():
                return None
            t_sent = self._clock.now()
            with s.lock:
                self._acks.pop(cmd, None)
            s.command_long(cmd, params, attempt)
            wait = min(self._cfg.command_timeout_s, deadline - t_sent)
            got = s.wait_until(lambda: cmd in self._acks
                               and self._acks[cmd][0] != mav.MAV_RESULT_IN_PROGRESS, wait)
            if got:
                return self._acks[cmd][0]
            if self._clock.now() >= deadline:
                break
        s.ensure_alive()
        return None

    def _reasons_since(self, t0: float) -> tuple[str, ...]:
        s = self._s
        if self._cfg.statustext_grace_s > 0:
            s.wait_until(lambda: False, self._cfg.statustext_grace_s)
        return tuple(st.text for st in s.texts_since(t0) if st.severity <= mav.MAV_SEVERITY_WARNING)

    def _result(self, res: int | None, t0: float, what: str) -> CommandResult:
        if res == mav.MAV_RESULT_ACCEPTED:
            return CommandResult(True, res)
        if res is None:
            return CommandResult(False, None, (f"{what}: no COMMAND_ACK",))
        reasons = self._reasons_since(t0) or (f"{what}: {result_name(res)}",)
        return CommandResult(False, res, reasons)

    def arm(self, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(True, False, timeout_s)

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(False, force, timeout_s)

    def _arm_disarm(self, arm: bool, force: bool, timeout_s: float) -> CommandResult:
        s = self._s
        t0 = self._clock.now()
        with s.lock:
            self._pending_arm.expect(arm, t0 + timeout_s + 2.0)
        res = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM,
                           [1.0 if arm else 0.0, FORCE_DISARM if force else 0.0], timeout_s)
        result = self._result(res, t0, "arm" if arm else "disarm")
        if result.accepted:
            s.command_long(mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_HEARTBEAT])
            s.wait_until(lambda: (st := self._status()) is not None and st.armed == arm,
                         max(0.0, t0 + timeout_s - self._clock.now()))
        return result

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        number = COPTER_MODES.get(mode)
        if number is None:
            return CommandResult(False, None, (f"{mode.value} is not an ArduPilot Copter mode",))
        s = self._s
        t0 = self._clock.now()
        st = self._status()
        if st is not None and st.custom_mode == number:
            return CommandResult(True, mav.MAV_RESULT_ACCEPTED)
        with s.lock:
            self._pending_mode.expect(mode, t0 + max(timeout_s, self._cfg.mode_confirm_timeout_s)
                                      + 1.0)
        pilot = self._pilot
        if pilot is not None:
            pilot.ours(t0)

        def overruled() -> bool:
            return pilot is not None and pilot.since(t0) is not None

        res = self.command(mav.MAV_CMD_DO_SET_MODE,
                           [mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number], timeout_s, overruled)
        if pilot is not None and (theirs := pilot.since(t0)) is not None:
            return CommandResult(False, res, (f"mode {mode.value}: the pilot switched to "
                                              f"{theirs.value} (forwarded ground station)",))
        result = self._result(res, t0, f"mode {mode.value}")
        if not result.accepted:
            return result
        s.command_long(mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_HEARTBEAT])
        ok = s.wait_until(lambda: ((st := self._status()) is not None and st.custom_mode == number)
                          or overruled(), self._cfg.mode_confirm_timeout_s)
        if overruled():
            theirs = pilot.since(t0) if pilot is not None else None
            return CommandResult(False, res, (f"mode {mode.value}: the pilot switched to "
                                              f"{theirs.value if theirs else '?'} (forwarded "
                                              "ground station)",))
        if not ok:
            return CommandResult(False, res, (f"mode {mode.value} accepted but not shown by the "
                                              "HEARTBEAT",))
        return result

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        t0 = self._clock.now()
        res = self.command(mav.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, 0, 0, 0, float(height_m)],
                           timeout_s)
        return self._result(res, t0, "take-off")
