"""Terrain-normal (slope) estimation from translational flow in several windows (paper §V-B).

A window k with frame R̂t_k (NED; third axis its direction) measures
``ŵ_t,k = Λ⁻¹Λ̂_k R̂t_kᵀ v/d`` (eq. 18-19), where Λ⁻¹Λ̂_k depends on the true normal eta' seen in the
window frame, ``(b, c, a) = R̂t_kᵀ eta'``. The flows of two windows 90° apart give eq. (24)-(25);
with N ≥ 2 windows the normal and v/d are the least-squares solution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize_scalar

from groundstation.core.frames import normalize, rot_appendix, spherical_direction
from groundstation.core.window import window_gain_matrix, window_lambda

Arr = NDArray[np.float64]


def two_window_matrices(theta0_rad: float, alpha_tilde1_rad: float) -> tuple[Arr, Arr]:
    """The matrices of eq. (24) and (25): ŵ_t1 = M1 R̂t1ᵀ v/d and ŵ_t2 = M2 R̂t1ᵀ v/d, β̃ = 0,
    window 2 at α̂2 = α̂1 − 90°."""
    lam = window_lambda(theta0_rad)
    c, s = np.cos(alpha_tilde1_rad), np.sin(alpha_tilde1_rad)
    M1 = np.array([[c, 0.0, -lam * s], [0.0, c, 0.0], [-0.5 * s, 0.0, c]])
    M2 = np.array([[lam * c, 0.0, -s], [0.0, -s, 0.0], [s, 0.0, -0.5 * c]])
    return M1, M2


@dataclass(frozen=True, eq=False)
class SlopeFit:
    alpha_rad: float
    """zenith angle of the normal eta' from NED down"""
    beta_rad: float
    """azimuth of the normal about NED down (from north)"""
    eta_ned: Arr
    """(3,) unit normal into the terrain"""
    w_ned: Arr
    """(3,) translational flow v/d, 1/s"""
    residual: float
    """RMS of the flow residuals, 1/s"""


def slope_two_windows(w_t1: ArrayLike, w_t2: ArrayLike, alpha_hat1_rad: float, theta0_rad: float,
                      beta_rad: float = 0.0) -> SlopeFit:
    """Eq. (24)-(25): slope and v/d from windows at α̂1 and α̂1 − 90° in the known azimuth plane β.

    ``w_t1``/``w_t2`` are the measured flows expressed in their own window frames. For each α̃1 the
    model is linear in x = R̂t1ᵀ v/d; α̃1 is the 1-D minimiser of the residual.
    """
    z = np.concatenate([np.asarray(w_t1, float), np.asarray(w_t2, float)])

    def solve(at: float) -> tuple[float, Arr]:
        M1, M2 = two_window_matrices(theta0_rad, at)
        M = np.vstack([M1, M2])
        x = np.linalg.lstsq(M, z, rcond=None)[0]
        return float(np.sum((M @ x - z) ** 2)), x

    grid = np.radians(np.linspace(-80.0, 80.0, 161))
    costs = [solve(a)[0] for a in grid]
    i = int(np.argmin(costs))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(lambda a: solve(a)[0], bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12})
    at = float(res.x)
    cost, x = solve(at)
    alpha = alpha_hat1_rad + at
    Rt1 = rot_appendix(alpha_hat1_rad, beta_rad)
    return SlopeFit(alpha_rad=alpha, beta_rad=beta_rad,
                    eta_ned=spherical_direction(alpha, beta_rad), w_ned=Rt1 @ x,
                    residual=float(np.sqrt(cost / len(z))))


def predicted_window_flows(eta_ned: ArrayLike, w_ned: ArrayLike, R_t_hats: Sequence[ArrayLike],
                           theta0_rad: float) -> list[Arr]:
    """ŵ_t,k = Λ⁻¹Λ̂_k R̂t_kᵀ w for each window (eq. 18-19), in each window's frame."""
    eta = normalize(eta_ned)
    w = np.asarray(w_ned, dtype=float)
    out = []
    for Rt in R_t_hats:
        R = np.asarray(Rt, dtype=float)
        out.append(window_gain_matrix(theta0_rad, R.T @ eta) @ (R.T @ w))
    return out


def slope_n_windows(w_ts: Sequence[ArrayLike], R_t_hats: Sequence[ArrayLike], theta0_rad: float,
                    eta0_ned: ArrayLike | None = None) -> SlopeFit:
    """Least-squares normal and v/d from N ≥ 2 windows (the paper's proposed optimisation).

    Unknowns: (alpha, beta) of eta' and w = v/d (NED); residuals: measured minus
    :func:`predicted_window_flows`. Starts from ``eta0_ned`` (default: straight down) with w from
    the windows' average.
    """
    if len(w_ts) < 2 or len(w_ts) != len(R_t_hats):
        raise ValueError("need the flows and frames of at least two windows")
    z = np.concatenate([np.asarray(w, float) for w in w_ts])
    eta0 = normalize([0.0, 0.0, 1.0] if eta0_ned is None else eta0_ned)
    a0 = float(np.arccos(np.clip(eta0[2], -1, 1)))
    b0 = float(np.arctan2(eta0[1], eta0[0]))
    w0 = np.mean([np.asarray(R, float) @ np.asarray(w, float) for w, R in zip(w_ts, R_t_hats, strict=True)],
                 axis=0)

    def resid(x: Arr) -> Arr:
        eta = spherical_direction(x[0], x[1])
        return np.concatenate(predicted_window_flows(eta, x[2:], R_t_hats, theta0_rad)) - z

    sol = least_squares(resid, np.concatenate([[a0, b0], w0]), method="lm", xtol=1e-14, ftol=1e-14,
                        gtol=1e-14, max_nfev=2000)
    alpha, beta = float(sol.x[0]), float(sol.x[1])
    if alpha < 0:
        alpha, beta = -alpha, beta + np.pi
    beta = float(np.arctan2(np.sin(beta), np.cos(beta)))
    return SlopeFit(alpha_rad=alpha, beta_rad=beta, eta_ned=spherical_direction(alpha, beta),
                    w_ned=sol.x[2:].copy(), residual=float(np.sqrt(np.mean(sol.fun**2))))
