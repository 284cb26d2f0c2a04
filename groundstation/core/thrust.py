"""In-flight estimate of the hover throttle (the thrust that balances m g, §IV's <m g e_z, eta'>).

The vehicle's MOT_THST_HOVER / MPC_THR_HOVER is only a starting value (real ArduPilot SITL's was 8 %
off). With thrust-as-thrust commands the collective thrust is T = k * throttle; the accelerometer
reads the specific force f = (drag + thrust)/m along body z, so while flying (thrust dominant)
k ≈ -m f_z / throttle and the hover throttle is m g / k = g * throttle / (-f_z). The estimate is a
first-order low-pass of that ratio, updated only when the reading is informative.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from groundstation.core.frames import GRAVITY_MPS2


@dataclass(frozen=True)
class HoverEstimatorConfig:
    time_constant_s: float = 2.0
    """low-pass time constant"""
    min_throttle: float = 0.1
    """ignore readings below this commanded throttle (spool-up, idle)"""
    max_tilt_rad: float = np.radians(35.0)
    bounds: tuple[float, float] = (0.05, 0.95)
    """the estimate stays inside these throttle bounds"""


@dataclass(frozen=True)
class HoverEstimate:
    hover_throttle: float
    t_s: float | None = None
    n_updates: int = 0


def update_hover_estimate(est: HoverEstimate, cfg: HoverEstimatorConfig, t_s: float,
                          throttle: float, specific_force_z_mps2: float, tilt_rad: float) -> HoverEstimate:
    """One update from a commanded throttle and the body-z specific force measured at ``t_s``."""
    if est.t_s is not None and t_s <= est.t_s:
        return est
    if (throttle < cfg.min_throttle or tilt_rad > cfg.max_tilt_rad
            or not np.isfinite(specific_force_z_mps2) or specific_force_z_mps2 > -1.0):
        return replace(est, t_s=t_s)
    sample = GRAVITY_MPS2 * throttle / -specific_force_z_mps2
    dt = 0.0 if est.t_s is None else t_s - est.t_s
    alpha = 1.0 - np.exp(-dt / cfg.time_constant_s) if est.n_updates else 0.05
    value = float(np.clip(est.hover_throttle + alpha * (sample - est.hover_throttle), *cfg.bounds))
    return HoverEstimate(hover_throttle=value, t_s=t_s, n_updates=est.n_updates + 1)


class AccelBias:
    """The accelerometer's bias (in NED), from the measured velocity over a long window.

    NED: v̇ = g e3 + R f. Over a window of T seconds the mean of the measured R f minus
    (Δv/T − g e3) is the bias R b (≈ constant while the attitude stays near level). The velocity's
    noise enters divided by T (0.05 m/s over 20 s: 0.004 m/s², against typical biases of 0.03 m/s²,
    i.e. 0.3 % of g, which would otherwise bias the hover estimate and, integrated, the estimator's
    velocity by as much). Pure: times are passed in.
    """

    def __init__(self, window_s: float = 20.0, min_window_s: float = 8.0) -> None:
        self.window_s = window_s
        self.min_window_s = min_window_s
        self._f: deque[tuple[float, np.ndarray]] = deque()
        self._v: deque[tuple[float, np.ndarray]] = deque()
        self._sum_f = np.zeros(3)

    def add_specific_force(self, t_s: float, f_ned: np.ndarray) -> None:
        f = np.asarray(f_ned, dtype=float)
        self._f.append((t_s, f))
        self._sum_f = self._sum_f + f
        while self._f and self._f[0][0] < t_s - self.window_s:
            self._sum_f = self._sum_f - self._f.popleft()[1]

    def add_velocity(self, t_s: float, v_ned: np.ndarray) -> None:
        self._v.append((t_s, np.asarray(v_ned, dtype=float)))
        while self._v and self._v[0][0] < t_s - self.window_s:
            self._v.popleft()

    def reset(self) -> None:
        self._f.clear()
        self._v.clear()
        self._sum_f = np.zeros(3)

    def bias_ned(self) -> np.ndarray:
        """R b in m/s² (zero until the window holds ``min_window_s`` of data)."""
        if len(self._v) < 2 or len(self._f) < 10:
            return np.zeros(3)
        (t0, v0), (t1, v1) = self._v[0], self._v[-1]
        if t1 - t0 < self.min_window_s or self._f[-1][0] - self._f[0][0] < self.min_window_s:
            return np.zeros(3)
        mean_f = self._sum_f / len(self._f)
        return mean_f - ((v1 - v0) / (t1 - t0) - np.array([0.0, 0.0, GRAVITY_MPS2]))
