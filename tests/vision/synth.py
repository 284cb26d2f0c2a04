"""Model-consistent synthetic data for the estimator tests (truth drawn from the filter's model).

The truth follows the terrain filter's process exactly: d decreases by <eta', v dt + a dt²/2>, the
velocity integrates the acceleration, and on every interval a process-noise sample of the model's
covariance (unmodelled acceleration, terrain offset and gradient random walks) is added. The IMU
reports the (noise-free) held acceleration as specific force; the velocity and flow measurements
carry
white noise of the covariance given to the filter. Implemented independently of
groundstation.core.terrain_filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.core.frames import GRAVITY_MPS2, euler_to_rot, rot_to_quat, skew
from groundstation.core.measurement import FlowEstimator, FlowMeasurement, WindowFlow
from groundstation.core.pointfit import window_gains
from groundstation.core.terrain_filter import FilterParams
from groundstation.core.types import AttitudeSample, ImuSample, VelocitySample
from groundstation.core.window import cap_points


def eta_of(g: np.ndarray) -> np.ndarray:
    u = np.array([g[0], g[1], 1.0])
    return u / np.linalg.norm(u)


def window_gain_ned(axis_ned: np.ndarray, theta0_rad: float = np.radians(20.0), n: int = 384,
                    estimator: FlowEstimator = FlowEstimator.LSQ) -> np.ndarray:
    """Gain tensor of a full window around ``axis_ned`` (body = NED here)."""
    P = cap_points(n, theta0_rad, axis_ned)
    G, _ = window_gains(P, axis_ned, estimator)
    return G


def matrix_cov(axis_ned: np.ndarray, sigma_point: float, theta0_rad: float = np.radians(20.0),
               n: int = 384) -> np.ndarray:
    """(9, 9) covariance of a window's flow-matrix fit with per-point flow noise ``sigma_point``."""
    P = cap_points(n, theta0_rad, axis_ned)
    Q = (P[:, :, None] * P[:, None, :]).reshape(n, 9)
    S2 = P.T @ P
    T4 = Q.T @ Q
    N = np.kron(S2, np.eye(3)) - T4.reshape(3, 3, 3, 3).transpose(0, 2, 1, 3).reshape(9, 9)
    return sigma_point**2 * np.linalg.pinv(N, rcond=1e-10)


def flow_measurement(t_s: float, w_ned: np.ndarray, cov: np.ndarray, gain: np.ndarray,
                     axis_ned: np.ndarray | None = None, M_ned: np.ndarray | None = None,
                     M_cov_ned: np.ndarray | None = None) -> FlowMeasurement:
    axis = np.array([0.0, 0.0, 1.0]) if axis_ned is None else axis_ned
    wf = WindowFlow(direction_ned=axis, R_ned_win=np.eye(3), w_ned=w_ned, w_cov_ned=cov,
                    gain_ned=gain, w_lsq_ned=w_ned, w_eq10_ned=w_ned, n_points=384, n_visible=384,
                    n_tracked=384, n_inliers=384, coverage=1.0, residual_rms=0.0)
    z3 = np.zeros(3)
    return FlowMeasurement(t_meas_s=t_s, t0_s=t_s - 0.02, t1_s=t_s + 0.02, windows=(wf,),
                           R_ned_frd=np.eye(3), omega_frd=z3, omega_img_frd=z3,
                           uv0_px=np.zeros((0, 2)), uv1_px=np.zeros((0, 2)),
                           inlier_px=np.zeros(0, dtype=bool), M_ned=M_ned, M_cov_ned=M_cov_ned)


