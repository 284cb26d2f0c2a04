"""Window constants against the paper's reference values and against numerical integration."""

import numpy as np
import pytest

from groundstation.core.frames import rot_appendix, spherical_direction
from groundstation.core.window import (
    cap_area,
    cap_points,
    cap_points_local,
    lambda_hat_abc,
    window_gain_matrix,
    window_Lambda,
    window_lambda,
    window_Lambda_hat,
    window_mu,
)


def _cap_quadrature(theta0, n_theta=48, n_phi=96):
    """Gauss-Legendre in theta x uniform in phi: numerical integration over the cap."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th = 0.5 * theta0 * (x + 1.0)
    wt = 0.5 * theta0 * w * np.sin(th)
    ph = 2 * np.pi * np.arange(n_phi) / n_phi
    T, PH = np.meshgrid(th, ph, indexing="ij")
    W = np.repeat(wt[:, None], n_phi, axis=1) * (2 * np.pi / n_phi)
    q = np.stack([np.sin(T) * np.cos(PH), np.sin(T) * np.sin(PH), np.cos(T)], axis=-1).reshape(-1, 3)
    return q, W.ravel()


def test_reference_values_20_deg():
    th = np.radians(20)
    assert window_mu(th) == pytest.approx(0.3675, abs=5e-5)
    assert np.allclose(np.diag(window_Lambda(th)), [0.3567, 0.3567, 0.0215], atol=5e-5)
    assert np.allclose(window_Lambda(th), np.diag(np.diag(window_Lambda(th))))


def test_reference_values_hemisphere():
    th = np.radians(90)
    assert window_mu(th) == pytest.approx(np.pi)
    assert np.allclose(window_Lambda(th), np.pi / 4 * np.diag([3, 3, 2]))


@pytest.mark.parametrize("theta0_deg", [5, 20, 45, 80, 90])
def test_mu_and_Lambda_are_the_cap_integrals(theta0_deg):
    th = np.radians(theta0_deg)
    q, w = _cap_quadrature(th)
    assert np.isclose(w.sum(), cap_area(th), rtol=1e-12)
    assert np.isclose(np.linalg.norm(w @ q), window_mu(th), rtol=1e-12)
    e3 = np.array([0, 0, 1.0])
    L = np.einsum("i,i,ijk->jk", w, q @ e3, np.eye(3)[None] - q[:, :, None] * q[:, None, :])
    assert np.allclose(L, window_Lambda(th), rtol=1e-10, atol=1e-14)


def test_lambda_hat_formula_against_numerical_integration():
    rng = np.random.default_rng(20090512)
    worst = 0.0
    for _ in range(60):
        th = np.radians(rng.uniform(5, 80))
        alpha, alpha_hat = rng.uniform(-0.6, 0.6, 2)
        beta, beta_hat = rng.uniform(-np.pi, np.pi, 2)
        Rt = rot_appendix(alpha_hat, beta_hat)
        eta_true = spherical_direction(alpha, beta)
        q, w = _cap_quadrature(th)
        n_win = Rt.T @ eta_true
        L_num = np.einsum("i,i,ijk->jk", w, q @ n_win, np.eye(3)[None] - q[:, :, None] * q[:, None, :])
        L_formula = window_Lambda_hat(th, alpha, alpha_hat, beta - beta_hat)
        rel = np.max(np.abs(L_formula - L_num)) / np.max(np.abs(L_num))
        worst = max(worst, rel)
        # (a, b, c) are the true normal in the window frame: (b, c, a) = n_win
        a, b, c = lambda_hat_abc(alpha, alpha_hat, beta - beta_hat)
        assert np.allclose([b, c, a], n_win, atol=1e-12)
    assert worst <= 1e-4, worst


def test_lambda_hat_reduces_to_lambda_and_eq19():
    th = np.radians(20)
    assert np.allclose(window_Lambda_hat(th, 0.3, 0.3, 0.0), window_Lambda(th))
    a_t = np.radians(14)
    M = np.linalg.solve(window_Lambda(th), window_Lambda_hat(th, a_t, 0.0, 0.0))
    lam = window_lambda(th)
    c, s = np.cos(a_t), np.sin(a_t)
    assert np.allclose(M, [[c, 0, -lam * s], [0, c, 0], [-s / 2, 0, c]])
    assert np.allclose(M, window_gain_matrix(th, [s, 0, c]))


@pytest.mark.parametrize("rng", [None, np.random.default_rng(1)], ids=["fibonacci", "random"])
def test_cap_points_uniform_in_area(rng):
    th = np.radians(20)
    n = 20000
    p = cap_points_local(n, th, rng)
    assert np.allclose(np.linalg.norm(p, axis=1), 1.0)
    assert np.all(p[:, 2] >= np.cos(th) - 1e-12)
    # area-uniform: mean of p equals mu/area along e3, cos(theta) is uniform
    tol = 1e-4 if rng is None else 3e-3
    assert np.allclose(p.mean(0), [0, 0, window_mu(th) / cap_area(th)], atol=tol)
    z = np.sort(p[:, 2])
    expect = np.linspace(np.cos(th), 1.0, n)
    assert np.max(np.abs(z - expect)) < (1e-3 if rng is None else 1e-2) * (1 - np.cos(th))


def test_cap_points_around_direction():
    d = spherical_direction(0.4, 1.0)
    p = cap_points(500, np.radians(15), d)
    assert np.all(p @ d >= np.cos(np.radians(15)) - 1e-12)
