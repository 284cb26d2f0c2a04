"""Fast point-wise fits of the planar flow model for the front-end (same results as core.flow).

:func:`groundstation.core.flow.fit_translational_flow` and
:func:`~groundstation.core.flow.fit_plane_normal`
build one 3x3 block per point and contract them with ``einsum``; here the structure of the blocks is
used instead, so every sum is one matrix product:

- translational flow, ``A_i = -c_i pi_i`` with ``c_i = <p_i, eta>``: ``Σ w_i A_iᵀA_i =
  (Σ w_i c_i²) I - Pᵀ diag(w c²) P`` (pi_i is a symmetric projector) and ``Σ w_i A_iᵀ b_i =
  -Σ w_i c_i pi_i b_i``;
- plane normal with V known, ``A_i = -(pi_i V) p_iᵀ``: ``A_iᵀA_i = |pi_i V|² p_i p_iᵀ`` and
  ``A_iᵀ b_i = -p_i <pi_i V, b_i>``.

The robust weighting (prior weights, by default the core's ``"eq10"`` 1/<p_i, eta>, times Huber
weights, rejection beyond ``reject_k`` sigma, sigma from the median residual) and the sandwich
covariance are those of ``core.flow._robust_lsq``; tests check both agree to 1e-10.
Also the gain tensors of the window estimators (see :mod:`groundstation.core.measurement`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from groundstation.core.flow import FlowFit
from groundstation.core.measurement import FlowEstimator

Arr = NDArray[np.float64]
_EYE = np.eye(3)


def sym_sum(P: Arr, a: Arr) -> Arr:
    """Σ_i a_i pi_i = (Σ a) I - Pᵀ diag(a) P."""
    return float(a.sum()) * _EYE - (P * a[:, None]).T @ P


def _solve3(A: Arr, b: Arr) -> Arr:
    try:
        return np.asarray(np.linalg.solve(A, b), dtype=float)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.lstsq(A, b, rcond=None)[0], dtype=float)


def _robust(normal: Callable[[Arr], Arr], rhs: Callable[[Arr], Arr], resid: Callable[[Arr], Arr],
            w0: Arr, huber_k: float, reject_k: float, iterations: int
            ) -> tuple[Arr, Arr, NDArray[np.bool_]]:
    """IRLS as core.flow._robust_lsq (Huber weights times the prior weights ``w0``): returns
    (x, per-point residual vectors, inliers)."""
    w = w0.copy()
    inl = np.ones(len(w0), dtype=bool)
    x = np.zeros(3)
    for it in range(max(1, iterations)):
        x = _solve3(normal(w), rhs(w))
        if it == iterations - 1:
            break
        rv = resid(x)
        r = np.sqrt(np.einsum("ij,ij->i", rv, rv))
        sigma = float(np.median(r[inl])) / 1.1774 if inl.any() else 0.0
        if sigma <= 1e-15:
            break
        inl = r <= reject_k * sigma
        scaled = r / (huber_k * sigma)
        w = w0 * np.where(inl, np.minimum(1.0, 1.0 / np.maximum(scaled, 1e-12)), 0.0)
    return x, resid(x), inl


def _result(x: Arr, rv: Arr, inl: NDArray[np.bool_], normal: Callable[[Arr], Arr],
            w0: Arr) -> FlowFit:
    r2 = np.einsum("ij,ij->i", rv, rv)
    n_used = int(inl.sum())
    dof = max(2 * n_used - 3, 1)
    s2 = float(r2[inl].sum()) / dof
    if n_used:
        # sandwich covariance of the weighted estimate under i.i.d. residuals of variance s2
        wi = np.where(inl, w0, 0.0)
        H = normal(wi)
        try:
            H_inv = np.linalg.inv(H)
        except np.linalg.LinAlgError:
            H_inv = np.linalg.pinv(H)
        cov = s2 * H_inv @ normal(wi * wi) @ H_inv
    else:
        cov = np.full((3, 3), np.inf)
    rms = float(np.sqrt(r2[inl].mean())) if n_used else float("nan")
    return FlowFit(x=x, cov=cov, inliers=inl, residual_rms=rms, sigma=float(np.sqrt(s2)),
                   n_used=n_used)


def eq10_prior(P: Arr, eta: Arr) -> Arr:
    """The core's ``weighting="eq10"`` point weights 1/<p_i, eta>."""
    return 1.0 / np.maximum(P @ eta, 1e-3)


