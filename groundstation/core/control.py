"""The terrain-following control law (paper §IV, eq. 11) and its conversion to attitude + thrust.

Thrust vector ``u = T R e3`` (NED, newtons) with the translational dynamics ``m v̇ = −u + m g e3``
(eq. 2). In the target frame R_t (third axis the terrain normal eta', first axis the direction of
travel on the plane):

- normal axis: eq. (11), ``u_zt = kP (w_xt − ω*) + kD w_zt + <m g e3, eta'>``;
- travel axis: PI regulation of v_xt to |v*x| around gravity compensation;
- lateral axis: PI regulation of v_yt to 0.

``u`` is then limited (tilt and thrust, here and nowhere else: :func:`limit_thrust_vector`) and split
into ``T = |u|`` and ``R_d e3 = u/T`` with the yaw held (§IV).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import E3, normalize, rot_to_quat
from groundstation.core.types import AttitudeCommand

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class ControlLimits:
    """Saturation limits, enforced only by :func:`limit_thrust_vector`."""

    tilt_max_rad: float = np.radians(25.0)
    thrust_min_n: float = 0.5
    thrust_max_n: float = 16.0

    def __post_init__(self) -> None:
        if not 0.0 < self.tilt_max_rad < np.radians(80.0):
            raise ValueError(f"tilt_max must be in (0, 80) deg, got {np.degrees(self.tilt_max_rad)}")
        if not 0.0 <= self.thrust_min_n < self.thrust_max_n:
            raise ValueError("need 0 <= thrust_min_n < thrust_max_n")


@dataclass(frozen=True)
class ControllerConfig:
    mass_kg: float = 0.85
    kp: float = 2.8
    """kP of eq. (11), newtons per (1/s) of flow"""
    kd: float = 1.4
    """kD of eq. (11), newtons per (1/s) of divergent flow"""
    k_vel_per_s: float = 1.2
    """proportional gain of the travel/lateral velocity loops (acceleration per m/s)"""
    k_vel_int_per_s2: float = 0.3
    """integral gain of the velocity loops"""
    vel_int_limit_mps2: float = 3.0
    """anti-windup bound on the integral's acceleration"""
    limits: ControlLimits = ControlLimits()


@dataclass(frozen=True)
class Reference:
    """Set-points of the terrain-following task."""

    omega_star: float
    """desired forward flow ω*, 1/s (> 0)"""
    v_star_mps: float
    """desired speed along the terrain, |v*x|, m/s"""
    yaw_rad: float
    """yaw to hold"""
    course_ned: Arr
    """(3,) horizontal direction of travel (unit), NED"""

    @property
    def d_star_m(self) -> float:
        return abs(self.v_star_mps) / self.omega_star


@dataclass(frozen=True)
class ControlInput:
    """What the controller needs from the estimator at the command time."""

    t_s: float
    w_t: Arr
    """(3,) translational flow in the target frame, (w_xt, w_yt, w_zt), 1/s"""
    v_ned: Arr
    """(3,) velocity, m/s"""
    R_ned_t: Arr
    """(3, 3) target frame in NED (third column eta'); identity for the paper's R̂t = I3"""
    hover_thrust_n: float
    """thrust that balances m g (estimated in flight; m g at first)"""
    clearance_m: float | None = None
    """true clearance d (simulation only: the ideal-rangefinder baseline)"""
    clearance_rate_mps: float | None = None
    """its rate ḋ"""
    hold_integrators: bool = False
    """keep the velocity integrators where they are (ground contact suspected: no wind-up)"""


def law_11(
    w_xt: float,
    w_zt: float,
    omega_star: float,
    kp: float,
    kd: float,
    hover_thrust_n: float,
    eta_prime_ned: ArrayLike,
) -> float:
    """u_zt = kP (w_xt − ω*) + kD w_zt + <m g e_z, eta'> (eq. 11), newtons.

    ``hover_thrust_n`` stands for m g (the thrust that balances gravity).
    """
    return float(kp * (w_xt - omega_star) + kd * w_zt + hover_thrust_n * float(E3 @ normalize(eta_prime_ned)))


