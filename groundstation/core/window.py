"""The observation window W2: a spherical cap of half-angle theta0 (paper §III-B and appendix).

Closed forms of the window constants: mu (eq. 8 / appendix), lambda (eq. 19), Lambda (eq. 9, 26-27)
and Lambda-hat for a window centred off the true normal (appendix, with a, b, c), plus point sets
sampled uniformly in area on the cap.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.camera import CameraModel, sphere_to_pixel
from groundstation.core.frames import normalize, rot_z_to

Arr = NDArray[np.float64]

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def _check_theta0(theta0_rad: float) -> None:
    if not 0.0 < theta0_rad <= np.pi / 2 + 1e-12:
        raise ValueError(f"window half-angle must be in (0, 90] deg, got {np.degrees(theta0_rad)}")


def cap_area(theta0_rad: float) -> float:
    """Solid angle of the cap, 2 pi (1 - cos theta0) (steradians)."""
    _check_theta0(theta0_rad)
    return 2.0 * np.pi * (1.0 - np.cos(theta0_rad))


def window_mu(theta0_rad: float) -> float:
    """mu = |∫∫_W2 p dp| = pi sin^2(theta0) (appendix; 0.3675 at 20°, pi at 90°, eq. 9 and 26)."""
    _check_theta0(theta0_rad)
    return float(np.pi * np.sin(theta0_rad) ** 2)


def window_lambda(theta0_rad: float) -> float:
    """lambda = mu / (4 pi - mu) (eq. 19)."""
    mu = window_mu(theta0_rad)
    return mu / (4.0 * np.pi - mu)


def window_Lambda(theta0_rad: float) -> Arr:
    """Lambda = mu^2/(4 pi) diag(1/lambda, 1/lambda, 2) (eq. 9 at 90°, eq. 27 at 20°).

    Equal to ∫∫_W2 <p, eta> pi_p dp for a cap centred on the normal eta, in the window frame.
    """
    mu = window_mu(theta0_rad)
    lam = window_lambda(theta0_rad)
    return (mu * mu / (4.0 * np.pi)) * np.diag([1.0 / lam, 1.0 / lam, 2.0])


def lambda_hat_abc(
    alpha_rad: float, alpha_hat_rad: float, beta_tilde_rad: float
) -> tuple[float, float, float]:
    """(a, b, c) of the appendix: the true normal expressed in the window frame R̂_t.

    a = cos a cos â + sin a sin â cos β̃, b = sin a cos â cos β̃ − cos a sin â, c = sin a sin β̃.
    """
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    ch, sh = np.cos(alpha_hat_rad), np.sin(alpha_hat_rad)
    cb, sb = np.cos(beta_tilde_rad), np.sin(beta_tilde_rad)
    return float(ca * ch + sa * sh * cb), float(sa * ch * cb - ca * sh), float(sa * sb)


def window_Lambda_hat_from_normal(theta0_rad: float, n_win: ArrayLike) -> Arr:
    """Λ̂ = ∫∫_W2 π_q <q, n> dq for a cap around e3 and a true normal n (window frame).

    The appendix's closed form with (b, c, a) = (n_x, n_y, n_z):
    Λ̂ = mu^2/(4 pi) [[a/λ, 0, -b], [0, a/λ, -c], [-b, -c, 2a]].
    """
    b, c, a = normalize(n_win)
    mu = window_mu(theta0_rad)
    lam = window_lambda(theta0_rad)
    return (mu * mu / (4.0 * np.pi)) * np.array([[a / lam, 0.0, -b], [0.0, a / lam, -c], [-b, -c, 2.0 * a]])


def window_Lambda_hat(
    theta0_rad: float, alpha_rad: float, alpha_hat_rad: float, beta_tilde_rad: float
) -> Arr:
    """Λ̂ of the appendix for a window at (α̂, β̂) and a plane at (α, β), β̃ = β − β̂."""
    a, b, c = lambda_hat_abc(alpha_rad, alpha_hat_rad, beta_tilde_rad)
    return window_Lambda_hat_from_normal(theta0_rad, [b, c, a])


def window_gain_matrix(theta0_rad: float, n_win: ArrayLike) -> Arr:
    """Λ⁻¹Λ̂ (eq. 19): maps the true R̂_tᵀ v/d to the flow ŵ_t measured in a tilted window."""
    b, c, a = normalize(n_win)
    lam = window_lambda(theta0_rad)
    return np.array([[a, 0.0, -lam * b], [0.0, a, -lam * c], [-0.5 * b, -0.5 * c, a]])


# --- sampling -------------------------------------------------------------------------------------


def cap_points_local(n: int, theta0_rad: float, rng: np.random.Generator | None = None) -> Arr:
    """n unit vectors uniform in area on the cap around e3, (n, 3).

    With ``rng=None`` a deterministic Fibonacci spiral (equal-area rings, even coverage); with a
    generator, independent uniform samples (cos theta uniform on [cos theta0, 1]).
    """
    _check_theta0(theta0_rad)
    if n < 1:
        raise ValueError(f"need at least one point, got {n}")
    c0 = np.cos(theta0_rad)
    if rng is None:
        i = np.arange(n, dtype=float)
        z = 1.0 - (1.0 - c0) * (i + 0.5) / n
        phi = i * _GOLDEN_ANGLE
    else:
        z = 1.0 - (1.0 - c0) * rng.random(n)
        phi = 2.0 * np.pi * rng.random(n)
    s = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def cap_points(
    n: int, theta0_rad: float, direction: ArrayLike, rng: np.random.Generator | None = None
) -> Arr:
    """Cap points around ``direction`` (unit, any frame), returned in that frame (n, 3)."""
    return cap_points_local(n, theta0_rad, rng) @ rot_z_to(direction).T


def visible_cap_points(
    n: int,
    theta0_rad: float,
    eta_frd: ArrayLike,
    cam: CameraModel,
    rng: np.random.Generator | None = None,
    margin_px: float = 0.0,
) -> tuple[Arr, Arr, NDArray[np.bool_]]:
    """Cap points around the body-frame direction ``eta_frd`` with their pixels and visibility.

    Returns ``(p_frd (n,3), uv (n,2), visible (n,))``; a point is visible when it projects into the
    image at least ``margin_px`` from the border.
    """
    p = cap_points(n, theta0_rad, eta_frd, rng)
    uv, vis = sphere_to_pixel(p, cam)
    if margin_px > 0.0:
        vis &= (
            (uv[:, 0] >= margin_px - 0.5)
            & (uv[:, 0] <= cam.width_px - 0.5 - margin_px)
            & (uv[:, 1] >= margin_px - 0.5)
            & (uv[:, 1] <= cam.height_px - 0.5 - margin_px)
        )
    return p, uv, vis
