"""Latency-aware terrain estimator: every input is applied at its measurement time.

A time-keyed history of the inputs (IMU, attitude) and measurements (velocity, flow) of the last
``history_s`` seconds, with the filter state after each one. A measurement that arrives late (video:
capture = arrival - latency) is inserted at its ``t_meas_s``; the filter restarts from the state
just before it and re-applies everything after it, so the result is exactly that of a filter fed the
same data in true time order (tested to 1e-12). :meth:`TerrainEstimator.estimate` predicts the
newest state to "now" without changing it.

The filter itself is :mod:`groundstation.core.terrain_filter` (pure functions); :func:`step`
applies one event, and the plain in-order filter is ``functools.reduce(step, events)``.
"""

from __future__ import annotations

import bisect
import enum
import itertools
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core import velocity_bias as vbias
from groundstation.core.frames import E1, frame_from_normal_and_heading, quat_to_rot
from groundstation.core.history import AttitudeHistory
from groundstation.core.measurement import FlowMeasurement
from groundstation.core.terrain_filter import (
    FilterParams,
    FilterState,
    UpdateInfo,
    apply_imu,
    evolve,
    initial_state,
    propagate,
    set_attitude,
    update_flow,
    update_velocity,
)
from groundstation.core.terrain_models import I_G, I_RHO, I_V, N_X, normal_jacobian, normal_of
from groundstation.core.types import AttitudeSample, ImuSample, PositionSample, VelocitySample
from groundstation.core.velocity_bias import BiasState

Arr = NDArray[np.float64]


class EventKind(enum.IntEnum):
    """Order of events with the same time: inputs first, then measurements."""

    ATTITUDE = 0
    IMU = 1
    VELOCITY = 2
    FLOW = 3
    POSITION = 4
    """after the velocity of the same instant (LOCAL_POSITION_NED carries both)"""


@dataclass(frozen=True, eq=False)
class Event:
    t_s: float
    kind: EventKind
    payload: object
    order: int = 0
    """arrival counter: breaks ties between events of the same time and kind"""

    @property
    def key(self) -> tuple[float, int, int]:
        return (self.t_s, int(self.kind), self.order)


def step(state: FilterState, event: Event,
         params: FilterParams) -> tuple[FilterState, UpdateInfo | None]:
    """Apply one event to the filter state (pure)."""
    k = event.kind
    if k is EventKind.ATTITUDE:
        a: AttitudeSample = event.payload  # type: ignore[assignment]
        return set_attitude(state, a.t_meas_s, quat_to_rot(a.q_ned_frd), a.omega_frd), None
    if k is EventKind.IMU:
        m: ImuSample = event.payload  # type: ignore[assignment]
        return apply_imu(state, m.t_meas_s, m.accel_frd, params), None
    if k is EventKind.VELOCITY:
        vel, sigma = cast(tuple[VelocitySample, float | None], event.payload)
        b = state.bias
        if b is None:  # no position source (yet): the velocity as measured, as always
            s1, info = update_velocity(state, event.t_s, vel.v_ned, params, sigma)
        else:
            b = vbias.on_velocity(b, event.t_s, vel.v_ned, params.bias)
            s1, info = update_velocity(state, event.t_s, vel.v_ned - b.x[3:], params, sigma)
        return evolve(s1, bias=b, u_raw=(event.t_s, vel.v_ned)), info
    if k is EventKind.POSITION:
        pos: PositionSample = event.payload  # type: ignore[assignment]
        return _on_position(state, pos, params), None
    f: FlowMeasurement = event.payload  # type: ignore[assignment]
    return update_flow(state, f.t_meas_s, [w.w_ned for w in f.windows],
                       [w.w_cov_ned for w in f.windows], [w.gain_ned for w in f.windows], params,
                       f.M_ned, f.M_cov_ned)


def _on_position(state: FilterState, pos: PositionSample, params: FilterParams) -> FilterState:
    b = state.bias
    if b is None:
        if state.u_raw is None:
            return state  # no velocity to check yet
        t_u, u = state.u_raw
        b = vbias.start(pos.t_meas_s, pos.p_ned, u, t_u, params.bias)
    else:
        b = vbias.on_position(b, pos.t_meas_s, pos.p_ned, params.bias)
    return evolve(state, bias=b)


