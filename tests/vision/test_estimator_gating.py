"""The terrain estimator gates its inputs, not only the flow (issue 12 §2). Before: one 1e30
accelerometer sample put the velocity at 4e28 m/s; a 1e30 m/s velocity, rejected by the χ² gate
eight times, was then forced through by the reset path (5e29 m/s). Now both are ignored and
counted, and a plausible persistent disagreement is still applied (the reset path)."""

from __future__ import annotations

import numpy as np

from groundstation.core.estimator import TerrainEstimator
from groundstation.core.frames import GRAVITY_MPS2
from groundstation.core.types import AttitudeSample, ImuSample, VelocitySample

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
STILL = np.array([0.0, 0.0, -GRAVITY_MPS2])


def fly(n: int, accel=lambda k: STILL, velocity=lambda k: np.zeros(3)) -> TerrainEstimator:
    est = TerrainEstimator()
    for k in range(n):
        t = 0.05 * k
        est.add_attitude(AttitudeSample(t, t, LEVEL, np.zeros(3)))
        est.add_imu(ImuSample(t, t, np.zeros(3), accel(k)))
        est.add_velocity(VelocitySample(t, t, velocity(k)))
    return est


def test_a_1e30_accelerometer_sample_is_not_an_input():
    est = fly(20, accel=lambda k: np.array([0.0, 0.0, 1e30]) if k == 10 else STILL)
    s = est.state
    assert s is not None
    assert np.linalg.norm(s.x[1:4]) < 0.05
    assert s.n_input_rejected == 1


def test_a_1e30_velocity_is_never_applied():
    est = fly(40, velocity=lambda k: np.array([1e30 if k >= 10 else 0.0, 0.0, 0.0]))
    s = est.state
    assert s is not None
    assert np.linalg.norm(s.x[1:4]) < 0.05
    assert s.n_velocity_implausible == 30  # rejected every time, the reset path never forces it


def test_a_plausible_persistent_disagreement_is_still_applied():
    est = fly(40, velocity=lambda k: np.array([8.0 if k >= 10 else 0.0, 0.0, 0.0]))
    s = est.state
    assert s is not None
    assert float(s.x[1]) > 2.0  # followed (as before this change), not rejected for ever
    assert s.n_velocity_implausible == 0
