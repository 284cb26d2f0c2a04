"""The inter-frame rotation refined from the image itself, with the attitude's as the prior (pure).

The de-rotated flow of the tracked points still holds the rotation the attitude history got wrong,
``delta_omega`` (rad/s, mid-rotation body frame): ``F_i = -<p_i, eta> pi_i x + p_i × delta_omega``
(eq. 7 with the rotational term of the error). Over a window the two parts are separable -- a
rotation moves every point alike, a translation over a plane moves the near points more -- but only
weakly at the window's size (at theta0 = 20° the rotation's standard deviation is 1.3 times the
per-point flow noise over 384 points, against 0.05 times with x alone), so the rotation is fitted
jointly with x with a Gaussian prior ``delta_omega ~ N(0, prior_sigma² I)`` (the history's error),
by robust IRLS (Huber weights, rejection beyond ``reject_k`` sigma, sigma from the median residual,
as :mod:`groundstation.core.pointfit`). The flow is then corrected by the fitted rotation and goes
to the usual fits (:mod:`groundstation.core.windowfit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]

__all__ = ["RotationRefinement", "refine_rotation"]


@dataclass(frozen=True, eq=False)
class RotationRefinement:
    delta_omega_frd: Arr
    """(3,) rate the de-rotation missed, rad/s (mid-rotation body frame)"""
    cov: Arr
    """(3, 3) its posterior covariance"""
    x: Arr
    """(3,) the jointly fitted V/d (body, 1/s)"""
    sigma: float
    """robust residual scale per tangent component (1/s)"""


def _blocks(P: Arr, eta: Arr) -> Arr:
    """(N, 3, 6) per-point design ``[-<p, eta> pi_p, [p]x]``."""
    n = len(P)
    c = P @ eta
    A = np.zeros((n, 3, 6))
    A[:, :, :3] = -c[:, None, None] * (np.eye(3)[None] - P[:, :, None] * P[:, None, :])
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    A[:, 0, 4], A[:, 0, 5] = -z, y
    A[:, 1, 3], A[:, 1, 5] = z, -x
    A[:, 2, 3], A[:, 2, 4] = -y, x
    return A


def refine_rotation(P: Arr, F: Arr, eta: Arr, prior_sigma_rad_s: float, *, huber_k: float = 1.5,
                    reject_k: float = 4.0, iterations: int = 3) -> RotationRefinement | None:
    """Joint robust fit of x = V/d and the missed rotation rate (module docstring) from the
    de-rotated flow ``F`` of the unit bearings ``P`` (rows, one frame) over a plane of normal
    ``eta`` (unit, same frame). None with fewer than 8 points or a singular system."""
    if len(P) < 8 or not prior_sigma_rad_s > 0.0:
        return None
    A = _blocks(P, eta)
    AtA = np.einsum("nki,nkj->nij", A, A)  # (N, 6, 6)
    Atb = np.einsum("nki,nk->ni", A, F)  # (N, 6)
    w = np.ones(len(P))
    sol = np.zeros(6)
    sigma = 0.0
    prior = np.zeros((6, 6))
    for it in range(max(1, iterations) + 1):
        if it:
            r = np.sqrt(np.maximum(np.einsum("nk,nk->n", *(2 * [np.einsum(
                "nki,i->nk", A, sol) - F])), 0.0))
            s_new = float(np.median(r[w > 0])) / 1.1774 if np.any(w > 0) else 0.0
            if s_new <= 1e-15:
                break
            sigma = s_new
            inl = r <= reject_k * sigma
            w = np.where(inl, np.minimum(1.0, huber_k * sigma / np.maximum(r, 1e-15)), 0.0)
            prior[3:, 3:] = np.eye(3) * (sigma / prior_sigma_rad_s) ** 2
        N = np.einsum("n,nij->ij", w, AtA) + prior
        try:
            sol = np.linalg.solve(N, w @ Atb)
        except np.linalg.LinAlgError:
            return None
    if sigma <= 0.0 or not np.all(np.isfinite(sol)):
        return None
    cov = sigma**2 * np.linalg.inv(N)
    return RotationRefinement(delta_omega_frd=sol[3:].copy(), cov=cov[3:, 3:].copy(),
                              x=sol[:3].copy(), sigma=sigma)