def fit_translational_flow_fast(P: Arr, F: Arr, eta: Arr, *, huber_k: float = 1.5,
                                reject_k: float = 4.0, iterations: int = 6,
                                weighting: Literal["eq10", "uniform"] = "eq10") -> FlowFit:
    """Same as :func:`groundstation.core.flow.fit_translational_flow` (robust), P and F (N, 3)."""
    c = P @ eta
    piF = F - P * np.einsum("ij,ij->i", P, F)[:, None]
    cF = c[:, None] * piF
    w0 = eq10_prior(P, eta) if weighting == "eq10" else np.ones(len(P))

    def normal(w: Arr) -> Arr:
        return sym_sum(P, w * c * c)

    def rhs(w: Arr) -> Arr:
        return -(w @ cF)

    def resid(x: Arr) -> Arr:
        return -c[:, None] * (x[None, :] - P * (P @ x)[:, None]) - F

    x, rv, inl = _robust(normal, rhs, resid, w0, huber_k, reject_k, iterations)
    return _result(x, rv, inl, normal, w0)


def fit_plane_normal_fast(P: Arr, F: Arr, V: Arr, *, huber_k: float = 1.5, reject_k: float = 4.0,
                          iterations: int = 6) -> FlowFit:
    """Same as :func:`groundstation.core.flow.fit_plane_normal` (robust): n = eta/d with V known."""
    piV = V[None, :] - P * (P @ V)[:, None]
    q = np.einsum("ij,ij->i", piV, piV)
    s = np.einsum("ij,ij->i", piV, F)

    def normal(w: Arr) -> Arr:
        return (P * (w * q)[:, None]).T @ P

    def rhs(w: Arr) -> Arr:
        return -((w * s) @ P)

    def resid(x: Arr) -> Arr:
        return -piV * (P @ x)[:, None] - F

    w0 = np.ones(len(P))
    x, rv, inl = _robust(normal, rhs, resid, w0, huber_k, reject_k, iterations)
    return _result(x, rv, inl, normal, w0)


def window_gains(P: Arr, eta_hat: Arr, estimator: FlowEstimator,
                 weighting: Literal["eq10", "uniform"] = "eq10") -> tuple[Arr, Arr]:
    """Gain tensor G (3, 3, 3) of a window fit and the matrix it inverts (body frame, rows of P).

    With point weights u_i and c_i = <p_i, eta_hat> the fit solves N x = Σ u_i c_i pi_i pdot_i,
    N = Σ u_i c_i² pi_i, so for the flow of a plane with normal eta it reads
    x = N⁻¹ Σ_i u_i c_i <p_i, eta> pi_i V/d = Σ_j eta_j G[j] V/d. EQ10 and the LSQ fit with the
    core's ``"eq10"`` weighting (u_i = 1/c_i) both give Λ = Σ c_i pi_i and G[j] = Λ⁻¹ Σ p_ij pi_i
    (the point-set form of Λ⁻¹Λ̂, eq. 19); ``"uniform"`` LSQ weighting (u_i = 1) another gain.
    """
    c = P @ eta_hat
    u = eq10_prior(P, eta_hat) if (estimator is FlowEstimator.EQ10 or weighting == "eq10") else (
        np.ones(len(P)))
    A = sym_sum(P, u * c * c)
    M = np.stack([sym_sum(P, u * c * P[:, j]) for j in range(3)])
    G = np.asarray(np.linalg.solve(A[None, :, :], M), dtype=float)
    return G, A


def translational_flow(P: Arr, eta_b: Arr, x_b: Arr) -> Arr:
    """pdot_trans = -<p, eta> pi_p x for x = V/d (eq. 7 without rotation), rows."""
    c = P @ eta_b
    return -c[:, None] * (x_b[None, :] - P * (P @ x_b)[:, None])


def kabsch(a: Arr, b: Arr) -> Arr:
    """Rotation R minimising Σ |R a_i - b_i|² (rows)."""
    H = a.T @ b
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return Vt.T @ D @ U.T


