"""Synthetic camera sequences with recorded truth for the vision tests and benchmarks.

A vehicle moves at a constant velocity over the simulator's textured terrain (drivers.sim.render)
while its attitude follows sinusoids (or a constant-rate spin); attitude samples at the telemetry
rate
and frames at the video rate come with the exact truth: translational flow w = v/d, the distance d
and the normal of the plane below at every time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drivers.sim.render import Renderer, RenderOptions
from drivers.sim.terrain import Segment, SegmentKind, Terrain
from groundstation.core.camera import CameraModel, pinhole_from_fov
from groundstation.core.frames import GRAVITY_MPS2, euler_to_rot, rot_to_quat, unskew
from groundstation.core.history import AttitudeHistory
from groundstation.core.types import AttitudeSample, ImuSample, VelocitySample


@dataclass(frozen=True)
class Motion:
    """p(t) = p0 + v t (+ a velocity oscillation); attitude = Rz(yaw0 + yaw_rate t) Ry(pitch)
    Rx(roll) with sinusoidal angles."""

    p0_ned: np.ndarray
    v_ned: np.ndarray
    amp_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """roll, pitch, yaw amplitudes"""
    freq_hz: tuple[float, float, float] = (0.7, 0.5, 0.3)
    mean_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate_rad_s: float = 0.0
    phase: tuple[float, float, float] = (0.0, 1.0, 2.0)
    osc_amp_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """velocity oscillation amplitude (NED): v(t) = v + amp sin(2 pi f t)"""
    osc_freq_hz: float = 0.5

    def p(self, t: float) -> np.ndarray:
        om = 2 * np.pi * self.osc_freq_hz
        return (np.asarray(self.p0_ned, float) + np.asarray(self.v_ned, float) * t
                + np.asarray(self.osc_amp_mps) * (1.0 - np.cos(om * t)) / om)

    def v(self, t: float) -> np.ndarray:
        om = 2 * np.pi * self.osc_freq_hz
        return np.asarray(self.v_ned, float) + np.asarray(self.osc_amp_mps) * np.sin(om * t)

    def a(self, t: float) -> np.ndarray:
        om = 2 * np.pi * self.osc_freq_hz
        return np.asarray(self.osc_amp_mps) * om * np.cos(om * t)

    def R(self, t: float) -> np.ndarray:
        a = [self.mean_rad[i] + self.amp_rad[i] * np.sin(2 * np.pi * self.freq_hz[i] * t
                                                          + self.phase[i]) for i in range(3)]
        return euler_to_rot(a[0], a[1], a[2] + self.yaw_rate_rad_s * t)

    def omega(self, t: float, h: float = 1e-5) -> np.ndarray:
        """Body rate from the exact attitude (central difference of R, error ~1e-10 rad/s)."""
        Rm, Rp = self.R(t - h), self.R(t + h)
        R0 = self.R(t)
        return unskew(R0.T @ (Rp - Rm) / (2 * h))

    def attitude(self, t: float, t_recv: float | None = None) -> AttitudeSample:
        return AttitudeSample(t, t if t_recv is None else t_recv, rot_to_quat(self.R(t)),
                              self.omega(t))

    def history(self, t0: float, t1: float, rate_hz: float = 15.0, phase_s: float = 0.0,
                **kw) -> AttitudeHistory:
        h = AttitudeHistory(horizon_s=max(10.0, t1 - t0 + 1.0), **kw)
        for t in np.arange(t0 - 0.2 + phase_s, t1 + 0.2, 1.0 / rate_hz):
            h.add_attitude(self.attitude(float(t)))
        return h


def paper_camera(width_px: int = 320, height_px: int = 240) -> CameraModel:
    """The paper's experiment: 70° field of view, pointing down."""
    return pinhole_from_fov(width_px, height_px, 70.0)


@dataclass
class Scene:
    camera: CameraModel
    terrain: Terrain
    noise_std: float = 0.0
    seed: int = 0
    renderer: Renderer = field(init=False)

    def __post_init__(self) -> None:
        self.renderer = Renderer(self.camera, self.terrain,
                                 options=RenderOptions(noise_std=self.noise_std),
                                 rng=np.random.default_rng(self.seed))

    def render(self, motion: Motion, t: float,
               rng: np.random.Generator | None = None) -> np.ndarray:
        return self.renderer.render(motion.p(t), motion.R(t), rng=rng)

    def truth_w(self, motion: Motion, t: float) -> np.ndarray:
        return motion.v(t) / self.terrain.clearance(motion.p(t))

    def clearance(self, motion: Motion, t: float) -> float:
        return self.terrain.clearance(motion.p(t))

    def normal(self, motion: Motion, t: float) -> np.ndarray:
        return self.terrain.normal_below(motion.p(t))


def flat_scene(camera: CameraModel | None = None, noise_std: float = 0.0, seed: int = 0) -> Scene:
    return Scene(camera or paper_camera(), Terrain.flat(0.0), noise_std, seed)


def ramp_scene(slope_deg: float = 14.0, camera: CameraModel | None = None, noise_std: float = 0.0,
               seed: int = 0, flat_before_m: float = 5.0) -> Scene:
    """Flat ground, then from s = flat_before_m a long ramp rising north (course 0); with
    flat_before_m <= 0 the ramp alone, through z = 0 at s = 0 and extending backwards."""
    ramp = Segment(SegmentKind.RAMP, 1000.0, float(np.tan(np.radians(slope_deg))))
    segs: Sequence[Segment] = (
        [Segment(SegmentKind.FLAT, flat_before_m), ramp] if flat_before_m > 0 else [ramp])
    return Scene(camera or paper_camera(), Terrain.from_segments(segs, z0_ned=0.0), noise_std, seed)


def imu_samples(motion: Motion, t0: float, t1: float, rate_hz: float,
                rng: np.random.Generator | None = None, gyro_sigma: float = 0.0,
                accel_sigma: float = 0.0, g: float = GRAVITY_MPS2) -> list[ImuSample]:
    """IMU readings of the motion: specific force R^T (a - g e3), body rate."""
    out = []
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        R = motion.R(float(t))
        f = R.T @ (motion.a(float(t)) - np.array([0.0, 0.0, g]))
        gy = motion.omega(float(t))
        if rng is not None:
            gy = gy + rng.normal(0, gyro_sigma, 3)
            f = f + rng.normal(0, accel_sigma, 3)
        out.append(ImuSample(float(t), float(t), gy, f))
    return out


def velocity_samples(motion: Motion, t0: float, t1: float, rate_hz: float,
                     rng: np.random.Generator | None = None,
                     sigma: float = 0.0) -> list[VelocitySample]:
    out = []
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        v = motion.v(float(t))
        if rng is not None:
            v = v + rng.normal(0, sigma, 3)
        out.append(VelocitySample(float(t), float(t), v))
    return out
