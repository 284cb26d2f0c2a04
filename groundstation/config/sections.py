"""Configuration sections of the ground station (defaults live here and nowhere else)."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from groundstation.config.spec import param
from groundstation.core.camera import CameraKind, CameraModel
from groundstation.core.frames import camera_mount


@dataclass(frozen=True)
class VehicleConfig:
    """What the ground station knows of the vehicle."""

    name: str = param("x4-flyer", doc="label in logs and the dashboard")
    mass_kg: float = param(0.85, lo=0.05, hi=50.0, unit="kg", doc="take-off mass (paper: about 0.85 kg)")
    hover_throttle: float = param(0.0, lo=0.0, hi=0.95,
                                  doc="starting hover throttle; 0 = read the vehicle's parameter")
    thrust_lag_s: float = param(0.05, lo=0.0, hi=1.0, unit="s",
                                doc="delay from a thrust target to the thrust (motor lag + link), "
                                    "used by the in-flight hover-throttle estimate")


@dataclass(frozen=True)
class CameraConfig:
    """Camera intrinsics and mounting; ``file`` loads a calibration written by calibrate-camera."""

    file: str = param("", doc="camera TOML (configs/cameras/NAME.toml); its values replace these")
    model: CameraKind = param(CameraKind.PINHOLE, choices=tuple(CameraKind))
    width_px: int = param(320, lo=16, hi=8192, unit="px")
    height_px: int = param(240, lo=16, hi=8192, unit="px")
    hfov_deg: float = param(70.0, lo=5.0, hi=200.0, unit="deg",
                            doc="horizontal field of view, used when fx = 0 (paper: 70°)")
    fx: float = param(0.0, lo=0.0, unit="px", doc="0 = from hfov_deg")
    fy: float = param(0.0, lo=0.0, unit="px", doc="0 = fx")
    cx: float = param(-1.0, doc="negative = image centre")
    cy: float = param(-1.0, doc="negative = image centre")
    dist: tuple[float, ...] = param((), doc="pinhole (k1, k2, p1, p2, k3) or fisheye (k1..k4)")
    mount_pitch_deg: float = param(0.0, lo=-90.0, hi=90.0, unit="deg",
                                   doc="optical axis tilt from body down towards body forward")
    mount_roll_deg: float = param(0.0, lo=-90.0, hi=90.0, unit="deg")
    mount_yaw_deg: float = param(0.0, lo=-180.0, hi=180.0, unit="deg")

    def model_at(self, width_px: int | None = None, height_px: int | None = None) -> CameraModel:
        """The calibrated camera model (optionally rescaled to another image size)."""
        if self.fx > 0.0:
            fx = self.fx
        elif self.model is CameraKind.PINHOLE:
            fx = (self.width_px / 2.0) / np.tan(np.radians(self.hfov_deg) / 2.0)
        else:  # equidistant: r = f theta
            fx = (self.width_px / 2.0) / (np.radians(self.hfov_deg) / 2.0)
        fx = float(fx)
        fy = self.fy if self.fy > 0.0 else fx
        cx = self.cx if self.cx >= 0.0 else (self.width_px - 1) / 2.0
        cy = self.cy if self.cy >= 0.0 else (self.height_px - 1) / 2.0
        cam = CameraModel(self.model, self.width_px, self.height_px, fx, fy, cx, cy, self.dist,
                          camera_mount(self.mount_pitch_deg, self.mount_roll_deg, self.mount_yaw_deg))
        if width_px is not None and height_px is not None and (width_px, height_px) != (
                self.width_px, self.height_px):
            cam = cam.scaled(width_px, height_px)
        return cam


class HeightLaw(enum.Enum):
    """The height controller (the benchmark compares them on the same flights)."""

    HERISSE = "herisse"
    """law (11): the paper's nonlinear terrain-following law"""
    LINEAR_FLOW = "linear_flow"
    """baseline: PI on the forward flow (Ruffier and Franceschini style)"""
    RANGEFINDER = "rangefinder"
    """baseline: PD on the true clearance (an ideal rangefinder; simulation only)"""


