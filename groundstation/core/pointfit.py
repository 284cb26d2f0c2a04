"""Fast point-wise fits of the planar flow model for the front-end (same results as core.flow).

:func:`groundstation.core.flow.fit_translational_flow` and
:func:`~groundstation.core.flow.fit_plane_normal` build one 3x3 block per point and contract them
with ``einsum``; here each problem ``r_i = A_i x - b_i`` is written once as per-point features, the
unique entries of ``A_iᵀA_i`` and ``A_iᵀb_i`` side by side in one (N, K + n) matrix, so that every
weighted sum of an iteration is one matrix-vector product, and so is every squared residual:
``|r_i|² = xᵀ A_iᵀA_i x - 2 xᵀ A_iᵀb_i + |b_i|²``. The blocks:

- translational flow, ``A_i = -c_i pi_i`` with ``c_i = <p_i, eta>``: ``A_iᵀA_i = c_i² pi_i``
  (pi_i is a symmetric projector), ``A_iᵀb_i = -c_i pi_i b_i``;
- plane normal with V known, ``A_i = -(pi_i V) p_iᵀ``: ``A_iᵀA_i = |pi_i V|² p_i p_iᵀ`` and
  ``A_iᵀ b_i = -p_i <pi_i V, b_i>``;
- the planar flow matrix, ``A_i = -pi_i (p_iᵀ ⊗ I)``: ``(A_iᵀA_i)[3j+a, 3k+b] = p_ij p_ik
  (pi_i)_ab``.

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


def _unique_index(n: int) -> tuple[Arr, NDArray[np.intp], Arr]:
    """For the upper triangle of a symmetric n x n matrix stored row-major as a vector: its
    (row, col) pairs, the index that rebuilds the full matrix, and the multiplicity (1 on the
    diagonal, 2 off it) that turns ``Σ S_ab x_a x_b`` into a dot product."""
    iu = np.triu_indices(n)
    pos = np.empty((n, n), dtype=np.intp)
    pos[iu] = pos[iu[1], iu[0]] = np.arange(len(iu[0]))
    full = pos.reshape(-1)
    mult = np.where(iu[0] == iu[1], 1.0, 2.0)
    return np.array(iu), full, mult


_IU3, _FULL3, _MULT3 = _unique_index(3)
_I6 = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])
"""the identity's upper triangle"""
_IU9, _FULL9, _MULT9 = _unique_index(9)


def outer6(P: Arr) -> Arr:
    """(6, N) products p_a p_b (xx, xy, xz, yy, yz, zz) of each row of P (N, 3): weighted second
    moments of the points are then one matrix-vector product,
    ``sym6(outer6(P) @ a) = Pᵀ diag(a) P``."""
    Pt = np.ascontiguousarray(P.T)
    return Pt[_IU3[0]] * Pt[_IU3[1]]


def sym6(s: Arr) -> Arr:
    """The symmetric 3x3 matrix from its 6 upper-triangle values (xx, xy, xz, yy, yz, zz)."""
    return s[..., _FULL3].reshape(*s.shape[:-1], 3, 3)


def sym_sum(P: Arr, a: Arr) -> Arr:
    """Σ_i a_i pi_i = (Σ a) I - Pᵀ diag(a) P."""
    return float(a.sum()) * _EYE - (P * a[:, None]).T @ P


def median(a: Arr) -> float:
    """``np.median`` of a 1-D array (the same value, bit for bit) without its generic overhead."""
    n = a.shape[0]
    k = n // 2
    if n % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def inv3(A: Arr) -> Arr | None:
    """Inverse of a 3x3 matrix by its adjugate (Python floats: no LAPACK call overhead); None
    when it is singular or not finite."""
    (a, b, c), (d, e, f), (g, h, i) = A.tolist()
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    if det == 0.0 or not np.isfinite(det):
        return None
    r = 1.0 / det
    return np.array([[c00 * r, (c * h - b * i) * r, (b * f - c * e) * r],
                     [c01 * r, (a * i - c * g) * r, (c * d - a * f) * r],
                     [c02 * r, (b * g - a * h) * r, (a * e - b * d) * r]])


def inv3_or_pinv(A: Arr) -> Arr:
    """:func:`inv3`, or the pseudo-inverse when A is singular."""
    A_inv = inv3(A)
    return np.asarray(np.linalg.pinv(A), dtype=float) if A_inv is None else A_inv


def _solve3(A: Arr, b: Arr) -> Arr:
    A_inv = inv3(A)
    if A_inv is None:
        return np.asarray(np.linalg.lstsq(A, b, rcond=None)[0], dtype=float)
    return A_inv @ b