# --- the full planar flow matrix
# -------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MatrixFit:
    """Least-squares M of the planar flow ``pdot_trans_i = -pi_i M p_i`` with ``M = V nᵀ`` (eq. 7:
    V the body velocity, n = eta/d). The flow fixes M only up to a multiple of the identity
    (pi_i p_i = 0); the fit is the minimum-norm (traceless) solution."""

    M: Arr
    """(3, 3) traceless part of V nᵀ, 1/s, body frame"""
    cov: Arr
    """(9, 9) covariance of vec(M) (column-major: vec(M)[3 j + a] = M[a, j]), rank 8"""
    inliers: NDArray[np.bool_]
    n_used: int
    sigma: float
    """residual scale per tangent component"""


_U9 = np.eye(3).reshape(9) / np.sqrt(3.0)


def fit_flow_matrix(P: Arr, F: Arr, *, huber_k: float = 1.5, reject_k: float = 4.0,
                    iterations: int = 6) -> MatrixFit:
    """Robust least squares of the 8 free parameters of M from the de-rotated flow (rows).

    Normal matrix ``N[3j+a, 3k+b] = Σ w_i p_ij p_ik (pi_i)_ab``: a second and a fourth moment of the
    points. Unlike the window flow w, M carries the plane's tilt in how the flow varies across the
    window, independently of the vertical velocity.
    """
    n = len(P)
    piF = F - P * np.einsum("ij,ij->i", P, F)[:, None]
    Q = (P[:, :, None] * P[:, None, :]).reshape(n, 9)  # vec(p pᵀ), index 3 j + k

    def normal(w: Arr) -> Arr:
        S2 = (P * w[:, None]).T @ P
        T4 = (Q * w[:, None]).T @ Q  # [3j+k, 3a+b] = Σ w p_j p_k p_a p_b
        # kron(S2, I) - T4 with T4's indices reordered to [3j+a, 3k+b]
        K = (S2[:, None, :, None] * _EYE[None, :, None, :]).reshape(9, 9)
        return K - T4.reshape(3, 3, 3, 3).transpose(0, 2, 1, 3).reshape(9, 9)

    def rhs(w: Arr) -> Arr:
        R = piF.T @ (P * w[:, None])  # R[a, j] = Σ w (pi b)_a p_j
        return -R.T.reshape(9)  # column-major vec: index 3 j + a

    def resid(m: Arr) -> Arr:
        M = m.reshape(3, 3).T  # from column-major
        Mp = P @ M.T
        return -(Mp - P * np.einsum("ij,ij->i", P, Mp)[:, None]) - F

    # N has the null vector u = vec(I)/sqrt(3) (pi_i p_i = 0) and the right-hand side is orthogonal
    # to
    # it, so (N + u uᵀ)⁻¹ rhs is the minimum-norm solution and (N + u uᵀ)⁻¹ - u uᵀ = N⁺
    uu = np.outer(_U9, _U9)
    w = np.ones(n)
    inl = np.ones(n, dtype=bool)
    m = np.zeros(9)
    for it in range(max(1, iterations)):
        m = np.asarray(np.linalg.solve(normal(w) + uu, rhs(w)), dtype=float)
        if it == iterations - 1:
            break
        rv = resid(m)
        r = np.sqrt(np.einsum("ij,ij->i", rv, rv))
        sigma = float(np.median(r[inl])) / 1.1774 if inl.any() else 0.0
        if sigma <= 1e-15:
            break
        inl = r <= reject_k * sigma
        w = np.where(inl, np.minimum(1.0, 1.0 / np.maximum(r / (huber_k * sigma), 1e-12)), 0.0)
    rv = resid(m)
    r2 = np.einsum("ij,ij->i", rv, rv)
    n_used = int(inl.sum())
    s2 = float(r2[inl].sum()) / max(2 * n_used - 8, 1)
    cov = s2 * (np.asarray(np.linalg.inv(normal(inl.astype(float)) + uu), dtype=float) - uu)
    return MatrixFit(M=m.reshape(3, 3).T.copy(), cov=cov, inliers=inl, n_used=n_used,
                     sigma=float(np.sqrt(s2)))


def vec(M: Arr) -> Arr:
    """Column-major vec (vec(M)[3 j + a] = M[a, j])."""
    return np.asarray(M).T.reshape(-1)


def rotate_matrix_cov(R: Arr, cov: Arr) -> Arr:
    """Covariance of vec(R M Rᵀ) from that of vec(M): vec(R M Rᵀ) = (R ⊗ R) vec(M)."""
    K = (R[:, None, :, None] * R[None, :, None, :]).reshape(9, 9)  # kron(R, R)
    return K @ cov @ K.T
