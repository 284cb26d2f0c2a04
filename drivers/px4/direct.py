"""The PX4 driver's own MAVLink messages through MAVSDK's mavlink_direct plugin (TIMESYNC requests,
COMMAND_LONG for what MAVSDK's plugins do not cover)."""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from drivers.px4 import convert
from groundstation.config.link import LinkConfig

if TYPE_CHECKING:
    from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect

log = logging.getLogger("drivers.px4.link")


class Px4Direct:
    """Messages from our ids to the autopilot ``target_system`` (component 1); ``send_errors``
    counts the messages MAVSDK refused."""

    def __init__(self, direct: MavlinkDirect, cfg: LinkConfig, target_system: int):
        self._direct = direct
        self._cfg = cfg
        self._target = target_system
        self.send_errors = 0

    def _message(self, name: str, fields: Mapping[str, Any]) -> Any:
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage

        return MavlinkMessage(message_name=name, system_id=self._cfg.system_id,
                              component_id=self._cfg.component_id,
                              target_system_id=self._target, target_component_id=1,
                              fields_json=json.dumps(dict(fields)))

    def send(self, name: str, fields: Mapping[str, Any]) -> None:
        """Fire and forget; a refusal is counted, never raised."""
        try:
            self._direct.send_message(self._message(name, fields))
        except Exception as exc:  # MavlinkDirectError: nothing to do but count
            self.send_errors += 1
            log.debug("mavlink_direct %s: %s", name, exc)

    def command_long(self, command: int, params: list[float], timeout_s: float) -> int | None:
        """A COMMAND_LONG (MAVSDK retransmits); the final MAV_RESULT, or None without one."""
        p = (list(params) + [0.0] * 7)[:7]
        f: dict[str, float | int] = {"target_system": self._target, "target_component": 1,
                                     "command": int(command), "confirmation": 0}
        f.update({f"param{i + 1}": float(v) for i, v in enumerate(p)})
        try:
            ack = self._direct.send_command(self._message("COMMAND_LONG", f))
        except Exception as exc:  # no final ACK
            log.debug("command %d: %s", command, exc)
            return None
        return int(convert.fields(ack).get("result", -1))