def limit_thrust_vector(u_ned: ArrayLike, limits: ControlLimits) -> tuple[Arr, tuple[str, ...]]:
    """The one place where tilt and thrust limits are enforced.

    Vertical thrust has priority: the vertical component is kept within [thrust_min, thrust_max],
    the horizontal part is clipped to the tilt limit and then to what the thrust limit leaves; a
    vector below thrust_min is scaled up. Returns the limited vector and the active limits.
    """
    u = np.asarray(u_ned, dtype=float)
    active: list[str] = []
    uz = float(u[2])
    h = u[:2].copy()
    if uz < limits.thrust_min_n:
        uz = limits.thrust_min_n
        active.append("thrust_min")
    elif uz > limits.thrust_max_n:
        uz = limits.thrust_max_n
        active.append("thrust_max")
    h_norm = float(np.linalg.norm(h))
    h_max = uz * np.tan(limits.tilt_max_rad)
    if h_norm > h_max:
        h *= h_max / h_norm
        h_norm = h_max
        active.append("tilt")
    h_room = np.sqrt(max(limits.thrust_max_n**2 - uz**2, 0.0))
    if h_norm > h_room:
        h *= h_room / h_norm
        if "thrust_max" not in active:
            active.append("thrust_max")
    return np.array([h[0], h[1], uz]), tuple(active)


def attitude_from_thrust_vector(u_ned: ArrayLike, yaw_rad: float) -> tuple[Arr, float]:
    """Split u into T = |u| and R_d with R_d e3 = u/T and heading ``yaw_rad`` (§IV).

    "Yaw held" in MAVLink's ZYX sense: the body x axis projected on the horizontal points along
    ``yaw_rad``. Returns (q_ned_frd wxyz, T in newtons).
    """
    u = np.asarray(u_ned, dtype=float)
    T = float(np.linalg.norm(u))
    z_b = u / T
    # body x in the vertical plane of the heading: its MAVLink (ZYX) yaw is exactly yaw_rad
    h = np.array([-np.sin(yaw_rad), np.cos(yaw_rad), 0.0])
    x_b = normalize(np.cross(h, z_b))
    y_b = np.cross(z_b, x_b)
    return rot_to_quat(np.column_stack([x_b, y_b, z_b])), T


def travel_axes(R_ned_t: Arr, course_ned: ArrayLike) -> tuple[Arr, Arr, Arr]:
    """(forward, lateral, normal) unit axes of the plane: the course projected on the plane of
    normal ``R_ned_t[:, 2]`` (its first column when the course is along the normal)."""
    x_t, z_t = R_ned_t[:, 0], R_ned_t[:, 2]
    course = np.asarray(course_ned, dtype=float)
    fwd = course - (course @ z_t) * z_t
    fwd = normalize(fwd) if np.linalg.norm(fwd) > 1e-6 else x_t
    return fwd, np.cross(z_t, fwd), z_t


@dataclass(frozen=True)
class ControllerState:
    """Integrators of the velocity loops (travel, lateral), m/s² of command."""

    int_x: float = 0.0
    int_y: float = 0.0
    t_last_s: float | None = None


