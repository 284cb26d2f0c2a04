"""What the ground station wrote on the wire, decoded, with the ground time of each write.

For tests and benchmarks that measure a reaction at the socket (failsafe reaction times): it takes
the link's kept raw messages (:meth:`ArduPilotLink.take_messages`), so use it on a flight without a
flight log (the recorder would otherwise take them first).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from drivers.mavlink.codec import MavCodec, mav
from drivers.mavlink.modes import copter_mode
from groundstation.core.types import FlightMode


@dataclass(frozen=True, slots=True)
class WireMessage:
    t_s: float
    """ground time it was written"""
    name: str
    msg: Any


def mode_requested(m: WireMessage) -> FlightMode | None:
    """The mode an outgoing message asks for (COMMAND_LONG DO_SET_MODE or SET_MODE), else None."""
    if m.name == "COMMAND_LONG" and int(m.msg.command) == mav.MAV_CMD_DO_SET_MODE:
        return copter_mode(int(m.msg.param2))
    if m.name == "SET_MODE":
        return copter_mode(int(m.msg.custom_mode))
    return None


class WireTap:
    def __init__(self, link: Any) -> None:
        self._link = link
        self._codec = MavCodec(0, 0)
        self.sent: list[WireMessage] = []

    def drain(self) -> None:
        """Decode what was written since the last call (call it often: the link keeps a bounded
        buffer)."""
        for raw in self._link.take_messages():
            if raw.outgoing:
                self.sent += [WireMessage(raw.t_s, m.get_type(), m) for m in self._codec.decode(raw.raw)]

    def targets(self, after_s: float = -1e18) -> list[WireMessage]:
        return [m for m in self.sent if m.name == "SET_ATTITUDE_TARGET" and m.t_s >= after_s]

    def first_mode_request(self, mode: FlightMode, after_s: float) -> WireMessage | None:
        return next((m for m in self.sent if m.t_s >= after_s and mode_requested(m) is mode), None)
