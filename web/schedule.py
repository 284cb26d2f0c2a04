"""When the dashboard's update thread refreshes each view (pure): every view at most at its own
rate, on the grid of the snapshot polls.

A view is due when its time has come; the next time is one interval later, but never earlier than
one interval after now (less half a poll, for the polls' jitter). So the schedule keeps its phase
while the polls keep up, and after a stall (the update thread starved on a busy machine) the view
is refreshed once and then at its rate again: no catching up. The earlier rule (next time at
least half a poll before now) refreshed at consecutive polls whenever they came late: 13.5 plot
refreshes a second against 10 configured, and 11.1 camera frames against 8, with two tabs at a
load average of 14 (benchmarks/bench_dashboard.py).
"""

from __future__ import annotations


class Schedule:
    """``every``: view name → seconds between refreshes; ``period_s``: the poll period."""

    def __init__(self, every: dict[str, float], period_s: float) -> None:
        if period_s <= 0.0 or any(not e > 0.0 for e in every.values()):
            raise ValueError(f"intervals must be > 0 s: poll {period_s}, views {every}")
        self.every = dict(every)
        self.period_s = period_s
        self._next = dict.fromkeys(every, 0.0)

    def due(self, key: str, now: float) -> bool:
        """Is ``key`` due at ``now`` (monotonic s)? If so, its next time is set."""
        if now < self._next[key]:
            return False
        e = self.every[key]
        self._next[key] = max(self._next[key] + e, now + e - 0.5 * self.period_s)
        return True
