"""The terrain filter as pure functions on a frozen state (filterpy does the Kalman algebra).

State ``x = [rho, v_n, v_e, v_d, g_x, g_y]``:

- ``rho = 1/d`` (1/m): inverse orthogonal distance to the terrain plane below (inverse depth keeps
  the flow model bilinear and lets the hover case, where d is unobservable, stay well-posed);
- ``v_ned`` (m/s): velocity;
- ``g = (g_x, g_y)``: terrain gradient parameters of the unit normal into the plane,
  ``eta' = (g_x, g_y, 1)/sqrt(1 + |g|^2)`` (NED), so the slope angle is ``atan |g|`` and its
  azimuth ``atan2(g_y, g_x)`` (the paper's alpha, beta of the appendix).

Process (time passed in): ``d_dot = -<eta', v>`` (d decreases when moving into the plane),
``v_dot = R f + g e3`` from the IMU's specific force f (zero-order hold between samples), the
normal a slow random walk. The propagation is exact in d for a held acceleration:
``d1 = d0 - <eta', v0 dt + a dt^2/2>``.

Measurements:

- velocity ``z = v_ned``;
- flow (``flow_model="matrix"``, the default): the planar flow matrix fitted over all windows,
  ``z = B8ᵀ vec(M)`` with ``h = B8ᵀ vec(rho v eta'ᵀ)`` (8 numbers, :mod:`terrain_models`). It sees
  the slope in how the flow varies across the window, independently of the vertical velocity --
  the paper's proposed dynamic estimator of R_t (§VI);
- flow (``flow_model="window"``): the K windows' flows ``z_k = w_k`` (NED) with their exact gain
  tensors (:class:`groundstation.core.measurement.WindowFlow`), ``h_k = rho (Σ_j eta'_j G_k[j]) v``:
  the identity for a window centred on the true normal (w = v/d, eq. 10), off it the point-set
  form of Λ⁻¹Λ̂ (eq. 18-19). Here the slope is seen only through the divergence against the
  vertical velocity, so it is much weaker.

Each update is gated by its NIS against χ²; after ``reset_after_rejections`` consecutive rejected
flow updates (new terrain plane) the distance and normal are re-initialised from the flow.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from groundstation.core.frames import GRAVITY_MPS2, so3_exp
from groundstation.core.terrain_models import (
    B8T,
    I_G,
    I_RHO,
    I_V,
    N_X,
    SKEW9,
    FlowModel,
    flow_model,
    matrix_model,
    normal_jacobian,
    normal_of,
    vec,
)
from groundstation.core.terrain_params import FilterParams
from groundstation.core.velocity_bias import BiasState

Arr = NDArray[np.float64]

__all__ = ["FilterParams", "FilterState", "UpdateInfo", "apply_imu", "chi2_gate", "evolve",
           "flow_measurement_noise",
           "initial_state", "matrix_measurement_noise", "propagate", "set_attitude", "update_flow",
           "update_velocity"]


@dataclass(frozen=True, eq=False)
class UpdateInfo:
    """Diagnostics of one measurement update."""

    kind: str
    """"flow" or "velocity\""""
    t_s: float
    innovation: Arr
    """z - h(x) (NED, stacked per window for the flow)"""
    S: Arr
    """innovation covariance"""
    nis: float
    """normalised innovation squared y^T S^-1 y"""
    dof: int
    accepted: bool
    """False when the χ² gate rejected it"""
    reset: bool = False
    """True when this update re-initialised distance and normal"""


