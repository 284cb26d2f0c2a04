"""The flow measurement produced by the vision front-end from one pair of frames.

A frozen value: what the estimator needs (the flow per window, its covariance and the window's gain
tensor, and the full planar flow matrix M = rho v eta'ᵀ with its covariance, all NED, at the
measurement time) plus quality figures and the tracked pixels for the dashboard's overlay.

The gain tensor G (3, 3, 3) of a window makes its estimate exact for any true terrain normal:
the window was fitted with the flow model of its own axis eta_hat, and for the true normal eta'
and velocity v the estimate is ``w = (1/d) Σ_j eta'_j G[j] @ v`` (NED). For eta' = eta_hat it
reduces to ``w = v/d`` (eq. 10); otherwise it is the point-set form of Λ⁻¹Λ̂ R̂tᵀ v/d (eq. 18-19).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


class FlowEstimator(enum.Enum):
    """Which estimator gives a window's ``w_ned``."""

    LSQ = "lsq"
    """point-wise robust least squares of the planar flow model (eq. 7) -- the default"""
    EQ10 = "eq10"
    """the paper's window average (eq. 8, 10) with the moments summed over the tracked points"""


class FrontEndStatus(enum.Enum):
    """Outcome of :meth:`FlowFrontEnd.process` (why there is no measurement)."""

    OK = "ok"
    FIRST_FRAME = "first_frame"
    NO_ATTITUDE = "no_attitude"
    """the attitude history does not cover a capture time"""
    GAP = "gap"
    """the frames are too far apart (or out of order)"""
    BAD_IMAGE = "bad_image"
    """wrong size, type or an empty image"""
    WINDOW_OUTSIDE = "window_outside"
    """too little of the window in the image"""
    TOO_FEW_POINTS = "too_few_points"
    """too few points survived tracking and outlier rejection"""
    NO_TEXTURE = "no_texture"
    """too little contrast to track anything (a covered lens, darkness, fog): no flow"""
    FROZEN = "frozen"
    """the image repeats the previous one, or stands still while the gyro or the velocity says
    it must move (a stuck camera or encoder): no flow, never a measurement of w = 0"""
    FIT_FAILED = "fit_failed"


@dataclass(frozen=True, eq=False)
class WindowFlow:
    """Result of one observation window."""

    direction_ned: Arr
    """(3,) window axis eta_hat (unit, NED)"""
    R_ned_win: Arr
    """(3, 3) window frame R̂t in NED (third column the axis; first the course on the plane)"""
    w_ned: Arr
    """(3,) translational flow of the chosen estimator, 1/s, NED"""
    w_cov_ned: Arr
    """(3, 3) its covariance, 1/s²"""
    gain_ned: Arr
    """(3, 3, 3) gain tensor: w = (1/d) Σ_j eta'_j gain[j] @ v_ned"""
    w_lsq_ned: Arr
    """(3,) point-wise least squares estimate"""
    w_eq10_ned: Arr
    """(3,) window-average estimate (eq. 10, discrete moments)"""
    n_points: int
    """points sampled on the cap"""
    n_visible: int
    """of them inside the image"""
    n_tracked: int
    """of them tracked and through the forward-backward check"""
    n_inliers: int
    """of them kept by the robust fit"""
    coverage: float
    """fraction of the window inside the image (n_visible / n_points)"""
    residual_rms: float
    """RMS residual of the fit, sphere units per second"""


@dataclass(frozen=True, eq=False)
class FlowMeasurement:
    """Translational flow from the frames captured at t0_s and t1_s."""

    t_meas_s: float
    """the time the measurement refers to: the mid-time (t0 + t1)/2 of the captures"""
    t0_s: float
    """capture time of the first frame (ground clock)"""
    t1_s: float
    """capture time of the second frame"""
    windows: tuple[WindowFlow, ...]
    """one per observation direction; windows[0] is the main window"""
    R_ned_frd: Arr
    """(3, 3) attitude at the mid-rotation between the frames (the frame of the fit)"""
    omega_frd: Arr
    """(3,) mean body rate between the captures from the attitude history, rad/s"""
    omega_img_frd: Arr
    """(3,) rotation rate seen in the image (rotation-only fit of the raw tracks), rad/s"""
    uv0_px: Arr
    """(M, 2) tracked points in the first frame (all windows), pixels"""
    uv1_px: Arr
    """(M, 2) the same points in the second frame"""
    inlier_px: NDArray[np.bool_]
    """(M,) points kept by the fits"""
    n_fit_ned: Arr | None = None
    """(3,) n = eta'/d (1/m, NED) fitted with the velocity known, or None"""
    n_fit_cov_ned: Arr | None = None
    """(3, 3) its covariance"""
    v_ned_used: Arr | None = None
    """(3,) the velocity given for the n fit"""
    M_ned: Arr | None = None
    """(3, 3) traceless part of the planar flow matrix rho v eta'ᵀ (1/s, NED) fitted over the
    inliers of all windows (:func:`groundstation.core.pointfit.fit_flow_matrix`); None when not
    fitted"""
    M_cov_ned: Arr | None = None
    """(9, 9) covariance of its column-major vec"""
    fb_rejected: int = 0
    """points rejected by the forward-backward check"""
    lk_failed: int = 0
    """points LK lost"""
    seq0: int = -1
    seq1: int = -1

    @property
    def main(self) -> WindowFlow:
        return self.windows[0]

    @property
    def dt_s(self) -> float:
        return self.t1_s - self.t0_s

    @property
    def w_ned(self) -> Arr:
        """(3,) flow of the main window, 1/s, NED"""
        return self.windows[0].w_ned

    @property
    def w_cov_ned(self) -> Arr:
        return self.windows[0].w_cov_ned

    @property
    def direction_ned(self) -> Arr:
        return self.windows[0].direction_ned

    @property
    def coverage(self) -> float:
        return self.windows[0].coverage

    @property
    def inliers(self) -> int:
        """inlier points over all windows"""
        return int(sum(w.n_inliers for w in self.windows))

    @property
    def residual_rms(self) -> float:
        return self.windows[0].residual_rms

    @property
    def flow_px(self) -> Arr:
        """(M, 2) pixel displacement of each tracked point (for the overlay)"""
        return self.uv1_px - self.uv0_px
