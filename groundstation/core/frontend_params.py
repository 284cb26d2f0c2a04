"""The vision front-end's parameters: windows, tracker, checks and the robust fit
(:mod:`groundstation.core.frontend` documents the steps they tune)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.core.measurement import FlowEstimator

__all__ = ["FrontEndParams"]


@dataclass(frozen=True)
class FrontEndParams:
    theta0_rad: float = float(np.radians(20.0))
    """window half-angle (paper: 20°)"""
    n_points: int = 384
    """points per window (paper: 384)"""
    extra_zenith_rad: tuple[float, ...] = ()
    """extra windows: their axes tilted from the main axis towards the course by these angles"""
    estimator: FlowEstimator = FlowEstimator.LSQ
    fit_weighting: str = "eq10"
    """LSQ point weights: "eq10" (1/<p, eta>, the fit then reads the paper's ŵ of eq. 18-19 off the
    normal) or "uniform" (see core.flow.fit_translational_flow)"""
    lk_win_px: int = 21
    lk_levels: int = 3
    """largest pyramid level used"""
    adaptive_levels: bool = True
    """use only the levels the prediction error needs (retry at full depth when tracking fails)"""
    lk_iterations: int = 30
    lk_epsilon_px: float = 0.01
    lk_min_eig: float = 1e-4
    fb_check: bool = True
    fb_max_px: float = 0.5
    fb_fraction: float = 0.25
    """fraction of the tracked points tracked back: those whose forward track matched worst
    (largest patch error from LK); the others are taken as tracked. 1 = every point. In the
    flights of benchmarks/bench_vision.py the full check rejects no point; where it does reject
    (texture that changed, occlusions: tests/vision/test_frontend.py) most of those points are
    among the worst matched (65 of the 80 there, the robust fit then takes w within 0.2 % of the
    full check's). The backward pass costs as much per point as the forward one"""
    border_px: float = 2.0
    """points closer than this to the image border are not tracked"""
    predict_translation: bool = True
    """add the previous pair's translational flow to the gyro prediction"""
    predict_rotation: bool = True
    """start LK from the rotated positions (False: plain LK from the same pixels, for comparison)"""
    min_points: int = 24
    """fewest inliers for a window result"""
    fit_matrix: bool = True
    """also fit the full planar flow matrix M = V nᵀ over all inliers (the estimator's
    measurement)"""
    min_coverage: float = 0.05
    max_dt_s: float = 0.25
    min_contrast: float = 4.0
    """grey-level standard deviation below which an image shows nothing to track"""
    frozen_ratio: float = 0.2
    """a pair is frozen when the points moved less than this fraction of the motion predicted
    from the gyro, the last flow and the velocity ..."""
    frozen_min_expected_px: float = 0.5
    """... provided that predicted motion is at least this large (hovering still is not frozen)"""
    frozen_speed_margin_mps: float = 0.15
    """the velocity's part of the prediction counts only the speed beyond this (its noise: a
    vehicle standing on the ground reads a few cm/s)"""
    """frames further apart than this are not paired"""
    fuse_attitude: bool = False
    """the frame pair's rotation from one fit of every attitude and gyro sample around it
    (:mod:`groundstation.core.attitude_fit`) instead of the history's Hermite curve"""
    gyro_sigma_rad_s: float = 0.003
    """white noise of a body-rate sample (ATTITUDE rates, IMU gyro), for that fit"""
    attitude_walk_rad_rthz: float = 1e-4
    """random walk of the attitude's error (its relative precision between samples)"""
    refine_rotation: bool = False
    """fit the rotation the attitude missed jointly with the translational flow on the main
    window's points (:mod:`groundstation.core.rotation_refine`) and remove it from the flow"""
    rotation_prior_sigma_rad_s: float = 0.001
    """prior standard deviation of that missed rate (the attitude's frame-to-frame error)"""
    huber_k: float = 1.5
    reject_k: float = 4.0
    irls_iterations: int = 3

    def __post_init__(self) -> None:
        if not 0.0 < self.theta0_rad <= np.pi / 2:
            raise ValueError("theta0_rad must be in (0, pi/2]")
        if self.fit_weighting not in ("eq10", "uniform"):
            raise ValueError(
                f"fit_weighting must be 'eq10' or 'uniform', got {self.fit_weighting!r}")
        if not 0.0 < self.fb_fraction <= 1.0:
            raise ValueError(f"fb_fraction must be in (0, 1], got {self.fb_fraction}")
        if self.n_points < 8 or self.lk_win_px < 5 or not 0 <= self.lk_levels <= 6:
            raise ValueError("n_points >= 8, lk_win_px >= 5 and lk_levels in [0, 6] required")
