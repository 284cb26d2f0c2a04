"""The output gate on the PX4 path (issue 12 §3): forged targets through the real Px4Link, MAVSDK
and a real UDP socket to the PX4-like emulator; every SET_ATTITUDE_TARGET the emulator decodes
(pymavlink, before its own checks) is a finite unit quaternion within the tilt limit and a throttle
in [0, 1], and a violation arrives as the safe hold (level, hover throttle)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from groundstation.core.control import ControlLimits
from groundstation.core.frames import euler_to_quat
from groundstation.core.gate import tilt_rad
from groundstation.core.types import AttitudeCommand
from tests.links.rig import make_rig

pytest.importorskip("mavsdk")


def forged(q: object, thrust_n: object) -> AttitudeCommand:
    cmd = AttitudeCommand(0.0, np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    object.__setattr__(cmd, "q_ned_frd", q)
    object.__setattr__(cmd, "thrust_n", thrust_n)
    return cmd


def test_px4_sends_only_valid_targets():
    r = make_rig("px4")
    wire: list[tuple[np.ndarray, float]] = []
    original = r.emu._attitude_target

    def tap(m: Any, t: float) -> None:  # the bytes as the emulator decoded them
        wire.append((np.array(m.q, dtype=float), float(m.thrust)))
        original(m, t)

    r.emu._attitude_target = tap
    try:
        r.link.connect(20.0)
        mg = r.world.hover_thrust_n
        h = r.world.hover_throttle
        limits = ControlLimits(math.radians(25.0), 0.1 * mg, 1.8 * mg)
        r.link.set_hover_throttle(h, mg)
        r.link.set_output_limits(limits)
        cases = [(np.zeros(4), mg), (euler_to_quat(math.pi, 0.0, 0.0), mg),
                 (euler_to_quat(0.0, 0.0, 0.0), 1e9), (np.full(4, np.nan), mg),
                 (euler_to_quat(0.0, 0.0, 0.0), -5.0)]
        for q, thrust in cases:
            n = len(wire)
            timing = r.link.send_attitude_target(forged(q, thrust))
            assert timing.gate_violations
            deadline = time.monotonic() + 10.0
            while len(wire) <= n and time.monotonic() < deadline:
                time.sleep(0.02)
            assert len(wire) > n, "no setpoint reached the vehicle"
            q_w, thr = wire[-1]
            assert tilt_rad(q_w / np.linalg.norm(q_w)) < 1e-3 and thr == pytest.approx(h, abs=1e-3)
        assert r.link.health().counters["gate_violations"] == len(cases)
        assert wire
        for q_w, thr in wire:
            assert np.all(np.isfinite(q_w)) and abs(float(np.linalg.norm(q_w)) - 1.0) < 1e-3
            assert tilt_rad(q_w / np.linalg.norm(q_w)) <= limits.tilt_max_rad + 1e-3
            assert math.isfinite(thr) and 0.0 <= thr <= 1.0
    finally:
        r.link.close()
        r.runner.stop()
        r.transport.close()