@dataclass(frozen=True, eq=False)
class FilterState:
    t_s: float
    x: Arr
    """(6,) state, see module docstring"""
    P: Arr
    """(6, 6) covariance"""
    a_ned: Arr | None = None
    """held acceleration input (m/s², NED) from the last IMU sample"""
    t_input_s: float = -np.inf
    R_ned_frd: Arr | None = None
    """held attitude (for rotating the specific force)"""
    omega_frd: Arr | None = None
    t_att_s: float = -np.inf
    rho_ready: bool = False
    """False until the distance has been initialised from a flow measurement"""
    rejections: int = 0
    """consecutive flow updates rejected by the gate"""
    t_last_flow_s: float | None = None
    t_last_velocity_s: float | None = None
    last_flow: UpdateInfo | None = None
    gain_main_ned: Arr | None = None
    """(3, 3, 3) gain tensor of the main window of the last flow measurement"""
    n_flow: int = 0
    n_flow_rejected: int = 0
    n_resets: int = 0
    vel_rejections: int = 0
    """consecutive velocity updates rejected by the gate"""
    n_velocity: int = 0
    """velocity updates applied"""
    n_velocity_implausible: int = 0
    """velocity measurements beyond ``max_speed_mps`` (rejected, never forced through)"""
    n_input_rejected: int = 0
    """IMU inputs beyond ``max_specific_force_mps2`` (ignored)"""
    bias: BiasState | None = None
    """the velocity-bias filter, None until the first position (then velocity updates apply the
    measured velocity minus its estimated bias)"""
    u_raw: tuple[float, Arr] | None = None
    """(t, v) of the newest velocity measurement as measured (the bias filter's input)"""


def _evolve(s: FilterState, **changes: object) -> FilterState:
    """``dataclasses.replace`` for the filter state without its per-call machinery (hot path)."""
    new = object.__new__(FilterState)
    new.__dict__.update(s.__dict__)
    new.__dict__.update(changes)
    return new


evolve = _evolve
"""the same, for the estimator's event step (which keeps the bias filter's state in this one)"""


@lru_cache(maxsize=64)
def chi2_gate(dof: int, probability: float) -> float:
    return float(chi2.ppf(probability, dof))


def initial_state(t_s: float, p: FilterParams) -> FilterState:
    x = np.array([1.0 / p.d_init_m, 0.0, 0.0, 0.0, 0.0, 0.0])
    sg = p.grad_sigma_init if p.estimate_slope else 0.0
    P = np.diag([p.rho_sigma_init_1pm**2, *([p.v_sigma_init_mps**2] * 3), sg**2, sg**2])
    return FilterState(t_s=float(t_s), x=x, P=P)


def _cap_covariance(P: Arr, p: FilterParams) -> Arr:
    """Bound the unobservable directions (rho at hover, g) by their initial variances."""
    limits = {I_RHO: p.rho_sigma_init_1pm**2}
    if p.estimate_slope:
        limits.update({4: p.grad_sigma_init**2, 5: p.grad_sigma_init**2})
    for i, lim in limits.items():
        if P[i, i] > lim:
            s = np.sqrt(lim / P[i, i])
            P[i, :] *= s
            P[:, i] *= s
    return P


def _clamp(x: Arr, p: FilterParams) -> Arr:
    x[I_RHO] = float(np.clip(x[I_RHO], 1.0 / p.d_max_m, 1.0 / p.d_min_m))
    if p.estimate_slope:
        gn = float(np.hypot(x[4], x[5]))
        if gn > p.grad_max:
            x[I_G] *= p.grad_max / gn
    else:
        x[I_G] = 0.0
    return x