@dataclass(frozen=True, eq=False)
class _Design:
    """``r_i = A_i x - b_i`` for N points as features (see the module docstring)."""

    NR: Arr
    """(K + n, N): the K unique entries of A_iᵀA_i (upper triangle, row-major), then A_iᵀb_i, one
    column per point (rows contiguous: building and weighting them gathers whole rows)"""
    bb: Arr
    """(N,) |b_i|²"""
    n: int
    full: NDArray[np.intp]
    mult: Arr

    @property
    def K(self) -> int:
        return self.NR.shape[0] - self.n

    def normal(self, w: Arr) -> Arr:
        """Σ w_i A_iᵀA_i (n, n)."""
        return (self.NR[:self.K] @ w)[self.full].reshape(self.n, self.n)

    def moments(self, w: Arr) -> tuple[Arr, Arr]:
        """(Σ w_i A_iᵀA_i, Σ w_i A_iᵀb_i)."""
        s = self.NR @ w
        return s[self.full].reshape(self.n, self.n), s[self.K:]

    def r2(self, x: Arr) -> Arr:
        """(N,) squared residual norms at x (clipped at 0 against round-off)."""
        if self.n == 3:
            a, b, c = x.tolist()
            z = np.array([a * a, 2.0 * a * b, 2.0 * a * c, b * b, 2.0 * b * c, c * c,
                          -2.0 * a, -2.0 * b, -2.0 * c])
        else:
            z = np.concatenate([x[_IU9[0]] * x[_IU9[1]] * self.mult, -2.0 * x])
        r2 = z @ self.NR
        r2 += self.bb
        return np.maximum(r2, 0.0, out=r2)


def _design(AtA_unique: Arr, Atb: Arr, b: Arr) -> _Design:
    """From the (K, N) and (n, N) feature rows and the (N, 3) targets."""
    n = Atb.shape[0]
    full, mult = (_FULL3, _MULT3) if n == 3 else (_FULL9, _MULT9)
    return _Design(np.concatenate([AtA_unique, Atb]), np.einsum("ij,ij->i", b, b), n, full,
                   mult)


def _irls(d: _Design, solve: Callable[[Arr, Arr], Arr], w0: Arr, huber_k: float,
          reject_k: float, iterations: int) -> tuple[Arr, Arr, NDArray[np.bool_]]:
    """IRLS as core.flow._robust_lsq (Huber weights times the prior weights ``w0``): returns
    (x, squared residual norms at x, inliers)."""
    w = w0
    inl = np.ones(len(w0), dtype=bool)
    all_in = True
    x = np.zeros(d.n)
    for it in range(max(1, iterations)):
        x = solve(*d.moments(w))
        if it == iterations - 1:
            break
        r = np.sqrt(d.r2(x))
        # residuals live in the 2-D tangent plane: |r| ~ sigma * chi(2); median |r| = 1.1774 sigma
        sigma = median(r if all_in else r[inl]) / 1.1774 if all_in or inl.any() else 0.0
        if sigma <= 1e-15:
            break
        inl = r <= reject_k * sigma
        all_in = bool(inl.all())
        scaled = r / (huber_k * sigma)
        w = w0 * np.where(inl, np.minimum(1.0, 1.0 / np.maximum(scaled, 1e-12)), 0.0)
    return x, d.r2(x), inl


def _result(x: Arr, r2: Arr, inl: NDArray[np.bool_], d: _Design, w0: Arr) -> FlowFit:
    n_used = int(np.count_nonzero(inl))
    dof = max(2 * n_used - 3, 1)
    r2_in = r2[inl]
    s2 = float(r2_in.sum()) / dof
    if n_used:
        # sandwich covariance of the weighted estimate under i.i.d. residuals of variance s2
        wi = w0 * inl
        H, G = d.normal(wi), d.normal(wi * wi)
        H_inv = inv3_or_pinv(H)
        cov = s2 * H_inv @ G @ H_inv
    else:
        cov = np.full((3, 3), np.inf)
    rms = float(np.sqrt(r2_in.mean())) if n_used else float("nan")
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
    c2 = c * c
    piF = F - P * np.einsum("ij,ij->i", P, F)[:, None]
    AtA = (_I6[:, None] - outer6(P)) * c2  # c² (I - p pᵀ)
    d = _design(AtA, piF.T * -c, F)
    w0 = eq10_prior(P, eta) if weighting == "eq10" else np.ones(len(P))
    x, r2, inl = _irls(d, _solve3, w0, huber_k, reject_k, iterations)
    return _result(x, r2, inl, d, w0)


