"""Configuration of the video source, the flow front-end and the estimator.

Each section converts itself to the pure core's parameter values (``params()``), so the core never
imports the configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.config.sections import WindowConfig
from groundstation.config.spec import param
from groundstation.core.frontend import FrontEndParams
from groundstation.core.latency import LatencyParams
from groundstation.core.measurement import FlowEstimator
from groundstation.core.terrain_filter import FilterParams
from groundstation.core.velocity_bias import BiasParams


@dataclass(frozen=True)
class VideoConfig:
    source: str = param("",
                        doc="camera: device index, /dev/videoN, file path, or rtsp/http/udp URL")
    latency_s: float = param(0.08, lo=0.0, hi=1.0, unit="s",
                             doc="configured video latency (capture to arrival)")
    latency_online: bool = param(True, doc="use the online latency estimate when it is confident")
    frame_rate_hz: float = param(25.0, lo=1.0, hi=1000.0, unit="Hz",
                                 doc="the camera's nominal frame rate (paper: 25 Hz)")
    smooth_timestamps: bool = param(True, doc="remove the arrival jitter from the frame times "
                                              "(fit of a fixed frame rate; core/frameclock.py)")
    attitude_wait_s: float = param(0.5, lo=0.0, hi=2.0, unit="s",
                                   doc="a frame whose capture time the attitude has not reached "
                                       "waits this long at most for it (0 = never waits)")
    latency_max_s: float = param(0.4, lo=0.02, hi=2.0, unit="s",
                                 doc="largest latency the online estimator searches")
    latency_window_s: float = param(20.0, lo=2.0, hi=300.0, unit="s",
                                    doc="data used by the online latency estimate")
    latency_min_correlation: float = param(0.8, lo=0.1, hi=1.0,
                                           doc="peak correlation needed to trust the estimate")
    latency_min_excitation_rad_s: float = param(0.15, lo=0.0, hi=10.0, unit="rad/s",
                                                doc="RMS body rate needed to trust the estimate")
    width_px: int = param(0, lo=0, hi=8192, unit="px", doc="requested frame width (0 = as sent)")
    height_px: int = param(0, lo=0, hi=8192, unit="px", doc="requested frame height (0 = as sent)")
    grey: bool = param(True, doc="convert frames to grey in the driver")
    stall_s: float = param(0.5, lo=0.02, hi=30.0, unit="s",
                           doc="an interval without frames longer than this counts as a stall")
    open_timeout_s: float = param(5.0, lo=0.1, hi=120.0, unit="s")
    read_timeout_s: float = param(2.0, lo=0.1, hi=120.0, unit="s",
                                  doc="a read blocked this long counts as a loss (network streams)")
    reconnect_delay_s: float = param(0.5, lo=0.0, hi=60.0, unit="s",
                                     doc="first delay before reopening a lost source (doubles)")
    reconnect_max_delay_s: float = param(5.0, lo=0.0, hi=300.0, unit="s")
    reconnect_attempts: int = param(20, lo=0, hi=1_000_000,
                                    doc="reopen attempts after a loss before giving up (0 = never)")
    file_realtime: bool = param(True,
                                doc="play files at their frame rate (False = as fast as read)")
    file_loop: bool = param(False, doc="restart a file at its end")
    record_fourcc: str = param("FFV1", doc="codec of recordings (FFV1 lossless, MJPG smaller)")


@dataclass(frozen=True)
class FrontEndConfig:
    """Flow front-end (LK tracking, outlier rejection, fits); the window is in ``window``."""

    estimator: FlowEstimator = param(FlowEstimator.LSQ, choices=tuple(FlowEstimator),
                                     doc="lsq: point-wise robust fit; eq10: the paper's average")
    fit_weighting: str = param("eq10", choices=("eq10", "uniform"),
                               doc="lsq point weights: eq10 (1/cos, reads the paper's ŵ off the "
                                   "normal, eq. 18-19) or uniform")
    fit_matrix: bool = param(True, doc="fit the planar flow matrix (the estimator's measurement)")
    lk_win_px: int = param(21, lo=5, hi=101, unit="px", doc="LK window side")
    lk_levels: int = param(3, lo=0, hi=6, doc="largest pyramid level")
    adaptive_levels: bool = param(True, doc="only the pyramid levels the gyro prediction needs")
    lk_iterations: int = param(30, lo=1, hi=200)
    lk_epsilon_px: float = param(0.01, lo=1e-4, hi=1.0, unit="px")
    fb_check: bool = param(True, doc="forward-backward consistency check")
    fb_max_px: float = param(0.5, lo=0.01, hi=20.0, unit="px")
    fb_fraction: float = param(0.25, lo=0.01, hi=1.0,
                               doc="fraction of the tracked points checked: those LK matched "
                                   "worst (1 = every point)")
    predict_translation: bool = param(True, doc="add the last translational flow to the prediction")
    min_points: int = param(24, lo=6, hi=4096, doc="fewest inliers for a window result")
    max_dt_s: float = param(0.25, lo=0.01, hi=5.0, unit="s",
                            doc="frames further apart are not paired")
    fuse_attitude: bool = param(False, doc="the frame pair's rotation from one fit of every attitude "
                                           "and gyro sample around it (else the Hermite curve): "
                                           "w's error halves at 5 m, but it costs ~3.8 ms a frame "
                                           "in flight here (README, flow accuracy)")
    gyro_sigma_rad_s: float = param(0.003, lo=1e-6, hi=1.0, unit="rad/s",
                                    doc="white noise of a body-rate sample, for that fit")
    attitude_walk_rad_rthz: float = param(1e-4, lo=1e-7, hi=1.0, unit="rad/sqrt(s)",
                                          doc="random walk of the attitude's error, for that fit")
    refine_rotation: bool = param(False, doc="fit the rotation the attitude missed jointly with "
                                             "the flow on the main window (issue 13: no gain at "
                                             "theta0 = 20 deg)")
    rotation_prior_sigma_rad_s: float = param(0.001, lo=1e-6, hi=1.0, unit="rad/s",
                                              doc="prior std of that missed rate")
    huber_k: float = param(1.5, lo=0.5, hi=10.0)
    reject_k: float = param(4.0, lo=1.0, hi=20.0)
    irls_iterations: int = param(3, lo=1, hi=20, doc="robust re-weighting passes of the fits")
    min_contrast: float = param(4.0, lo=0.0, hi=100.0,
                                doc="grey-level std below which a frame shows nothing to track "
                                    "(covered lens, darkness)")
    frozen_ratio: float = param(0.2, lo=0.01, hi=0.9,
                                doc="frozen video: the points moved less than this fraction of "
                                    "the motion the gyro, last flow and velocity predict")
    frozen_min_expected_px: float = param(0.5, lo=0.05, hi=20.0, unit="px",
                                          doc="the frozen test needs this much predicted motion")
    frozen_speed_margin_mps: float = param(
        0.15, lo=0.0, hi=10.0, unit="m/s",
        doc="the frozen test counts only the speed beyond this (the velocity's noise)")

    def params(self, window: WindowConfig) -> FrontEndParams:
        return FrontEndParams(
            theta0_rad=float(np.radians(window.theta0_deg)), n_points=window.n_points,
            extra_zenith_rad=tuple(float(np.radians(z)) for z in window.extra_directions_deg),
            estimator=self.estimator, fit_weighting=self.fit_weighting, fit_matrix=self.fit_matrix,
            lk_win_px=self.lk_win_px, lk_levels=self.lk_levels,
            adaptive_levels=self.adaptive_levels, lk_iterations=self.lk_iterations,
            lk_epsilon_px=self.lk_epsilon_px, fb_check=self.fb_check, fb_max_px=self.fb_max_px,
            fb_fraction=self.fb_fraction,
            predict_translation=self.predict_translation, min_points=self.min_points,
            max_dt_s=self.max_dt_s, huber_k=self.huber_k, reject_k=self.reject_k,
            irls_iterations=self.irls_iterations, min_contrast=self.min_contrast,
            frozen_ratio=self.frozen_ratio, frozen_speed_margin_mps=self.frozen_speed_margin_mps,
            frozen_min_expected_px=self.frozen_min_expected_px, fuse_attitude=self.fuse_attitude,
            gyro_sigma_rad_s=self.gyro_sigma_rad_s,
            attitude_walk_rad_rthz=self.attitude_walk_rad_rthz,
            refine_rotation=self.refine_rotation,
            rotation_prior_sigma_rad_s=self.rotation_prior_sigma_rad_s)


@dataclass(frozen=True)
class EstimatorConfig:
    """Terrain estimator (distance, velocity, terrain normal) with latency handling."""

    history_s: float = param(1.0, lo=0.1, hi=10.0, unit="s",
                             doc="oldest measurement applied at its capture time")
    max_flow_age_s: float = param(0.3, lo=0.02, hi=5.0, unit="s",
                                  doc="estimate valid while the last flow update is this recent")
    accel_noise_mps2_rthz: float = param(0.05, lo=1e-4, hi=50.0, unit="m/s^2/sqrt(Hz)")
    accel_noise_no_imu_mps2_rthz: float = param(3.0, lo=1e-3, hi=100.0, unit="m/s^2/sqrt(Hz)")
    d_noise_m_rthz: float = param(0.02, lo=0.0, hi=10.0, unit="m/sqrt(Hz)",
                                  doc="random walk of the terrain plane's offset")
    grad_noise_rthz: float = param(0.005, lo=0.0, hi=10.0, unit="1/sqrt(Hz)",
                                   doc="random walk of the terrain gradient")
    d_init_m: float = param(1.0, lo=0.05, hi=100.0, unit="m")
    d_min_m: float = param(0.05, lo=0.001, hi=10.0, unit="m")
    d_max_m: float = param(200.0, lo=1.0, hi=10000.0, unit="m")
    slope_max_deg: float = param(55.0, lo=1.0, hi=80.0, unit="deg")
    slope_sigma_init_deg: float = param(24.0, lo=0.1, hi=60.0, unit="deg")
    velocity_sigma_mps: float = param(0.1, lo=1e-4, hi=10.0, unit="m/s",
                                      doc="noise of the vehicle's velocity estimate")
    flow_sigma_floor_per_s: float = param(0.0015, lo=0.0, hi=1.0, unit="1/s")
    flow_cov_scale: float = param(1.0, lo=0.01, hi=100.0,
                                  doc="multiplies the front-end's flow covariance")
    flow_model: str = param("matrix", choices=("matrix", "window"),
                            doc="matrix: the planar flow matrix over all windows; window: each "
                                "window's flow w with its gain")
    derotation_sigma_rad_s: float = param(0.0015, lo=0.0, hi=1.0, unit="rad/s",
                                          doc="error of the attitude history's frame-to-frame "
                                              "rotation (matrix model)")
    matrix_sigma_floor_per_s: float = param(0.003, lo=0.0, hi=1.0, unit="1/s",
                                            doc="added to each flow-matrix entry's sigma")
    gate_probability: float = param(0.9999, lo=0.9, hi=0.9999999, hi_open=True,
                                    doc="χ² gate of the flow and velocity updates")
    robust_factor: float = param(4.0, lo=1.0, hi=1e6,
                                 doc="beyond the χ² gate an update is down-weighted (R x NIS/gate); "
                                     "only beyond this multiple of the gate is it rejected (1 = hard gate)")
    reset_after_rejections: int = param(8, lo=1, hi=1000,
                                        doc="consecutive gated updates that re-initialise d, slope")
    estimate_slope: bool = param(True, doc="estimate the terrain normal (else horizontal ground)")
    velocity_bias: bool = param(True, doc="estimate the velocity source's bias from the vehicle's "
                                          "position and fly the de-biased velocity (needs a position "
                                          "source; a log recorded before this key replays without)")
    velocity_bias_walk_mps_rthz: float = param(0.003, lo=1e-5, hi=1.0, unit="m/s/sqrt(s)",
                                               doc="random walk of the velocity bias")
    velocity_bias_sigma_init_mps: float = param(0.2, lo=1e-3, hi=10.0, unit="m/s",
                                                doc="prior std of the velocity bias")
    position_sigma_m: float = param(0.1, lo=1e-3, hi=100.0, unit="m",
                                    doc="white noise of one position measurement")
    position_walk_m_rthz: float = param(0.03, lo=1e-4, hi=10.0, unit="m/sqrt(s)",
                                        doc="random walk of the integrated position (velocity noise, "
                                            "the position source's drift)")
    position_gate_probability: float = param(0.9999, lo=0.9, hi=0.9999999, hi_open=True,
                                             doc="χ² gate of the position against the integrated "
                                                 "velocity")
    velocity_bias_limit_mps: float = param(0.05, lo=1e-3, hi=10.0, unit="m/s",
                                           doc="an estimated horizontal bias beyond this warns before "
                                               "flight and raises a health alarm in flight")

    def __post_init__(self) -> None:
        if not self.d_min_m < self.d_init_m < self.d_max_m:
            raise ValueError(f"need d_min_m < d_init_m < d_max_m, got {self.d_min_m}, "
                             f"{self.d_init_m}, {self.d_max_m}")

    def params(self) -> FilterParams:
        return FilterParams(
            accel_noise_mps2_rthz=self.accel_noise_mps2_rthz,
            accel_noise_no_imu_mps2_rthz=self.accel_noise_no_imu_mps2_rthz,
            d_noise_m_rthz=self.d_noise_m_rthz, grad_noise_rthz=self.grad_noise_rthz,
            d_init_m=self.d_init_m, d_min_m=self.d_min_m, d_max_m=self.d_max_m,
            grad_max=float(np.tan(np.radians(self.slope_max_deg))),
            grad_sigma_init=float(np.tan(np.radians(self.slope_sigma_init_deg))),
            velocity_sigma_mps=self.velocity_sigma_mps,
            flow_sigma_floor_per_s=self.flow_sigma_floor_per_s, flow_cov_scale=self.flow_cov_scale,
            flow_model=self.flow_model, derotation_sigma_rad_s=self.derotation_sigma_rad_s,
            matrix_sigma_floor_per_s=self.matrix_sigma_floor_per_s,
            gate_probability=self.gate_probability, robust_factor=self.robust_factor,
            reset_after_rejections=self.reset_after_rejections, estimate_slope=self.estimate_slope,
            bias=BiasParams(bias_walk_mps_rthz=self.velocity_bias_walk_mps_rthz,
                            bias_sigma_init_mps=self.velocity_bias_sigma_init_mps,
                            position_sigma_m=self.position_sigma_m,
                            position_walk_m_rthz=self.position_walk_m_rthz,
                            gate_probability=self.position_gate_probability))


def latency_params(video: VideoConfig) -> LatencyParams:
    """The online latency estimator's parameters from the video section."""
    return LatencyParams(window_s=video.latency_window_s, max_latency_s=video.latency_max_s,
                         min_correlation=video.latency_min_correlation,
                         min_excitation_rad_s=video.latency_min_excitation_rad_s)
