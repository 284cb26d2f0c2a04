"""Quad-X mixing and ArduPilot's thrust curve, against ArduPilot's own definitions
(AP_MotorsMatrix.cpp MOTOR_FRAME_TYPE_X, AP_Motors_Thrust_Linearization.cpp)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sitl.mixer import QUAD_X, MotorCurve, QuadXMixer, isa_density_ratio, read_parm_file

#: AP_MotorsMatrix.cpp, case MOTOR_FRAME_TYPE_X: {angle, yaw factor} for motors 1..4
ARDUPILOT_X = ((45.0, +1), (-135.0, +1), (-45.0, -1), (135.0, -1))


def ardupilot_factors() -> np.ndarray:
    """(4, 3) roll, pitch, yaw factors as add_motor computes them: cos(angle + 90), cos(angle),
    yaw factor (before normalisation, which only scales)."""
    return np.array([[math.cos(math.radians(a + 90)), math.cos(math.radians(a)), y]
                     for a, y in ARDUPILOT_X])


def _mixer(tau_s: float = 0.0) -> QuadXMixer:
    return QuadXMixer(MotorCurve(), thrust_max_n=20.0, arm_m=0.23, yaw_moment_m=0.016,
                      motor_tau_s=tau_s)


def _torque_for(thrusts_frac: list[float]) -> np.ndarray:
    m = _mixer()
    pwm = [int(round(m.curve.pwm_for(f))) if f > 0 else 1000 for f in thrusts_frac]
    m.step(pwm, 1.0, 0.001)
    return m.torque_frd.copy()


def test_motor_order_and_directions_are_ardupilots():
    assert QUAD_X == ARDUPILOT_X
    # M1 front-right CCW, M2 rear-left CCW, M3 front-left CW, M4 rear-right CW
    names = []
    for a, d in QUAD_X:
        x, y = math.cos(math.radians(a)), math.sin(math.radians(a))
        names.append(("front" if x > 0 else "rear") + "-" + ("right" if y > 0 else "left")
                     + (" CCW" if d > 0 else " CW"))
    assert names == ["front-right CCW", "rear-left CCW", "front-left CW", "rear-right CW"]


@pytest.mark.parametrize("motor, roll, pitch, yaw", [
    (0, -1, +1, +1),  # front-right CCW: right side up rolls left, nose up, CCW drag yaws right
    (1, +1, -1, +1),  # rear-left CCW
    (2, +1, +1, -1),  # front-left CW
    (3, -1, -1, -1),  # rear-right CW
])
def test_each_motor_torque_sign(motor, roll, pitch, yaw):
    base = [0.4] * 4
    more = list(base)
    more[motor] += 0.1
    d = _torque_for(more) - _torque_for(base)
    assert np.sign(d).tolist() == [roll, pitch, yaw]
    assert abs(d[0]) == pytest.approx(abs(d[1]), rel=1e-9)  # X: 45 deg arms


def test_ardupilots_mixing_drives_the_model_the_right_way():
    """ArduPilot adds factor x demand to each motor's thrust; the model's torque response to a
    roll / pitch / yaw demand must be that axis only, positive."""
    F = ardupilot_factors()
    m = _mixer()
    lever = np.array([[-y, x, m.yaw_moment_m * spin] for x, y, spin in m.geometry])
    G = lever.T @ F * m.motor_thrust_max_n  # torque per unit demand, (3 axes x 3 demands)
    assert np.all(np.diag(G) > 0)
    off = G - np.diag(np.diag(G))
    assert np.abs(off).max() < 1e-12


def test_thrust_curve_inverts_ardupilots_linearisation():
    curve = MotorCurve()
    for f in np.linspace(0.01, 1.0, 50):
        pwm = curve.pwm_for(float(f))
        assert curve.thrust_fraction(pwm) == pytest.approx(f, abs=1e-12)
    # ArduPilot's formula verbatim (thrust_to_actuator with lift_max = 1, output_to_pwm)
    e, f = 0.65, 0.36
    ratio = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * f)) / (2.0 * e)
    actuator = 0.15 + (0.95 - 0.15) * ratio
    assert curve.pwm_for(f) == pytest.approx(1000 + 1000 * actuator)


def test_thrust_curve_ends():
    c = MotorCurve()
    assert c.thrust_fraction(0) == 0.0 and c.thrust_fraction(1000) == 0.0
    assert c.thrust_fraction(1100) == 0.0  # MOT_SPIN_ARM idle: no thrust
    assert c.thrust_fraction(1150) == 0.0 and c.thrust_fraction(1151) > 0.0
    assert c.thrust_fraction(1950) == pytest.approx(1.0) and c.thrust_fraction(2000) == 1.0


def test_linear_curve_with_expo_zero():
    c = MotorCurve(expo=0.0)
    assert c.thrust_fraction(1550) == pytest.approx((0.55 - 0.15) / 0.8)
    assert c.pwm_for(0.5) == pytest.approx(1000 + 1000 * (0.15 + 0.4))


def test_bad_curves_are_rejected():
    for kw in ({"pwm_min_us": 2000.0}, {"spin_min": 0.9, "spin_max": 0.5}, {"expo": 1.5}):
        with pytest.raises(ValueError):
            MotorCurve(**kw)


def test_collective_thrust_density_and_lag():
    m = _mixer(tau_s=0.04)
    pwm = [int(round(m.curve.pwm_for(0.5)))] * 4
    rho = isa_density_ratio(584.0)
    T = 0.0
    for _ in range(2000):
        T = m.step(pwm, rho, 0.001)
    assert T == pytest.approx(0.5 * 20.0 * rho, rel=2e-3)  # 2 s >> 40 ms lag; PWM rounding
    m2 = _mixer(tau_s=0.04)
    T1 = m2.step(pwm, 1.0, 0.001)
    assert 0.0 < T1 < 0.05 * 10.0  # first-order lag: 1 ms of 40 ms
    assert m.stop(0.001) < T


def test_isa_density():
    assert isa_density_ratio(0.0) == 1.0
    assert isa_density_ratio(584.0) == pytest.approx(0.9451, abs=2e-4)
    assert isa_density_ratio(1000.0) == pytest.approx(0.9075, abs=2e-4)


def test_read_parm_file():
    text = "# comment\nFRAME_CLASS 1 # quad\nMOT_THST_EXPO,0.5\n\nGUID_TIMEOUT\t1.0\n"
    assert read_parm_file(text) == {"FRAME_CLASS": 1.0, "MOT_THST_EXPO": 0.5, "GUID_TIMEOUT": 1.0}
    with pytest.raises(ValueError):
        read_parm_file("LONELY_NAME\n")
