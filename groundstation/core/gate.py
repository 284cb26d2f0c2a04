"""The output gate: the last check of every attitude target before a driver encodes it (issue 12 §3).

The control law, the holds and the take-off ramp all go through ``control.limit_thrust_vector``, so a
valid command always passes; the gate is there for what reaches a driver by other means (a bug, a
value mutated after construction, a command built without the limits). It checks what leaves:

- the quaternion (wxyz) is finite and of unit norm (within ``NORM_TOL``), and its tilt, the angle
  between the body z axis and NED down (``arccos(R[2, 2])``), is at most ``limits.tilt_max_rad``;
- the collective thrust is finite and within ``[limits.thrust_min_n, limits.thrust_max_n]``;
- after the driver's newton-to-throttle map, the normalised throttle is finite and not negative
  (above 1 it is clipped to 1: the configured thrust range may exceed full throttle).

A violation replaces the whole target by :func:`safe_hold`: level at the current heading (when known)
at hover thrust; the driver counts it and reports it with the send so that the application raises a
fault and logs it. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.core.control import ControlLimits
from groundstation.core.frames import euler_to_quat
from groundstation.core.types import Arr

NORM_TOL = 1e-3
"""|‖q‖ − 1| allowed before the quaternion counts as not unit (the law's are unit to 1e-12)"""
TILT_TOL_RAD = 1e-6
"""rounding allowed above the tilt limit"""
THRUST_TOL = 1e-9
"""relative rounding allowed outside the thrust range"""


@dataclass(frozen=True, slots=True, eq=False)
class GateResult:
    """What a driver may encode: the target (the one given, or the safe hold) and why it was
    replaced (empty when the target passed)."""

    q_ned_frd: Arr
    """(4,) unit quaternion wxyz, tilt within the limit"""
    thrust_n: float
    """collective thrust, newtons, within the configured range"""
    violations: tuple[str, ...] = ()
    """which checks failed: "q_nonfinite", "q_shape", "q_norm", "tilt", "thrust_nonfinite",
    "thrust_range", "throttle" """

    @property
    def ok(self) -> bool:
        return not self.violations


def _norm(q: Arr) -> float:
    """Euclidean norm of a finite vector without overflow (1e300 components)."""
    m = float(np.max(np.abs(q))) if q.size else 0.0
    return 0.0 if m == 0.0 else m * float(np.sqrt(np.sum((q / m) ** 2)))


def tilt_rad(q_wxyz: Arr | tuple[float, ...]) -> float:
    """Angle between body z and NED down of a unit quaternion: arccos(R[2, 2]), R[2, 2] = 1 − 2(x² + y²)."""
    x, y = float(q_wxyz[1]), float(q_wxyz[2])
    c = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(min(max(c, -1.0), 1.0))


def yaw_rad_of(q_wxyz: object) -> float | None:
    """The ZYX yaw of a quaternion (any norm), None when it has none (non-finite, zero, wrong shape)."""
    try:
        q = np.asarray(q_wxyz, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return None
    n = _norm(q)
    if not 1e-6 < n:
        return None
    w, x, y, z = q / n
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw if math.isfinite(yaw) else None


def safe_hold(limits: ControlLimits, hover_thrust_n: float, heading_rad: float | None) -> GateResult:
    """Level at ``heading_rad`` (0 when unknown) at hover thrust, clipped into the thrust range."""
    yaw = heading_rad if heading_rad is not None and math.isfinite(heading_rad) else 0.0
    hover = hover_thrust_n if math.isfinite(hover_thrust_n) else limits.thrust_min_n
    thrust = min(max(hover, limits.thrust_min_n), limits.thrust_max_n)
    q = euler_to_quat(0.0, 0.0, yaw)
    q.setflags(write=False)
    return GateResult(q, float(thrust))


def _as_quat(q_wxyz: object) -> tuple[float, float, float, float] | None:
    """Four Python floats, None when ``q_wxyz`` is not four numbers (scalar math: the hot path)."""
    try:
        vals = np.asarray(q_wxyz, dtype=float).reshape(-1).tolist()
    except (TypeError, ValueError, OverflowError):
        return None
    if len(vals) != 4:
        return None
    return (vals[0], vals[1], vals[2], vals[3])


def _check(q: tuple[float, float, float, float] | None, thrust_n: object,
           limits: ControlLimits) -> tuple[tuple[str, ...], float]:
    out: list[str] = []
    n = math.nan
    if q is None:
        out.append("q_shape")
    elif not all(math.isfinite(v) for v in q):
        out.append("q_nonfinite")
    else:
        n = math.hypot(*q)  # no overflow for 1e300 components
        if not abs(n - 1.0) <= NORM_TOL:
            out.append("q_norm")
        elif tilt_rad((q[0] / n, q[1] / n, q[2] / n, q[3] / n)) > limits.tilt_max_rad + TILT_TOL_RAD:
            out.append("tilt")
    try:
        t = float(thrust_n)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        t = math.nan
    if not math.isfinite(t):
        out.append("thrust_nonfinite")
    elif not (limits.thrust_min_n * (1.0 - THRUST_TOL) - THRUST_TOL <= t
              <= limits.thrust_max_n * (1.0 + THRUST_TOL)):
        out.append("thrust_range")
    return tuple(out), n


def check_target(q_wxyz: object, thrust_n: object, limits: ControlLimits) -> tuple[str, ...]:
    """The checks of the module docstring on a raw quaternion and thrust; empty when they pass."""
    return _check(_as_quat(q_wxyz), thrust_n, limits)[0]


def gate_target(q_wxyz: object, thrust_n: object, limits: ControlLimits, hover_thrust_n: float,
                heading_rad: float | None = None) -> GateResult:
    """The target to encode for (``q_wxyz``, ``thrust_n``): itself (normalised, clipped into the
    range by rounding) when it passes :func:`check_target`, else :func:`safe_hold` at
    ``heading_rad`` (or, when that is unknown, at the yaw of ``q_wxyz`` if it has one)."""
    q = _as_quat(q_wxyz)
    violations, n = _check(q, thrust_n, limits)
    if violations or q is None:
        heading = heading_rad if heading_rad is not None else yaw_rad_of(q_wxyz)
        hold = safe_hold(limits, hover_thrust_n, heading)
        return GateResult(hold.q_ned_frd, hold.thrust_n, violations)
    qn = np.array(q) / n
    qn.setflags(write=False)
    t = min(max(float(thrust_n), limits.thrust_min_n), limits.thrust_max_n)  # type: ignore[arg-type]
    return GateResult(qn, t)


def gate_command(cmd: object, limits: ControlLimits, hover_thrust_n: float,
                 heading_rad: float | None = None) -> GateResult:
    """:func:`gate_target` on an ``AttitudeCommand`` (or anything with ``q_ned_frd`` and
    ``thrust_n``; missing fields count as violations)."""
    return gate_target(getattr(cmd, "q_ned_frd", None), getattr(cmd, "thrust_n", None), limits,
                       hover_thrust_n, heading_rad)


def gate_throttle(throttle: float, hover_throttle: float) -> tuple[float, tuple[str, ...]]:
    """The normalised throttle to send and its violation: finite and >= 0, else ``hover_throttle``
    and ("throttle",); above 1 it is clipped to 1 (not a violation: the configured thrust range
    may ask for more than full throttle)."""
    if not math.isfinite(throttle) or throttle < 0.0:
        h = hover_throttle if math.isfinite(hover_throttle) else 0.0
        return min(max(h, 0.0), 1.0), ("throttle",)
    return min(throttle, 1.0), ()


def widest_limits(hover_thrust_n: float) -> ControlLimits:
    """The gate's limits before the application sets its own: the widest the configuration
    allows (``control.tilt_max_deg`` <= 60, ``thrust_max_ratio`` <= 4)."""
    return ControlLimits(math.radians(60.0), 0.0, 4.0 * hover_thrust_n)
