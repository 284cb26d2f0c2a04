"""The flight pipeline drops samples beyond the physical bounds that reach it by any route (issue
12 §2). Before: one 1e30 m/s velocity sample drove the HOLD command to the 25° tilt limit."""

from __future__ import annotations

import numpy as np

from groundstation.config import load_config
from groundstation.core.frames import quat_to_rot, tilt_of
from groundstation.core.types import AttitudeSample, ImuSample, PositionSample, VelocitySample
from groundstation.flight.pipeline import Pipeline
from groundstation.flight.records import Setpoints
from groundstation.flight.types import CommandMode

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def test_a_1e30_velocity_does_not_tilt_the_hold():
    cfg = load_config(None, [])
    p = Pipeline(cfg)
    for k in range(10):
        t = 0.05 * k
        p.on_sample(AttitudeSample(t, t, LEVEL, np.zeros(3)))
        p.on_sample(VelocitySample(t, t, np.array([1e30 if k == 9 else 0.0, 0.0, 0.0])))
    p.on_sample(ImuSample(0.5, 0.5, np.zeros(3), np.array([0.0, 0.0, 1e30])))
    p.on_sample(PositionSample(0.5, 0.5, np.array([0.0, 0.0, -1e30])))
    assert p.implausible_dropped == 3
    assert p.telemetry.position_ned is None
    c = cfg.control
    p.commander.enter(CommandMode.HOLD_LEVEL)
    cmd = p.command(0.5, CommandMode.HOLD_LEVEL, Setpoints(c.kp, c.kd, c.omega_star, c.v_star_mps),
                    None, None)
    assert cmd is not None
    assert np.degrees(tilt_of(quat_to_rot(cmd.q_ned_frd))) < 1e-6
    assert abs(cmd.thrust_n - p.hover_thrust_n) < 1e-9
