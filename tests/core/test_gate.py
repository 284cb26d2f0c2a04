"""The output gate (core/gate.py): what passes is unchanged, what does not becomes the safe hold, and
whatever goes in, what comes out is a finite unit quaternion within the tilt limit and a thrust within
the range (property tests, including values AttitudeCommand itself would reject)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.core.control import ControlLimits, attitude_from_thrust_vector, limit_thrust_vector
from groundstation.core.frames import euler_to_quat
from groundstation.core.gate import (
    gate_command,
    gate_target,
    gate_throttle,
    safe_hold,
    tilt_rad,
    yaw_rad_of,
)
from groundstation.core.types import AttitudeCommand

LIMITS = ControlLimits(math.radians(25.0), 0.83, 15.0)
HOVER_N = 8.34


def forged(q: object, thrust_n: object) -> AttitudeCommand:
    """An AttitudeCommand holding values its constructor would refuse (reached by other means)."""
    cmd = AttitudeCommand(0.0, np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    object.__setattr__(cmd, "q_ned_frd", q)
    object.__setattr__(cmd, "thrust_n", thrust_n)
    return cmd


def assert_safe(q: np.ndarray, thrust_n: float, limits: ControlLimits = LIMITS) -> None:
    q = np.asarray(q, dtype=float)
    assert q.shape == (4,) and np.all(np.isfinite(q))
    assert abs(float(np.linalg.norm(q)) - 1.0) < 1e-9
    assert tilt_rad(q) <= limits.tilt_max_rad + 1e-9
    assert math.isfinite(thrust_n) and limits.thrust_min_n <= thrust_n <= limits.thrust_max_n


def test_the_issue_cases_become_the_safe_hold():
    yaw = math.radians(40.0)
    hold = safe_hold(LIMITS, HOVER_N, yaw)
    cases = {
        "zero quaternion": (np.zeros(4), HOVER_N, "q_norm"),
        "NaN quaternion": (np.full(4, np.nan), HOVER_N, "q_nonfinite"),
        "inverted": (euler_to_quat(math.pi, 0.0, yaw), HOVER_N, "tilt"),
        "1e9 N": (euler_to_quat(0.0, 0.0, yaw), 1e9, "thrust_range"),
        "negative thrust": (euler_to_quat(0.0, 0.0, yaw), -1.0, "thrust_range"),
        "inf thrust": (euler_to_quat(0.0, 0.0, yaw), math.inf, "thrust_nonfinite"),
        "30 deg tilt": (euler_to_quat(math.radians(30.0), 0.0, yaw), HOVER_N, "tilt"),
        "wrong shape": (np.ones(3), HOVER_N, "q_shape"),
        "not a number": ("level", "hover", "q_shape"),
    }
    for name, (q, thrust, why) in cases.items():
        g = gate_command(forged(q, thrust), LIMITS, HOVER_N, yaw)
        assert why in g.violations, name
        assert not g.ok
        np.testing.assert_allclose(g.q_ned_frd, hold.q_ned_frd, atol=1e-12, err_msg=name)
        assert g.thrust_n == HOVER_N
        assert yaw_rad_of(g.q_ned_frd) == np.float64(yaw) or abs(yaw_rad_of(g.q_ned_frd) - yaw) < 1e-12


def test_safe_hold_is_level_at_hover_thrust_clipped_into_the_range():
    g = safe_hold(LIMITS, HOVER_N, None)
    np.testing.assert_allclose(g.q_ned_frd, [1.0, 0.0, 0.0, 0.0])
    assert g.thrust_n == HOVER_N and g.ok
    assert safe_hold(LIMITS, 100.0, 0.3).thrust_n == LIMITS.thrust_max_n
    assert safe_hold(LIMITS, math.nan, math.nan).thrust_n == LIMITS.thrust_min_n


def test_unknown_heading_falls_back_to_the_commands_own_yaw():
    q = euler_to_quat(math.radians(50.0), 0.0, 1.2)  # too much tilt, but a yaw
    g = gate_target(q, HOVER_N, LIMITS, HOVER_N, None)
    assert g.violations == ("tilt",)
    assert abs(yaw_rad_of(g.q_ned_frd) - 1.2) < 1e-12  # type: ignore[operator]
    assert tilt_rad(g.q_ned_frd) < 1e-12


@settings(max_examples=300, deadline=None)
@given(u=st.tuples(*(st.floats(-1e6, 1e6) for _ in range(3))), yaw=st.floats(-math.pi, math.pi))
def test_what_the_law_sends_passes_unchanged(u, yaw):
    v, _ = limit_thrust_vector(np.array(u), LIMITS)
    if float(np.linalg.norm(v)) == 0.0:
        return
    q, T = attitude_from_thrust_vector(v, yaw)
    g = gate_target(q, T, LIMITS, HOVER_N)
    assert g.ok, (u, g.violations)
    np.testing.assert_allclose(g.q_ned_frd, q, atol=1e-12)
    assert g.thrust_n == T


anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 1e9, -1e9]),
)


@settings(max_examples=600, deadline=None)
@given(q=st.one_of(st.lists(anything, min_size=4, max_size=4), st.lists(anything, max_size=6)),
       thrust=st.one_of(anything, st.floats(-100.0, 100.0)),
       heading=st.one_of(st.none(), anything))
def test_nothing_invalid_comes_out(q, thrust, heading):
    g = gate_command(forged(np.array(q, dtype=float), thrust), LIMITS, HOVER_N, heading)
    assert_safe(g.q_ned_frd, g.thrust_n)
    if g.violations:
        assert tilt_rad(g.q_ned_frd) < 1e-12 and g.thrust_n == HOVER_N


def test_throttle_gate():
    assert gate_throttle(0.4, 0.39) == (0.4, ())
    assert gate_throttle(1.7, 0.39) == (1.0, ())  # the thrust range may exceed full throttle
    for bad in (math.nan, math.inf, -math.inf, -0.1):
        thr, why = gate_throttle(bad, 0.39)
        assert why == ("throttle",) and thr == 0.39
