"""Keeping SITL's simulated time on the wall clock, and measuring how well that works.

SITL paces itself (``--speedup``) by sleeping off a "sleep debt", but never builds up more than 0.1
s of negative debt: after any longer stall (a slow physics step, a loaded machine) its clock stays
behind the wall clock for good, and a ground station that maps vehicle time to its own clock with a
constant offset sees telemetry and video shifted by the accumulated lag. So the bridge tells SITL
not to pace (``no_time_sync``) and paces the lock-step itself with :class:`Pacer`: each reply leaves
at ``epoch + t_sim / speedup`` on the monotonic clock; after a stall it answers at once until it has
caught up completely; beyond ``max_lag_s`` behind it gives the lag up (a counted slip) rather than
racing for long.

:class:`RealtimeMeter` reports simulated seconds per wall second. The clock is injected (tests use a
fake one).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable

log = logging.getLogger(__name__)

Clock = Callable[[], float]


class Pacer:
    def __init__(self, speedup: float = 1.0, max_lag_s: float = 2.0, *,
                 clock: Clock = time.monotonic, min_sleep_s: float = 0.002) -> None:
        if not speedup > 0.0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.max_lag_s = float(max_lag_s)
        self.min_sleep_s = float(min_sleep_s)
        self._clock = clock
        self.epoch_s: float | None = None
        """monotonic time of simulated time 0"""
        self.slips = 0
        self.lag_s = 0.0
        """how far the last reply was behind its wall time"""

    def reset(self) -> None:
        self.epoch_s = None
        self.lag_s = 0.0

    def delay(self, t_sim_s: float) -> float:
        """Seconds to wait before sending the reply of simulated time ``t_sim_s`` (0: send now).
        Waits shorter than ``min_sleep_s`` are skipped (they add up until one is worth sleeping)."""
        now = self._clock()
        if self.epoch_s is None:
            self.epoch_s = now - t_sim_s / self.speedup
        ahead = self.epoch_s + t_sim_s / self.speedup - now
        self.lag_s = max(0.0, -ahead)
        if ahead > self.min_sleep_s:
            return ahead
        if -ahead > self.max_lag_s:
            self.slips += 1
            log.warning("physics %.2f s behind the wall clock: giving the lag up (slip %d)",
                        -ahead, self.slips)
            self.epoch_s = now - t_sim_s / self.speedup
            self.lag_s = 0.0
        return 0.0

    def wall_time_of(self, t_sim_s: float) -> float:
        """Monotonic time at which the simulation is (or was) at ``t_sim_s``; before the first
        reply, now."""
        if self.epoch_s is None:
            return self._clock()
        return self.epoch_s + t_sim_s / self.speedup


class RealtimeMeter:
    """Simulated seconds per wall second, from (wall, simulated) samples."""

    def __init__(self, clock: Clock = time.monotonic, keep: int = 64) -> None:
        self._clock = clock
        self._first: tuple[float, float] | None = None
        self._samples: deque[tuple[float, float]] = deque(maxlen=keep)

    def sample(self, t_sim_s: float) -> None:
        s = (self._clock(), float(t_sim_s))
        if self._first is None:
            self._first = s
        self._samples.append(s)

    def factor(self, window_s: float | None = None) -> float | None:
        """Over all samples (None) or the last ``window_s`` of wall time; None until two samples
        at least 0.5 s apart."""
        if not self._samples or self._first is None:
            return None
        last = self._samples[-1]
        if window_s is None:
            first = self._first
        else:
            first = next(s for s in self._samples if s[0] >= last[0] - window_s)
        if last[0] - first[0] < 0.5:
            return None
        return round((last[1] - first[1]) / (last[0] - first[0]), 4)