class SlopeMode(enum.Enum):
    """Where the terrain normal used by the law comes from."""

    IDENTITY = "identity"
    """R̂t = I3: the window looks straight down, the slope is not estimated (paper's experiment)"""
    ESTIMATED = "estimated"
    """the estimator's terrain normal"""
    KNOWN = "known"
    """the true normal (simulation only: from the simulator's truth)"""


class SpeedSource(enum.Enum):
    """Where the travel axis gets its speed (issue 13 §5, the paper's Remark 4.2)."""

    VELOCITY = "velocity"
    """the vehicle's velocity (de-biased against its position): the travel and lateral loops
    regulate it to |v*x| and 0"""
    NONE = "none"
    """no velocity: a constant forward tilt (drag settles the speed), the lateral drift held on the
    lateral flow; law (11) still keeps d > 0 and d converges to an unknown constant"""


@dataclass(frozen=True)
class ControlConfig:
    """Law (11) gains, set-points and limits."""

    kp: float = param(2.8, lo=0.0, hi=1000.0, lo_open=True, unit="N s", doc="kP of eq. (11)")
    kd: float = param(1.4, lo=0.0, hi=1000.0, lo_open=True, unit="N s", doc="kD of eq. (11)")
    omega_star: float = param(0.3, lo=0.01, hi=5.0, unit="1/s", doc="desired forward flow ω*")
    v_star_mps: float = param(0.3, lo=0.05, hi=10.0, unit="m/s", doc="desired speed |v*x|")
    course_deg: float = param(0.0, lo=-180.0, hi=180.0, unit="deg",
                              doc="direction of travel, from north")
    k_vel_per_s: float = param(1.2, lo=0.0, hi=20.0, unit="1/s")
    k_vel_int_per_s2: float = param(0.3, lo=0.0, hi=20.0, unit="1/s^2")
    velocity_filter_s: float = param(0.3, lo=0.0, hi=5.0, unit="s",
                                     doc="low-pass of the measured velocity used by the velocity loops "
                                         "(GPS-like noise would otherwise shake the attitude)")
    tilt_max_deg: float = param(25.0, lo=1.0, hi=60.0, unit="deg")
    thrust_min_ratio: float = param(0.1, lo=0.0, hi=0.9, doc="minimum thrust / hover thrust")
    thrust_max_ratio: float = param(1.8, lo=1.05, hi=4.0, doc="maximum thrust / hover thrust")
    law: HeightLaw = param(HeightLaw.HERISSE, choices=tuple(HeightLaw))
    slope_mode: SlopeMode = param(SlopeMode.IDENTITY, choices=tuple(SlopeMode))
    slope_uncertainty_deg: float = param(14.0, lo=0.0, hi=60.0, unit="deg",
                                         doc="largest window tilt α̃ the gains must tolerate (eq. 23)")
    allow_outside_region: bool = param(False, doc="expert override: engage with kD/kP outside (23)")
    speed_source: SpeedSource = param(SpeedSource.VELOCITY, choices=tuple(SpeedSource))
    flow_only_tilt_deg: float = param(
        0.5, lo=0.0, hi=15.0, unit="deg",
        doc="forward tilt of the travel axis when following on flow alone (speed_source = none; "
            "after a velocity loss the velocity loop's own integrator is kept instead): drag "
            "settles the speed (0.5 deg: about 0.3 m/s for the simulator's vehicle)")


@dataclass(frozen=True)
class WindowConfig:
    """Observation window W2 (paper §VI: 20°, 384 points)."""

    theta0_deg: float = param(20.0, lo=2.0, hi=60.0, unit="deg", doc="cap half-angle θ0")
    n_points: int = param(384, lo=16, hi=4096, doc="flow points per window")
    extra_directions_deg: tuple[float, ...] = param(
        (), doc="zenith angles (deg, towards the course) of extra windows for slope estimation")
