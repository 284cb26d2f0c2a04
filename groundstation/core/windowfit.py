"""Step 5 of the vision front-end (pure): from the de-rotated flow of the tracked points to the
window measurements (:mod:`groundstation.core.frontend` does the tracking).

Per window the robust point-wise fit of eq. (7) (``fit_translational_flow_fast``, unbiased on partial
windows) and the paper's window average (eq. 10 with the moments summed over the same points), with
the gain tensor that makes the estimate exact for any true normal
(:mod:`groundstation.core.measurement`); over the inliers of all windows the planar flow matrix
M = V nᵀ and, with the velocity known, the plane fit n = eta/d.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import frame_from_normal_and_heading
from groundstation.core.frontend_params import FrontEndParams
from groundstation.core.measurement import FlowEstimator, WindowFlow
from groundstation.core.pointfit import (
    fit_flow_matrix,
    fit_plane_normal_fast,
    fit_translational_flow_fast,
    inv3_or_pinv,
    rotate_matrix_cov,
    sym_sum,
    window_gains,
)

Arr = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class WindowFits:
    windows: tuple[WindowFlow, ...]
    """the main window first, then those of the extra axes that had enough points"""
    inliers: NDArray[np.bool_]
    """per tracked point: an inlier of its window's fit"""
    M_ned: Arr | None
    M_cov_ned: Arr | None
    n_fit_ned: Arr | None
    n_fit_cov_ned: Arr | None
    v_ned_used: Arr | None


def fit_windows(p: FrontEndParams, axes: list[Arr], Pm: Arr, Fm: Arr, Rm: Arr,
                wid: NDArray[np.intp], n_visible: list[int], course_ned: ArrayLike | None, R0: Arr,
                v_ned: ArrayLike | None) -> WindowFits | None:
    """The fits of the points ``Pm`` (unit bearings, mid-rotation body frame ``Rm``) with flow ``Fm``;
    ``wid``: each point's window (index into ``axes``); ``n_visible``: the points each window had
    in view. None when the main window cannot be fitted."""
    windows: list[WindowFlow] = []
    inl_all = np.zeros(len(Pm), dtype=bool)
    for k, a in enumerate(axes):
        sel = np.flatnonzero(wid == k) if len(axes) > 1 else None
        Pk, Fk = (Pm, Fm) if sel is None else (Pm[sel], Fm[sel])
        wf = fit_window(p, a, Pk, Fk, Rm, course_ned, R0, n_visible[k], len(Pk))
        if wf is None:
            if k == 0:
                return None
            continue
        window, inl = wf
        windows.append(window)
        if sel is None:
            inl_all = inl
        else:
            inl_all[sel[inl]] = True
    n_inl = int(np.count_nonzero(inl_all))
    all_in = n_inl == len(inl_all)
    Pi, Fi = (Pm, Fm) if all_in else (Pm[inl_all], Fm[inl_all])
    M_ned = M_cov = None
    if p.fit_matrix and n_inl >= max(p.min_points, 16):
        # the window fits already removed the outliers: one re-weighting is enough here
        mf = fit_flow_matrix(Pi, Fi, huber_k=p.huber_k, reject_k=p.reject_k, iterations=2)
        if mf.n_used >= 16 and np.all(np.isfinite(mf.M)):
            M_ned = Rm @ mf.M @ Rm.T
            M_cov = rotate_matrix_cov(Rm, mf.cov)
    n_fit = n_cov = v_used = None
    if v_ned is not None:
        v_used = np.asarray(v_ned, dtype=float)
        nf = fit_plane_normal_fast(Pi, Fi, Rm.T @ v_used, huber_k=p.huber_k,
                                   reject_k=p.reject_k, iterations=p.irls_iterations)
        if np.all(np.isfinite(nf.x)):
            n_fit, n_cov = Rm @ nf.x, Rm @ nf.cov @ Rm.T
    return WindowFits(tuple(windows), inl_all, M_ned, M_cov, n_fit, n_cov, v_used)


def fit_window(p: FrontEndParams, axis_ned: Arr, P: Arr, F: Arr, Rm: Arr, course_ned: ArrayLike | None,
               R0: Arr, n_visible: int, n_tracked: int) -> tuple[WindowFlow, NDArray[np.bool_]] | None:
    """One window's fits: the measurement and, per point, whether it is an inlier."""
    if len(P) < p.min_points:
        return None
    eta_b = Rm.T @ axis_ned
    fit = fit_translational_flow_fast(P, F, eta_b, huber_k=p.huber_k, reject_k=p.reject_k,
                                      iterations=p.irls_iterations,
                                      weighting=p.fit_weighting)  # type: ignore[arg-type]
    inl = fit.inliers
    if fit.n_used < p.min_points or not np.all(np.isfinite(fit.x)):
        return None
    Pi_, Fi = (P, F) if fit.n_used == len(P) else (P[inl], F[inl])
    est = p.estimator
    G, A = window_gains(Pi_, eta_b, est, p.fit_weighting)  # type: ignore[arg-type]
    # eq. (10) with the moments summed over the same points: x = -Λ⁻¹ Σ pdot_i,
    # Λ = Σ <p_i, eta_hat> pi_i (uniform area weights cancel)
    Lam = A if est is FlowEstimator.EQ10 else sym_sum(Pi_, Pi_ @ eta_b)
    Lam_inv = inv3_or_pinv(Lam)
    x_eq10 = -(Lam_inv @ Fi.sum(axis=0))
    if est is FlowEstimator.LSQ:
        x_b, cov_b = fit.x, fit.cov
    else:
        x_b = x_eq10
        cov_b = fit.sigma**2 * Lam_inv @ sym_sum(Pi_, np.ones(len(Pi_))) @ Lam_inv.T
    # the gain tensor in NED: w_ned = (1/d) Σ_j eta'_j G_ned[j] v_ned, with
    # G_b[k] = Σ_j R[k, j] G[j] for eta'_ned (Σ_k (Rᵀ eta')_k G_k) and G_ned[k] = R G_b[k] Rᵀ
    Gb = (Rm @ G.reshape(3, 9)).reshape(3, 3, 3)
    G_ned = Rm @ Gb @ Rm.T
    heading = R0[:, 0] if course_ned is None else np.asarray(course_ned, dtype=float)
    window = WindowFlow(
        direction_ned=axis_ned.copy(),
        R_ned_win=frame_from_normal_and_heading(axis_ned, heading),
        w_ned=Rm @ x_b, w_cov_ned=Rm @ cov_b @ Rm.T, gain_ned=G_ned, w_lsq_ned=Rm @ fit.x,
        w_eq10_ned=Rm @ x_eq10, n_points=p.n_points, n_visible=n_visible, n_tracked=n_tracked,
        n_inliers=int(fit.n_used), coverage=n_visible / p.n_points,
        residual_rms=fit.residual_rms)
    return window, inl