@dataclass(frozen=True, eq=False)
class TerrainEstimate:
    """The terrain state at ``t_s`` (ground time), predicted from the newest measurements."""

    t_s: float
    d_m: float
    """orthogonal distance to the terrain plane"""
    d_sigma_m: float
    d_dot_mps: float
    """rate of change of d (= -<eta', v>)"""
    d_dot_sigma_mps: float
    v_ned: Arr
    """(3,) velocity, m/s"""
    w_ned: Arr
    """(3,) translational flow v/d, 1/s, NED"""
    w_cov_ned: Arr
    """(3, 3)"""
    w_t: Arr
    """(3,) the flow in the target frame R_t: (w_xt forward on the plane, w_yt, w_zt along eta')"""
    R_ned_t: Arr
    """(3, 3) target frame (third column eta', first the heading projected on the plane)"""
    normal_ned: Arr
    """(3,) terrain normal eta' (unit, into the terrain)"""
    slope_rad: float
    """angle of the terrain from horizontal (alpha of the appendix)"""
    slope_azimuth_rad: float
    """direction of the normal's horizontal part, from north (beta; the terrain rises the other
    way)"""
    slope_cov: Arr
    """(2, 2) covariance of (slope, azimuth), rad²"""
    w_window_ned: Arr | None
    """(3,) flow the main window measures now (the paper's ŵ, eq. 17-18), None before any flow"""
    x: Arr
    """(6,) filter state [rho, v_ned, g_x, g_y]"""
    covariance: Arr
    """(6, 6)"""
    nis: float
    """NIS of the last flow update (nan before any)"""
    innovation: Arr
    """innovation of the last flow update (empty before any)"""
    flow_age_s: float
    """time since the last flow measurement (inf before any)"""
    velocity_age_s: float
    valid: bool
    """distance initialised, a flow update within ``max_flow_age_s`` and finite values"""
    n_flow: int = 0
    n_flow_rejected: int = 0
    n_resets: int = 0
    bias: BiasState | None = None
    """the velocity-bias filter (None without a position source): ``bias.bias_ned`` is what the
    velocity source reads too much; ``v_ned`` above is de-biased already"""

    @property
    def velocity_bias_ned(self) -> Arr:
        """(3,) estimated bias of the velocity source (zeros without a position source)"""
        return np.zeros(3) if self.bias is None else self.bias.x[3:].copy()


class TerrainEstimator:
    """Fuses IMU, attitude, velocity and flow, each at its measurement time (pure; time passed in).

    ``history`` (an :class:`AttitudeHistory` fed by :meth:`add_attitude`) is the one to give the
    front-end, so both use the same interpolated attitude.
    """

    def __init__(self, params: FilterParams | None = None, *, history_s: float = 1.0,
                 max_flow_age_s: float = 0.3, history: AttitudeHistory | None = None) -> None:
        if history_s <= 0.0:
            raise ValueError("history_s must be > 0")
        self.params = params or FilterParams()
        self.history_s = float(history_s)
        self.max_flow_age_s = float(max_flow_age_s)
        self.history = history if history is not None else AttitudeHistory()
        self._counter = itertools.count()
        self._events: list[Event] = []
        self._keys: list[tuple[float, int, int]] = []
        self._states: list[FilterState] = []
        """state after each event"""
        self._base: FilterState | None = None
        """state before the first kept event"""
        self.too_old = 0
        """events refused: older than the history"""
        self.replayed = 0
        """events re-applied because an older one arrived"""
        self.last_update: UpdateInfo | None = None

    # --- input ----------------------------------------------------------------------------------

    def add_imu(self, sample: ImuSample) -> None:
        self.history.add_gyro(sample)
        self._insert(Event(sample.t_meas_s, EventKind.IMU, sample, next(self._counter)))

    def add_attitude(self, sample: AttitudeSample) -> None:
        self.history.add_attitude(sample)
        self._insert(Event(sample.t_meas_s, EventKind.ATTITUDE, sample, next(self._counter)))

    def add_velocity(self, sample: VelocitySample, sigma_mps: float | None = None) -> None:
        self._insert(Event(sample.t_meas_s, EventKind.VELOCITY, (sample, sigma_mps),
                           next(self._counter)))

    def add_position(self, sample: PositionSample) -> None:
        """A position (NED, any fixed origin): checks the velocity source, see
        :mod:`groundstation.core.velocity_bias`."""
        self._insert(Event(sample.t_meas_s, EventKind.POSITION, sample, next(self._counter)))

    def add_flow(self, meas: FlowMeasurement) -> UpdateInfo | None:
        """Apply a flow measurement at its ``t_meas_s``; returns its update diagnostics."""
        return self._insert(Event(meas.t_meas_s, EventKind.FLOW, meas, next(self._counter)))

    def _insert(self, e: Event) -> UpdateInfo | None:
        if self._base is None:
            # start one history length back so that the first delayed measurements are accepted
            self._base = initial_state(e.t_s - self.history_s, self.params)
        newest = self._states[-1].t_s if self._states else self._base.t_s
        if e.t_s < self._base.t_s or e.t_s < newest - self.history_s:
            self.too_old += 1
            return None
        i = bisect.bisect_right(self._keys, e.key)
        self._events.insert(i, e)
        self._keys.insert(i, e.key)
        del self._states[i:]
        s = self._states[-1] if self._states else self._base
        info_new: UpdateInfo | None = None
        for j in range(i, len(self._events)):
            s, info = step(s, self._events[j], self.params)
            self._states.append(s)
            if j == i:
                info_new = info
            elif info is not None:
                self.replayed += 1
            if info is not None and info.kind == "flow":
                self.last_update = info
        self._prune()
        return info_new

    def _prune(self) -> None:
        newest = self._states[-1].t_s
        cut = bisect.bisect_left(self._keys, (newest - self.history_s, -1, -1))
        if cut > 0:
            self._base = self._states[cut - 1]
            del self._events[:cut], self._keys[:cut], self._states[:cut]

    # --- output ---------------------------------------------------------------------------------

    @property
    def state(self) -> FilterState | None:
        """The newest filter state (at the newest event time)."""
        if self._states:
            return self._states[-1]
        return self._base

    def state_at(self, t_s: float) -> FilterState | None:
        """The filter state predicted to ``t_s`` (from the newest state; an earlier ``t_s`` gives
        the newest state as it is)."""
        s = self.state
        if s is None:
            return None
        return propagate(s, max(float(t_s), s.t_s), self.params)

    def estimate(self, t_now_s: float,
                 heading_ned: ArrayLike | None = None) -> TerrainEstimate | None:
        """d, ḋ, w, the terrain normal and their covariances predicted to ``t_now_s``.

        ``heading_ned`` sets the target frame's first axis (default: the body x axis of the newest
        attitude). None before any input.
        """
        s = self.state_at(t_now_s)
        if s is None:
            return None
        if heading_ned is None:
            heading_ned = s.R_ned_frd[:, 0] if s.R_ned_frd is not None else E1
        return make_estimate(s, heading_ned, self.params, self.max_flow_age_s)

    def reset(self) -> None:
        self._events.clear()
        self._keys.clear()
        self._states.clear()
        self._base = None
        self.last_update = None


