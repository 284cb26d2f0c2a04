"""The rotation between two frame captures from every attitude and gyro sample around them (pure).

The attitude history's Hermite curve (:mod:`groundstation.core.history`) takes each segment from
its two end attitudes and their body rates, so the rate noise goes straight into the shape of the
curve inside the segment -- and that shape is what a frame pair 40 ms apart sees. The quaternions
themselves are far more precise relative to each other (an attitude estimate integrates the gyro:
its error is a slow random walk), and the IMU adds gyro samples of its own. This fit uses them all.

Around the frames ``t0 < t1`` the nodes from one before the segment of ``t0`` to two after that of
``t1`` are expressed in the tangent space at the node ``k`` just before ``t0``:
``R(t) = R_k exp(phi(tau))``, ``tau = (t - t_k)/h``, ``phi(tau) = Σ_{n=1..D} c_n tau^n`` (so
``phi(0) = 0``). Observations, each weighted by its standard deviation:

- the attitudes, ``phi(tau_j) = log(R_kᵀ R_j)``, as increments between consecutive nodes (the
  attitude's error is a random walk: its increments are independent), sigma
  ``walk * sqrt(t_j+1 - t_j)`` (plus a floor);
- every body rate (the ATTITUDE message's and each IMU gyro sample in the span),
  ``phi'(tau) = h J_r⁻¹(phi(tau)) omega``, sigma ``h * gyro_sigma``; ``phi(tau)`` inside the
  Jacobian is the node's own, or for an IMU sample between nodes that of a first pass.

The degree D (3..7) minimises the weighted residual plus a penalty per coefficient, so a slow
motion is carried by the precise attitudes (the rate noise is averaged out) while a fast swing gets
the degree that follows it; when none follows it over the whole span (a swing at 15 Hz), the fit is
redone over the nodes that bracket the frames. Both rotations come from the same fit: no seam
between segments enters the relative rotation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from groundstation.core.frames import so3_exp, so3_log

Arr = NDArray[np.float64]

__all__ = ["fit_rotation_curve", "RotationCurve"]

_MIN_POS_SIGMA = 1e-7
"""rad: floor of an attitude's standard deviation (quaternion round-off in the messages)"""


