"""The PX4 driver's commands (``link.commands``): arm/disarm (MAVSDK action, or COMMAND_LONG for a
forced disarm), mode changes confirmed by the HEARTBEAT (OFFBOARD through the offboard part),
take-off. Refusals carry PX4's STATUSTEXT reasons.

The flight application names its modes by role, ArduPilot's way: GUIDED (the vehicle's own
guidance: PX4's Hold, after its Takeoff) and GUIDED_NOGPS (our attitude targets: PX4's Offboard);
:data:`ROLE_MODES` maps them (the supervisor takes PX4's modes for those roles:
``flight.supervisor.PX4_MODE_ALIASES``). Offboard is primed with the safe hold (level, hover
thrust) when no target was sent yet, as PX4 needs the stream first; leaving Offboard stops it first
(PX4 goes to Hold), then switches: MAVSDK's stop sent after a LAND would override the LAND.

Sets the mode and arming expectations the telemetry part claims; reads the status and the recent
STATUSTEXT from the telemetry part.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from drivers.mavlink.codec import mav
from drivers.mavlink.commands import FORCE_DISARM
from drivers.mavlink.modes import PX4_MODES
from drivers.pending import PendingChange
from drivers.px4.offboard import Px4Offboard
from drivers.px4.telemetry import Px4Telemetry
from groundstation.config.link import LinkConfig
from groundstation.core.types import FlightMode
from groundstation.ports import Clock, CommandResult

if TYPE_CHECKING:
    from mavsdk.plugins.action.action import Action

CommandLong = Callable[[int, list[float], float], int | None]
"""``command_long(command, params, timeout_s)`` → the final MAV_RESULT, None without one"""

log = logging.getLogger("drivers.px4.link")

ACCEPTED = mav.MAV_RESULT_ACCEPTED
ROLE_MODES = {FlightMode.GUIDED: FlightMode.HOLD, FlightMode.GUIDED_NOGPS: FlightMode.OFFBOARD}


class Px4Commands:
    """``arm``, ``disarm``, ``set_mode``, ``takeoff`` (see the module docstring)."""

    def __init__(self, action: Action, clock: Clock, cfg: LinkConfig, *, telemetry: Px4Telemetry,
                 offboard: Px4Offboard, command_long: CommandLong,
                 pending_mode: PendingChange[FlightMode], pending_arm: PendingChange[bool],
                 prime_offboard: Callable[[], None] | None = None):
        self._action = action
        self._clock = clock
        self._cfg = cfg
        self._tel = telemetry
        self._offboard = offboard
        self._command_long = command_long
        self._pending_mode = pending_mode
        self._pending_arm = pending_arm
        self._prime_offboard = prime_offboard
        """sends the first setpoint (the safe hold) when Offboard is asked for without a stream"""

    def _reasons(self, t0: float) -> tuple[str, ...]:
        self._clock.sleep(self._cfg.statustext_grace_s)
        return tuple(s.text for s in self._tel.texts_since(t0)
                     if s.severity <= mav.MAV_SEVERITY_WARNING)

    def arm(self, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(True, False, timeout_s)

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> CommandResult:
        return self._arm_disarm(False, force, timeout_s)

    def _arm_disarm(self, arm: bool, force: bool, timeout_s: float) -> CommandResult:
        tel = self._tel
        tel.ensure_alive()
        t0 = self._clock.now()
        with tel.lock:
            self._pending_arm.expect(arm, t0 + timeout_s + 2.0)
        code: int | None
        if force:
            code = self._command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM,
                                      [1.0 if arm else 0.0, FORCE_DISARM], timeout_s)
            ok = code == ACCEPTED
        else:
            try:
                (self._action.arm if arm else self._action.disarm)()
                ok, code = True, ACCEPTED
            except Exception as exc:  # ActionError with an ActionResult
                ok, code = False, int(getattr(exc, "result", -1))
        if ok:
            deadline = t0 + timeout_s
            while ((st := tel.status) is None or st.armed != arm) and self._clock.now() < deadline:
                self._clock.sleep(0.02)
            return CommandResult(True, ACCEPTED)
        reasons = self._reasons(t0) or (f"{'arm' if arm else 'disarm'} refused (result {code})",)
        return CommandResult(False, code, reasons)

    def set_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> CommandResult:
        tel = self._tel
        tel.ensure_alive()
        mode = ROLE_MODES.get(mode, mode)
        if mode not in PX4_MODES:
            return CommandResult(False, None, (f"{mode.value} is not a PX4 mode",))
        t0 = self._clock.now()
        st = tel.status
        if st is not None and st.mode is mode:
            return CommandResult(True, ACCEPTED)
        with tel.lock:
            self._pending_mode.expect(mode, t0 + max(timeout_s, self._cfg.mode_confirm_timeout_s)
                                      + 1.0)
        if mode is FlightMode.OFFBOARD:
            if not self._offboard.streaming and self._prime_offboard is not None:
                try:
                    self._prime_offboard()
                except Exception as exc:  # CommandRejected: no hover map yet
                    return CommandResult(False, None, (f"offboard: cannot prime the stream: {exc}",))
            if not self._offboard.streaming:
                return CommandResult(False, None, ("offboard needs the setpoint stream first: send "
                                                   "attitude targets before set_mode(OFFBOARD)",))
            try:
                self._offboard.start()
            except Exception as exc:  # OffboardError
                return CommandResult(False, int(getattr(exc, "result", -1)),
                                     self._reasons(t0) or (f"offboard start: {exc}",))
        else:
            if self._offboard.active:
                try:
                    self._offboard.stop()
                except Exception as exc:  # OffboardError: switch anyway
                    log.warning("offboard stop before %s: %s", mode.value, exc)
            main, sub = PX4_MODES[mode]
            res = self._command_long(mav.MAV_CMD_DO_SET_MODE,
                                     [mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(main), int(sub)],
                                     timeout_s)
            if res != ACCEPTED:
                return CommandResult(False, res, self._reasons(t0) or
                                     (f"mode {mode.value}: result {res}",))
        deadline = self._clock.now() + self._cfg.mode_confirm_timeout_s
        while self._clock.now() < deadline:
            st = tel.status
            if st is not None and st.mode is mode:
                return CommandResult(True, ACCEPTED)
            if mode is FlightMode.OFFBOARD:
                self._offboard.keep_alive()
            self._clock.sleep(0.02)
        return CommandResult(False, ACCEPTED, (f"mode {mode.value} not shown by the HEARTBEAT",))

    def takeoff(self, height_m: float, timeout_s: float = 5.0) -> CommandResult:
        self._tel.ensure_alive()
        t0 = self._clock.now()
        try:
            self._action.set_takeoff_altitude(float(height_m))
            self._action.takeoff()
        except Exception as exc:  # ActionError
            return CommandResult(False, int(getattr(exc, "result", -1)),
                                 self._reasons(t0) or (f"take-off: {exc}",))
        return CommandResult(True, ACCEPTED)