def propagate(s: FilterState, t_s: float, p: FilterParams) -> FilterState:
    """The state at ``t_s`` >= s.t_s under the held input (exact in d for a held acceleration)."""
    dt = float(t_s) - s.t_s
    if dt <= 0.0:
        return s
    held = s.a_ned is not None and (t_s - s.t_input_s) <= p.max_input_age_s
    a = s.a_ned if held and s.a_ned is not None else np.zeros(3)
    qa = (p.accel_noise_mps2_rthz if held else p.accel_noise_no_imu_mps2_rthz) ** 2
    x0 = s.x
    rho0 = x0[I_RHO]
    v0 = x0[I_V]
    g = x0[I_G]
    eta = normal_of(g)
    disp = v0 * dt + 0.5 * a * dt * dt
    d1 = float(np.clip(1.0 / rho0 - eta @ disp, p.d_min_m, p.d_max_m))
    rho1 = 1.0 / d1
    x1 = x0.copy()
    x1[I_RHO] = rho1
    x1[I_V] = v0 + a * dt
    F = np.eye(N_X)
    r2 = rho1 * rho1
    F[I_RHO, I_RHO] = r2 / (rho0 * rho0)
    F[I_RHO, I_V] = r2 * eta * dt
    F[I_RHO, I_G] = r2 * (normal_jacobian(g).T @ disp)
    Q = np.zeros((N_X, N_X))
    Q[I_V, I_V] = qa * dt * np.eye(3)
    Q[I_RHO, I_RHO] = r2 * r2 * (qa * dt**3 / 3.0 + p.d_noise_m_rthz**2 * dt)
    cross = r2 * qa * dt * dt / 2.0 * eta
    Q[I_RHO, I_V] = cross
    Q[I_V, I_RHO] = cross
    if p.estimate_slope:
        Q[I_G, I_G] = p.grad_noise_rthz**2 * dt * np.eye(2)
    else:
        F[I_RHO, I_G] = 0.0
    _, P1 = kf_predict(x1, s.P, F, Q)
    P1 = _cap_covariance(0.5 * (P1 + P1.T), p)
    return _evolve(s, t_s=float(t_s), x=x1, P=P1)


def set_attitude(s: FilterState, t_s: float, R_ned_frd: Arr, omega_frd: Arr) -> FilterState:
    """Hold the attitude (used to rotate the next specific-force readings). No propagation."""
    return _evolve(s, R_ned_frd=np.asarray(R_ned_frd, float),
                   omega_frd=np.asarray(omega_frd, float),
                   t_att_s=float(t_s))


def apply_imu(s: FilterState, t_s: float, accel_frd: ArrayLike, p: FilterParams) -> FilterState:
    """Propagate to ``t_s`` and hold ``a = R f + g e3`` (R: held attitude advanced by its rate)."""
    s = propagate(s, t_s, p)
    f = np.asarray(accel_frd, dtype=float)
    if not (np.all(np.isfinite(f)) and float(np.linalg.norm(f)) <= p.max_specific_force_mps2):
        return _evolve(s, n_input_rejected=s.n_input_rejected + 1)  # the held input stays
    if s.R_ned_frd is None or s.omega_frd is None or t_s - s.t_att_s > p.max_input_age_s:
        return _evolve(s, a_ned=None)
    R = s.R_ned_frd @ so3_exp(s.omega_frd * (float(t_s) - s.t_att_s))
    a = R @ f + np.array([0.0, 0.0, GRAVITY_MPS2])
    return _evolve(s, a_ned=a, t_input_s=float(t_s))


def _ekf_update(s: FilterState, z: Arr, hx: Arr, H: Arr, R: Arr, kind: str, t_s: float,
                gate: bool, p: FilterParams) -> tuple[FilterState, UpdateInfo]:
    y = z - hx
    S = H @ s.P @ H.T + R
    S = 0.5 * (S + S.T)
    nis = float(y @ np.linalg.solve(S, y))
    dof = len(z)
    limit = chi2_gate(dof, p.gate_probability)
    ok = (not gate) or nis <= limit * max(p.robust_factor, 1.0)
    info = UpdateInfo(kind=kind, t_s=t_s, innovation=y, S=S, nis=nis, dof=dof, accepted=ok)
    if not ok:
        return s, info
    if gate and nis > limit:
        # beyond the gate but not absurd: inflate R until the innovation sits on the gate (Huber)
        R = R * (nis / limit)
    # filterpy's update is linear (y = z - H x); feeding z - h(x) + H x gives the EKF innovation.
    # It uses the Joseph form P = (I-KH) P (I-KH)' + K R K', which stays symmetric positive
    # definite under round-off and with the suboptimal gains of a linearised model.
    x, P = kf_update(s.x, s.P, y + H @ s.x, R, H)
    x = _clamp(np.asarray(x, dtype=float).reshape(N_X), p)
    P = _cap_covariance(0.5 * (P + P.T), p)
    return _evolve(s, x=x, P=P), info


