"""Translational flow estimators on flow fields generated from eq. (7)."""

import numpy as np
import pytest

from groundstation.core.flow import (
    derotate,
    derotate_discrete,
    fit_plane_normal,
    fit_translational_flow,
    sphere_flow,
    window_flow_eq10,
)
from groundstation.core.frames import (
    euler_to_rot,
    frame_from_normal_and_heading,
    rot_z_to,
    so3_exp,
    spherical_direction,
)
from groundstation.core.window import cap_points

TH0 = np.radians(20)


def _random_case(rng):
    alpha = rng.uniform(0, np.radians(30))
    eta_ned = spherical_direction(alpha, rng.uniform(-np.pi, np.pi))
    R = euler_to_rot(*rng.uniform(-0.4, 0.4, 2), rng.uniform(-np.pi, np.pi))
    v_ned = rng.uniform(-1.5, 1.5, 3)
    omega = rng.uniform(-2.0, 2.0, 3)
    d = rng.uniform(0.3, 20.0)
    return eta_ned, R, v_ned, omega, d


def _window(eta_ned, R, n=384, rng=None):
    """Cap points around the true normal seen in the body frame; window frame R_t with that axis."""
    eta_b = R.T @ eta_ned
    p = cap_points(n, TH0, eta_b, rng)
    Rt = frame_from_normal_and_heading(eta_ned, [1.0, 0.0, 0.0])
    return p, eta_b, Rt


def test_both_estimators_exact_without_noise():
    rng = np.random.default_rng(7)
    for _ in range(200):
        eta_ned, R, v_ned, omega, d = _random_case(rng)
        p, eta_b, Rt = _window(eta_ned, R)
        f = sphere_flow(p, omega, R.T @ v_ned, eta_b, d)
        w_true = v_ned / d
        w10 = window_flow_eq10(p, f, omega, eta_b, R, Rt, TH0)
        assert np.allclose(w10, w_true, rtol=0, atol=1e-9 * max(1.0, np.linalg.norm(w_true)))
        fit = fit_translational_flow(p, derotate(p, f, omega), eta_b)
        assert np.allclose(R @ fit.x, w_true, rtol=0, atol=1e-9 * max(1.0, np.linalg.norm(w_true)))
        nfit = fit_plane_normal(p, derotate(p, f, omega), R.T @ v_ned)
        if np.linalg.norm(np.cross(R.T @ v_ned, eta_b)) > 0.2:
            assert np.allclose(nfit.x, eta_b / d, atol=1e-9 / d)


def test_closed_form_moments_converge_on_a_full_window():
    rng = np.random.default_rng(8)
    eta_ned, R, v_ned, omega, d = _random_case(rng)
    p, eta_b, Rt = _window(eta_ned, R, n=20000)
    f = sphere_flow(p, np.zeros(3), R.T @ v_ned, eta_b, d)
    w = window_flow_eq10(p, f, np.zeros(3), eta_b, R, Rt, TH0, moments="closed")
    assert np.allclose(w, v_ned / d, atol=2e-4 * np.linalg.norm(v_ned / d))


def test_discrete_moments_remove_the_quadrature_error_of_derotation():
    """With the closed-form mu, the de-rotation mu Omega x eta does not cancel the sampled rotational
    flow exactly; at 384 points and ~2 rad/s this costs several per cent. The discrete moments don't."""
    rng = np.random.default_rng(8)
    eta_ned, R, v_ned, omega, d = _random_case(rng)
    p, eta_b, Rt = _window(eta_ned, R, n=384)
    f = sphere_flow(p, omega, R.T @ v_ned, eta_b, d)
    w_true = v_ned / d
    closed = window_flow_eq10(p, f, omega, eta_b, R, Rt, TH0, moments="closed")
    discrete = window_flow_eq10(p, f, omega, eta_b, R, Rt, TH0, moments="discrete")
    assert np.linalg.norm(closed - w_true) > 0.01 * np.linalg.norm(w_true)
    assert np.linalg.norm(discrete - w_true) < 1e-9 * np.linalg.norm(w_true)


