"""Capture times of a fixed-rate camera, from the jittery arrival times of its frames (pure).

A camera (or the simulator) captures at a steady rate, but frames arrive with a varying delay (USB,
network, decoding, the operating system): stamping each frame at arrival puts that jitter into the
interval between two frames, and the translational flow is a displacement divided by that
interval. Measured here on the MJPEG path: arrivals 40 ± 8 ms apart for frames captured exactly 40 ms
apart, i.e. ±20 % noise on every flow measurement. The arrival of frame k is modelled as
``t_k = a + T k + jitter_k``; ``T`` is fitted over a sliding window (least squares on the frame
numbers, which count dropped frames too) and ``a`` is the median offset, so the smoothed time has
the jitter removed and keeps the mean delay (which the latency then accounts for).
"""

from __future__ import annotations

from collections import deque

import numpy as np


class FrameClock:
    def __init__(self, nominal_period_s: float = 0.04, window: int = 75, min_frames: int = 12,
                 reset_after_s: float = 0.5) -> None:
        if nominal_period_s <= 0.0 or window < 4 or min_frames < 3:
            raise ValueError("need nominal_period_s > 0, window >= 4, min_frames >= 3")
        self.nominal_period_s = float(nominal_period_s)
        self.window = int(window)
        self.min_frames = int(min_frames)
        self.reset_after_s = float(reset_after_s)
        self._k: deque[int] = deque(maxlen=window)
        self._t: deque[float] = deque(maxlen=window)
        self.period_s = float(nominal_period_s)
        self.resets = 0

    def reset(self) -> None:
        self._k.clear()
        self._t.clear()
        self.period_s = self.nominal_period_s

    def smooth(self, seq: int, t_arrival_s: float) -> float:
        """The de-jittered arrival time of frame ``seq`` (its raw arrival until enough frames)."""
        if self._k and (seq <= self._k[-1] or abs(self._predict(seq) - t_arrival_s) > self.reset_after_s):
            self.resets += 1  # the source restarted or jumped: start over
            self.reset()
        self._k.append(int(seq))
        self._t.append(float(t_arrival_s))
        if len(self._k) < self.min_frames:
            return float(t_arrival_s)
        k = np.asarray(self._k, dtype=float)
        t = np.asarray(self._t, dtype=float)
        kc = k - k.mean()
        den = float(kc @ kc)
        T = float(kc @ (t - t.mean()) / den) if den > 0 else self.nominal_period_s
        if not 0.5 * self.nominal_period_s < T < 2.0 * self.nominal_period_s:
            T = self.nominal_period_s
        self.period_s = T
        a = float(np.median(t - T * k))
        return a + T * seq

    def peek(self, seq: int, t_arrival_s: float) -> float:
        """What :meth:`smooth` would return for frame ``seq`` now, without taking it in."""
        saved = (self._k.copy(), self._t.copy(), self.period_s, self.resets)
        try:
            return self.smooth(seq, t_arrival_s)
        finally:
            self._k, self._t, self.period_s, self.resets = saved

    def _predict(self, seq: int) -> float:
        k, t = self._k[-1], self._t[-1]
        return t + self.period_s * (seq - k)
