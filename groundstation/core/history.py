"""Time-keyed attitude and body-rate history with interpolation on SO(3) (pure; time passed in).

The vision front-end needs the attitude at the capture time of every frame and the exact relative
rotation between two capture times (to predict the pixel motion and to de-rotate the flow), while
the
attitude arrives at 15 Hz and the frames at 25 Hz. Between two samples k, k+1 the rotation is the
cubic Hermite curve in the tangent space at R_k that matches both attitudes *and* both body rates:

    R(t) = R_k exp(phi(s)),  s = (t - t_k)/h,  phi(0) = 0,  phi(1) = log(R_kᵀ R_k+1) = Δ,
    phi'(0) = Omega_k h,     phi'(1) = J_r⁻¹(Δ) Omega_k+1 h

(eq. 3 integrated: the body rate of R(t) is J_r(phi) phi'/h). It is exact for a constant rate and
third-order for a smoothly varying one; plain slerp (``method="slerp"``) is the first-order
fallback.
Beyond the newest sample the attitude is extrapolated at the last rate for ``max_extrapolation_s``.
:meth:`AttitudeHistory.pair` gives the two attitudes of a frame pair, optionally from one fit of
all the attitude and gyro samples around them (:mod:`groundstation.core.attitude_fit`).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.attitude_fit import fit_rotation_curve
from groundstation.core.frames import quat_to_rot, rot_to_quat, skew, so3_exp, so3_log
from groundstation.core.types import AttitudeSample, ImuSample

Arr = NDArray[np.float64]


def so3_right_jacobian(phi: ArrayLike) -> Arr:
    """J_r(phi): body rate = J_r(phi) d(phi)/dt for R = R0 exp(phi)."""
    v = np.asarray(phi, dtype=float)
    t = float(np.linalg.norm(v))
    K = skew(v)
    if t < 1e-6:
        return np.eye(3) - 0.5 * K + K @ K / 6.0
    return np.eye(3) - (1.0 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * K @ K


def so3_right_jacobian_inv(phi: ArrayLike) -> Arr:
    """J_r⁻¹(phi) in closed form."""
    v = np.asarray(phi, dtype=float)
    t = float(np.linalg.norm(v))
    K = skew(v)
    if t < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    c = 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    return np.eye(3) + 0.5 * K + c * K @ K


@dataclass(frozen=True, slots=True)
class _Node:
    t_s: float
    R_ned_frd: Arr
    omega_frd: Arr


class AttitudeHistory:
    """Attitude (quaternion wxyz, body FRD to NED) and body rate at any recent time.

    Samples may arrive out of order; a sample with the time of an existing one replaces it. Samples
    older than ``horizon_s`` before the newest are dropped. Queries outside the covered span
    (before the
    first sample, across a gap longer than ``max_gap_s``, or later than ``max_extrapolation_s``
    after
    the newest) return None.
    """

    def __init__(self, horizon_s: float = 5.0, max_gap_s: float = 0.5,
                 max_extrapolation_s: float = 0.12,
                 method: Literal["hermite", "slerp"] = "hermite") -> None:
        if horizon_s <= 0 or max_gap_s <= 0 or max_extrapolation_s < 0:
            raise ValueError("horizon_s and max_gap_s must be > 0, max_extrapolation_s >= 0")
        if method not in ("hermite", "slerp"):
            raise ValueError(f"unknown interpolation method {method!r}")
        self.horizon_s = float(horizon_s)
        self.max_gap_s = float(max_gap_s)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.method = method
        self._t: list[float] = []
        self._nodes: list[_Node] = []
        self._gyro_t: list[float] = []
        self._gyro: list[Arr] = []
        self.rejected = 0
        """samples refused (older than the horizon)"""

    # --- input ----------------------------------------------------------------------------------

    def add_attitude(self, sample: AttitudeSample) -> bool:
        """Insert an attitude sample at its ``t_meas_s``; False when older than the horizon."""
        return self.add(sample.t_meas_s, sample.q_ned_frd, sample.omega_frd)

    def add(self, t_s: float, q_ned_frd: ArrayLike, omega_frd: ArrayLike) -> bool:
        """Insert the attitude ``q_ned_frd`` (wxyz) and body rate at ``t_s``."""
        t = float(t_s)
        if self._t and t < self._t[-1] - self.horizon_s:
            self.rejected += 1
            return False
        node = _Node(t, quat_to_rot(q_ned_frd), np.array(omega_frd, dtype=float))
        i = bisect.bisect_left(self._t, t)
        if i < len(self._t) and self._t[i] == t:
            self._nodes[i] = node
        else:
            self._t.insert(i, t)
            self._nodes.insert(i, node)
        self._prune()
        return True

    def add_gyro(self, sample: ImuSample) -> None:
        """Keep the IMU gyro reading (``gyro_frd`` at ``t_meas_s``) for :meth:`gyro_frd`."""
        t = float(sample.t_meas_s)
        i = bisect.bisect_left(self._gyro_t, t)
        if i < len(self._gyro_t) and self._gyro_t[i] == t:
            self._gyro[i] = sample.gyro_frd
        else:
            self._gyro_t.insert(i, t)
            self._gyro.insert(i, sample.gyro_frd)
        cut = bisect.bisect_left(self._gyro_t, self._gyro_t[-1] - self.horizon_s)
        if cut:
            del self._gyro_t[:cut], self._gyro[:cut]

    def _prune(self) -> None:
        cut = bisect.bisect_left(self._t, self._t[-1] - self.horizon_s)
        if cut > 0:
            del self._t[:cut], self._nodes[:cut]

    # --- queries --------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._t)

    @property
    def t_first_s(self) -> float | None:
        return self._t[0] if self._t else None

    @property
    def t_last_s(self) -> float | None:
        return self._t[-1] if self._t else None

    def _locate(self, t: float) -> tuple[int, float] | None:
        """(k, s): segment index and fraction, s > 1 meaning extrapolation past the last node."""
        ts = self._t
        if not ts or t < ts[0]:
            return None
        if t >= ts[-1]:
            if t - ts[-1] > self.max_extrapolation_s:
                return None
            return len(ts) - 1, t - ts[-1]
        k = bisect.bisect_right(ts, t) - 1
        h = ts[k + 1] - ts[k]
        if h > self.max_gap_s:
            return None
        return k, (t - ts[k]) / h

    def _segment(self, k: int, s: float) -> tuple[Arr, Arr]:
        """(phi, phi') of segment k at fraction s, in the tangent space at R_k (phi' per unit s)."""
        a, b = self._nodes[k], self._nodes[k + 1]
        h = b.t_s - a.t_s
        delta = so3_log(a.R_ned_frd.T @ b.R_ned_frd)
        if self.method == "slerp":
            return s * delta, delta
        m0 = a.omega_frd * h
        m1 = so3_right_jacobian_inv(delta) @ b.omega_frd * h
        s2, s3 = s * s, s * s * s
        phi = (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * delta + (s3 - s2) * m1
        dphi = (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * delta + (3 * s2 - 2 * s) * m1
        return phi, dphi

    def R_ned_frd(self, t_s: float) -> Arr | None:
        """Attitude matrix at ``t_s`` (maps FRD vectors to NED), or None outside the coverage."""
        loc = self._locate(float(t_s))
        if loc is None:
            return None
        k, s = loc
        if k == len(self._nodes) - 1:  # at or after the newest sample: constant-rate extrapolation
            node = self._nodes[k]
            return node.R_ned_frd @ so3_exp(node.omega_frd * s)
        phi, _ = self._segment(k, s)
        return self._nodes[k].R_ned_frd @ so3_exp(phi)

    def q_ned_frd(self, t_s: float) -> Arr | None:
        R = self.R_ned_frd(t_s)
        return None if R is None else rot_to_quat(R)

    def omega_frd(self, t_s: float) -> Arr | None:
        """Body rate (rad/s) of the interpolated attitude curve at ``t_s``."""
        loc = self._locate(float(t_s))
        if loc is None:
            return None
        k, s = loc
        if k == len(self._nodes) - 1:
            return self._nodes[k].omega_frd.copy()
        phi, dphi = self._segment(k, s)
        h = self._t[k + 1] - self._t[k]
        return so3_right_jacobian(phi) @ dphi / h

    def relative_rotation(self, t0_s: float, t1_s: float) -> Arr | None:
        """``R_b0_b1`` = R(t0)ᵀ R(t1): maps body vectors at t1 into the body frame at t0."""
        R0 = self.R_ned_frd(t0_s)
        R1 = self.R_ned_frd(t1_s)
        if R0 is None or R1 is None:
            return None
        return R0.T @ R1

    def pair(self, t0_s: float, t1_s: float, *, fused: bool = False,
             gyro_sigma_rad_s: float = 0.003,
             attitude_walk_rad_rthz: float = 1e-4) -> tuple[Arr, Arr] | None:
        """The attitudes at two frame captures ``t0_s < t1_s`` (None outside the coverage).

        ``fused=False``: :meth:`R_ned_frd` at each. ``fused=True``: both from one fit of every
        attitude and gyro sample around them (:func:`groundstation.core.attitude_fit
        .fit_rotation_curve`, weighted by the gyro's white noise and the attitude's random walk);
        more than half a sample period past the newest sample, the Hermite curve's constant-rate
        extrapolation instead.
        """
        loc0, loc1 = self._locate(float(t0_s)), self._locate(float(t1_s))
        if loc0 is None or loc1 is None:
            return None
        if not fused:
            R0, R1 = self.R_ned_frd(t0_s), self.R_ned_frd(t1_s)
            assert R0 is not None and R1 is not None
            return R0, R1
        k0, k1 = loc0[0], loc1[0]
        ts = self._t
        lo, hi = k0, min(k1 + 1, len(ts) - 1)
        if lo > 0 and ts[lo] - ts[lo - 1] <= self.max_gap_s:
            lo -= 1
        if hi + 1 < len(ts) and ts[hi + 1] - ts[hi] <= self.max_gap_s:
            hi += 1
        # beyond the newest sample only briefly: the polynomial is no model to extrapolate far
        if hi - lo < 1 or t1_s > ts[hi] + 0.5 * (ts[hi] - ts[lo]) / (hi - lo):
            return self.pair(t0_s, t1_s)
        nodes = self._nodes[lo:hi + 1]
        g0 = bisect.bisect_left(self._gyro_t, ts[lo])
        g1 = bisect.bisect_right(self._gyro_t, ts[hi])
        curve = fit_rotation_curve(
            ts[lo:hi + 1], [n.R_ned_frd for n in nodes], [n.omega_frd for n in nodes], k0 - lo,
            self._gyro_t[g0:g1], self._gyro[g0:g1], gyro_sigma_rad_s=gyro_sigma_rad_s,
            attitude_walk_rad_rthz=attitude_walk_rad_rthz,
            inner=(k0 - lo, min(k1 + 1, len(ts) - 1) - lo))
        return curve.R_ned_frd(float(t0_s)), curve.R_ned_frd(float(t1_s))

    def gyro_frd(self, t_s: float) -> Arr | None:
        """IMU gyro reading linearly interpolated at ``t_s`` (None outside the gyro samples)."""
        ts = self._gyro_t
        t = float(t_s)
        if not ts or t < ts[0] or t > ts[-1]:
            return None
        k = bisect.bisect_right(ts, t) - 1
        if k >= len(ts) - 1:
            return self._gyro[-1].copy()
        s = (t - ts[k]) / (ts[k + 1] - ts[k])
        return (1.0 - s) * self._gyro[k] + s * self._gyro[k + 1]
