"""Handing values from a driver's reader thread to the flight loop without a lock."""

from __future__ import annotations

from collections import deque
from typing import TypeVar

T = TypeVar("T")


def take_all(d: deque[T]) -> list[T]:
    """Everything in ``d``, oldest first, removed. Safe while another thread appends: each
    ``popleft`` is atomic, and what is appended meanwhile is taken too or left for the next call."""
    out: list[T] = []
    pop = d.popleft
    try:
        while True:
            out.append(pop())
    except IndexError:
        pass
    return out
