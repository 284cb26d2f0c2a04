"""The output gate on the wire (issue 12 §3): arbitrary attitude targets, also ones AttitudeCommand
would refuse, go through the real ArduPilot driver onto a real UDP socket on loopback; a vehicle
socket decodes the bytes with pymavlink and nothing invalid ever arrives: unit finite quaternion,
tilt within the limit, throttle in [0, 1]. Violations are counted and name the checks."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.clock import MonotonicClock
from drivers.mavlink import ArduPilotLink
from drivers.mavlink.codec import MavCodec, mav
from groundstation.config import load_config
from groundstation.core.control import ControlLimits
from groundstation.core.frames import euler_to_quat
from groundstation.core.gate import tilt_rad, yaw_rad_of
from groundstation.core.types import AttitudeCommand

HOVER_THROTTLE = 0.39
HOVER_N = 0.85 * 9.80665
LIMITS = ControlLimits(math.radians(25.0), 0.1 * HOVER_N, 1.8 * HOVER_N)
HEADING_RAD = math.radians(35.0)


class FakeVehicle:
    """A bound UDP socket speaking as an ArduPilot autopilot: HEARTBEATs and ATTITUDE (the heading)
    at 10 Hz once the ground has spoken, and every SET_ATTITUDE_TARGET it receives, decoded."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.codec = MavCodec(1, 1)
        self.targets: list[object] = []
        self.cond = threading.Condition()
        self._peer: tuple[str, int] | None = None
        self._running = True
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _send_status(self) -> None:
        if self._peer is None:
            return
        t_ms = int((time.monotonic() - self._t0) * 1000)
        hb = self.codec.encode("heartbeat", mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                               mav.MAV_MODE_FLAG_SAFETY_ARMED, 20, mav.MAV_STATE_ACTIVE)
        att = self.codec.encode("attitude", t_ms, 0.0, 0.0, HEADING_RAD, 0.0, 0.0, 0.0)
        for raw in (hb, att):
            self.sock.sendto(raw, self._peer)

    def _run(self) -> None:
        next_status = 0.0
        while self._running:
            try:
                data, peer = self.sock.recvfrom(65536)
            except TimeoutError:
                data = b""
            except OSError:
                return
            if data:
                self._peer = peer
                for m in self.codec.decode(data):
                    if m.get_type() == "SET_ATTITUDE_TARGET":
                        with self.cond:
                            self.targets.append(m)
                            self.cond.notify_all()
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.1
                self._send_status()

    def wait_targets(self, n: int, timeout_s: float = 10.0) -> list[object]:
        with self.cond:
            self.cond.wait_for(lambda: len(self.targets) >= n, timeout_s)
            assert len(self.targets) >= n, f"{len(self.targets)} of {n} targets arrived"
            return list(self.targets)

    def stop(self) -> None:
        self._running = False
        self._thread.join(2.0)
        self.sock.close()


@pytest.fixture(scope="module")
def wire() -> Iterator[tuple[FakeVehicle, ArduPilotLink]]:
    vehicle = FakeVehicle()
    cfg = load_config(None, [])
    link = ArduPilotLink(f"udpout:127.0.0.1:{vehicle.port}", MonotonicClock(), cfg.link)
    try:
        link.connect(10.0)
        link.set_hover_throttle(HOVER_THROTTLE, HOVER_N)
        link.set_output_limits(LIMITS)
        deadline = time.monotonic() + 10.0  # the heading the safe hold keeps
        while link.session.latest_attitude is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert link.session.latest_attitude is not None
        yield vehicle, link
    finally:
        link.close()
        vehicle.stop()


def forged(q: object, thrust_n: object) -> AttitudeCommand:
    cmd = AttitudeCommand(0.0, np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    object.__setattr__(cmd, "q_ned_frd", q)
    object.__setattr__(cmd, "thrust_n", thrust_n)
    return cmd


def send_and_receive(vehicle: FakeVehicle, link: ArduPilotLink, cmd: AttitudeCommand):
    n = len(vehicle.targets)
    timing = link.send_attitude_target(cmd)
    return timing, vehicle.wait_targets(n + 1)[n]


def assert_valid_on_wire(m) -> None:
    q = np.array(m.q, dtype=float)
    assert np.all(np.isfinite(q)) and abs(float(np.linalg.norm(q)) - 1.0) < 1e-6  # float32
    assert tilt_rad(q / np.linalg.norm(q)) <= LIMITS.tilt_max_rad + 1e-6
    assert math.isfinite(m.thrust) and 0.0 <= m.thrust <= 1.0
    assert m.type_mask == 0b111


def test_the_issue_cases_leave_as_the_safe_hold(wire):
    vehicle, link = wire
    before = link.health().counters["gate_violations"]
    cases = [(np.zeros(4), HOVER_N), (euler_to_quat(math.pi, 0.0, 0.0), HOVER_N),
             (euler_to_quat(0.0, 0.0, 0.0), 1e9), (np.full(4, np.nan), HOVER_N)]
    for q, thrust in cases:
        timing, m = send_and_receive(vehicle, link, forged(q, thrust))
        assert timing.gate_violations
        assert_valid_on_wire(m)
        q_wire = np.array(m.q, dtype=float)
        assert tilt_rad(q_wire) < 1e-6  # level
        assert abs(yaw_rad_of(q_wire) - HEADING_RAD) < 1e-6  # type: ignore[operator]
        # hover thrust (the angle boost the driver assumes is on is undone with cos(0) = 1)
        assert m.thrust == pytest.approx(HOVER_THROTTLE, abs=1e-6)
    assert link.health().counters["gate_violations"] == before + len(cases)


def test_a_valid_target_leaves_unchanged(wire):
    vehicle, link = wire
    q = euler_to_quat(math.radians(10.0), math.radians(-5.0), 0.7)
    timing, m = send_and_receive(vehicle, link, AttitudeCommand(0.0, q, 1.2 * HOVER_N))
    assert timing.gate_violations == ()
    np.testing.assert_allclose(np.array(m.q), q, atol=1e-6)
    assert m.thrust == pytest.approx(link.throttle_for(AttitudeCommand(0.0, q, 1.2 * HOVER_N)),
                                     abs=1e-6)


anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1.5, 1.5),
    st.sampled_from([0.0, 1e-300, 1e30, -1e30, 1e9]),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(q=st.one_of(st.lists(anything, min_size=4, max_size=4),
                   st.tuples(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi),
                             st.floats(-math.pi, math.pi)).map(lambda e: list(euler_to_quat(*e)))),
       thrust=st.one_of(anything, st.floats(-50.0, 50.0)))
def test_nothing_invalid_leaves_on_the_wire(wire, q, thrust):
    vehicle, link = wire
    timing, m = send_and_receive(vehicle, link, forged(np.array(q, dtype=float), thrust))
    assert_valid_on_wire(m)
    if timing.gate_violations:
        assert tilt_rad(np.array(m.q, dtype=float)) < 1e-6