@dataclass
class Truth:
    t: np.ndarray
    """(n,) times"""
    d: np.ndarray
    v: np.ndarray
    """(n, 3)"""
    g: np.ndarray
    """(n, 2)"""

    def at(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        i = int(np.argmin(np.abs(self.t - t)))
        assert abs(self.t[i] - t) < 1e-9, "truth is kept at event times only"
        return float(self.d[i]), self.v[i], self.g[i]

    def x(self, t: float) -> np.ndarray:
        d, v, g = self.at(t)
        return np.concatenate([[1.0 / d], v, g])


@dataclass
class Dataset:
    attitude: list[AttitudeSample]
    imu: list[ImuSample]
    velocity: list[VelocitySample]
    flow: list[FlowMeasurement]
    truth: Truth


def simulate(seed: int, duration_s: float = 8.0, imu_hz: float = 15.0, flow_hz: float = 25.0,
             vel_hz: float = 10.0, d0_m: float = 2.0, v0_ned=(0.5, 0.1, 0.0),
             g0=(0.25, 0.0), q_accel: float = 0.05, q_d: float = 0.02, q_g: float = 0.005,
             sigma_v: float = 0.1, sigma_w: float = 0.01,
             gain_axis=(0.0, 0.0, 1.0), t0_s: float = 100.0,
             turn_rate_rad_s: float = 0.0, matrix: bool = False,
             params: FilterParams | None = None, sigma_point: float = 0.005) -> Dataset:
    """One seeded run; every sample carries its true ``t_meas_s`` (the caller decides the order in
    which they arrive). The velocity reference turns at ``turn_rate_rad_s`` (a straight course
    leaves the slope across the course unobservable: only the flow's divergence along the motion
    sees the tilt).

    ``matrix``: the flow measurements also carry the planar flow matrix M = rho v eta'ᵀ (traceless)
    with the noise the filter's matrix model assumes (fit covariance for ``sigma_point`` plus the
    de-rotation error and the floor of ``params``)."""
    rng = np.random.default_rng(seed)
    t_imu = t0_s + np.arange(0.0, duration_s, 1.0 / imu_hz)
    t_flow = t0_s + 0.013 + np.arange(0.0, duration_s - 0.05, 1.0 / flow_hz)
    t_vel = t0_s + 0.007 + np.arange(0.0, duration_s - 0.05, 1.0 / vel_hz)
    times = np.unique(np.concatenate([t_imu, t_flow, t_vel]))
    axis = np.asarray(gain_axis, dtype=float) / np.linalg.norm(gain_axis)
    gain = window_gain_ned(axis)
    fp = params or FilterParams()
    Mcov = matrix_cov(axis, sigma_point)
    skew9 = np.column_stack([skew(np.eye(3)[k]).T.reshape(-1) for k in range(3)])
    R9 = (fp.flow_cov_scale * Mcov + fp.derotation_sigma_rad_s**2 * skew9 @ skew9.T
          + fp.matrix_sigma_floor_per_s**2 * np.eye(9))
    L9 = np.linalg.cholesky(R9 + 1e-18 * np.eye(9))
    d = d0_m
    v = np.array(v0_ned, dtype=float)
    g = np.array(g0, dtype=float)
    a = np.zeros(3)
    ds, vs, gs = [], [], []
    att, imu, vel, flow = [], [], [], []
    R = euler_to_rot(0.05, -0.03, 0.2)
    t_prev = times[0]
    imu_set = set(np.round(t_imu, 9))
    flow_set = set(np.round(t_flow, 9))
    vel_set = set(np.round(t_vel, 9))
    for t in times:
        dt = t - t_prev
        if dt > 0:
            eta = eta_of(g)
            d = d - eta @ (v * dt + 0.5 * a * dt * dt)
            v = v + a * dt
            # process noise with the model's covariance, in (d, v, g)
            Qdv = np.zeros((4, 4))
            Qdv[0, 0] = q_accel**2 * dt**3 / 3.0 + q_d**2 * dt
            Qdv[0, 1:] = Qdv[1:, 0] = -q_accel**2 * dt**2 / 2.0 * eta
            Qdv[1:, 1:] = q_accel**2 * dt * np.eye(3)
            n = rng.multivariate_normal(np.zeros(4), Qdv)
            d += n[0]
            v = v + n[1:]
            g = g + rng.normal(0.0, q_g * np.sqrt(dt), 2)
        t_prev = t
        key = round(float(t), 9)
        if key in imu_set:
            # a new held acceleration: gentle random manoeuvres keeping the speed moderate
            eta = eta_of(g)
            c, sn = np.cos(turn_rate_rad_s * (t - t0_s)), np.sin(turn_rate_rad_s * (t - t0_s))
            v_ref = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array(v0_ned)
            a = 0.3 * rng.standard_normal(3) - 0.8 * (v - v_ref)
            a -= (a @ eta) * eta
            # hold the distance near d0: d'' = -k1 (d - d0) - k2 d'  with  d'' = -<eta, a>
            a += eta * (1.0 * (d - d0_m) - 1.5 * float(eta @ v))
            f = R.T @ (a - np.array([0.0, 0.0, GRAVITY_MPS2]))
            att.append(AttitudeSample(float(t), float(t), rot_to_quat(R), np.zeros(3)))
            imu.append(ImuSample(float(t), float(t), np.zeros(3), f))
        if key in vel_set:
            vel.append(VelocitySample(float(t), float(t), v + rng.normal(0.0, sigma_v, 3)))
        if key in flow_set:
            eta = eta_of(g)
            M = np.einsum("j,jab->ab", eta, gain)
            w = M @ v / d + rng.normal(0.0, sigma_w, 3)
            Mz = Mc = None
            if matrix:
                Mt = np.outer(v, eta) / d
                Mt = Mt - np.trace(Mt) / 3.0 * np.eye(3)
                Mz = Mt + (L9 @ rng.standard_normal(9)).reshape(3, 3).T
                Mc = Mcov
            flow.append(flow_measurement(float(t), w, sigma_w**2 * np.eye(3), gain, axis, Mz, Mc))
        ds.append(d)
        vs.append(v.copy())
        gs.append(g.copy())
    truth = Truth(times, np.array(ds), np.array(vs), np.array(gs))
    return Dataset(att, imu, vel, flow, truth)
