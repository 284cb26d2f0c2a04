"""Online video latency: cross-correlation of the gyro with the rotation seen in the images."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.frames import so3_log
from groundstation.core.frontend import FlowFrontEnd, FrontEndParams
from groundstation.core.latency import LatencyEstimator, LatencyParams, choose_latency
from tests.vision.scenes import Motion, flat_scene, imu_samples

#: body rates of a few tenths of rad/s on every axis, several frequencies
MOTION = Motion(np.array([0.0, 0.0, -1.5]), np.array([0.3, 0.0, 0.0]), amp_rad=(0.12, 0.1, 0.3),
                freq_hz=(0.8, 0.55, 0.35))


def _image_rates(motion, t0, t1, latency_s, rng, noise_rad_s=0.02, jitter_s=0.004):
    """(arrival0, arrival1, mean rate between the captures) of a 25 Hz camera."""
    out = []
    tc = np.arange(t0, t1, 0.04)
    arr = tc + latency_s + rng.uniform(-jitter_s, jitter_s, len(tc))
    for i in range(1, len(tc)):
        R = motion.R(tc[i - 1]).T @ motion.R(tc[i])
        w = so3_log(R) / (tc[i] - tc[i - 1]) + rng.normal(0.0, noise_rad_s, 3)
        out.append((arr[i - 1], arr[i], w))
    return out


@pytest.mark.parametrize("latency_s", [0.08, 0.0, 0.23])
def test_recovers_a_simulated_delay(latency_s):
    rng = np.random.default_rng(5)
    est = LatencyEstimator(LatencyParams(window_s=15.0))
    for s in imu_samples(MOTION, 0.0, 16.0, 15.0, rng, gyro_sigma=0.01):
        est.add_gyro(s.t_meas_s, s.gyro_frd)
    for a0, a1, w in _image_rates(MOTION, 0.5, 15.5, latency_s, rng):
        est.add_image_rate(a0, a1, w)
    e = est.estimate()
    assert e.confident, e
    assert abs(e.latency_s - latency_s) < 0.01, e
    assert e.correlation > 0.9
    assert 0.0 < e.sigma_s < 0.01
    assert choose_latency(0.05, e, True) == e.latency_s
    assert choose_latency(0.05, e, False) == 0.05


def test_not_confident_without_rotation_or_with_unrelated_images():
    rng = np.random.default_rng(6)
    still = Motion(np.zeros(3), np.zeros(3))
    est = LatencyEstimator()
    for s in imu_samples(still, 0.0, 12.0, 15.0, rng, gyro_sigma=0.01):
        est.add_gyro(s.t_meas_s, s.gyro_frd)
    for a0, a1, w in _image_rates(still, 0.5, 11.5, 0.08, rng):
        est.add_image_rate(a0, a1, w)
    e = est.estimate()
    assert not e.confident and e.excitation_rad_s < 0.05
    assert choose_latency(0.08, e, True) == 0.08
    # images that do not follow the gyro at all
    est2 = LatencyEstimator()
    for s in imu_samples(MOTION, 0.0, 12.0, 15.0, rng):
        est2.add_gyro(s.t_meas_s, s.gyro_frd)
    for i in range(250):
        est2.add_image_rate(0.5 + 0.04 * i, 0.54 + 0.04 * i, rng.normal(0, 0.5, 3))
    e2 = est2.estimate()
    assert not e2.confident and e2.correlation < 0.5
    assert not LatencyEstimator().estimate().confident


def test_end_to_end_through_the_front_end_on_rendered_frames():
    """Frames captured at 25 Hz arrive 80 ms later; the front-end (told a wrong latency of 20 ms)
    measures the rotation in the images; the estimator finds the true 80 ms within 10 ms."""
    latency = 0.08
    scene = flat_scene(noise_std=2.0)
    hist = MOTION.history(-1.0, 14.0)
    fe = FlowFrontEnd(FrontEndParams(), scene.camera)
    est = LatencyEstimator(LatencyParams(window_s=12.0))
    rng = np.random.default_rng(7)
    for s in imu_samples(MOTION, 0.0, 12.0, 15.0, rng, gyro_sigma=0.005):
        est.add_gyro(s.t_meas_s, s.gyro_frd)
    prev_arrival = None
    for k, tc in enumerate(np.arange(0.5, 11.5, 0.04)):
        img = scene.render(MOTION, tc, rng)
        arrival = tc + latency + rng.uniform(-0.003, 0.003)
        meas = fe.process(img, arrival - 0.02, hist, seq=k)
        if meas is not None and prev_arrival is not None:
            est.add_image_rate(prev_arrival, arrival, meas.omega_img_frd)
        prev_arrival = arrival
    e = est.estimate()
    assert e.confident, e
    assert abs(e.latency_s - latency) < 0.01, e


def test_bad_parameters():
    with pytest.raises(ValueError):
        LatencyParams(min_latency_s=0.3, max_latency_s=0.2)
