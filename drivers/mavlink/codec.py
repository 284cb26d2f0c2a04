"""MAVLink 2 encoding and robust decoding over pymavlink's generated ArduPilot dialect.

One :class:`MavCodec` per endpoint holds the parser state and our sequence number. Decoding never
raises: bytes the parser rejects (bad prefix, CRC, truncated frame) are counted in ``bad_bytes`` /
``bad_frames``; frames of messages this dialect does not know are counted in ``unknown``.

Signing (:meth:`MavCodec.enable_signing`): every message we pack is signed, and every message
without a valid signature is refused, counted in ``unsigned_refused`` (no signature) or
``bad_signature`` (wrong key, replayed or stale timestamp), never in ``bad_frames``. No unsigned
message is accepted, not even RADIO_STATUS. pymavlink records a stream's timestamp before it
checks the signature, so one forged frame with a huge timestamp would make every later genuine
frame of that stream look replayed; :class:`_SignedMAVLink` checks the signature first.
"""

from __future__ import annotations

import hashlib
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


class _SignedMAVLink(mavlink.MAVLink):
    """pymavlink's parser with the signature checked before the stream timestamp is recorded."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        sig = self.signing
        assert sig.secret_key is not None
        link_id = msgbuf[-13]
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = int(tlow) + (int(thigh) << 32)
        h = hashlib.new("sha256")
        h.update(sig.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        key = (link_id, srcSystem, srcComponent)
        last = sig.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            return False  # replayed, or older than what this stream already sent
        if last is None and timestamp + 6000 * 1000 < sig.timestamp:
            return False  # a new stream more than a minute behind us
        sig.stream_timestamps[key] = timestamp
        sig.timestamp = max(sig.timestamp, timestamp)
        return True


def _refuse_unsigned(mav_obj: Any, msg_id: int) -> bool:
    return False


class MavCodec:
    """Encoder/decoder for one MAVLink endpoint (thread-safe: one lock around pack and parse)."""

    def __init__(self, system_id: int, component_id: int):
        self._mav = _SignedMAVLink(_NullFile(), srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._lock = threading.Lock()
        self.unsigned_refused = 0
        self.bad_signature = 0
        self.signed_accepted = 0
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

    # --- signing ------------------------------------------------------------------------------

    def enable_signing(self, key: bytes, timestamp: int, link_id: int = 0) -> None:
        """Sign everything we pack with ``key`` from signing timestamp ``timestamp`` (10 µs units
        since 2015) on ``link_id``, and refuse every message not correctly signed."""
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        with self._lock:
            sig = self._mav.signing
            sig.secret_key = bytes(key)
            sig.timestamp = max(int(sig.timestamp), int(timestamp))
            sig.link_id = int(link_id) & 0xFF
            sig.sign_outgoing = True
            sig.allow_unsigned_callback = _refuse_unsigned

    def disable_signing(self) -> None:
        with self._lock:
            sig = self._mav.signing
            sig.secret_key = None
            sig.sign_outgoing = False
            sig.allow_unsigned_callback = None
            sig.stream_timestamps.clear()

    @property
    def signing(self) -> bool:
        """True when we sign and verify."""
        return self._mav.signing.secret_key is not None

    @property
    def signing_key(self) -> bytes | None:
        """The key in use (to restore it after a failed key change); never log it."""
        k = self._mav.signing.secret_key
        return None if k is None else bytes(k)

    @property
    def signing_timestamp(self) -> int:
        return int(self._mav.signing.timestamp)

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
                self._reset_parser()
                return out
            for m in msgs or ():
                mid = m.get_msgId()
                if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA and m.reason == "Invalid signature":
                    if len(m.data) > 10 and m.data[0] == mavlink.PROTOCOL_MARKER_V2 \
                            and m.data[2] & mavlink.MAVLINK_IFLAG_SIGNED:
                        self.bad_signature += 1
                    else:
                        self.unsigned_refused += 1
                elif mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                    self.bad_frames += 1
                    self.bad_bytes += len(m.data)
                elif mid == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                    self.unknown += 1
                else:
                    self.decoded += 1
                    if m.get_signed():
                        self.signed_accepted += 1
                    out.append(m)
        return out

    def decode_datagram(self, data: bytes) -> list[MAVLinkMessage]:
        """:meth:`decode` for one whole datagram (UDP): a frame never spans datagrams, so what a
        datagram leaves incomplete (a truncated frame) is dropped and counted, not joined to the
        next datagram, whose frames it would swallow (a cut frame followed by the vehicle's
        HEARTBEAT cost the heartbeat), nor to a datagram from another sender."""
        out = self.decode(data)
        with self._lock:
            left = len(self._mav.buf) - self._mav.buf_index
            if left > 0:
                self.bad_frames += 1
                self.bad_bytes += left
                self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self._mav.have_prefix_error = False


def msg_id(name: str) -> int:
    """MAVLink message id of a message name (``"ATTITUDE"`` → 30); ``KeyError`` when unknown."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}"))


def text_of(field: Any) -> str:
    """A MAVLink char[] field as text (pymavlink gives str or bytes; trailing NULs removed)."""
    if isinstance(field, bytes | bytearray):
        field = field.decode("utf-8", "replace")
    return str(field).split("\x00", 1)[0]