def update_velocity(s: FilterState, t_s: float, v_ned: ArrayLike, p: FilterParams,
                    sigma_mps: float | None = None) -> tuple[FilterState, UpdateInfo]:
    """Velocity measurement ``z = v_ned`` at ``t_s`` (propagates first)."""
    s = propagate(s, t_s, p)
    H = np.zeros((3, N_X))
    H[:, I_V] = np.eye(3)
    sig = p.velocity_sigma_mps if sigma_mps is None else float(sigma_mps)
    z = np.asarray(v_ned, dtype=float)
    Rv = sig * sig * np.eye(3)
    if not (np.all(np.isfinite(z)) and float(np.linalg.norm(z)) <= p.max_speed_mps):
        y = np.where(np.isfinite(z), z, 0.0) - s.x[I_V]
        info = UpdateInfo(kind="velocity", t_s=float(t_s), innovation=y, S=H @ s.P @ H.T + Rv,
                          nis=float("inf"), dof=3, accepted=False)
        return _evolve(s, n_velocity_implausible=s.n_velocity_implausible + 1), info
    s2, info = _ekf_update(s, z, s.x[I_V], H, Rv, "velocity", t_s, True, p)
    if info.accepted:
        return _evolve(s2, t_last_velocity_s=float(t_s), vel_rejections=0,
                       n_velocity=s.n_velocity + 1), info
    if s.vel_rejections + 1 < p.reset_after_rejections:
        return _evolve(s, vel_rejections=s.vel_rejections + 1), info
    # the velocity source is trusted over the model: a persistent disagreement is applied anyway
    s2, info = _ekf_update(s, z, s.x[I_V], H, Rv, "velocity", t_s, False, p)
    return _evolve(s2, t_last_velocity_s=float(t_s), vel_rejections=0,
                   n_velocity=s.n_velocity + 1), replace(info, reset=True)


def _init_rho(s: FilterState, z: Arr, Rm: Arr, model: FlowModel,
              p: FilterParams) -> FilterState | None:
    """Linearisation point for the first flow update: rho from least squares with the current
    velocity and normal, with a wide variance (half of rho) and no correlations, so that the EKF
    update that follows builds the correlations with v and g itself. None when not observable."""
    v = s.x[I_V]
    speed = float(np.linalg.norm(v))
    if (s.n_velocity < p.init_min_velocity_updates or speed < p.init_min_speed_mps
            or np.sqrt(np.trace(s.P[I_V, I_V]) / 3.0) > p.init_max_speed_rel_sigma * speed):
        return None
    m = model(s.x)[0] / s.x[I_RHO]  # both models are linear in rho
    Rinv_m = np.linalg.solve(Rm, m)
    info = float(m @ Rinv_m)
    if info <= 0.0:
        return None
    rho = float(Rinv_m @ z) / info
    if not 1.0 / p.d_max_m <= rho <= 1.0 / p.d_min_m:
        return None
    x = s.x.copy()
    x[I_RHO] = rho
    P = s.P.copy()
    P[I_RHO, :] = 0.0
    P[:, I_RHO] = 0.0
    P[I_RHO, I_RHO] = min((0.5 * rho) ** 2, p.rho_sigma_init_1pm**2)
    return _evolve(s, x=x, P=P, rho_ready=True)


