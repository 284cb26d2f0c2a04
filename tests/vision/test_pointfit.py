"""The front-end's fast fits agree with the core's reference implementations (core.flow)."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.flow import (
    derotate,
    fit_plane_normal,
    fit_translational_flow,
    sphere_flow,
    window_flow_eq10,
)
from groundstation.core.frames import (
    euler_to_rot,
    frame_from_normal_and_heading,
    spherical_direction,
)
from groundstation.core.measurement import FlowEstimator
from groundstation.core.pointfit import (
    fit_plane_normal_fast,
    fit_translational_flow_fast,
    window_gains,
)
from groundstation.core.window import cap_points, window_gain_matrix

TH0 = np.radians(20.0)


def _case(seed, outliers=0.0):
    rng = np.random.default_rng(seed)
    eta_ned = spherical_direction(rng.uniform(0, 0.4), rng.uniform(-np.pi, np.pi))
    R = euler_to_rot(*rng.uniform(-0.3, 0.3, 3))
    eta_b = R.T @ eta_ned
    P = cap_points(300, TH0, R.T @ np.array([0, 0, 1.0]), rng)
    V = R.T @ rng.uniform(-1, 1, 3)
    om = rng.uniform(-1, 1, 3)
    d = rng.uniform(0.5, 8)
    F = derotate(P, sphere_flow(P, om, V, eta_b, d), om)
    noise = rng.normal(0, 0.01, F.shape)
    F = F + noise - P * np.sum(noise * P, axis=1, keepdims=True)
    k = int(outliers * len(P))
    F[:k] += rng.normal(0, 0.3, (k, 3))
    return P, F, eta_b, V, d, R, eta_ned


@pytest.mark.parametrize("seed, outliers", [(1, 0.0), (2, 0.1), (3, 0.3)])
def test_fast_fits_equal_the_core_fits(seed, outliers):
    P, F, eta_b, V, d, _, _ = _case(seed, outliers)
    for it, weighting in ((1, "eq10"), (3, "uniform"), (6, "eq10"), (6, "uniform")):
        a = fit_translational_flow(P, F, eta_b, iterations=it, weighting=weighting)
        b = fit_translational_flow_fast(P, F, eta_b, iterations=it, weighting=weighting)
        assert np.allclose(a.x, b.x, rtol=0, atol=1e-10)
        assert np.allclose(a.cov, b.cov, rtol=1e-8, atol=1e-14)
        assert np.array_equal(a.inliers, b.inliers) and a.n_used == b.n_used
        assert a.residual_rms == pytest.approx(b.residual_rms, rel=1e-9)
        a = fit_plane_normal(P, F, V, iterations=it)
        b = fit_plane_normal_fast(P, F, V, iterations=it)
        assert np.allclose(a.x, b.x, rtol=0, atol=1e-9)
        assert np.array_equal(a.inliers, b.inliers)


def test_gain_tensor_definition_and_limits():
    P, _, _, V, d, R, eta_ned = _case(4)
    axis_b = R.T @ np.array([0.0, 0.0, 1.0])
    eta_b = R.T @ eta_ned
    for est, weighting in ((FlowEstimator.LSQ, "eq10"), (FlowEstimator.LSQ, "uniform"),
                           (FlowEstimator.EQ10, "eq10")):
        G, _ = window_gains(P, axis_b, est, weighting)
        # centred on the true normal: the identity (w = V/d exactly)
        assert np.allclose(np.einsum("j,jab->ab", axis_b, G), np.eye(3), atol=1e-12)
        # off the normal: the estimator applied to the exact flow of that plane
        F = derotate(P, sphere_flow(P, np.zeros(3), V, eta_b, d), np.zeros(3))
        x_model = np.einsum("j,jab->ab", eta_b, G) @ V / d
        if est is FlowEstimator.LSQ:
            x_fit = fit_translational_flow(P, F, axis_b, robust=False, weighting=weighting).x
        else:
            Rt = frame_from_normal_and_heading(np.array([0, 0, 1.0]), [1, 0, 0])
            x_fit = R.T @ window_flow_eq10(P, F, np.zeros(3), axis_b, R, Rt, TH0)
        assert np.allclose(x_model, x_fit, atol=1e-10)


def test_eq10_gain_approaches_the_appendix_on_a_dense_cap():
    """With many uniform points the EQ10 gain tends to the paper's Λ⁻¹Λ̂ (eq. 19)."""
    P = cap_points(20000, TH0, [0.0, 0.0, 1.0])
    G, _ = window_gains(P, np.array([0.0, 0.0, 1.0]), FlowEstimator.EQ10)
    n = spherical_direction(np.radians(14.0), 0.3)
    assert np.allclose(np.einsum("j,jab->ab", n, G), window_gain_matrix(TH0, n), atol=2e-3)
