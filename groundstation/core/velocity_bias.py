"""Velocity-source integrity: the bias of the velocity source, estimated from the vehicle's position.

Law (11) holds d = v/ω*, so a per cent of error in the velocity the ground station believes is a
per cent of height (issue 13: ArduPilot's EKF velocity read 5 % slow against the rate of its own
position). A GPS-like position has errors of its own, but they are independent of the velocity's and
do not accumulate, so over tens of seconds the position's rate is an unbiased speed.

Design: a small Kalman filter beside the terrain filter, state ``[p_ned (3), b_ned (3)]`` (m, m/s),
driven by the *measured* velocity u as its input: ``p_dot = u - b``, ``b`` a random walk
(``bias_walk_mps_rthz``). The position measurement is ``z = p`` (``position_sigma_m``); the
position's own slowly varying error and the white noise of u both enter as a random walk of p
(``position_walk_m_rthz``). The de-biased velocity is ``u - b``. This is the "position measures an
integrated-position state" form; it is chosen over adding b to the terrain filter because

- the flow constrains v/d, never v, so b is observable only from the position: nothing is lost by
  keeping the filters apart, and the terrain filter's state, tuning and tests stay as they were;
- the 6-state filter's linearisation (rho, v, g) is not disturbed by a position that can jump
  (a GPS re-acquisition): a position update that fails its χ² gate is not applied, and after
  ``reset_after_gated`` consecutive ones p is re-anchored on the position with b kept;
- with no position source the filter simply never starts (b = 0): today's behaviour exactly.

The state is a frozen value; :func:`on_velocity` and :func:`on_position` are pure, so the terrain
estimator keeps it in its replayed history and applies both at their measurement times.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

Arr = NDArray[np.float64]

__all__ = ["BiasParams", "BiasState", "bias_sigma", "describe", "integrity", "on_position", "on_velocity",
           "start"]

_EYE3 = np.eye(3)


@dataclass(frozen=True)
class BiasParams:
    """Noise model of the velocity-bias filter (SI units)."""

    bias_walk_mps_rthz: float = 0.003
    """random walk of the velocity bias (m/s per sqrt(s)): how fast the bias may change"""
    bias_sigma_init_mps: float = 0.2
    """prior std of the bias"""
    position_sigma_m: float = 0.1
    """white noise of one position measurement"""
    position_walk_m_rthz: float = 0.03
    """random walk of the position state (the velocity's white noise integrated, the position
    source's own slow drift)"""
    no_input_walk_m_rthz: float = 1.0
    """the same while no velocity input is held"""
    max_input_age_s: float = 0.5
    gate_probability: float = 0.9999
    reset_after_gated: int = 10

    def __post_init__(self) -> None:
        for name in ("bias_walk_mps_rthz", "bias_sigma_init_mps", "position_sigma_m",
                     "position_walk_m_rthz", "no_input_walk_m_rthz", "max_input_age_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"BiasParams.{name} must be > 0")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError("BiasParams.gate_probability must be in (0.5, 1)")
        if self.reset_after_gated < 1:
            raise ValueError("BiasParams.reset_after_gated must be >= 1")


@dataclass(frozen=True, eq=False)
class BiasState:
    t_s: float
    x: Arr
    """(6,) [p_ned, b_ned]"""
    P: Arr
    """(6, 6)"""
    u_ned: Arr | None = None
    """held velocity input (the measured velocity), m/s"""
    t_u_s: float = -np.inf
    n_position: int = 0
    """position updates applied"""
    n_gated: int = 0
    """position updates refused by the gate (total)"""
    gated_run: int = 0
    """consecutive refused ones"""
    n_resets: int = 0
    nis: float = float("nan")
    """NIS of the last position update (3 dof)"""
    gate: float = float("nan")
    """its χ² gate"""

    @property
    def bias_ned(self) -> Arr:
        return self.x[3:].copy()

    @property
    def bias_cov(self) -> Arr:
        return self.P[3:, 3:].copy()


def bias_sigma(s: BiasState) -> float:
    """Std of the horizontal bias (the larger axis), m/s."""
    return float(np.sqrt(max(np.linalg.eigvalsh(s.P[3:5, 3:5]).max(), 0.0)))


def start(t_s: float, p_ned: ArrayLike, u_ned: ArrayLike | None, t_u_s: float,
          p: BiasParams) -> BiasState:
    """The filter at its first position: p on it, b = 0 with its prior."""
    x = np.zeros(6)
    x[:3] = np.asarray(p_ned, dtype=float)
    P = np.diag([p.position_sigma_m**2] * 3 + [p.bias_sigma_init_mps**2] * 3)
    u = None if u_ned is None else np.asarray(u_ned, dtype=float)
    return BiasState(t_s=float(t_s), x=x, P=P, u_ned=u, t_u_s=float(t_u_s),
                     gate=float(chi2.ppf(p.gate_probability, 3)))


def propagate(s: BiasState, t_s: float, p: BiasParams) -> BiasState:
    """p += (u - b) dt under the held input."""
    dt = float(t_s) - s.t_s
    if dt <= 0.0:
        return s
    held = s.u_ned is not None and t_s - s.t_u_s <= p.max_input_age_s
    x = s.x.copy()
    if held and s.u_ned is not None:
        x[:3] += (s.u_ned - x[3:]) * dt
        qp = p.position_walk_m_rthz**2
    else:
        qp = p.no_input_walk_m_rthz**2
    F = np.eye(6)
    F[:3, 3:] = -dt * _EYE3
    qb = p.bias_walk_mps_rthz**2
    Q = np.zeros((6, 6))
    Q[:3, :3] = (qp * dt + qb * dt**3 / 3.0) * _EYE3
    Q[:3, 3:] = Q[3:, :3] = -qb * dt * dt / 2.0 * _EYE3
    Q[3:, 3:] = qb * dt * _EYE3
    P = F @ s.P @ F.T + Q
    return replace(s, t_s=float(t_s), x=x, P=0.5 * (P + P.T))


def on_velocity(s: BiasState, t_s: float, u_ned: ArrayLike, p: BiasParams) -> BiasState:
    """A velocity measurement becomes the held input from ``t_s`` on."""
    s = propagate(s, max(float(t_s), s.t_s), p)
    return replace(s, u_ned=np.asarray(u_ned, dtype=float), t_u_s=float(t_s))


def on_position(s: BiasState, t_s: float, z_ned: ArrayLike, p: BiasParams) -> BiasState:
    """A position measurement ``z = p`` at ``t_s`` (propagates first), gated by its NIS."""
    s = propagate(s, max(float(t_s), s.t_s), p)
    z = np.asarray(z_ned, dtype=float)
    y = z - s.x[:3]
    S = s.P[:3, :3] + p.position_sigma_m**2 * _EYE3
    nis = float(y @ np.linalg.solve(S, y))
    if nis > s.gate:
        if s.gated_run + 1 < p.reset_after_gated:
            return replace(s, nis=nis, n_gated=s.n_gated + 1, gated_run=s.gated_run + 1)
        # the position jumped for good (a new fix, a reset origin): re-anchor p, keep b
        x = s.x.copy()
        x[:3] = z
        P = s.P.copy()
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = p.position_sigma_m**2 * _EYE3
        return replace(s, x=x, P=P, nis=nis, n_gated=s.n_gated + 1, gated_run=0,
                       n_resets=s.n_resets + 1)
    K = np.linalg.solve(S, s.P[:3, :]).T  # P Hᵀ S⁻¹ with H = [I 0]
    x = s.x + K @ y
    IKH = np.eye(6)
    IKH[:, :3] -= K
    P = IKH @ s.P @ IKH.T + p.position_sigma_m**2 * K @ K.T
    return replace(s, x=x, P=0.5 * (P + P.T), nis=nis, gated_run=0, n_position=s.n_position + 1)


def integrity(s: BiasState | None, limit_mps: float) -> str | None:
    """Why the velocity source fails its check against the position, None when it passes (or when
    there is no position to check it with): a horizontal bias beyond ``limit_mps`` once the
    estimate knows it better than the limit, or the last position outside its χ² gate."""
    if s is None:
        return None
    b = s.x[3:5]
    bh = float(np.hypot(b[0], b[1]))
    if bh > limit_mps and bias_sigma(s) < limit_mps:
        return (f"velocity source bias {bh:.3f} m/s (n {b[0]:+.3f}, e {b[1]:+.3f}) beyond "
                f"{limit_mps:g} m/s")
    if s.gated_run > 0 or (np.isfinite(s.nis) and s.nis > s.gate):
        return (f"position and velocity disagree: NIS {s.nis:.1f} > gate {s.gate:.1f} "
                f"({s.n_gated} positions refused, {s.n_resets} re-anchored)")
    return None


def describe(s: BiasState | None) -> str:
    """One status line: the estimated bias and its std, or why there is none."""
    if s is None:
        return "no position source: velocity flown as measured"
    b = s.x[3:]
    return (f"bias n {b[0]:+.3f} e {b[1]:+.3f} d {b[2]:+.3f} m/s (± {bias_sigma(s):.3f}), "
            f"{s.n_position} positions")


def summary(s: BiasState | None, enabled: bool = True) -> dict[str, object]:
    """The run report's ``velocity_bias`` entry."""
    if not enabled:
        return {"source": "off", "status": "off: velocity flown as measured"}
    if s is None:
        return {"source": "none", "status": describe(None)}
    return {"source": "position", "status": describe(s),
            "bias_ned_mps": [float(v) for v in s.x[3:]], "sigma_mps": bias_sigma(s),
            "positions": s.n_position, "positions_refused": s.n_gated, "reanchored": s.n_resets}
