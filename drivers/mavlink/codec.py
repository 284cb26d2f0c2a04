"""MAVLink 2 encoding and robust decoding over pymavlink's generated ArduPilot dialect.

One :class:`MavCodec` per endpoint holds the parser state and our sequence number. Decoding never
raises: bytes the parser rejects (bad prefix, CRC, truncated frame) are counted in ``bad_bytes`` /
``bad_frames``; frames of messages this dialect does not know are counted in ``unknown``.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as MAVLinkMessage

log = logging.getLogger(__name__)

__all__ = ["MAVLinkMessage", "MavCodec", "mav", "msg_id", "text_of"]

mav = mavlink
"""the generated dialect module (enums and constants: ``mav.MAV_CMD_COMPONENT_ARM_DISARM``,
``mav.MAV_RESULT_ACCEPTED``, ``mav.COPTER_MODE_GUIDED_NOGPS``, ...)"""


class _NullFile:
    def write(self, data: bytes) -> None:  # pymavlink wants a file; we take the bytes from pack()
        pass


class MavCodec:
    """Encoder/decoder for one MAVLink endpoint (thread-safe: one lock around pack and parse)."""

    def __init__(self, system_id: int, component_id: int):
        self._mav = mavlink.MAVLink(_NullFile(), srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._lock = threading.Lock()
        self.bad_bytes = 0
        self.bad_frames = 0
        self.unknown = 0
        self.decoded = 0
        self.sent = 0

    @property
    def mav(self) -> Any:
        """The pymavlink MAVLink object, for its ``*_encode`` methods."""
        return self._mav

    @property
    def system_id(self) -> int:
        return int(self._mav.srcSystem)

    @property
    def component_id(self) -> int:
        return int(self._mav.srcComponent)

    def pack(self, msg: MAVLinkMessage) -> bytes:
        """Serialise ``msg`` with our ids and the next sequence number."""
        with self._lock:
            buf = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
            self.sent += 1
            return bytes(buf)

    def encode(self, name: str, *args: Any) -> bytes:
        """``encode("heartbeat", 6, 8, 0, 0, 4)``: build with ``<name>_encode`` and pack."""
        with self._lock:
            msg = getattr(self._mav, f"{name}_encode")(*args)
            buf = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
            self.sent += 1
            return bytes(buf)

    def decode(self, data: bytes) -> list[MAVLinkMessage]:
        """Every complete, valid message in ``data`` (and in what was buffered before)."""
        if not data:
            return []
        out: list[MAVLinkMessage] = []
        with self._lock:
            try:
                msgs = self._mav.parse_buffer(data)
            except Exception as exc:  # pymavlink bug or exotic frame: drop the buffer, keep going
                log.debug("MAVLink parser error %r; buffer dropped", exc)
                self.bad_frames += 1
                self.bad_bytes += len(data)
                self._mav.buf = bytearray()
                self._mav.buf_index = 0
                self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
                return out
            for m in msgs or ():
                mid = m.get_msgId()
                if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                    self.bad_frames += 1
                    self.bad_bytes += len(m.data)
                elif mid == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                    self.unknown += 1
                else:
                    self.decoded += 1
                    out.append(m)
        return out


def msg_id(name: str) -> int:
    """MAVLink message id of a message name (``"ATTITUDE"`` → 30); ``KeyError`` when unknown."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}"))


def text_of(field: Any) -> str:
    """A MAVLink char[] field as text (pymavlink gives str or bytes; trailing NULs removed)."""
    if isinstance(field, bytes | bytearray):
        field = field.decode("utf-8", "replace")
    return str(field).split("\x00", 1)[0]
