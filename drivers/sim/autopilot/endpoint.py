"""The emulated autopilot's MAVLink endpoint: parse with counters, send, schedule telemetry streams.

Streams are per endpoint and held in RAM, as ArduPilot's per-link rates: nothing is sent until a
ground station asks (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM) unless the personality sets
defaults.
Intervals are kept in microseconds; the ArduPilot personality rounds them to whole milliseconds
before storing them, as ArduPilot does.

Signing (:meth:`Endpoint.enable_signing`, from SETUP_SIGNING or a pre-provisioned key): as on a
vehicle with a key, everything sent is signed and everything not signed with the key is refused
and counted (``unsigned_refused``, ``bad_signature`` in :meth:`Endpoint.health`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from drivers.mavlink.codec import MavCodec, MAVLinkMessage
from drivers.transport import ByteTransport

log = logging.getLogger(__name__)


@dataclass
class Stream:
    interval_s: float
    next_s: float


class Endpoint:
    def __init__(self, transport: ByteTransport, system_id: int, component_id: int):
        self.transport = transport
        self.codec = MavCodec(system_id, component_id)
        self.streams: dict[int, Stream] = {}
        self.counters: dict[str, int] = {
            "messages": 0, "not_for_us": 0, "unsupported_commands": 0, "nonfinite": 0,
        }
        self.gcs_heartbeat_s: float | None = None
        """vehicle time of the last HEARTBEAT from a ground station (MAV_TYPE_GCS)"""
        self.gcs_sysids: set[int] = set()
        self.muted = False
        """a scripted radio outage (sim.link_faults "silent"): everything sent is lost"""

    @property
    def system_id(self) -> int:
        return self.codec.system_id

    @property
    def component_id(self) -> int:
        return self.codec.component_id

    def receive(self) -> Iterator[MAVLinkMessage]:
        """Messages that arrived, without those addressed to another system or component."""
        try:
            data = self.transport.read()
        except OSError as exc:  # a socket error must not stop the simulation
            log.debug("emulator transport read failed: %r", exc)
            return
        for m in self.codec.decode(data):
            self.counters["messages"] += 1
            ts = getattr(m, "target_system", None)
            if ts not in (None, 0, self.system_id):
                self.counters["not_for_us"] += 1
                continue
            tc = getattr(m, "target_component", None)
            if ts == self.system_id and tc not in (None, 0, self.component_id):
                self.counters["not_for_us"] += 1
                continue
            yield m

    def enable_signing(self, key: bytes, timestamp: int) -> None:
        self.codec.enable_signing(key, timestamp)

    def disable_signing(self) -> None:
        self.codec.disable_signing()

    @property
    def signing(self) -> bool:
        return self.codec.signing

    def send(self, msg: MAVLinkMessage) -> None:
        data = self.codec.pack(msg)  # packed all the same: the sequence numbers show the gap
        if self.muted:
            self.counters["muted"] = self.counters.get("muted", 0) + 1
            return
        self.transport.write(data)

    @property
    def mav(self) -> Any:
        return self.codec.mav

    # --- streams ------------------------------------------------------------------------------

    def set_interval(self, msg_id: int, interval_s: float, now_s: float) -> None:
        """interval_s <= 0 stops the stream."""
        if interval_s <= 0.0:
            self.streams.pop(msg_id, None)
        else:
            self.streams[msg_id] = Stream(interval_s, now_s + interval_s)

    def interval_of(self, msg_id: int) -> float:
        s = self.streams.get(msg_id)
        return 0.0 if s is None else s.interval_s

    def due(self, now_s: float) -> list[int]:
        """Streams due now; each is rescheduled one interval later (no burst after a stall)."""
        out = []
        for mid, s in self.streams.items():
            if now_s + 1e-9 >= s.next_s:
                out.append(mid)
                s.next_s += s.interval_s
                if s.next_s < now_s:
                    s.next_s = now_s + s.interval_s
        return out

    def clear_streams(self) -> None:
        self.streams.clear()

    def health(self) -> dict[str, int]:
        return dict(self.counters, bad_bytes=self.codec.bad_bytes, bad_frames=self.codec.bad_frames,
                    unknown_messages=self.codec.unknown, sent=self.codec.sent,
                    unsigned_refused=self.codec.unsigned_refused,
                    bad_signature=self.codec.bad_signature,
                    signed_accepted=self.codec.signed_accepted)
