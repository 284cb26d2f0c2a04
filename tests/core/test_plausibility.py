"""Physical bounds on telemetry (core/plausibility.py): ordinary samples pass, absurd finite values
(the issue's 1e30) do not, position jumps beyond what the speed bound allows do not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.core.plausibility import SensorBounds, implausible, implausible_time
from groundstation.core.types import (
    AttitudeSample,
    BatterySample,
    ImuSample,
    PositionSample,
    VelocitySample,
)

B = SensorBounds()
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def test_ordinary_samples_pass():
    ok = [
        ImuSample(0.0, 0.0, np.array([0.1, -2.0, 0.3]), np.array([0.5, 0.2, -9.81])),
        AttitudeSample(0.0, 0.0, LEVEL, np.array([0.0, 3.0, 0.0])),
        VelocitySample(0.0, 0.0, np.array([12.0, -3.0, 1.0])),
        PositionSample(0.0, 0.0, np.array([150.0, -20.0, -30.0])),
        BatterySample(0.0, 16.4, 3.0, 80.0),
    ]
    for s in ok:
        assert implausible(s, B) is None, s
    assert implausible_time(1234.5, B) is None
    assert implausible_time(1.7e9, B) is None  # a Unix time in seconds


def forged_attitude(q: np.ndarray) -> AttitudeSample:
    """An attitude its constructor would refuse (|q| != 1), as if it came by other means."""
    s = AttitudeSample(0.0, 0.0, LEVEL, np.zeros(3))
    object.__setattr__(s, "q_ned_frd", q)
    return s


@pytest.mark.parametrize("sample", [
    ImuSample(0.0, 0.0, np.zeros(3), np.array([0.0, 0.0, 1e30])),
    ImuSample(0.0, 0.0, np.array([50.0, 0.0, 0.0]), np.array([0.0, 0.0, -9.81])),
    forged_attitude(np.array([3.0, 0.0, 0.0, 0.0])),
    AttitudeSample(0.0, 0.0, LEVEL, np.array([0.0, 0.0, 1e9])),
    VelocitySample(0.0, 0.0, np.array([1e30, 0.0, 0.0])),
    VelocitySample(0.0, 0.0, np.array([50.0, 50.0, 0.0])),
    PositionSample(0.0, 0.0, np.array([0.0, 0.0, -1e7])),
    BatterySample(0.0, 1e6, 0.0, 50.0),
])
def test_absurd_finite_values_are_named(sample):
    assert implausible(sample, B)


def test_position_jumps_beyond_the_speed_bound():
    p0 = PositionSample(0.0, 0.0, np.zeros(3))
    near = PositionSample(0.1, 0.1, np.array([1.0, 0.0, 0.0]))
    far = PositionSample(0.1, 0.1, np.array([B.speed_mps * 0.1 + B.position_jump_m + 1.0, 0.0, 0.0]))
    assert implausible(near, B, p0) is None
    assert "jumped" in (implausible(far, B, p0) or "")


@pytest.mark.parametrize("t", [-1.0, math.nan, math.inf, 2.0**63 * 1e-6])
def test_vehicle_times(t):
    assert implausible_time(t, B)


def test_bounds_must_be_positive():
    with pytest.raises(ValueError, match="speed_mps"):
        SensorBounds(speed_mps=0.0)


def test_one_outlier_costs_one_sample_and_a_reset_is_followed():
    from groundstation.core.plausibility import RESET_AFTER_JUMPS, PositionTrack, check_sample

    track = PositionTrack()

    def at(t: float, x: float) -> PositionSample:
        return PositionSample(t, t, np.array([x, 0.0, 0.0]))
    why, track = check_sample(at(0.0, 0.0), B, track)
    assert why is None
    why, track = check_sample(at(0.1, 5000.0), B, track)  # an outlier
    assert why and "jumped" in why
    why, track = check_sample(at(0.2, 0.5), B, track)  # the next good one passes
    assert why is None
    for k in range(RESET_AFTER_JUMPS):  # the origin moved: followed after a few samples
        why, track = check_sample(at(0.3 + 0.1 * k, 3000.0 + k), B, track)
        assert (why is None) == (k == RESET_AFTER_JUMPS - 1)
    why, track = check_sample(at(1.0, 3003.0), B, track)
    assert why is None
