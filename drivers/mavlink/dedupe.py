"""Exact MAVLink duplicates: the same frame delivered twice (a radio's or a network's retransmission,
a UDP datagram duplicated on the way).

A sender numbers every frame it sends (``seq``, 8 bits, one counter per system and component), so
a frame from the same (system, component) with the same ``seq``, message id and checksum (which
covers the payload) seen again within ``window_s`` is a copy of one already handled, not a new
message: the counter wraps only after 256 frames, and a new frame with the same number would also
need the same payload. Handling a copy twice would count rates double, append a STATUSTEXT chunk
twice and answer a vehicle's TIMESYNC request twice. Pure logic: the caller passes the time.
"""

from __future__ import annotations

from collections import deque

Key = tuple[int, int, int, int, int]
"""(system id, component id, seq, message id, checksum)"""


class DuplicateFilter:
    def __init__(self, window_s: float = 0.5, capacity: int = 4096):
        if not window_s > 0.0:
            raise ValueError(f"window_s {window_s} must be > 0")
        self.window_s = window_s
        self._capacity = capacity
        self._seen: dict[Key, float] = {}
        self._order: deque[tuple[float, Key]] = deque()
        self.duplicates = 0

    def is_duplicate(self, key: Key, t_s: float) -> bool:
        """True (and counted) when ``key`` was seen within ``window_s`` before ``t_s``; else it is
        remembered."""
        self._expire(t_s)
        seen = self._seen.get(key)
        if seen is not None and t_s - seen <= self.window_s:
            self.duplicates += 1
            return True
        self._seen[key] = t_s
        self._order.append((t_s, key))
        return False

    def _expire(self, t_s: float) -> None:
        order, seen = self._order, self._seen
        while order and (t_s - order[0][0] > self.window_s or len(order) > self._capacity):
            t, key = order.popleft()
            if seen.get(key) == t:
                del seen[key]