def _noisy_trials(n_trials, sigma_rad_s, estimator):
    rng = np.random.default_rng(2009)
    errs = []
    eta_ned = np.array([0.0, 0.0, 1.0])
    R = euler_to_rot(0.05, -0.08, 0.3)
    d = 2.0
    v_ned = np.array([0.5, 0.1, 0.2])
    omega = np.array([0.3, -0.2, 0.1])
    p, eta_b, Rt = _window(eta_ned, R)
    f0 = sphere_flow(p, omega, R.T @ v_ned, eta_b, d)
    for _ in range(n_trials):
        noise = rng.normal(0, sigma_rad_s, p.shape)
        noise -= p * np.sum(noise * p, axis=1, keepdims=True)  # tangent noise
        errs.append(estimator(p, f0 + noise, omega, eta_b, R, Rt) - v_ned / d)
    return np.mean(errs, axis=0), np.std(errs, axis=0), v_ned / d


@pytest.mark.parametrize("name", ["eq10", "lsq"])
def test_no_bias_over_1000_noisy_trials(name):
    def eq10(p, f, om, eta_b, R, Rt):
        return window_flow_eq10(p, f, om, eta_b, R, Rt, TH0)

    def lsq(p, f, om, eta_b, R, Rt):
        return R @ fit_translational_flow(p, derotate(p, f, om), eta_b).x

    mean_err, std_err, w_true = _noisy_trials(1000, 0.02, eq10 if name == "eq10" else lsq)
    # relative bias per axis against the magnitude of w, < 0.2 %
    assert np.all(np.abs(mean_err) < 0.002 * np.linalg.norm(w_true)), (mean_err, std_err)
    assert np.all(std_err > 0)  # the trials really were noisy


def naive_mean_flow(p, pdot_trans):
    """The plain unweighted mean of the de-rotated flow, read with the small-angle planar model:
    forward flow = −v_x/d everywhere, radial flow = theta v_z/d (slope through the origin)."""
    m = pdot_trans.mean(0)
    r = np.linalg.norm(p[:, :2], axis=1)
    theta = np.arcsin(np.clip(r, 0, 1))
    radial = np.sum(pdot_trans[:, :2] * p[:, :2], axis=1) / np.maximum(r, 1e-12)
    wz = np.sum(radial * theta) / np.sum(theta * theta)
    return np.array([-m[0], -m[1], wz])


def test_naive_mean_is_biased_and_ours_is_not():
    """Over a θ0 = 20° cap on a plane the naive mean reads low; both estimators read exact."""
    eta = np.array([0.0, 0.0, 1.0])
    p = cap_points(4096, TH0, eta)
    d = 3.0
    for V, axis in [(np.array([0.6, 0, 0]), 0), (np.array([0, 0, 0.6]), 2)]:
        f = sphere_flow(p, np.zeros(3), V, eta, d)
        naive = naive_mean_flow(p, f)[axis] / (V[axis] / d)
        ours = fit_translational_flow(p, f, eta).x[axis] / (V[axis] / d)
        eq10 = window_flow_eq10(p, f, np.zeros(3), eta, np.eye(3), np.eye(3), TH0)[axis] / (V[axis] / d)
        assert naive < 0.95  # at least 5 % low (measured: 5.8 % forward, 9.1 % divergent)
        assert abs(ours - 1) < 1e-9 and abs(eq10 - 1) < 1e-9


def test_partial_window_stays_unbiased():
    rng = np.random.default_rng(11)
    eta_ned, R, v_ned, omega, d = _random_case(rng)
    p, eta_b, Rt = _window(eta_ned, R)
    keep = p @ rot_z_to(eta_b)[:, 0] < 0.1  # cut away a side of the window (image border)
    f = sphere_flow(p, omega, R.T @ v_ned, eta_b, d)
    fit = fit_translational_flow(p[keep], derotate(p[keep], f[keep], omega), eta_b)
    assert keep.mean() < 0.8
    assert np.allclose(R @ fit.x, v_ned / d, atol=1e-9)
    w10 = window_flow_eq10(p[keep], f[keep], omega, eta_b, R, Rt, TH0)  # discrete moments
    assert np.allclose(w10, v_ned / d, atol=1e-9)


