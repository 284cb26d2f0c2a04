"""Checks of operator edits against the configured ranges and the theory (region (23))."""

from __future__ import annotations

import dataclasses

import numpy as np

from groundstation.config.sections import ControlConfig, WindowConfig
from groundstation.config.spec import ConfigError, _check_range
from groundstation.core.theory import GainRegion, equilibrium_factor_A, gain_region

_FIELDS = {f.name: f for f in dataclasses.fields(ControlConfig)}


def _range_error(name: str, value: float) -> str | None:
    try:
        _check_range(value, _FIELDS[name].metadata, name)
    except ConfigError as exc:
        return str(exc)
    if not np.isfinite(value):
        return f"{name} must be finite"
    return None


def region_for(control: ControlConfig, window: WindowConfig) -> GainRegion:
    """Region (23) for the configured window and slope uncertainty."""
    return gain_region(np.radians(window.theta0_deg), np.radians(control.slope_uncertainty_deg))


def check_gains(kp: float, kd: float, control: ControlConfig, window: WindowConfig,
                override: bool = False) -> str | None:
    """Why (kp, kd) is refused, or None. Outside (23) is refused unless ``override`` (expert)."""
    for name, v in (("kp", kp), ("kd", kd)):
        err = _range_error(name, v)
        if err:
            return err
    reason = region_for(control, window).reason(kd / kp)
    if reason and not (override or control.allow_outside_region):
        return (f"{reason} for a slope uncertainty of {control.slope_uncertainty_deg:g}° "
                f"and a {window.theta0_deg:g}° window")
    return None


def check_setpoints(omega_star: float, v_star_mps: float) -> str | None:
    for name, v in (("omega_star", omega_star), ("v_star_mps", v_star_mps)):
        err = _range_error(name, v)
        if err:
            return err
    return None


def expected_equilibrium(control: ControlConfig, window: WindowConfig, alpha_tilde_rad: float) -> float:
    """d* or A d* (eq. 21) for a window tilted by alpha_tilde from the true normal."""
    d_star = control.v_star_mps / control.omega_star
    if abs(alpha_tilde_rad) < 1e-9:
        return d_star
    return d_star * equilibrium_factor_A(np.radians(window.theta0_deg), alpha_tilde_rad,
                                         control.kp, control.kd)
