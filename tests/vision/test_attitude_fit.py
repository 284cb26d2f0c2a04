"""The frame pair's rotation from every attitude and gyro sample (core.attitude_fit) and the rotation
refined from the image (core.rotation_refine), against the exact rotation of a known motion."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.attitude_fit import fit_rotation_curve
from groundstation.core.flow import fit_translational_flow, sphere_flow
from groundstation.core.frames import rot_to_quat, so3_exp, so3_log
from groundstation.core.history import AttitudeHistory
from groundstation.core.rotation_refine import refine_rotation
from groundstation.core.types import AttitudeSample, ImuSample
from groundstation.core.window import cap_points_local
from tests.vision.scenes import Motion

SLOW = Motion(np.zeros(3), np.zeros(3), amp_rad=(0.06, 0.05, 0.15), freq_hz=(0.7, 0.5, 0.3))
"""the attitude motion of benchmarks/bench_vision.py's accuracy rows"""
_A = 0.25
SWING = Motion(np.zeros(3), np.zeros(3), amp_rad=(_A, 0.5 * _A, 0.0),
               freq_hz=(np.radians(200) / (2 * np.pi * _A), 0.9 * np.radians(200) / (2 * np.pi * _A),
                        0.1))
"""roll/pitch swing, peak 200 °/s"""


def _history(motion, rng, gyro_sigma=0.003, walk=1e-4, rate_hz=15.0):
    """Attitude (random-walk error) and rates (white noise) at 15 Hz, plus IMU gyro samples."""
    h = AttitudeHistory(horizon_s=10.0)
    err = np.zeros(3)
    dt = 1.0 / rate_hz
    for t in np.arange(-0.5, 4.5, dt):
        t = float(t)
        err = err + rng.normal(0.0, walk * np.sqrt(dt), 3)
        om = motion.omega(t)
        h.add_attitude(AttitudeSample(t, t, rot_to_quat(motion.R(t) @ so3_exp(err)),
                                      om + rng.normal(0.0, gyro_sigma, 3)))
        h.add_gyro(ImuSample(t, t, om + rng.normal(0.0, gyro_sigma, 3), np.zeros(3)))
    return h


def _pair_errors(motion, h, fused):
    """Error of the rotation between frames 40 ms apart, as a rate (rad/s)."""
    out = []
    for t0 in np.arange(0.3, 3.7, 0.04):
        R0, R1 = h.pair(t0, t0 + 0.04, fused=fused)
        true = motion.R(t0).T @ motion.R(t0 + 0.04)
        out.append(np.linalg.norm(so3_log(true.T @ (R0.T @ R1))) / 0.04)
    return np.array(out)


def test_noisy_rates_precise_attitudes_the_fit_beats_hermite():
    h = _history(SLOW, np.random.default_rng(4))
    e_h, e_f = _pair_errors(SLOW, h, False), _pair_errors(SLOW, h, True)
    assert np.median(e_f) < 0.5 * np.median(e_h)
    assert np.percentile(e_f, 95) < 0.5 * np.percentile(e_h, 95)


def test_fast_swing_the_fit_follows_it_better_than_hermite():
    h = _history(SWING, np.random.default_rng(5))
    e_h, e_f = _pair_errors(SWING, h, False), _pair_errors(SWING, h, True)
    assert np.median(e_f) < 0.5 * np.median(e_h)
    assert np.percentile(e_f, 95) < 0.7 * np.percentile(e_h, 95)


def test_constant_rate_is_exact_and_gaps_are_none():
    omega = np.array([0.5, -1.2, 3.49])
    h = AttitudeHistory()
    for t in np.arange(0.0, 2.0, 1 / 15):
        h.add(float(t), rot_to_quat(so3_exp(omega * t)), omega)
    for t0 in (0.05, 0.5, 1.31, 1.9):
        R0, R1 = h.pair(t0, t0 + 0.04, fused=True)
        assert np.linalg.norm(so3_log(R0.T @ so3_exp(omega * t0))) < 1e-9
        assert np.linalg.norm(so3_log((R0.T @ R1).T @ so3_exp(omega * 0.04))) < 1e-9
    assert h.pair(-0.1, 0.0, fused=True) is None  # before the first sample
    assert h.pair(1.9, 2.5, fused=True) is None  # beyond the extrapolation


def test_imu_samples_between_the_attitudes_are_used():
    """Attitudes at 10 Hz with noisy rates during the swing; 100 Hz IMU gyro samples inside the
    segment let the fit follow the motion the two end rates cannot describe."""
    rng = np.random.default_rng(7)
    nodes_t = np.arange(0.0, 0.45, 0.1)
    Rs = [SWING.R(t) for t in nodes_t]
    oms = [SWING.omega(t) + rng.normal(0.0, 0.003, 3) for t in nodes_t]
    g_t = np.arange(0.0, 0.4001, 0.01)
    gyro = [SWING.omega(t) + rng.normal(0.0, 0.003, 3) for t in g_t]
    kw = dict(gyro_sigma_rad_s=0.003, attitude_walk_rad_rthz=1e-4, inner=(1, 2))
    with_imu = fit_rotation_curve(nodes_t, Rs, oms, 1, g_t, gyro, **kw)
    without = fit_rotation_curve(nodes_t, Rs, oms, 1, [], [], **kw)

    def err(c):
        out = 0.0
        for t0 in (0.11, 0.13, 0.15):
            true = SWING.R(t0).T @ SWING.R(t0 + 0.04)
            out += np.linalg.norm(so3_log(true.T @ (c.R_ned_frd(t0).T @ c.R_ned_frd(t0 + 0.04))))
        return out

    assert err(with_imu) < 0.2 * err(without)
    with pytest.raises(ValueError):
        fit_rotation_curve(nodes_t[:1], Rs[:1], oms[:1], 0, [], [], gyro_sigma_rad_s=0.003,
                           attitude_walk_rad_rthz=1e-4)