class TerrainFollowingController:
    """Law (11) along the terrain normal with velocity regulation on the plane (pure; time passed in)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self._state = ControllerState()

    @property
    def state(self) -> ControllerState:
        return self._state

    def reset(self) -> None:
        self._state = ControllerState()

    def thrust_vector(self, inp: ControlInput, ref: Reference) -> Arr:
        """Unlimited thrust vector u (NED, N) for the current input; advances the integrators."""
        c = self.config
        R_t = np.asarray(inp.R_ned_t, dtype=float)
        fwd, lat, z_t = travel_axes(R_t, ref.course_ned)
        v = np.asarray(inp.v_ned, dtype=float)
        e_x = float(v @ fwd) - abs(ref.v_star_mps)
        e_y = float(v @ lat)
        st = self._state
        dt = 0.0 if st.t_last_s is None else max(0.0, min(inp.t_s - st.t_last_s, 0.2))
        lim = c.vel_int_limit_mps2
        k_int = 0.0 if inp.hold_integrators else c.k_vel_int_per_s2
        int_x = float(np.clip(st.int_x + k_int * e_x * dt, -lim, lim))
        int_y = float(np.clip(st.int_y + k_int * e_y * dt, -lim, lim))
        self._state = replace(st, int_x=int_x, int_y=int_y, t_last_s=inp.t_s)
        # flow expressed along the travel axis of the plane (w_xt of eq. 11)
        w_ned = R_t @ np.asarray(inp.w_t, dtype=float)
        w_xt = float(w_ned @ fwd)
        w_zt = float(w_ned @ z_t)
        g_dir = inp.hover_thrust_n / c.mass_kg  # acceleration that balances gravity
        u_f = c.mass_kg * (g_dir * float(E3 @ fwd) + c.k_vel_per_s * e_x + int_x)
        u_l = c.mass_kg * (g_dir * float(E3 @ lat) + c.k_vel_per_s * e_y + int_y)
        u_n = self.normal_thrust(inp, ref, w_xt, w_zt, z_t, dt)
        return u_f * fwd + u_l * lat + u_n * z_t

    def flow_only_thrust_vector(self, inp: ControlInput, ref: Reference, a_fwd_mps2: float) -> Arr:
        """Unlimited u without a velocity (the paper's Remark 4.2): law (11) along the normal, a
        constant ``a_fwd_mps2`` along the travel axis (negative: thrust tilted forward; drag settles
        the speed) and the lateral drift regulated on the lateral flow, scaled by d* (w_yt d* is
        the lateral speed at the desired clearance). ``inp.v_ned`` is not read; the integrators
        stay where they are."""
        c = self.config
        R_t = np.asarray(inp.R_ned_t, dtype=float)
        fwd, lat, z_t = travel_axes(R_t, ref.course_ned)
        w_ned = R_t @ np.asarray(inp.w_t, dtype=float)
        w_xt, w_yt, w_zt = float(w_ned @ fwd), float(w_ned @ lat), float(w_ned @ z_t)
        g_dir = inp.hover_thrust_n / c.mass_kg
        u_f = c.mass_kg * (g_dir * float(E3 @ fwd) + a_fwd_mps2)
        u_l = c.mass_kg * (g_dir * float(E3 @ lat) + c.k_vel_per_s * ref.d_star_m * w_yt)
        u_n = self.normal_thrust(inp, ref, w_xt, w_zt, z_t, 0.0)
        return u_f * fwd + u_l * lat + u_n * z_t

    def step_flow_only(self, inp: ControlInput, ref: Reference, a_fwd_mps2: float) -> AttitudeCommand:
        """:meth:`step` on flow alone (:meth:`flow_only_thrust_vector`), through the same limits."""
        u, active = limit_thrust_vector(self.flow_only_thrust_vector(inp, ref, a_fwd_mps2),
                                        self.config.limits)
        q, T = attitude_from_thrust_vector(u, ref.yaw_rad)
        return AttitudeCommand(t_s=inp.t_s, q_ned_frd=q, thrust_n=T, saturated=active)

    def normal_thrust(
        self, inp: ControlInput, ref: Reference, w_xt: float, w_zt: float, z_t: Arr, dt_s: float
    ) -> float:
        """The thrust along the terrain normal: law (11). Baselines override this only."""
        c = self.config
        return law_11(w_xt, w_zt, ref.omega_star, c.kp, c.kd, inp.hover_thrust_n, z_t)

    def step(self, inp: ControlInput, ref: Reference) -> AttitudeCommand:
        """One control step: law (11), limits, attitude and thrust."""
        u, active = limit_thrust_vector(self.thrust_vector(inp, ref), self.config.limits)
        q, T = attitude_from_thrust_vector(u, ref.yaw_rad)
        return AttitudeCommand(t_s=inp.t_s, q_ned_frd=q, thrust_n=T, saturated=active)


def hover_command(
    t_s: float, yaw_rad: float, hover_thrust_n: float, limits: ControlLimits
) -> AttitudeCommand:
    """Level attitude at hover thrust (the failsafe hold), through the same limits."""
    u, active = limit_thrust_vector(np.array([0.0, 0.0, hover_thrust_n]), limits)
    q, T = attitude_from_thrust_vector(u, yaw_rad)
    return AttitudeCommand(t_s=t_s, q_ned_frd=q, thrust_n=T, saturated=active)


def velocity_hold_thrust_vector(
    v_ned: ArrayLike, v_target_ned: ArrayLike, k_vel_per_s: float, mass_kg: float, hover_thrust_n: float
) -> Arr:
    """Thrust vector that drives the velocity to a target (the failsafe level hold, climbs and the
    thrust-ramp take-off): ``u = hover e3 + m k (v − v_target)`` (from m v̇ = −u + m g e3)."""
    err = np.asarray(v_ned, dtype=float) - np.asarray(v_target_ned, dtype=float)
    return hover_thrust_n * E3 + mass_kg * k_vel_per_s * err
