"""A flight through the vision chain on rendered frames, with sensor noise, latency and truth.

Shared by bench_vision.py and bench_compensation.py. Frames are rendered at their capture times (25 Hz)
and arrive ``latency_s`` later; attitude and IMU arrive at 15 Hz with a small link delay, the
velocity at 10 Hz; the front-end is given ``t_capture = t_arrival - latency``; every sample goes
into the TerrainEstimator in arrival order, as the flight application does.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from groundstation.core.estimator import TerrainEstimate, TerrainEstimator  # noqa: E402
from groundstation.core.frames import GRAVITY_MPS2, rot_to_quat, so3_exp  # noqa: E402
from groundstation.core.frontend import FlowFrontEnd, FrontEndParams  # noqa: E402
from groundstation.core.history import AttitudeHistory  # noqa: E402
from groundstation.core.measurement import FlowMeasurement  # noqa: E402
from groundstation.core.terrain_filter import FilterParams  # noqa: E402
from groundstation.core.types import AttitudeSample, ImuSample, VelocitySample  # noqa: E402
from tests.vision.scenes import Motion, Scene  # noqa: E402


@dataclass(frozen=True)
class Sensors:
    imu_hz: float = 15.0
    vel_hz: float = 10.0
    gyro_sigma_rad_s: float = 0.003
    """white noise on the body rates (IMU and attitude messages)"""
    accel_sigma_mps2: float = 0.05
    attitude_arw_rad_rthz: float = 1e-4
    """random walk of the attitude error (a MEMS gyro's angle random walk, ~0.35 deg/sqrt(h))"""
    vel_sigma_mps: float = 0.05
    link_delay_s: float = 0.02
    """telemetry arrival delay"""


NOISELESS = Sensors(gyro_sigma_rad_s=0.0, accel_sigma_mps2=0.0, attitude_arw_rad_rthz=0.0,
                    vel_sigma_mps=0.0)


@dataclass
class Record:
    t_capture_s: float
    t_arrival_s: float
    meas: FlowMeasurement | None
    w_true_meas: np.ndarray
    """truth w at the measurement time"""
    w_true_now: np.ndarray
    """truth w at the arrival time"""
    est_now: TerrainEstimate | None
    """the estimator's estimate at the arrival time ("now")"""
    d_true: float = float("nan")
    normal_true: np.ndarray = field(default_factory=lambda: np.zeros(3))


def telemetry(motion: Motion, t0: float, t1: float, s: Sensors, rng: np.random.Generator):
    """(arrival time, kind, sample) of attitude, IMU and velocity, with noise."""
    out = []
    err = np.zeros(3)
    dt = 1.0 / s.imu_hz
    for t in np.arange(t0, t1, dt):
        t = float(t)
        err = err + rng.normal(0.0, s.attitude_arw_rad_rthz * np.sqrt(dt), 3)
        R = motion.R(t) @ so3_exp(err)
        om = motion.omega(t)
        gy = om + rng.normal(0.0, s.gyro_sigma_rad_s, 3)
        f = motion.R(t).T @ (motion.a(t) - np.array([0.0, 0.0, GRAVITY_MPS2])) + rng.normal(
            0.0, s.accel_sigma_mps2, 3)
        ta = t + s.link_delay_s
        out.append((ta, 0, AttitudeSample(t, ta, rot_to_quat(R), om + rng.normal(
            0.0, s.gyro_sigma_rad_s, 3))))
        out.append((ta, 1, ImuSample(t, ta, gy, f)))
    for t in np.arange(t0 + 0.013, t1, 1.0 / s.vel_hz):
        t = float(t)
        ta = t + s.link_delay_s
        v = motion.v(t) + rng.normal(0.0, s.vel_sigma_mps, 3)
        out.append((ta, 2, VelocitySample(t, ta, v)))
    return out


def fly(scene: Scene, motion: Motion, duration_s: float, *, latency_s: float = 0.08,
        sensors: Sensors = Sensors(), params: FrontEndParams | None = None,
        filter_params: FilterParams | None = None, seed: int = 1, t0: float = 0.0,
        window_on_normal: bool = False, velocity_to_frontend: bool = True,
        frame_hz: float = 25.0, assumed_latency_s: float | None = None,
        history: AttitudeHistory | None = None) -> list[Record]:
    rng = np.random.default_rng(seed)
    est = TerrainEstimator(filter_params or FilterParams(), history=history)
    fe = FlowFrontEnd(params or FrontEndParams(), scene.camera)
    events = telemetry(motion, t0 - 0.5, t0 + duration_s + 0.5, sensors, rng)
    lat_used = latency_s if assumed_latency_s is None else assumed_latency_s
    for tc in np.arange(t0, t0 + duration_s, 1.0 / frame_hz):
        events.append((float(tc) + latency_s, 3, float(tc)))
    events.sort(key=lambda e: (e[0], e[1]))
    recs: list[Record] = []
    feed = (est.add_attitude, est.add_imu, est.add_velocity)
    for ta, kind, x in events:
        if kind < 3:
            feed[kind](x)  # type: ignore[operator]
            continue
        tc = x
        img = scene.render(motion, tc, rng)
        t_cap = ta - lat_used
        axis = None
        if window_on_normal:
            e = est.estimate(t_cap)
            axis = e.normal_ned if e is not None and e.valid else None
        v = None
        if velocity_to_frontend:
            s = est.state_at(t_cap)
            v = None if s is None else s.x[1:4].copy()
        meas = fe.process(img, t_cap, est.history, v_ned=v, window_axis_ned=axis,
                          course_ned=np.array([1.0, 0.0, 0.0]))
        if meas is not None:
            est.add_flow(meas)
        t_meas = meas.t_meas_s if meas is not None else t_cap
        tm_true = t_meas - t_cap + tc  # the true time the measurement refers to
        recs.append(Record(t_capture_s=tc, t_arrival_s=ta, meas=meas,
                           w_true_meas=scene.truth_w(motion, tm_true),
                           w_true_now=scene.truth_w(motion, ta), est_now=est.estimate(ta),
                           d_true=scene.clearance(motion, ta),
                           normal_true=scene.normal(motion, ta)))
    return recs
