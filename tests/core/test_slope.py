"""Slope estimation from two windows (eq. 24-25) and from N windows (least squares)."""

import numpy as np
import pytest

from groundstation.core.frames import rot_appendix, spherical_direction
from groundstation.core.slope import (
    predicted_window_flows,
    slope_n_windows,
    slope_two_windows,
    two_window_matrices,
)
from groundstation.core.window import window_gain_matrix

TH0 = np.radians(20)


def test_eq_24_25_matrices_match_the_general_model():
    a_t = np.radians(9)
    alpha = np.radians(14)
    a1 = alpha - a_t
    a2 = a1 - np.pi / 2
    R1, R2 = rot_appendix(a1, 0.0), rot_appendix(a2, 0.0)
    eta = spherical_direction(alpha, 0.0)
    M1, M2 = two_window_matrices(TH0, a_t)
    assert np.allclose(M1, window_gain_matrix(TH0, R1.T @ eta))
    assert np.allclose(M2, window_gain_matrix(TH0, R2.T @ eta) @ R2.T @ R1)


def test_two_windows_recover_the_slope():
    alpha = np.radians(14)
    a1 = np.radians(5)
    eta = spherical_direction(alpha, 0.0)
    R1, R2 = rot_appendix(a1, 0.0), rot_appendix(a1 - np.pi / 2, 0.0)
    w = np.array([0.3, 0.0, -0.05])
    w1, w2 = predicted_window_flows(eta, w, [R1, R2], TH0)
    fit = slope_two_windows(w1, w2, a1, TH0)
    assert fit.alpha_rad == pytest.approx(alpha, abs=1e-7)
    assert np.allclose(fit.w_ned, w, atol=1e-9)


def test_n_windows_least_squares_recovers_normal_and_flow():
    rng = np.random.default_rng(4)
    for _ in range(20):
        alpha, beta = rng.uniform(0, np.radians(35)), rng.uniform(-np.pi, np.pi)
        eta = spherical_direction(alpha, beta)
        w = rng.uniform(-0.5, 0.5, 3)
        w[:2] += 0.3
        frames = [
            rot_appendix(np.radians(z), np.radians(az)) for z, az in [(0, 0), (25, 0), (25, 90), (25, 200)]
        ]
        obs = predicted_window_flows(eta, w, frames, TH0)
        fit = slope_n_windows(obs, frames, TH0)
        assert np.allclose(fit.eta_ned, eta, atol=1e-6)
        assert np.allclose(fit.w_ned, w, atol=1e-8)
        assert fit.residual < 1e-9


def test_n_windows_needs_two():
    with pytest.raises(ValueError):
        slope_n_windows([np.zeros(3)], [np.eye(3)], TH0)
