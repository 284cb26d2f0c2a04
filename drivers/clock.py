"""The real ground clock: monotonic seconds (implements groundstation.ports.Clock)."""

from __future__ import annotations

import time


class MonotonicClock:
    """``now()`` = ``time.monotonic()``; ``sleep(dt)`` = ``time.sleep(dt)``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0.0:
            time.sleep(dt_s)