def flow_measurement_noise(covs_ned: list[Arr], p: FilterParams) -> Arr:
    """Block-diagonal R of the stacked windows (scaled fit covariances plus the floor)."""
    K = len(covs_ned)
    R = np.zeros((3 * K, 3 * K))
    for k, C in enumerate(covs_ned):
        R[3 * k:3 * k + 3, 3 * k:3 * k + 3] = (
            p.flow_cov_scale * np.asarray(C, float) + p.flow_sigma_floor_per_s**2 * np.eye(3))
    return R


def matrix_measurement_noise(cov9: Arr, p: FilterParams) -> Arr:
    """R (8, 8): the fit's covariance, the de-rotation error (which enters M as [dOmega]x) and the
    floor, in the traceless basis."""
    R9 = (p.flow_cov_scale * np.asarray(cov9, float)
          + p.derotation_sigma_rad_s**2 * SKEW9 @ SKEW9.T
          + p.matrix_sigma_floor_per_s**2 * np.eye(9))
    return B8T @ R9 @ B8T.T


def update_flow(s: FilterState, t_s: float, w_ned: list[Arr], cov_ned: list[Arr],
                gains_ned: list[Arr], p: FilterParams, M_ned: Arr | None = None,
                M_cov_ned: Arr | None = None) -> tuple[FilterState, UpdateInfo | None]:
    """Flow at ``t_s`` (propagates first).

    With ``p.flow_model == "matrix"`` and a fitted matrix: ``z = B8ᵀ vec(M)``, ``h = B8ᵀ vec(rho v
    eta'ᵀ)``. Otherwise the K windows: ``z_k = w_k`` with ``h_k = rho (Σ_j eta'_j G_k[j]) v``.
    Returns the new state and the update diagnostics (None when the measurement only tried to
    initialise the distance, which is not observable yet).
    """
    s = propagate(s, t_s, p)
    model: FlowModel
    if p.flow_model == "matrix" and M_ned is not None and M_cov_ned is not None:
        z = B8T @ vec(M_ned)
        Rm = matrix_measurement_noise(M_cov_ned, p)
        model = matrix_model
    else:
        z = np.concatenate([np.asarray(w, float) for w in w_ned])
        Rm = flow_measurement_noise(cov_ned, p)

        def model(x: Arr) -> tuple[Arr, Arr]:
            return flow_model(x, gains_ned)

    s = _evolve(s, t_last_flow_s=float(t_s), gain_main_ned=gains_ned[0], n_flow=s.n_flow + 1)
    first = not s.rho_ready
    if first:
        init = _init_rho(s, z, Rm, model, p)
        if init is None:
            return s, None
        s = init
    hx, H = model(s.x)
    # the update right after the initialisation is not gated: its linearisation point is rough
    s2, info = _ekf_update(s, z, hx, H, Rm, "flow", t_s, not first, p)
    if info.accepted:
        return _evolve(s2, rejections=0, last_flow=info), info
    rej = s.rejections + 1
    s = _evolve(s, rejections=rej, n_flow_rejected=s.n_flow_rejected + 1, last_flow=info)
    if rej < p.reset_after_rejections:
        return s, info
    # a new terrain plane: forget distance and normal, re-initialise from this measurement
    P = s.P.copy()
    P[I_RHO, :] = P[:, I_RHO] = 0.0
    P[I_RHO, I_RHO] = p.rho_sigma_init_1pm**2
    x = s.x.copy()
    if p.estimate_slope:
        P[I_G, :] = 0.0
        P[:, I_G] = 0.0
        P[I_G, I_G] = p.grad_sigma_init**2 * np.eye(2)
        x[I_G] = 0.0
    s = _evolve(s, x=x, P=P, rho_ready=False, rejections=0, n_resets=s.n_resets + 1)
    init = _init_rho(s, z, Rm, model, p)
    if init is None:
        return s, replace(info, reset=True)
    s = init
    hx, H = model(s.x)
    s2, info2 = _ekf_update(s, z, hx, H, Rm, "flow", t_s, False, p)
    info2 = replace(info2, reset=True)
    return _evolve(s2, last_flow=info2), info2
