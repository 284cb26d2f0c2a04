"""The world driven by motor PWM: rest on the ground, lift-off, hover thrust, collisions, and the
attitude jump of a landing shown to ArduPilot as a rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sitl.mixer import isa_density_ratio
from drivers.sitl.physics import SitlModel, SitlPhysics
from drivers.sitl.protocol import encode_state, parse_like_sitl
from groundstation.config import load_scenario
from groundstation.core.frames import GRAVITY_MPS2, euler_to_quat, quat_to_rot, so3_log

RATE = 1200.0


@pytest.fixture(scope="module")
def cfg():
    return load_scenario("paper-experiment", ["sim.camera.noise_std=0"])


def _phys(cfg, **model) -> SitlPhysics:
    return SitlPhysics(cfg, RATE, SitlModel(**model))


def _hover_pwm(ph: SitlPhysics, scale: float = 1.0) -> list[int]:
    """PWM asking for the true hover thrust (ArduPilot's units), density compensated as
    ArduPilot does it."""
    f = ph.hover_throttle * scale / isa_density_ratio(ph.model.home_alt_m)
    return [int(round(ph.model.curve.pwm_for(f)))] * 4 + [0] * 12


def _run(ph: SitlPhysics, pwm: list[int], seconds: float) -> None:
    for _ in range(int(seconds * RATE)):
        ph.step(pwm)


def test_at_rest_on_the_ground(cfg):
    ph = _phys(cfg)
    assert ph.world.dt_s == pytest.approx(1.0 / RATE)
    _run(ph, [1000] * 16, 0.5)
    s = ph.state()
    assert s.timestamp_s == pytest.approx(0.5)
    assert s.accel_body_frd == pytest.approx((0.0, 0.0, -GRAVITY_MPS2), abs=1e-9)
    assert s.gyro_frd == (0.0, 0.0, 0.0) and s.velocity_ned == (0.0, 0.0, 0.0)
    assert s.position_ned == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert s.quaternion_wxyz == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert ph.truth.landed and not ph.truth.collided
    parse_like_sitl(encode_state(s))  # what SITL gets is valid


def test_idle_and_below_hover_thrust_stay_on_the_ground(cfg):
    ph = _phys(cfg)
    _run(ph, [1100] * 4 + [0] * 12, 0.5)  # armed idle (MOT_SPIN_ARM)
    assert ph.truth.landed and ph.vehicle.mixer.thrust_n == 0.0
    _run(ph, _hover_pwm(ph, 0.9), 1.0)
    assert ph.truth.landed and ph.state().position_ned[2] == pytest.approx(0.0, abs=1e-12)
    assert ph.vehicle.mixer.thrust_n == pytest.approx(0.9 * ph.world.hover_thrust_n, rel=0.01)


def test_true_hover_thrust_in_ardupilot_units(cfg):
    """Asking for sim.vehicle.hover_throttle (what MOT_THST_HOVER should learn) balances the weight
    exactly at the home altitude, because the model's density scaling mirrors ArduPilot's
    compensation."""
    ph = _phys(cfg)
    _run(ph, _hover_pwm(ph, 1.15), 1.0)  # climb off the ground
    assert not ph.truth.on_ground and ph.state().velocity_ned[2] < -0.1
    _run(ph, _hover_pwm(ph), 1.0)
    a = ph.state().accel_body_frd
    # specific force = -g along body z when the thrust equals the weight (drag ~ v small)
    assert a[2] == pytest.approx(-GRAVITY_MPS2, abs=0.02 * GRAVITY_MPS2)
    T = ph.vehicle.mixer.thrust_n
    assert T == pytest.approx(ph.world.hover_thrust_n, rel=0.005)


def test_torque_reaches_the_rigid_body(cfg):
    ph = _phys(cfg)
    _run(ph, _hover_pwm(ph, 1.2), 0.8)
    pwm = _hover_pwm(ph)
    pwm[2] += 20  # front-left up, rear-right via symmetric pair: roll right, pitch up
    pwm[1] += 20  # rear-left up
    _run(ph, pwm, 0.05)
    g = ph.state().gyro_frd
    assert g[0] > 0.1 and abs(g[1]) < 0.2 * g[0]  # both left motors up: roll right


def test_landing_hard_is_a_collision(cfg):
    ph = _phys(cfg)
    _run(ph, _hover_pwm(ph, 1.3), 1.5)
    assert not ph.truth.on_ground
    _run(ph, [1000] * 16, 3.0)  # motors cut in the air: falls
    assert ph.truth.collided and ph.world.collision is not None
    assert ph.world.collision.speed_mps > 1.0


def test_rangefinder_along_body_z(cfg):
    ph = _phys(cfg, rangefinder=True)
    s = ph.state()
    assert s.rangefinder_m == pytest.approx(cfg.sim.vehicle.gear_height_m, abs=1e-9)
    assert parse_like_sitl(encode_state(s))["rng_1"] == pytest.approx(s.rangefinder_m)


def test_attitude_jump_is_reported_as_a_rotation(cfg):
    """The world snaps a landed vehicle onto the facet (here: a 14 deg jump with zero rate). SITL
    must see a continuous rotation whose gyro integrates to it, never the jump."""
    ph = _phys(cfg)
    _run(ph, [1000] * 16, 0.1)
    body = ph.vehicle.body
    R_new = quat_to_rot(euler_to_quat(0.0, math.radians(14.0), 0.0))
    q_prev = np.array(ph.state().quaternion_wxyz)
    body.set_state(body.p_ned, np.zeros(3), R_new, np.zeros(3))  # what the world's snap does
    rate = ph.model.settle_rate_rad_s
    dt = 1.0 / RATE
    gyro_sum = np.zeros(3)
    steps = int(math.radians(14.0) / (rate * dt)) + 10
    max_step = 0.0
    for _ in range(steps):
        ph.step([1000] * 16)
        s = ph.state()
        q = np.array(s.quaternion_wxyz)
        ang = 2.0 * math.acos(min(1.0, abs(float(q @ q_prev))))
        max_step = max(max_step, ang)
        gyro_sum += np.array(s.gyro_frd) * dt
        q_prev = q
    assert max_step <= rate * dt * 1.01 + 1e-9
    assert gyro_sum[1] == pytest.approx(math.radians(14.0), abs=rate * dt * 2)
    assert abs(gyro_sum[0]) < 1e-6 and abs(gyro_sum[2]) < 1e-6
    R_rep = quat_to_rot(q_prev)
    assert np.linalg.norm(so3_log(R_rep.T @ R_new)) < 1e-9  # settled on the true attitude
    assert ph.state().accel_body_frd == pytest.approx(tuple(-GRAVITY_MPS2 * R_new[2, :]), abs=1e-9)


def test_warm_up_leaves_the_run_unchanged(cfg):
    a, b = _phys(cfg), _phys(cfg)
    b.warm_up()
    pwm = _hover_pwm(a, 1.2)
    _run(a, pwm, 1.0)
    _run(b, pwm, 1.0)
    assert a.state() == b.state()
    fa, fb = a.pop_frames(), b.pop_frames()
    assert len(fa) == len(fb) > 0
    assert all(np.array_equal(x.image, y.image) for x, y in zip(fa, fb, strict=True))
