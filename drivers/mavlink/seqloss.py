"""Packet loss from MAVLink sequence numbers: a sender numbers every frame it sends (``seq``, 8 bits,
one counter per system and component), so the frames missing between two received ones were lost
on the way (or rejected by the parser: a corrupted frame is a lost one too).

A forward step of 1 is the next frame; a step of ``k`` in 2..``MAX_GAP`` means ``k - 1`` frames
lost. A larger step is taken for a frame overtaken on the way or a sender that restarted its counter,
not for 200 lost frames: nothing is counted, the count starts again from it. Pure bookkeeping: the
session calls :meth:`SeqLoss.see` for every frame from the locked vehicle, after the duplicate
filter (a copy would read as a step of 0, i.e. 256).
"""

from __future__ import annotations

MAX_GAP = 128
"""a forward step beyond this is a reorder or a restart, not a loss"""


class SeqLoss:
    def __init__(self) -> None:
        self._last: dict[tuple[int, int], int] = {}
        self.received = 0
        """frames seen with a sequence number (from the locked vehicle)"""
        self.lost = 0
        """frames missing in the sequence"""

    def see(self, system: int, component: int, seq: int) -> int:
        """Note a received frame; returns the number of frames found missing before it."""
        key = (system, component)
        last = self._last.get(key)
        self._last[key] = seq
        self.received += 1
        if last is None:
            return 0
        step = (seq - last) % 256
        if 1 < step <= MAX_GAP:
            self.lost += step - 1
            return step - 1
        return 0

    def fraction(self) -> float:
        """lost / (lost + received) since the start; 0 before any frame."""
        n = self.lost + self.received
        return self.lost / n if n else 0.0
