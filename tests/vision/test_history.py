"""Attitude history: interpolation on SO(3) against the exact attitude of a known motion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.core.frames import so3_exp, so3_log
from groundstation.core.history import (
    AttitudeHistory,
    so3_right_jacobian,
    so3_right_jacobian_inv,
)
from groundstation.core.types import AttitudeSample, ImuSample
from tests.vision.scenes import Motion

MOTION = Motion(np.zeros(3), np.zeros(3), amp_rad=(0.3, 0.2, 0.5), freq_hz=(0.9, 0.6, 0.4))


def _angle(Ra, Rb):
    return float(np.linalg.norm(so3_log(Ra.T @ Rb)))


@given(st.lists(st.floats(-2.5, 2.5), min_size=3, max_size=3))
@settings(max_examples=50, deadline=None)
def test_right_jacobian_inverse(v):
    phi = np.array(v)
    assert np.allclose(so3_right_jacobian(phi) @ so3_right_jacobian_inv(phi), np.eye(3), atol=1e-9)
    # J_r maps a perturbation of phi to the body-frame rotation it causes
    d = np.array([1e-6, -2e-6, 1.5e-6])
    lhs = so3_log(so3_exp(phi).T @ so3_exp(phi + d))
    assert np.allclose(lhs, so3_right_jacobian(phi) @ d, atol=1e-10)


def test_constant_rate_is_exact_and_rates_are_consistent():
    omega = np.array([0.5, -1.2, 3.49])  # 200 deg/s about z plus roll/pitch rates
    h = AttitudeHistory()
    R0 = np.eye(3)
    for t in np.arange(0.0, 2.0, 1 / 15):
        R = R0 @ so3_exp(omega * t)
        from groundstation.core.frames import rot_to_quat

        h.add(t, rot_to_quat(R), omega)
    for t in np.linspace(0.1, 1.8, 37):
        assert _angle(h.R_ned_frd(t), so3_exp(omega * t)) < 1e-9
        assert np.allclose(h.omega_frd(t), omega, atol=1e-8)
    Rrel = h.relative_rotation(0.5, 0.54)
    assert _angle(Rrel, so3_exp(omega * 0.04)) < 1e-9


def test_hermite_beats_slerp_on_a_varying_rate():
    herm = MOTION.history(0.0, 6.0, rate_hz=15.0)
    slerp = MOTION.history(0.0, 6.0, rate_hz=15.0, method="slerp")
    e_h, e_s = [], []
    for t in np.linspace(0.5, 5.5, 200):
        R = MOTION.R(t)
        e_h.append(_angle(herm.R_ned_frd(t), R))
        e_s.append(_angle(slerp.R_ned_frd(t), R))
    assert np.max(e_h) < 2e-4  # rad
    assert np.max(e_h) < 0.1 * np.max(e_s)


def test_out_of_order_insert_gap_extrapolation_and_horizon():
    h = AttitudeHistory(horizon_s=1.0, max_gap_s=0.3, max_extrapolation_s=0.1)
    ts = np.arange(0.0, 1.0, 1 / 15)
    for t in ts[::-1]:  # newest first
        h.add_attitude(MOTION.attitude(float(t)))
    assert len(h) == len(ts)
    assert _angle(h.R_ned_frd(0.5), MOTION.R(0.5)) < 1e-3
    assert h.R_ned_frd(-0.01) is None  # before the first sample
    assert h.R_ned_frd(ts[-1] + 0.05) is not None  # extrapolated at the last rate
    assert h.R_ned_frd(ts[-1] + 0.2) is None
    # a gap longer than max_gap_s is not interpolated
    h.add_attitude(MOTION.attitude(1.5))
    assert h.R_ned_frd(1.2) is None
    # the horizon drops old samples and refuses older ones
    assert h.t_first_s >= 0.5 - 1e-9
    assert not h.add_attitude(MOTION.attitude(0.1))
    assert h.rejected == 1
    # a sample at an existing time replaces it
    n = len(h)
    h.add_attitude(MOTION.attitude(1.5))
    assert len(h) == n


def test_gyro_interpolation():
    h = AttitudeHistory()
    for t in (0.0, 0.1, 0.2):
        h.add_gyro(ImuSample(t, t, np.array([t, 2 * t, -t]), np.zeros(3)))
    assert np.allclose(h.gyro_frd(0.15), [0.15, 0.3, -0.15])
    assert h.gyro_frd(0.3) is None


@pytest.mark.parametrize("bad", [dict(horizon_s=0.0), dict(max_gap_s=-1.0), dict(method="cubic")])
def test_bad_parameters_are_rejected(bad):
    with pytest.raises(ValueError):
        AttitudeHistory(**bad)


def test_samples_reject_non_unit_quaternions():
    with pytest.raises(ValueError):
        AttitudeSample(0.0, 0.0, np.array([1.0, 0.1, 0.0, 0.0]), np.zeros(3))
