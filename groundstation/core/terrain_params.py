"""The terrain filter's noise model, gates and limits (:mod:`groundstation.core.terrain_filter`
documents the state and the measurements they apply to)."""

from __future__ import annotations

from dataclasses import dataclass, field

from groundstation.core.velocity_bias import BiasParams

__all__ = ["FilterParams"]


@dataclass(frozen=True)
class FilterParams:
    """Noise model and limits of the terrain filter (SI units)."""

    accel_noise_mps2_rthz: float = 0.05
    """unmodelled acceleration (IMU noise, vibration aliasing), continuous white noise amplitude.
    Keep it near the accelerometer's real noise: it sets how long the flow's tight constraint on
    v/d survives noisy velocity updates (a large value makes w follow the velocity noise)"""
    accel_noise_no_imu_mps2_rthz: float = 3.0
    """the same when no IMU input is held (constant-velocity model)"""
    d_noise_m_rthz: float = 0.02
    """random walk of the terrain plane's offset (roughness, steps)"""
    grad_noise_rthz: float = 0.005
    """random walk of the terrain gradient g"""
    d_init_m: float = 1.0
    rho_sigma_init_1pm: float = 1.0
    v_sigma_init_mps: float = 2.0
    grad_sigma_init: float = 0.45
    """initial std of the gradient components (tan 24°)"""
    d_min_m: float = 0.05
    d_max_m: float = 200.0
    grad_max: float = 1.5
    """largest accepted gradient magnitude (56°)"""
    velocity_sigma_mps: float = 0.1
    flow_sigma_floor_per_s: float = 0.0015
    """added in quadrature to the flow standard deviation (per axis, 1/s): the de-rotation error
    from the attitude history (about half the body-rate noise) that the fit's covariance lacks"""
    flow_cov_scale: float = 1.0
    flow_model: str = "matrix"
    """"matrix": the planar flow matrix M = rho v eta'ᵀ over all windows (8 numbers: holds the slope
    independently of the vertical velocity); "window": the K windows' flows w_k with their gains"""
    derotation_sigma_rad_s: float = 0.0015
    """error of the attitude history's rotation between two frames, per second (matrix model)"""
    matrix_sigma_floor_per_s: float = 0.003
    """added to every entry of the flow matrix (1/s): the tracker's systematic errors that the
    fit's covariance lacks; it keeps the weakly determined entries from biasing the distance"""
    gate_probability: float = 0.9999
    robust_factor: float = 4.0
    """an innovation beyond the χ² gate is down-weighted (R scaled by NIS/gate: a Huber-like update
    that keeps heavy-tailed but genuine measurements from being thrown away); only beyond this
    multiple of the gate is it rejected. 1 = hard gating"""
    reset_after_rejections: int = 8
    estimate_slope: bool = True
    init_min_speed_mps: float = 0.1
    init_min_velocity_updates: int = 3
    init_max_speed_rel_sigma: float = 0.15
    """the distance is initialised once the speed is known to this fraction (linearisation point)"""
    max_input_age_s: float = 0.5
    """an IMU input older than this is no longer held (constant-velocity model)"""
    max_specific_force_mps2: float = 16.0 * 9.80665
    """an IMU specific force beyond this (the usual ±16 g full scale) is not an input: the held one
    stays (``core.plausibility`` drops it at the decoder already; this is the estimator's own gate)"""
    max_speed_mps: float = 60.0
    """a velocity measurement beyond this is rejected always, never applied by the
    ``reset_after_rejections`` path that lets a persistent, plausible disagreement through"""
    bias: BiasParams = field(default_factory=BiasParams)
    """the velocity-bias filter (:mod:`groundstation.core.velocity_bias`), started by the first
    position measurement"""

    def __post_init__(self) -> None:
        positive = ("d_init_m", "rho_sigma_init_1pm", "v_sigma_init_mps", "grad_sigma_init",
                    "d_min_m", "velocity_sigma_mps", "flow_cov_scale", "grad_max",
                    "max_specific_force_mps2", "max_speed_mps")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"FilterParams.{name} must be > 0")
        if not self.d_min_m < self.d_init_m < self.d_max_m:
            raise ValueError("need d_min_m < d_init_m < d_max_m")
        if self.flow_model not in ("matrix", "window"):
            raise ValueError(f"flow_model must be 'matrix' or 'window', got {self.flow_model!r}")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError("gate_probability must be in (0.5, 1)")
