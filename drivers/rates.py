"""Achieved message rates over a sliding window (pure: times are passed in)."""

from __future__ import annotations

from collections import deque


class RateMeter:
    """Counts arrivals per name; ``rate`` = ``(n - 1) / (t_last - t_first)`` over the arrivals of
    the last ``window_s`` (exact for a regular stream, right after two samples). A stream that stops
    decays (the span runs to now once the silence exceeds two mean intervals) and reads zero once
    its samples leave the window."""

    def __init__(self, window_s: float = 3.0, max_samples: int = 4096):
        self._window = window_s
        self._max = max_samples
        self._t: dict[str, deque[float]] = {}
        self.counts: dict[str, int] = {}

    def tick(self, name: str, t_s: float) -> None:
        d = self._t.get(name)
        if d is None:
            d = self._t[name] = deque(maxlen=self._max)
        d.append(t_s)
        self.counts[name] = self.counts.get(name, 0) + 1

    def rate(self, name: str, t_now_s: float) -> float:
        d = self._t.get(name)
        if not d:
            return 0.0
        lo = t_now_s - self._window
        while d and d[0] < lo:
            d.popleft()
        if len(d) < 2:
            return 0.0
        span = d[-1] - d[0]
        if span <= 0.0:
            return 0.0
        mean_dt = span / (len(d) - 1)
        if t_now_s - d[-1] > 2.0 * mean_dt:  # the stream stopped: let the rate decay
            span = t_now_s - d[0]
        return (len(d) - 1) / span

    def rates(self, t_now_s: float) -> dict[str, float]:
        return {name: self.rate(name, t_now_s) for name in list(self._t)}

    def reset(self, name: str | None = None) -> None:
        if name is None:
            self._t.clear()
        else:
            self._t.pop(name, None)