def test_refinement_recovers_a_rotation_error_injected_in_the_prior():
    """The de-rotation missed 0.05 rad/s about x: the joint fit finds it and w's error drops."""
    rng = np.random.default_rng(11)
    P = cap_points_local(384, np.radians(20.0))
    eta = np.array([0.0, 0.0, 1.0])
    V, d = np.array([0.3, 0.1, 0.05]), 5.0
    missed = np.array([0.05, -0.02, 0.0])
    F = sphere_flow(P, missed, V, eta, d)  # the flow left after a de-rotation that missed `missed`
    F += rng.normal(0.0, 0.0025, F.shape)  # per-point flow noise of a 320x240 track
    F -= P * np.einsum("ij,ij->i", P, F)[:, None]
    ref = refine_rotation(P, F, eta, prior_sigma_rad_s=0.05)
    assert ref is not None
    # sphere_flow's rotational term is -omega x p = p x omega: the fitted rate is the missed one
    assert np.linalg.norm(ref.delta_omega_frd - missed) < 0.3 * np.linalg.norm(missed)
    assert np.linalg.norm(ref.delta_omega_frd - missed) < 3.0 * np.sqrt(np.trace(ref.cov))
    w_true = V / d
    before = fit_translational_flow(P, F, eta).x
    after = fit_translational_flow(P, F - np.cross(P, ref.delta_omega_frd), eta).x
    assert np.linalg.norm(after - w_true) < 0.2 * np.linalg.norm(before - w_true)
    # a tight prior keeps the correction small: the image alone cannot overrule a good attitude
    tight = refine_rotation(P, F, eta, prior_sigma_rad_s=1e-4)
    assert tight is not None and np.linalg.norm(tight.delta_omega_frd) < 0.002
    assert refine_rotation(P[:5], F[:5], eta, 0.05) is None


def test_frontend_refinement_removes_an_attitude_rate_error():
    """Rendered frames; the attitude history turns 0.03 rad/s too fast about x. With the
    refinement on (a loose prior) the front-end finds that rate in the image and w's error drops."""
    from groundstation.core.frontend import FlowFrontEnd, FrontEndParams
    from tests.vision.scenes import flat_scene

    scene = flat_scene(noise_std=3.0)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.1, 0.0]),
                    amp_rad=(0.05, 0.04, 0.1), freq_hz=(0.7, 0.5, 0.3))
    bad = np.array([0.03, 0.0, 0.0])
    h = AttitudeHistory(horizon_s=10.0)
    for t in np.arange(-0.5, 1.5, 1 / 15):
        t = float(t)
        h.add_attitude(AttitudeSample(t, t, rot_to_quat(motion.R(t) @ so3_exp(bad * t)),
                                      motion.omega(t) + bad))
    errs, corr = {}, []
    for refine in (False, True):
        fe = FlowFrontEnd(FrontEndParams(fuse_attitude=True, refine_rotation=refine,
                                         rotation_prior_sigma_rad_s=0.05),
                          scene.camera)
        rng = np.random.default_rng(2)
        e = []
        for k in range(12):
            t = k / 25.0
            m = fe.process(scene.render(motion, t, rng), t, h)
            if m is not None:
                w_true = scene.truth_w(motion, m.t_meas_s)
                e.append(np.linalg.norm(m.w_ned - w_true) / np.linalg.norm(w_true))
                if refine:
                    corr.append(fe.stats.last_rotation_correction_rad_s.copy())
        errs[refine] = float(np.median(e))
    assert errs[False] > 0.05  # the injected error is there: ~0.03 rad/s against w ~ 0.32 1/s
    assert errs[True] < 0.3 * errs[False]
    # the correction is the injected rate, up to the image's precision (~0.01 rad/s here)
    assert abs(np.linalg.norm(np.median(corr, axis=0)) - 0.03) < 0.012


def test_far_beyond_the_newest_sample_the_pair_is_the_hermite_extrapolation():
    h = _history(SLOW, np.random.default_rng(9))
    t_last = h.t_last_s
    far = h.pair(t_last - 0.02, t_last + 0.06, fused=True)  # 0.06 s > half a period (0.033 s)
    herm = h.pair(t_last - 0.02, t_last + 0.06, fused=False)
    assert far is not None and herm is not None
    assert np.allclose(far[0], herm[0]) and np.allclose(far[1], herm[1])
    near = h.pair(t_last - 0.03, t_last + 0.01, fused=True)
    assert near is not None and not np.allclose(near[0], h.pair(t_last - 0.03, t_last + 0.01)[0],
                                                atol=1e-12)
