"""Stability theory of the terrain-following law (paper §IV-V): eq. (12)-(16), (20)-(23).

Sign convention for the window tilt: ``alpha_tilde > 0`` when the true plane normal is tilted
towards the direction of travel, i.e. the terrain rises ahead (climbing a ramp with the window
looking straight down, the paper's experiment with R̂t = I3 on a 25 % slope: alpha_tilde = +14°).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.core.window import window_lambda


@dataclass(frozen=True)
class GainRegion:
    """The open interval of kD/kP allowed by eq. (23)."""

    lower: float
    """lambda |tan alpha_tilde|"""
    upper: float
    """(2/3) |cot alpha_tilde + lambda tan alpha_tilde| (inf for alpha_tilde = 0)"""

    def contains(self, kd_over_kp: float) -> bool:
        return self.lower < kd_over_kp < self.upper

    def reason(self, kd_over_kp: float) -> str | None:
        """Why ``kd_over_kp`` is outside the region, or None when inside."""
        if kd_over_kp <= self.lower:
            return (f"kD/kP = {kd_over_kp:.4g} is at or below the lower bound {self.lower:.4g} of "
                    "eq. (23): the damping B of eq. (22) is not positive")
        if kd_over_kp >= self.upper:
            return (f"kD/kP = {kd_over_kp:.4g} is at or above the upper bound {self.upper:.4g} of "
                    "eq. (23): the equilibrium factor A of eq. (21) is not positive")
        return None


def gain_region(theta0_rad: float, alpha_tilde_rad: float) -> GainRegion:
    """Bounds of eq. (23) on kD/kP for a window of half-angle theta0 tilted by alpha_tilde.

    θ0 = 20°, α̃ = 14° gives (0.0075, 2.679) with the exact lambda (paper eq. 28 prints 0.0073,
    from lambda ≈ mu/4π).
    """
    lam = window_lambda(theta0_rad)
    a = abs(alpha_tilde_rad)
    if a < 1e-12:
        return GainRegion(0.0, float("inf"))
    upper = (2.0 / 3.0) * abs(1.0 / np.tan(a) + lam * np.tan(a))
    lower = lam * abs(np.tan(a))
    return GainRegion(float(lower), float(upper))


def equilibrium_factor_A(theta0_rad: float, alpha_tilde_rad: float, kp: float, kd: float) -> float:
    """A of eq. (21): with the window tilted by alpha_tilde (β̃ = 0) d converges to A d*."""
    lam = window_lambda(theta0_rad)
    a = alpha_tilde_rad
    return float(np.cos(a) + lam * np.sin(a) * np.tan(a) - 1.5 * (kd / kp) * np.sin(a))


def damping_factor_B(theta0_rad: float, alpha_tilde_rad: float, kp: float, kd: float) -> float:
    """B of eq. (22): the effective damping factor of the tilted closed loop (eq. 20)."""
    lam = window_lambda(theta0_rad)
    a = alpha_tilde_rad
    return float(np.cos(a) - lam * (kp / kd) * np.sin(a))


def lyapunov(d_m: float, d_dot_mps: float, mass_kg: float, kp: float, v_star_mps: float,
             d_star_m: float) -> float:
    """L = m ḋ²/2 + kP |v*x| g(d/d*), g(u) = u − ln u − 1 (eq. 15); +inf for d ≤ 0."""
    if d_m <= 0.0:
        return float("inf")
    u = d_m / d_star_m
    return float(0.5 * mass_kg * d_dot_mps**2 + kp * abs(v_star_mps) * (u - np.log(u) - 1.0))


def lyapunov_rate(d_m: float, d_dot_mps: float, kd: float) -> float:
    """L̇ = −kD ḋ²/d along the reduced closed loop (eq. 16)."""
    return float(-kd * d_dot_mps**2 / d_m)


def reduced_dynamics(state: np.ndarray, mass_kg: float, kp: float, kd: float, v_star_mps: float,
                     omega_star: float) -> np.ndarray:
    """Right-hand side of eq. (12): m d̈ = kP(|v*x|/d − ω*) − kD ḋ/d, state (d, ḋ)."""
    d, dd = float(state[0]), float(state[1])
    ddd = (kp * (abs(v_star_mps) / d - omega_star) - kd * dd / d) / mass_kg
    return np.array([dd, ddd])


def tilted_dynamics(state: np.ndarray, mass_kg: float, kp: float, kd: float, v_star_mps: float,
                    omega_star: float, theta0_rad: float, alpha_tilde_rad: float) -> np.ndarray:
    """The closed loop along the window axis when the window is tilted by alpha_tilde (eq. 17-20).

    Forward speed along the window's x axis is held at |v*x|; the law (11) acts along the window
    axis on the measured flow ŵ_t = Λ⁻¹Λ̂ R̂tᵀ v/d (eq. 18-19, β̃ = 0). Returns (ḋ, d̈) for the true
    orthogonal distance d; equals eq. (20): m d̈ = −a kP ω* (d − A d*)/d − kD B ḋ/d.
    """
    d, dd = float(state[0]), float(state[1])
    lam = window_lambda(theta0_rad)
    a, b = np.cos(alpha_tilde_rad), np.sin(alpha_tilde_rad)
    vx = abs(v_star_mps)
    vz = -(dd + b * vx) / a  # ḋ = −<eta', v> with eta' = (b, 0, a) in the window frame
    wx = (a * vx - lam * b * vz) / d
    wz = (-0.5 * b * vx + a * vz) / d
    vz_dot = -(kp * (wx - omega_star) + kd * wz) / mass_kg
    return np.array([dd, -a * vz_dot])