def _jr_inv_apply(phi: Arr, omega: Arr) -> Arr:
    """Rows ``J_r⁻¹(phi_i) omega_i`` (closed form, :func:`groundstation.core.history
    .so3_right_jacobian_inv`): ``omega + phi×omega/2 + c (phi×(phi×omega))``."""
    t2 = np.einsum("ij,ij->i", phi, phi)
    t = np.sqrt(t2)
    small = t < 1e-6
    ts = np.where(small, 1.0, t)
    c = np.where(small, 1.0 / 12.0,
                 1.0 / np.where(small, 1.0, t2) - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    pxw = _cross(phi, omega)
    return np.asarray(omega + 0.5 * pxw + c[:, None] * _cross(phi, pxw), dtype=float)


def _cross(a: Arr, b: Arr) -> Arr:
    """Row-wise a × b (np.cross without its generic overhead)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class RotationCurve:
    """The fitted curve ``R(t) = R_k exp(phi((t - t_k)/h))``."""

    def __init__(self, t_k: float, h: float, R_k: Arr, coeffs: Arr) -> None:
        self.t_k, self.h, self.R_k = t_k, h, R_k
        self.coeffs = coeffs
        """(D, 3): c_1 .. c_D"""

    @property
    def degree(self) -> int:
        return int(self.coeffs.shape[0])

    def phi(self, t_s: float) -> Arr:
        tau = (t_s - self.t_k) / self.h
        powers = tau ** np.arange(1, self.degree + 1)
        return np.asarray(powers @ self.coeffs, dtype=float)

    def R_ned_frd(self, t_s: float) -> Arr:
        return np.asarray(self.R_k @ so3_exp(self.phi(t_s)), dtype=float)


def _rows(tau: Arr, degree: int, deriv: bool) -> Arr:
    n = np.arange(1, degree + 1)
    if not deriv:
        return np.asarray(tau[:, None] ** n[None, :], dtype=float)
    return np.asarray(n[None, :] * tau[:, None] ** (n[None, :] - 1), dtype=float)


def fit_rotation_curve(node_t: Sequence[float], node_R: Sequence[Arr],
                       node_omega: Sequence[Arr], k: int, gyro_t: Sequence[float],
                       gyro_frd: Sequence[Arr], *, gyro_sigma_rad_s: float,
                       attitude_walk_rad_rthz: float,
                       degree_penalty: float = 4.0, chi2_per_dof_max: float = 3.0,
                       inner: tuple[int, int] | None = None) -> RotationCurve:
    """The curve through the attitude nodes (times, R_ned_frd, body rate) in the tangent space at
    node ``k``, with the IMU gyro samples ``(gyro_t, gyro_frd)`` (those in the span of the nodes)
    as further rate observations (module docstring). Needs at least two nodes.

    The degree D in 3..7 minimises ``chi² + degree_penalty * D`` (per axis; 2 would be Akaike's
    criterion). ``inner``: the first and last node that bracket the times of interest; when no
    degree follows the motion over all the nodes (chi²/dof > ``chi2_per_dof_max`` for each), the
    fit is done again over these alone."""
    m = len(node_t)
    if m < 2 or not 0 <= k < m:
        raise ValueError("need at least two attitude nodes and k among them")
    t_k = float(node_t[k])
    R_k = np.asarray(node_R[k], dtype=float)
    h = (float(node_t[-1]) - float(node_t[0])) / (m - 1)
    tau_n = (np.asarray(node_t, dtype=float) - t_k) / h
    phi_n = np.zeros((m, 3))
    for j in range(m):
        if j != k:
            phi_n[j] = so3_log(R_k.T @ node_R[j])
    # the attitude's error is a random walk: the increments between consecutive nodes are the
    # independent observations
    sig_p = np.maximum(attitude_walk_rad_rthz * np.sqrt(np.diff(tau_n) * h), _MIN_POS_SIGMA)
    d_phi = np.diff(phi_n, axis=0)
    sig_r = max(gyro_sigma_rad_s, 1e-9) * h
    # rate observations: the nodes' and the IMU's within the span
    gt = np.asarray(gyro_t, dtype=float).reshape(-1)
    sel = (gt >= node_t[0]) & (gt <= node_t[-1])
    rate_tau = np.concatenate([tau_n, (gt[sel] - t_k) / h])
    rates = np.concatenate([np.asarray(node_omega, dtype=float).reshape(-1, 3),
                            np.asarray(gyro_frd, dtype=float).reshape(-1, 3)[sel]])
    # phi at each rate's time for the Jacobian: the nodes' exactly, the IMU's from slerp at first
    phi_r = np.concatenate([phi_n, np.column_stack(
        [np.interp(rate_tau[m:], tau_n, phi_n[:, a]) for a in range(3)])])
    n_obs = m - 1 + len(rate_tau)
    # rates at the same time (an IMU sample at a node's) add precision, not rank
    n_rank = m - 1 + len(np.unique(np.round(rate_tau * h, 9)))
    # an IMU sample at a node's time has that node's phi: no second pass for the Jacobian
    off_node = len(rate_tau) > m and bool(np.min(np.abs(
        rate_tau[m:, None] - tau_n[None, :]), axis=1).max() > 1e-6 / h)
    scale = max(float(np.max(np.abs(tau_n))), 1.0)  # powers of tau/scale in [-1, 1]
    d_max = min(7, n_rank)
    cs = scale ** -np.arange(1.0, d_max + 1)
    # every degree's design is the first columns of the highest one's: with A = QR once, degree D
    # leaves the residual |b|² - |(Qᵀb)[:D]|² and solves R[:D, :D] c = (Qᵀb)[:D]
    A = np.concatenate([np.diff(_rows(tau_n, d_max, False), axis=0) / sig_p[:, None],
                        _rows(rate_tau, d_max, True) / sig_r]) * cs[None, :]
    Q, Rq = np.linalg.qr(A)
    best: Arr | None = None
    consistent = False
    for _pass in range(2 if off_node else 1):
        b = np.concatenate([d_phi / sig_p[:, None],
                            _jr_inv_apply(phi_r, rates) * (h / sig_r)])
        qb = Q.T @ b
        left = float(np.sum(b * b)) - np.cumsum(np.sum(qb * qb, axis=1))  # residual by degree
        degrees = np.arange(min(3, n_rank), d_max + 1)
        chi2 = np.maximum(left[degrees - 1], 0.0) / 3.0  # per axis
        degree = int(degrees[np.argmin(chi2 + degree_penalty * degrees)])
        dof = n_obs - degrees
        consistent = bool(np.any((dof <= 0) | (chi2 <= chi2_per_dof_max * np.maximum(dof, 1))))
        try:
            u = np.linalg.solve(Rq[:degree, :degree], qb[:degree])
        except np.linalg.LinAlgError:
            u = np.linalg.lstsq(A[:, :degree], b, rcond=None)[0]
        best = u * cs[:degree, None]
        assert best is not None
        if off_node:
            phi_r[m:] = _rows(rate_tau[m:], best.shape[0], False) @ best
    assert best is not None
    if not consistent and inner is not None and (inner[0] > 0 or inner[1] < m - 1):
        lo, hi = inner
        if hi - lo >= 1 and lo <= k <= hi:
            return fit_rotation_curve(node_t[lo:hi + 1], node_R[lo:hi + 1], node_omega[lo:hi + 1],
                                      k - lo, gyro_t, gyro_frd, gyro_sigma_rad_s=gyro_sigma_rad_s,
                                      attitude_walk_rad_rthz=attitude_walk_rad_rthz,
                                      degree_penalty=degree_penalty,
                                      chi2_per_dof_max=chi2_per_dof_max)
    return RotationCurve(t_k, h, R_k, np.asarray(best, dtype=float))
