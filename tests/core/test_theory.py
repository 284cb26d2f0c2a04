"""Stability theory: gain bounds (23)/(28), closed loop (12) from many initial conditions, eq. (20)-(22)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from groundstation.core.theory import (
    damping_factor_B,
    equilibrium_factor_A,
    gain_region,
    lyapunov,
    lyapunov_rate,
    reduced_dynamics,
    tilted_dynamics,
)
from groundstation.core.window import window_lambda

TH0 = np.radians(20)
M = 0.85


def test_bounds_of_eq_28():
    r = gain_region(TH0, np.radians(14))
    assert r.upper == pytest.approx(2.679, abs=5e-4)
    assert r.lower == pytest.approx(0.0075, abs=5e-5)
    # the paper's 0.0073 comes from the approximation lambda ≈ mu / 4 pi
    approx_lower = (np.pi * np.sin(TH0) ** 2 / (4 * np.pi)) * np.tan(np.radians(14))
    assert approx_lower == pytest.approx(0.0073, abs=5e-5)
    assert r.contains(0.5) and not r.contains(0.005) and not r.contains(3.0)
    assert "lower bound" in r.reason(0.005) and "upper bound" in r.reason(3.0) and r.reason(0.5) is None


def test_A_B_positive_exactly_inside_region():
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = np.radians(rng.uniform(-40, 40))
        kp = rng.uniform(0.1, 10)
        kd = kp * 10 ** rng.uniform(-3, 1)
        inside = gain_region(TH0, a).contains(kd / kp)
        A = equilibrium_factor_A(TH0, a, kp, kd)
        B = damping_factor_B(TH0, a, kp, kd)
        if inside:
            assert A > 0 and B > 0
        if a > 0 and not inside:  # climbing: (23) is exact
            assert A <= 1e-12 or B <= 1e-12


def test_reduced_closed_loop_from_200_initial_conditions():
    rng = np.random.default_rng(12)
    kp, kd, v_star, omega_star = 2.8, 1.4, 0.3, 0.3
    d_star = v_star / omega_star
    worst_final = 0.0
    for _ in range(200):
        d0 = d_star * 10 ** rng.uniform(np.log10(0.05), np.log10(20))
        dd0 = rng.uniform(-3, 3)
        sol = solve_ivp(lambda t, s: reduced_dynamics(s, M, kp, kd, v_star, omega_star), (0, 200),
                        [d0, dd0], method="LSODA", rtol=1e-10, atol=1e-12, dense_output=True)
        t = np.linspace(0, 200, 4001)
        d, dd = sol.sol(t)
        assert np.all(d > 0)
        L = np.array([lyapunov(x, y, M, kp, v_star, d_star) for x, y in zip(d, dd, strict=True)])
        assert np.all(np.diff(L) <= 1e-7 * max(1.0, L[0]))
        worst_final = max(worst_final, abs(d[-1] - d_star) / d_star)
    assert worst_final < 0.01


def test_lyapunov_rate_matches_eq_16():
    s = np.array([0.7, -0.4])
    kp, kd, v, w = 2.0, 1.0, 0.3, 0.3
    ds = reduced_dynamics(s, M, kp, kd, v, w)
    eps = 1e-7
    L0 = lyapunov(s[0], s[1], M, kp, v, v / w)
    L1 = lyapunov(s[0] + eps * ds[0], s[1] + eps * ds[1], M, kp, v, v / w)
    assert (L1 - L0) / eps == pytest.approx(lyapunov_rate(s[0], s[1], kd), rel=1e-5)


def _tilted_final(kp, kd, alpha_t, d0=1.0, t_end=400.0):
    v, w = 0.3, 0.3
    sol = solve_ivp(lambda t, s: tilted_dynamics(s, M, kp, kd, v, w, TH0, alpha_t), (0, t_end),
                    [d0, 0.0], method="LSODA", rtol=1e-10, atol=1e-12,
                    events=lambda t, s: s[0] - 1e-3)
    return sol


def test_unknown_slope_converges_to_A_d_star_inside_region():
    kp = 2.8
    for ratio in (0.05, 0.5, 1.2):
        for alpha_deg in (14.0, -14.0, 25.0):
            a = np.radians(alpha_deg)
            kd = ratio * kp
            assert gain_region(TH0, a).contains(ratio)
            sol = _tilted_final(kp, kd, a)
            A = equilibrium_factor_A(TH0, a, kp, kd)
            assert sol.status == 0  # no collision event
            assert abs(sol.y[0, -1] - A * 1.0) < 0.02 * A


def test_tilted_dynamics_is_eq_20():
    kp, kd, a = 2.8, 1.4, np.radians(14)
    A = equilibrium_factor_A(TH0, a, kp, kd)
    B = damping_factor_B(TH0, a, kp, kd)
    for d, dd in [(0.5, 0.1), (1.2, -0.3), (3.0, 0.0)]:
        lhs = M * tilted_dynamics(np.array([d, dd]), M, kp, kd, 0.3, 0.3, TH0, a)[1]
        rhs = -np.cos(a) * kp * 0.3 * (d - A * 1.0) / d - kd * B * dd / d
        assert lhs == pytest.approx(rhs, rel=1e-12)


def test_below_lower_bound_does_not_converge():
    """kD/kP below lambda tan(alpha~): B < 0, the equilibrium A d* is unstable."""
    kp, a = 2.8, np.radians(14)
    lower = window_lambda(TH0) * np.tan(a)
    kd = 0.3 * lower * kp
    assert damping_factor_B(TH0, a, kp, kd) < 0
    A = equilibrium_factor_A(TH0, a, kp, kd)
    sol = _tilted_final(kp, kd, a, d0=A * 1.02, t_end=600.0)
    d = sol.y[0]
    late = d[sol.t > sol.t[-1] * 0.5]
    # diverging oscillation or a collision: never settles within 2 % of A d*
    assert sol.status == 1 or np.max(np.abs(late - A)) > 0.02 * A
