"""In-flight estimate of the hover throttle (the thrust that balances m g, §IV's <m g e_z, eta'>).

The vehicle's MOT_THST_HOVER / MPC_THR_HOVER is only a starting value (real ArduPilot SITL's was 8 %
off). With thrust-as-thrust commands the collective thrust is T = k * throttle; the accelerometer
reads the specific force f = (drag + thrust)/m along body z, so while flying (thrust dominant)
k ≈ -m f_z / throttle and the hover throttle is m g / k = g * throttle / (-f_z). The estimate is a
first-order low-pass of that ratio, updated only when the reading is informative.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from groundstation.core.control import GRAVITY_MPS2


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
