"""Translational optical flow w = v/d from spherical image flow (paper §III, eq. 7, 8, 10).

Two estimators over the points of one observation window:

- :func:`window_flow_eq10`: the paper's form, the area-weighted average of the flow over the cap (eq. 8),
  de-rotated by mu Omega×eta and scaled by Lambda⁻¹ (eq. 10). With ``moments="discrete"`` the window
  moments mu and Lambda are summed over the same points and weights as the flow, which makes the
  estimate exact for any point set (partial windows included); ``"closed"`` uses the closed forms.
- :func:`fit_translational_flow`: point-wise least squares of the planar flow model
  ``pdot + Omega×p = -<p, eta> pi_p V/d`` (eq. 7 with |P| = d/<p, eta>), with robust (Huber) weights.
  With the velocity known, :func:`fit_plane_normal` solves the same model for n = eta/d.

All vectors of one window share one frame (the body FRD frame at the instant of the flow).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import normalize, so3_exp, so3_log
from groundstation.core.window import cap_area, window_Lambda, window_mu

Arr = NDArray[np.float64]


def sphere_flow(p: ArrayLike, omega_frd: ArrayLike, V_frd: ArrayLike, eta_frd: ArrayLike,
                d_m: float) -> Arr:
    """Optical flow of stationary points of a plane on the unit sphere (eq. 7), (N, 3).

    ``pdot = -Omega×p - (<p, eta>/d) pi_p V`` for points p (N, 3), body rate Omega, body velocity V,
    plane normal eta (unit, into the plane) and orthogonal distance d > 0.
    """
    P = np.atleast_2d(np.asarray(p, dtype=float))
    V = np.asarray(V_frd, dtype=float)
    eta = normalize(eta_frd)
    cos_t = P @ eta
    piV = V[None, :] - P * (P @ V)[:, None]
    return -np.cross(np.asarray(omega_frd, dtype=float)[None, :], P) - (cos_t / d_m)[:, None] * piV


def derotate(p: ArrayLike, pdot: ArrayLike, omega_frd: ArrayLike) -> Arr:
    """Translational part of the flow, ``pdot + Omega×p`` (first-order de-rotation of eq. 6)."""
    P = np.atleast_2d(np.asarray(p, dtype=float))
    return np.atleast_2d(np.asarray(pdot, dtype=float)) + np.cross(np.asarray(omega_frd, float), P)


def derotate_discrete(p0_b0: ArrayLike, p1_b1: ArrayLike, R_ned_b0: ArrayLike, R_ned_b1: ArrayLike,
                      dt_s: float) -> tuple[Arr, Arr, Arr]:
    """Translational flow between two frames, de-rotated by their exact relative rotation.

    Both observations of each point are expressed in the body frame at the mid-rotation
    ``R_ned_bm = R0 exp(log(R0ᵀ R1)/2)``; the flow is their difference over dt at the normalised
    midpoint (second-order accurate, no Omega×p linearisation). Returns ``(p_bm, pdot_trans_bm,
    R_ned_bm)``; fit it with V and eta expressed in the mid frame.
    """
    R0 = np.asarray(R_ned_b0, dtype=float)
    R1 = np.asarray(R_ned_b1, dtype=float)
    R_b0_b1 = R0.T @ R1
    R_b0_bm = so3_exp(0.5 * so3_log(R_b0_b1))
    R_ned_bm = R0 @ R_b0_bm
    R_bm_b0 = R_b0_bm.T
    R_bm_b1 = R_bm_b0 @ R_b0_b1
    q0 = np.atleast_2d(np.asarray(p0_b0, dtype=float)) @ R_bm_b0.T
    q1 = np.atleast_2d(np.asarray(p1_b1, dtype=float)) @ R_bm_b1.T
    mid = q0 + q1
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    return mid, (q1 - q0) / dt_s, R_ned_bm


# --- the paper's window average, eq. (8) and (10) ------------------------------------------------


def window_flow_eq10(
    p: ArrayLike, pdot: ArrayLike, omega_frd: ArrayLike, eta_hat_frd: ArrayLike,
    R_ned_frd: ArrayLike, R_t_hat: ArrayLike, theta0_rad: float,
    weights: ArrayLike | None = None, moments: Literal["discrete", "closed"] = "discrete",
) -> Arr:
    """Translational flow w (NED, 1/s) from the window average (eq. 8, 10).

    ``phi = Σ w_i pdot_i`` approximates ∫∫_W2 pdot dp (default weights: cap area / N, i.e. points
    uniform in area); ``w = -(R̂t Λ⁻¹ R̂tᵀ) R (phi + mu Omega×etâ)``. ``R_t_hat`` is the window
    frame in NED (third column the inertial window direction, ``eta_hat_frd = Rᵀ R̂t e3``).
    With ``moments="discrete"``, mu etâ and Λ are the sums Σ w_i p_i and Σ w_i <p_i, etâ> pi_p
    over the same points (exact for any point set when etâ is the true normal); with ``"closed"``
    they are the cap's closed forms (eq. 26-27), as in the paper.
    """
    P = np.atleast_2d(np.asarray(p, dtype=float))
    F = np.atleast_2d(np.asarray(pdot, dtype=float))
    n = len(P)
    wts = np.full(n, cap_area(theta0_rad) / n) if weights is None else np.asarray(weights, float)
    R = np.asarray(R_ned_frd, dtype=float)
    Rt = np.asarray(R_t_hat, dtype=float)
    eta_hat = normalize(eta_hat_frd)
    omega = np.asarray(omega_frd, dtype=float)
    phi = wts @ F
    if moments == "closed":
        mu_eta = window_mu(theta0_rad) * eta_hat
        Lam_win = window_Lambda(theta0_rad)
    else:
        mu_eta = wts @ P
        cos_t = P @ eta_hat
        Lam_body = (wts * cos_t).sum() * np.eye(3) - np.einsum("i,ij,ik->jk", wts * cos_t, P, P)
        R_body_win = R.T @ Rt
        Lam_win = R_body_win.T @ Lam_body @ R_body_win
    derot = R @ (phi + np.cross(omega, mu_eta))
    return -(Rt @ np.linalg.solve(Lam_win, Rt.T @ derot))


# --- point-wise least squares ----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FlowFit:
    """Result of a point-wise fit of the planar flow model."""

    x: Arr
    """(3,) the solved vector: V/d (1/s, body frame) or n = eta/d (1/m, body frame)"""
    cov: Arr
    """(3, 3) covariance of x from the residual scale"""
    inliers: NDArray[np.bool_]
    """(N,) points kept by the robust weighting"""
    residual_rms: float
    """RMS of the inlier residuals (sphere units per second)"""
    sigma: float
    """robust residual scale per component"""
    n_used: int
    """number of inlier points"""


def _robust_lsq(A: Arr, b: Arr, huber_k: float, reject_k: float, iterations: int,
                prior_w: Arr | None = None) -> FlowFit:
    """IRLS for per-point 3x3 blocks A_i (N,3,3) and b_i (N,3); Huber weights on |r_i| times the
    fixed per-point weights ``prior_w``."""
    n = len(A)
    w0 = np.ones(n) if prior_w is None else prior_w
    w = w0.copy()
    inl = np.ones(n, dtype=bool)
    x = np.zeros(3)
    sigma = 0.0
    for it in range(max(1, iterations)):
        AtA = np.einsum("i,ikj,ikl->jl", w, A, A)
        Atb = np.einsum("i,ikj,ik->j", w, A, b)
        x = np.linalg.lstsq(AtA, Atb, rcond=None)[0]
        if it == iterations - 1:
            break
        r = np.linalg.norm(np.einsum("ijk,k->ij", A, x) - b, axis=1)
        # residuals live in the 2-D tangent plane: |r| ~ sigma * chi(2); median |r| = 1.1774 sigma
        sigma = float(np.median(r[inl])) / 1.1774 if inl.any() else 0.0
        if sigma <= 1e-15:
            break
        inl = r <= reject_k * sigma
        scaled = r / (huber_k * sigma)
        w = w0 * np.where(inl, np.minimum(1.0, 1.0 / np.maximum(scaled, 1e-12)), 0.0)
    r_vec = np.einsum("ijk,k->ij", A, x) - b
    r = np.linalg.norm(r_vec, axis=1)
    n_used = int(inl.sum())
    dof = max(2 * n_used - 3, 1)
    s2 = float((r[inl] ** 2).sum()) / dof
    if n_used:
        # sandwich covariance of the weighted estimate under i.i.d. residuals of variance s2
        Wi = w0[inl]
        H = np.einsum("i,ikj,ikl->jl", Wi, A[inl], A[inl])
        G = np.einsum("i,ikj,ikl->jl", Wi * Wi, A[inl], A[inl])
        Hinv = np.linalg.pinv(H)
        cov = s2 * Hinv @ G @ Hinv
    else:
        cov = np.full((3, 3), np.inf)
    rms = float(np.sqrt((r[inl] ** 2).mean())) if n_used else float("nan")
    return FlowFit(x=x, cov=cov, inliers=inl, residual_rms=rms,
                   sigma=float(np.sqrt(s2)), n_used=n_used)


def _projectors(P: Arr) -> Arr:
    return np.eye(3)[None, :, :] - P[:, :, None] * P[:, None, :]


def fit_translational_flow(
    p: ArrayLike, pdot_trans: ArrayLike, eta_frd: ArrayLike, *, robust: bool = True,
    huber_k: float = 1.5, reject_k: float = 4.0, iterations: int = 6,
    weighting: Literal["eq10", "uniform"] = "eq10",
) -> FlowFit:
    """Least-squares V/d (body, 1/s) from ``pdot_trans_i = -<p_i, eta> pi_{p_i} V/d`` (eq. 7).

    ``pdot_trans`` is the de-rotated flow (:func:`derotate` or :func:`derotate_discrete`). The
    inertial translational flow is ``w = R_ned_frd @ fit.x`` (eq. 10's w = v/d). Works on any subset
    of the window (partial windows at large tilt are unbiased).

    ``weighting="eq10"`` weights point i by 1/<p_i, eta>: the normal equations are then exactly the
    eq. (8)/(10) form with discrete moments, so when ``eta`` is not the true normal the fit reads the
    tilted flow ŵ = Λ⁻¹Λ̂ v/d of eq. (18)-(19) and the stability analysis (20)-(23) applies as is. The
    weights vary by at most 1/cos(theta0) (6 % at 20°), so efficiency is unchanged in practice.
    """
    P = np.atleast_2d(np.asarray(p, dtype=float))
    b = np.atleast_2d(np.asarray(pdot_trans, dtype=float))
    eta = normalize(eta_frd)
    cos_t = P @ eta
    A = -cos_t[:, None, None] * _projectors(P)
    prior = 1.0 / np.maximum(cos_t, 1e-3) if weighting == "eq10" else None
    return _robust_lsq(A, b, huber_k, reject_k, iterations if robust else 1, prior)


def fit_plane_normal(
    p: ArrayLike, pdot_trans: ArrayLike, V_frd: ArrayLike, *, robust: bool = True,
    huber_k: float = 1.5, reject_k: float = 4.0, iterations: int = 6,
) -> FlowFit:
    """Least-squares n = eta/d (body, 1/m) from ``pdot_trans_i = -pi_{p_i} V <p_i, n>`` with V known.

    Gives the distance ``d = 1/|n|`` and the plane normal ``eta = n/|n|`` from one window
    (well-conditioned when V has a component across the window).
    """
    P = np.atleast_2d(np.asarray(p, dtype=float))
    b = np.atleast_2d(np.asarray(pdot_trans, dtype=float))
    V = np.asarray(V_frd, dtype=float)
    piV = V[None, :] - P * (P @ V)[:, None]
    A = -piV[:, :, None] * P[:, None, :]
    return _robust_lsq(A, b, huber_k, reject_k, iterations if robust else 1)