def test_robust_fit_rejects_outliers():
    rng = np.random.default_rng(5)
    eta_ned, R, v_ned, omega, d = _random_case(rng)
    p, eta_b, _ = _window(eta_ned, R)
    f = derotate(p, sphere_flow(p, omega, R.T @ v_ned, eta_b, d), omega)
    f = f + 1e-3 * rng.normal(size=f.shape)
    bad = rng.random(len(p)) < 0.1
    f[bad] += rng.normal(0, 0.5, (bad.sum(), 3))
    robust = fit_translational_flow(p, f, eta_b)
    plain = fit_translational_flow(p, f, eta_b, robust=False)
    w = R.T @ v_ned / d
    assert np.linalg.norm(robust.x - w) < 0.3 * np.linalg.norm(plain.x - w)
    assert robust.n_used < len(p) and not robust.inliers[bad].all()


def test_discrete_derotation_of_two_frames():
    """Two exact views of a plane: the relative-rotation de-rotation is accurate at 200°/s."""
    d0, dt = 2.0, 0.04
    eta_ned = np.array([0.0, 0.0, 1.0])
    v_ned = np.array([0.5, 0.0, 0.1])
    omega = np.radians([200.0, -50.0, 30.0])
    R0 = euler_to_rot(0.1, -0.05, 0.2)
    R1 = R0 @ so3_exp(omega * dt)
    # world points on the plane z = d0 below the origin, seen in both frames
    p0 = cap_points(384, TH0, R0.T @ eta_ned)
    X = (R0 @ p0.T).T * (d0 / (R0 @ p0.T).T @ eta_ned)[:, None]
    c1 = v_ned * dt
    P1 = ((X - c1) @ R1)
    p1 = P1 / np.linalg.norm(P1, axis=1, keepdims=True)
    pm, fm, Rm = derotate_discrete(p0, p1, R0, R1, dt)
    # the mid-time position: d at mid = d0 - <eta, v> dt/2
    d_mid = d0 - eta_ned @ v_ned * dt / 2
    fit = fit_translational_flow(pm, fm, Rm.T @ eta_ned)
    w_est = Rm @ fit.x
    err_discrete = np.linalg.norm(w_est - v_ned / d_mid) / np.linalg.norm(v_ned / d_mid)
    # first-order de-rotation (Omega x p with the flow as a finite difference) for comparison
    fo = (p1 @ (R0.T @ R1).T - p0) / dt  # rotation removed... but first-order below
    naive = (p1 - p0) / dt + np.cross(omega, p0)
    fit_fo = fit_translational_flow(p0, naive, R0.T @ eta_ned)
    err_fo = np.linalg.norm(R0 @ fit_fo.x - v_ned / d_mid) / np.linalg.norm(v_ned / d_mid)
    assert err_discrete < 0.005
    assert err_fo > 5 * err_discrete
    assert np.isfinite(fo).all()


def test_eq10_weighted_fit_reads_the_tilted_flow_of_eq_18():
    """With the window axis off the true normal, the fit gives Λ⁻¹Λ̂ R̂tᵀ v/d (eq. 18-19), like the
    eq. (10) average: the stability analysis of §V-A applies to the fitted flow as is."""
    from groundstation.core.window import window_gain_matrix

    alpha = np.radians(14)
    eta_true = spherical_direction(alpha, 0.0)
    eta_hat = np.array([0.0, 0.0, 1.0])  # R̂t = I3
    p = cap_points(4096, TH0, eta_hat)
    v = np.array([0.3, 0.0, -0.05])
    d = 1.2
    f = sphere_flow(p, np.zeros(3), v, eta_true, d)
    fit = fit_translational_flow(p, f, eta_hat)
    expected = window_gain_matrix(TH0, eta_true) @ v / d
    assert np.allclose(fit.x, expected, rtol=2e-3, atol=1e-5)
    eq10 = window_flow_eq10(p, f, np.zeros(3), eta_hat, np.eye(3), np.eye(3), TH0)
    plain = fit_translational_flow(p, f, eta_hat, robust=False)
    assert np.allclose(plain.x, eq10, atol=1e-12)  # identical normal equations
    assert np.allclose(fit.x, eq10, rtol=1e-3, atol=1e-5)  # robust weights on the model mismatch: tiny shift
