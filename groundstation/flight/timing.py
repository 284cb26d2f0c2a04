"""Where the time between a frame's arrival and its command on the wire goes (perf-counter based).

The loop fills one :class:`FrameLatency` for every iteration that processed a frame and sent a
command; ``benchmarks/bench_latency.py`` reads them through ``FlightApp.latencies()``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class FrameLatency:
    """Seconds. ``total_s`` runs from the frame's arrival to the command's bytes written."""

    t_arrival_s: float
    decode_s: float
    wait_s: float
    """from the frame's arrival (decoded) to the loop picking it up"""
    frontend_s: float
    estimator_s: float
    """predicting the estimate to the command time"""
    control_s: float
    """the supervisor and the control law"""
    encode_s: float
    write_s: float
    total_s: float


class StageClock:
    """Stopwatch for one loop iteration: ``lap()`` returns the seconds since the previous lap."""

    def __init__(self) -> None:
        self._t0 = self._t = time.perf_counter()

    def lap(self) -> float:
        t = time.perf_counter()
        dt, self._t = t - self._t, t
        return dt

    def total_ms(self) -> float:
        """Milliseconds since the stopwatch started."""
        return (time.perf_counter() - self._t0) * 1e3


class LatencyLog:
    """The most recent ``maxlen`` records (the loop appends, readers copy)."""

    def __init__(self, maxlen: int = 5000) -> None:
        self._records: deque[FrameLatency] = deque(maxlen=maxlen)

    def add(self, rec: FrameLatency) -> None:
        self._records.append(rec)

    def records(self) -> tuple[FrameLatency, ...]:
        return tuple(self._records)
