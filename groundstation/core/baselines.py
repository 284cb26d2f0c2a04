"""Baseline height controllers for the benchmark, on the same velocity loops and limits as law (11).

- :class:`LinearFlowRegulator`: a linear optic-flow regulator in the style of Ruffier and
  Franceschini (OCTAVE): PI on the forward flow error, ``u_zt = hover + kP (w_xt − ω*) + kI ∫``,
  with a lead (derivative of the filtered forward flow, tuned to (11)'s damping at its
  equilibrium) so that it does not oscillate; no divergent flow, no 1/d structure.
- :class:`RangefinderPD`: an ideal rangefinder — the true clearance and its rate, no noise, no
  latency — in a PD loop with the stiffness and damping that (11) has at its equilibrium
  (kP ω*/d* and kD/d*): the best a height sensor could do with the same loop gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from groundstation.core.control import (
    E3,
    ControlInput,
    ControllerConfig,
    Reference,
    TerrainFollowingController,
)

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class LinearRegulatorGains:
    ki_per_s: float = 0.3
    """integral gain as a fraction of kP per second"""
    int_limit_n: float = 3.0
    lead: bool = True
    """add a derivative of the (filtered) forward flow with the damping (11) has at its
    equilibrium, kD/ω*: a PI alone on a double integrator oscillates, which would flatter (11)"""
    lead_filter_s: float = 0.2


class LinearFlowRegulator(TerrainFollowingController):
    def __init__(self, config: ControllerConfig, gains: LinearRegulatorGains | None = None) -> None:
        super().__init__(config)
        self.gains = gains or LinearRegulatorGains()
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._int_n = 0.0
        self._w_filt: float | None = None
        self._w_rate = 0.0

    def normal_thrust(self, inp: ControlInput, ref: Reference, w_xt: float, w_zt: float,
                      z_t: Arr, dt_s: float) -> float:
        c, g = self.config, self.gains
        err = w_xt - ref.omega_star
        if not inp.hold_integrators:  # ground contact suspected: no wind-up
            self._int_n = float(np.clip(self._int_n + g.ki_per_s * c.kp * err * dt_s,
                                        -g.int_limit_n, g.int_limit_n))
        lead = 0.0
        if g.lead:
            if self._w_filt is None or dt_s <= 0.0:
                self._w_filt = w_xt
            else:
                a = 1.0 - float(np.exp(-dt_s / g.lead_filter_s))
                w_new = self._w_filt + a * (w_xt - self._w_filt)
                self._w_rate = (w_new - self._w_filt) / dt_s
                self._w_filt = w_new
            # dw_x/dt = -w_x ḋ/d: at the set-point -ω* ḋ/d*; (11)'s damping there is kD/d*
            lead = (c.kd / ref.omega_star) * self._w_rate
        return c.kp * err + lead + self._int_n + inp.hover_thrust_n * float(E3 @ z_t)


class RangefinderPD(TerrainFollowingController):
    def normal_thrust(self, inp: ControlInput, ref: Reference, w_xt: float, w_zt: float,
                      z_t: Arr, dt_s: float) -> float:
        c = self.config
        if inp.clearance_m is None or inp.clearance_rate_mps is None:
            raise ValueError("RangefinderPD needs the true clearance (simulation only)")
        d_star = ref.d_star_m
        k = c.kp * ref.omega_star / d_star
        b = c.kd / d_star
        return (k * (d_star - inp.clearance_m) - b * inp.clearance_rate_mps
                + inp.hover_thrust_n * float(E3 @ z_t))