def make_estimate(s: FilterState, heading_ned: ArrayLike, p: FilterParams,
                  max_flow_age_s: float) -> TerrainEstimate:
    """Output quantities of a filter state with first-order covariances."""
    x, P = s.x, s.P
    rho = float(x[I_RHO])
    v = x[I_V]
    g = x[I_G]
    eta = normal_of(g)
    Jeta = normal_jacobian(g)
    d = 1.0 / rho
    d_sigma = float(np.sqrt(max(P[I_RHO, I_RHO], 0.0))) / rho**2
    J_dd = np.zeros(N_X)
    J_dd[I_V] = -eta
    J_dd[I_G] = -(Jeta.T @ v)
    d_dot = -float(eta @ v)
    J_w = np.zeros((3, N_X))
    J_w[:, I_RHO] = v
    J_w[:, I_V] = rho * np.eye(3)
    w = rho * v
    R_t = frame_from_normal_and_heading(eta, heading_ned)
    gn = float(np.hypot(g[0], g[1]))
    slope = float(np.arctan(gn))
    azimuth = float(np.arctan2(g[1], g[0])) if gn > 0 else 0.0
    # d(slope, azimuth)/dg; the azimuth is undefined on flat ground (its variance is then large)
    J_s = np.zeros((2, 2))
    if gn > 1e-9:
        J_s[0] = g / (gn * (1.0 + gn * gn))
        J_s[1] = np.array([-g[1], g[0]]) / (gn * gn)
    else:
        J_s[1] = [1e9, 1e9]
    slope_cov = J_s @ P[I_G, I_G] @ J_s.T
    w_window = None
    if s.gain_main_ned is not None:
        w_window = rho * np.einsum("j,jab->ab", eta, s.gain_main_ned) @ v
    flow_age = np.inf if s.t_last_flow_s is None else s.t_s - s.t_last_flow_s
    vel_age = np.inf if s.t_last_velocity_s is None else s.t_s - s.t_last_velocity_s
    lf = s.last_flow
    valid = bool(s.rho_ready and flow_age <= max_flow_age_s and np.all(np.isfinite(x)))
    return TerrainEstimate(
        t_s=s.t_s, d_m=d, d_sigma_m=d_sigma, d_dot_mps=d_dot,
        d_dot_sigma_mps=float(np.sqrt(max(float(J_dd @ P @ J_dd), 0.0))), v_ned=v.copy(), w_ned=w,
        w_cov_ned=J_w @ P @ J_w.T, w_t=R_t.T @ w, R_ned_t=R_t, normal_ned=eta, slope_rad=slope,
        slope_azimuth_rad=azimuth, slope_cov=slope_cov, w_window_ned=w_window, x=x.copy(),
        covariance=P.copy(), nis=float("nan") if lf is None else lf.nis,
        innovation=np.zeros(0) if lf is None else lf.innovation, flow_age_s=float(flow_age),
        velocity_age_s=float(vel_age), valid=valid, n_flow=s.n_flow,
        n_flow_rejected=s.n_flow_rejected, n_resets=s.n_resets, bias=s.bias)

