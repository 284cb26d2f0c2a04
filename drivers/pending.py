"""A change the ground station asked for and expects to see reported (a mode, the armed state).

The commands part of a driver sets the expectation before sending the command; the part reading the
HEARTBEAT asks whether a change it sees is that one, to mark the event ``commanded``. One small
object passed to both, instead of a field of one read and written by the other.
"""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")


class PendingChange(Generic[T]):
    """The latest expected value and the ground time until which it counts (thread-safe: one
    tuple, replaced whole)."""

    def __init__(self) -> None:
        self._expected: tuple[T, float] | None = None

    def expect(self, value: T, until_s: float) -> None:
        self._expected = (value, until_s)

    def matches(self, value: T, t_s: float) -> bool:
        """``value`` seen at ``t_s`` is the expected change (the expectation stays)."""
        e = self._expected
        return e is not None and e[0] == value and t_s <= e[1]

    def claim(self, value: T, t_s: float) -> bool:
        """Like :meth:`matches`, and a match uses the expectation up."""
        if not self.matches(value, t_s):
            return False
        self._expected = None
        return True
