"""Wind: a steady mean, first-order Markov turbulence and scripted (1 - cos) gusts, in NED."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from groundstation.config.sim import WindConfig

Arr = NDArray[np.float64]


class WindModel:
    """``wind(t) = mean + turbulence(t) + sum of gusts(t)``; advanced tick by tick by :meth:`at`."""

    def __init__(self, cfg: WindConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self._mean = np.array(cfg.mean_ned_mps, dtype=float)
        self._sigma = np.array([cfg.turbulence_std_mps, cfg.turbulence_std_mps,
                                cfg.turbulence_vertical_std_mps])
        self._turbulent = bool(np.any(self._sigma > 0))
        self._turb = self._sigma * rng.standard_normal(3) if self._turbulent else np.zeros(3)
        self._gusts = [(g.t_s, g.duration_s, np.array(g.peak_ned_mps, dtype=float))
                       for g in cfg.gusts]
        self._coef: tuple[float, float] = (-1.0, 0.0)
        self.current = self._mean + self._turb

    def gust(self, t_s: float) -> Arr:
        out = np.zeros(3)
        for t0, dur, peak in self._gusts:
            if t0 <= t_s <= t0 + dur:
                out += peak * 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - t0) / dur))
        return out

    def at(self, t_s: float, dt_s: float) -> Arr:
        """Wind during the tick starting at ``t_s`` (advances the turbulence by ``dt_s``)."""
        if self._turbulent:
            if self._coef[0] != dt_s:
                a = math.exp(-dt_s / self.cfg.turbulence_tau_s)
                self._coef = (dt_s, a)
            a = self._coef[1]
            noise = self._rng.standard_normal(3)
            self._turb = a * self._turb + self._sigma * math.sqrt(1 - a * a) * noise
        w = self._mean + self._turb
        if self._gusts:
            w = w + self.gust(t_s)
        self.current = w
        return w