def fit_plane_normal_fast(P: Arr, F: Arr, V: Arr, *, huber_k: float = 1.5, reject_k: float = 4.0,
                          iterations: int = 6) -> FlowFit:
    """Same as :func:`groundstation.core.flow.fit_plane_normal` (robust): n = eta/d with V known."""
    piV = V[None, :] - P * (P @ V)[:, None]
    q = np.einsum("ij,ij->i", piV, piV)
    s = np.einsum("ij,ij->i", piV, F)
    d = _design(outer6(P) * q, P.T * -s, F)
    w0 = np.ones(len(P))
    x, r2, inl = _irls(d, _solve3, w0, huber_k, reject_k, iterations)
    return _result(x, r2, inl, d, w0)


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
    a = u * c
    # row 0 of S: Σ u c² and Σ u c² p pᵀ; row 1 + j: Σ u c p_j and Σ u c p_j p pᵀ
    wts = np.concatenate([(a * c)[None, :], P.T * a])
    S = wts @ np.concatenate([np.ones((1, len(P))), outer6(P)]).T
    A = S[0, 0] * _EYE - sym6(S[0, 1:])
    M = S[1:, 0, None, None] * _EYE - sym6(S[1:, 1:])
    A_inv = inv3(A)
    if A_inv is None:
        G = np.asarray(np.linalg.lstsq(A, M.transpose(1, 0, 2).reshape(3, 9), rcond=None)[0],
                       dtype=float).reshape(3, 3, 3).transpose(1, 0, 2)
    else:
        G = np.einsum("ab,jbc->jac", A_inv, M)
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
_Q_ROWS = 3 * (_IU9[0] // 3) + _IU9[1] // 3
_PI_ROWS = 3 * (_IU9[0] % 3) + _IU9[1] % 3
_UU9 = np.outer(_U9, _U9)


def _solve_min_norm(N: Arr, rhs: Arr) -> Arr:
    # N has the null vector u = vec(I)/sqrt(3) (pi_i p_i = 0) and the right-hand side is orthogonal
    # to it, so (N + u uᵀ)⁻¹ rhs is the minimum-norm solution and (N + u uᵀ)⁻¹ - u uᵀ = N⁺
    return np.asarray(np.linalg.solve(N + _UU9, rhs), dtype=float)


def fit_flow_matrix(P: Arr, F: Arr, *, huber_k: float = 1.5, reject_k: float = 4.0,
                    iterations: int = 6) -> MatrixFit:
    """Robust least squares of the 8 free parameters of M from the de-rotated flow (rows).

    Normal matrix ``N[3j+a, 3k+b] = Σ w_i p_ij p_ik (pi_i)_ab``: a second and a fourth moment of the
    points. Unlike the window flow w, M carries the plane's tilt in how the flow varies across the
    window, independently of the vertical velocity.
    """
    n = len(P)
    Pt = np.ascontiguousarray(P.T)
    piFt = (F - P * np.einsum("ij,ij->i", P, F)[:, None]).T
    Q = (Pt[:, None, :] * Pt[None, :, :]).reshape(9, n)  # p_j p_k at row 3 j + k
    Pi = _EYE.reshape(9, 1) - Q  # (pi_i)_ab at row 3 a + b
    # (A_iᵀA_i)[3j+a, 3k+b] = p_j p_k (pi_i)_ab, taken at the upper-triangle pairs only
    AtA = Q[_Q_ROWS] * Pi[_PI_ROWS]
    Atb = -(Pt[:, None, :] * piFt[None, :, :]).reshape(9, n)  # -p_j (pi F)_a at row 3 j + a
    d = _design(AtA, Atb, F)
    m, r2, inl = _irls(d, _solve_min_norm, np.ones(n), huber_k, reject_k, iterations)
    n_used = int(np.count_nonzero(inl))
    s2 = float(r2[inl].sum()) / max(2 * n_used - 8, 1)
    cov = s2 * (np.asarray(np.linalg.inv(d.normal(inl.astype(float)) + _UU9), dtype=float) - _UU9)
    return MatrixFit(M=m.reshape(3, 3).T.copy(), cov=cov, inliers=inl, n_used=n_used,
                     sigma=float(np.sqrt(s2)))


def vec(M: Arr) -> Arr:
    """Column-major vec (vec(M)[3 j + a] = M[a, j])."""
    return np.asarray(M).T.reshape(-1)


def rotate_matrix_cov(R: Arr, cov: Arr) -> Arr:
    """Covariance of vec(R M Rᵀ) from that of vec(M): vec(R M Rᵀ) = (R ⊗ R) vec(M)."""
    K = (R[:, None, :, None] * R[None, :, None, :]).reshape(9, 9)  # kron(R, R)
    return K @ cov @ K.T
