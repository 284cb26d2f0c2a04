"""Who the vehicle is on a MAVLink link: the lock on one autopilot, and what else speaks there.

The first autopilot HEARTBEAT (``cfg.target_system`` / ``target_component``, 0 = any) locks the link
on its system and component id and, on UDP, on its source address. From then on nothing switches
it: another autopilot's HEARTBEAT is counted (``second_autopilot``), reported once as a
``SECOND_AUTOPILOT`` event and listed in :attr:`VehicleLock.other_autopilots` (the pre-flight check
fails on it); a message from another system or component is counted and dropped
(``foreign_system``, ``other_component``); a message with the vehicle's ids from another address
is refused and counted (``spoofed_source``; a HEARTBEAT also raises ``SPOOFED_HEARTBEAT`` once per
address). Only the first :data:`LISTED_MAX` of either are listed and logged: a flood of forged ids
is counted, not a log line and an event each.

Pure bookkeeping on the messages it is shown (no I/O, no clock); the session calls
:meth:`VehicleLock.admit` for every decoded message, under its lock.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from drivers.mavlink.codec import MAVLinkMessage, mav
from groundstation.config.link import LinkConfig
from groundstation.ports import LinkEvent, LinkEventKind

log = logging.getLogger(__name__)

LISTED_MAX = 16
"""other autopilots and spoofing addresses listed, logged and reported as events, each at most;
beyond, they are only counted (``second_autopilot``, ``spoofed_source``)"""

Address = tuple[str, int]


def is_autopilot_heartbeat(m: MAVLinkMessage) -> bool:
    """A HEARTBEAT that claims to come from an autopilot (not a GCS, camera, gimbal, companion)."""
    return (m.get_type() == "HEARTBEAT" and m.type != mav.MAV_TYPE_GCS
            and m.autopilot != mav.MAV_AUTOPILOT_INVALID)


class VehicleLock:
    """The locked vehicle's ids and address, and the count of every message refused for not
    being it. ``emit`` receives the events (second autopilot, spoofed heartbeat)."""

    def __init__(self, cfg: LinkConfig, emit: Callable[[LinkEvent], None]):
        self._cfg = cfg
        self._emit = emit
        self.target_system: int | None = cfg.target_system or None
        self.target_component = cfg.target_component or 1
        self.address: Address | None = None
        """where the locked vehicle's datagrams come from (UDP only; None on TCP, serial, pipes)"""
        self.first_heartbeat: MAVLinkMessage | None = None
        self.other_autopilots: dict[tuple[int, int], str] = {}
        """(sysid, compid) → description of every other autopilot heard since locking"""
        self._spoof_sources: set[Address] = set()
        self.counts: dict[str, int] = {
            "foreign_system": 0, "other_component": 0, "second_autopilot": 0, "spoofed_source": 0,
        }

    @property
    def locked(self) -> bool:
        return self.first_heartbeat is not None

    def admit(self, m: MAVLinkMessage, addr: Address | None, t: float) -> bool:
        """True when ``m`` comes from the locked vehicle (locking on it when it is the first
        wanted autopilot HEARTBEAT); False, counted, when not."""
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if self.first_heartbeat is None:
            if not (is_autopilot_heartbeat(m) and self._wanted(src, comp)):
                return False
            self.target_system, self.target_component = src, comp
            self.first_heartbeat = m
            self.address = addr
            log.info("locked on autopilot sysid %d compid %d%s", src, comp,
                     "" if addr is None else f" at {addr[0]}:{addr[1]}")
        if (src, comp) != (self.target_system, self.target_component) \
                and is_autopilot_heartbeat(m):
            self._second_autopilot(m, src, comp, addr, t)
        if src != self.target_system:
            self.counts["foreign_system"] += 1
            return False
        if comp != self.target_component:
            self.counts["other_component"] += 1
            return False
        if addr is not None and self.address is not None and addr != self.address:
            self._spoofed(m.get_type(), addr, t)
            return False
        return True

    def _wanted(self, src: int, comp: int) -> bool:
        return (self._cfg.target_system in (0, src)) and (self._cfg.target_component in (0, comp))

    def _second_autopilot(self, m: MAVLinkMessage, src: int, comp: int, addr: Address | None,
                          t: float) -> None:
        self.counts["second_autopilot"] += 1
        if (src, comp) in self.other_autopilots or len(self.other_autopilots) >= LISTED_MAX:
            return  # counted; a flood of forged ids must not cost a log line and an event each
        where = "" if addr is None else f" from {addr[0]}:{addr[1]}"
        text = f"sysid {src} compid {comp} (autopilot {int(m.autopilot)}, type {int(m.type)}){where}"
        self.other_autopilots[(src, comp)] = text
        log.warning("a second autopilot is on the link: %s (locked on sysid %s compid %s)", text,
                    self.target_system, self.target_component)
        self._emit(LinkEvent(t, LinkEventKind.SECOND_AUTOPILOT, text))

    def _spoofed(self, kind: str, addr: Address, t: float) -> None:
        self.counts["spoofed_source"] += 1
        if kind != "HEARTBEAT" or addr in self._spoof_sources or len(self._spoof_sources) >= LISTED_MAX:
            return
        self._spoof_sources.add(addr)
        va = self.address
        text = (f"HEARTBEAT with the vehicle's ids from {addr[0]}:{addr[1]}, the vehicle is at "
                f"{va[0]}:{va[1]}" if va is not None else f"from {addr[0]}:{addr[1]}")
        log.warning("refused a spoofed %s", text)
        self._emit(LinkEvent(t, LinkEventKind.SPOOFED_HEARTBEAT, text))
