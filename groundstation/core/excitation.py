"""The latency excitation: a small attitude oscillation in the hover before engaging (pure).

The online latency estimate (:mod:`groundstation.core.latency`) needs the body to rotate: below its
excitation floor (``LatencyParams.min_excitation_rad_s``, RMS of the gyro about its mean) it is
never confident, and a smooth hover or follow gives far less. A sine of amplitude A (rad) at
frequency f (Hz) on one axis gives a rate of RMS ``2 pi f A / sqrt(2)``.

The angle is an offset added to the level hold's attitude set-point: on yaw to the held heading, on
roll as a sideways tilt of the thrust vector, which then goes through the one place the tilt and
thrust limits are enforced (:func:`groundstation.core.control.limit_thrust_vector`). The first
period is faded in (raised cosine) so that the set-point starts without a step; an early end (the
estimate became confident) waits for the next zero of the sine (:func:`end_time_s`), so the angle
returns to zero continuously.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class ExcitationAxis(enum.Enum):
    YAW = "yaw"
    """about the body z axis: no tilt, no sideways motion"""
    ROLL = "roll"
    """about the body x axis: a sideways tilt, limited like every tilt"""


@dataclass(frozen=True, slots=True)
class ExcitationParams:
    axis: ExcitationAxis
    amplitude_rad: float
    """peak angle of the oscillation"""
    frequency_hz: float
    duration_s: float
    """longest run; it ends earlier once the latency estimate is confident"""

    def __post_init__(self) -> None:
        for name in ("amplitude_rad", "frequency_hz", "duration_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")

    @property
    def last_s(self) -> float:
        """The end of a run that goes its whole length: the last zero of the sine within
        ``duration_s`` (at least one half period)."""
        half = 0.5 / self.frequency_hz
        return max(math.floor(self.duration_s / half + 1e-9), 1) * half

    @property
    def rate_rms_rad_s(self) -> float:
        """RMS body rate of the full-amplitude sine (what the latency estimator's floor sees)."""
        return 2.0 * math.pi * self.frequency_hz * self.amplitude_rad / math.sqrt(2.0)


def angle_rad(p: ExcitationParams, t_rel_s: float) -> float:
    """The offset angle ``t_rel_s`` after the start: A sin(2 pi f t), faded in over the first
    period; 0 before the start and after :attr:`ExcitationParams.last_s`."""
    if not 0.0 <= t_rel_s <= p.last_s:
        return 0.0
    period = 1.0 / p.frequency_hz
    fade = 1.0 if t_rel_s >= period else 0.5 * (1.0 - math.cos(math.pi * t_rel_s / period))
    return p.amplitude_rad * fade * math.sin(2.0 * math.pi * p.frequency_hz * t_rel_s)


def end_time_s(p: ExcitationParams, t_rel_s: float) -> float:
    """When an excitation asked to stop at ``t_rel_s`` ends (relative to its start): at the next
    zero of the sine (a whole number of half periods), and never after ``last_s``."""
    half = 0.5 / p.frequency_hz
    return min(math.ceil(max(t_rel_s, 0.0) / half - 1e-9) * half, p.last_s)
