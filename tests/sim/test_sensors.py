"""Sensor models: statistics of noise, biases and Gauss-Markov errors; battery."""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.sensors import (
    AhrsModel,
    BatteryModel,
    GaussMarkov,
    ImuModel,
    PositionModel,
    VelocityModel,
)
from groundstation.config.sim import SensorsConfig
from groundstation.core.frames import GRAVITY_MPS2, quat_to_rot, so3_log

CFG = SensorsConfig()
N = 20000


def test_imu_at_rest_reads_gravity_with_noise_and_a_constant_bias():
    imu = ImuModel(CFG, np.random.default_rng(1))
    f = np.array([0.0, 0.0, -GRAVITY_MPS2])
    reads = [imu.read(k / 15.0, np.zeros(3), f) for k in range(N)]
    acc = np.array([r.accel_frd for r in reads])
    gyr = np.array([r.gyro_frd for r in reads])
    tol = 4 * CFG.accel_noise_mps2 / math.sqrt(N)
    assert np.allclose(acc.mean(axis=0), f + imu.accel_bias, atol=tol)
    assert np.allclose(acc.std(axis=0), CFG.accel_noise_mps2, rtol=0.05)
    # gyro: white noise on a slowly walking bias (the walk adds a little spread)
    white = np.diff(gyr, axis=0).std(axis=0) / math.sqrt(2)
    assert np.allclose(white, CFG.gyro_noise_rad_s, rtol=0.06)
    assert np.linalg.norm(imu.accel_bias) > 0  # a bias was drawn


def test_gauss_markov_is_stationary_at_any_read_rate():
    for dt in (0.01, 1.0):
        gm = GaussMarkov(1, 2.0, 5.0, np.random.default_rng(2))
        xs = np.array([gm.at(k * dt)[0] for k in range(1, 30000)])
        assert abs(xs.std() - 2.0) < 0.25
        lag = int(round(5.0 / dt))
        r = np.corrcoef(xs[:-lag], xs[lag:])[0, 1]
        assert abs(r - math.exp(-1.0)) < 0.1  # correlation e^-1 after tau


def test_ahrs_error_is_small_and_slow():
    ahrs = AhrsModel(CFG, np.random.default_rng(3))
    R = np.eye(3)
    qs = [ahrs.read(k * 0.1, R, np.zeros(3)).q_ned_frd for k in range(5000)]
    errs = np.array([np.degrees(np.linalg.norm(so3_log(quat_to_rot(q)))) for q in qs])
    # |error| of a 3-D Gaussian with 0.3 deg per axis: rms 0.52 deg
    assert 0.3 < math.sqrt(np.mean(errs**2)) < 0.8
    assert np.abs(np.diff(errs)).mean() < 0.05  # slowly varying


def test_velocity_and_position_noise():
    vel = VelocityModel(CFG, np.random.default_rng(4))
    pos = PositionModel(CFG, np.random.default_rng(5))
    v = np.array([vel.read(k * 0.1, np.array([1.0, 0.0, 0.0])).v_ned for k in range(N)])
    p = np.array([pos.read(k * 0.1, np.zeros(3)).p_ned for k in range(N)])
    white_v = np.diff(v, axis=0).std(axis=0) / math.sqrt(2)
    assert np.allclose(white_v, CFG.velocity_noise_mps, rtol=0.06)
    assert abs(v[:, 0].mean() - 1.0) < 0.05
    white_p = np.diff(p, axis=0).std(axis=0) / math.sqrt(2)
    assert np.allclose(white_p, CFG.position_noise_m, rtol=0.06)


def test_battery_drains_with_thrust():
    bat = BatteryModel(3, 2200.0, 9.0, 8.34, 0.0, np.random.default_rng(6))
    full = bat.read(0.0)
    assert abs(full.voltage_v - 3 * 4.2 + 0.045 * bat.AVIONICS_A) < 1e-9
    assert full.remaining_pct == 100.0
    assert abs(bat.current_for(8.34) - (9.0 + bat.AVIONICS_A)) < 1e-12
    for _ in range(600):  # 10 minutes of hover
        bat.integrate(8.34, 1.0)
    r = bat.read(600.0)
    used_pct = 100.0 * (9.3 * 600.0) / (2200 * 3.6)
    assert abs((100.0 - r.remaining_pct) - used_pct) < 1e-9
    assert r.voltage_v < full.voltage_v - 1.0
