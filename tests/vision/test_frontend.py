"""Flow front-end on the simulator's exact renders (drivers.sim.render) with recorded truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from groundstation.core.frontend import FlowFrontEnd, FrontEndParams
from groundstation.core.measurement import FlowEstimator, FrontEndStatus
from groundstation.core.window import visible_cap_points
from tests.vision.scenes import Motion, flat_scene, paper_camera, ramp_scene


def _run(scene, motion, n_frames, params=None, t0=0.0, rate_hz=25.0, v_known=False, seed=1,
         hist_rate_hz=15.0, **kw):
    hist = motion.history(t0 - 0.5, t0 + n_frames / rate_hz + 0.5, rate_hz=hist_rate_hz)
    fe = FlowFrontEnd(params or FrontEndParams(), scene.camera)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_frames):
        t = t0 + k / rate_hz
        img = scene.render(motion, t, rng)
        meas = fe.process(img, t, hist, v_ned=motion.v_ned if v_known else None, seq=k, **kw)
        if meas is not None:
            out.append(meas)
    return fe, out


def _rel_errors(scene, motion, meas_list, attr="w_ned"):
    errs = []
    for m in meas_list:
        w_true = scene.truth_w(motion, m.t_meas_s)
        errs.append((getattr(m.main, attr) - w_true) / np.linalg.norm(w_true))
    return np.array(errs)


@pytest.mark.parametrize("d_m, v_mps, noise", [(1.0, 0.3, 0.0), (5.0, 0.5, 0.0), (1.0, 0.3, 3.0)])
def test_w_is_unbiased_on_flat_ground(d_m, v_mps, noise):
    scene = flat_scene(noise_std=noise)
    motion = Motion(np.array([0.0, 0.0, -d_m]), np.array([0.8 * v_mps, 0.6 * v_mps, 0.0]),
                    amp_rad=(0.08, 0.06, 0.2))
    fe, ms = _run(scene, motion, 40)
    assert len(ms) == 39 and fe.stats.by_status == {"first_frame": 1, "ok": 39}
    e = _rel_errors(scene, motion, ms)
    # no bias on w_x, w_y or w_z (relative to |w|), and each measurement within a few per mille
    assert np.all(np.abs(e.mean(axis=0)) < 0.003), e.mean(axis=0)
    assert np.median(np.abs(e)) < 0.005
    for m in ms:
        assert m.main.n_inliers > 300 and m.coverage == 1.0
        assert m.t0_s < m.t_meas_s < m.t1_s
        assert m.uv0_px.shape == m.uv1_px.shape and m.flow_px.shape[1] == 2
    # the paper's window average agrees on full windows
    e10 = _rel_errors(scene, motion, ms, attr="w_eq10_ned")
    assert np.all(np.abs(e10.mean(axis=0)) < 0.004)
    # its covariance is not absurd: the errors are at most a few sigma
    z = [np.linalg.norm(np.linalg.cholesky(np.linalg.inv(m.w_cov_ned)).T @ (m.w_ned - scene.truth_w(
        motion, m.t_meas_s))) for m in ms]
    assert np.median(z) < 6.0


def test_partial_window_at_large_tilt_stays_unbiased():
    """Rolled 24°: part of the 20° cap around the vertical leaves the 70° image (15° margin)."""
    scene = flat_scene(noise_std=2.0)
    motion = Motion(np.array([0.0, 0.0, -2.0]), np.array([0.4, 0.0, 0.0]),
                    amp_rad=(0.02, 0.02, 0.0),
                    mean_rad=(np.radians(24.0), 0.0, 0.0))
    _, ms = _run(scene, motion, 30)
    cov = np.array([m.coverage for m in ms])
    assert np.all(cov < 0.9) and np.all(cov > 0.3)
    e = _rel_errors(scene, motion, ms)
    assert np.all(np.abs(e.mean(axis=0)) < 0.005), e.mean(axis=0)
    assert np.median(np.abs(e)) < 0.01


def test_fast_rotation_with_the_gyro_prediction():
    """200 °/s yaw: 30+ px of rotational motion per frame at 320x240; the prediction keeps LK on."""
    scene = flat_scene(noise_std=2.0)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.0, 0.0]),
                    yaw_rate_rad_s=np.radians(200.0), amp_rad=(0.03, 0.03, 0.0))
    fe, ms = _run(scene, motion, 30)
    assert len(ms) == 29
    e = _rel_errors(scene, motion, ms)
    assert np.median(np.abs(e)) < 0.01
    assert np.all(np.abs(e.mean(axis=0)) < 0.005)
    # the image rotation agrees with the gyro: exactly about the optical axis, and up to the
    # translational flow (which a 20° window confounds with roll and pitch) about the others
    for m in ms:
        w = np.linalg.norm(scene.truth_w(motion, m.t_meas_s))
        assert abs(m.omega_img_frd[2] - m.omega_frd[2]) < 0.01 * abs(m.omega_frd[2])
        assert np.linalg.norm(m.omega_img_frd - m.omega_frd) < 1.3 * w
    # after the first pair the prediction is good enough for the finest level alone
    assert fe.stats.last_levels <= 1


@pytest.mark.parametrize("fb_fraction", [FrontEndParams().fb_fraction, 1.0])
def test_forward_backward_check_and_robust_fit_reject_bad_tracks(fb_fraction):
    """In the second frame one region changes its texture (occlusion: the forward-backward check
    fails there) and a textured object moves against the terrain (tracked consistently, so the
    robust fit rejects it). The flow stays right, whether the check runs on the worst-matched
    points (the default) or on every point."""
    scene = flat_scene(noise_std=1.0)
    motion = Motion(np.array([0.0, 0.0, -1.5]), np.array([0.4, 0.1, 0.0]))
    hist = motion.history(-0.5, 1.0)
    fe = FlowFrontEnd(FrontEndParams(fb_fraction=fb_fraction), scene.camera)
    rng = np.random.default_rng(2)
    patch = cv2.GaussianBlur(rng.integers(0, 255, (60, 60)).astype(np.uint8), (0, 0), 1.5)
    other = cv2.GaussianBlur(rng.integers(0, 255, (50, 50)).astype(np.uint8), (0, 0), 1.5)
    img0 = scene.render(motion, 0.0)
    img1 = scene.render(motion, 0.04)
    img0[90:150, 150:210] = patch
    img1[96:156, 142:202] = patch  # moved by (-8, +6) px: not the terrain's motion
    img1[60:110, 90:140] = other  # new texture: nothing there matches frame 0
    fe.process(img0, 0.0, hist)
    m = fe.process(img1, 0.04, hist)
    assert m is not None

    def inside(x0, x1, y0, y1, margin=11):
        u, v = m.uv0_px[:, 0], m.uv0_px[:, 1]
        return (u > x0 + margin) & (u < x1 - margin) & (v > y0 + margin) & (v < y1 - margin)

    # the sampled points that fall in the occluded region (the window as the front-end samples it)
    down_b = motion.R(0.0).T @ np.array([0, 0, 1.0])
    _, uv_all, vis = visible_cap_points(384, np.radians(20.0), down_b, scene.camera)
    uv_all = uv_all[vis]
    n_occluded = int(np.sum((uv_all[:, 0] > 101) & (uv_all[:, 0] < 129) & (uv_all[:, 1] > 71)
                            & (uv_all[:, 1] < 99)))
    assert n_occluded > 5
    # almost none of the occluded points survive tracking and the check
    assert np.sum(inside(90, 140, 60, 110)) <= 0.2 * n_occluded
    assert m.fb_rejected + m.lk_failed >= 0.8 * n_occluded
    # the moving object's points are tracked but are outliers of the fit
    moving = inside(150, 210, 90, 150)
    assert moving.sum() > 5 and not np.any(m.inlier_px[moving])
    e = (m.w_ned - scene.truth_w(motion, m.t_meas_s)) / np.linalg.norm(scene.truth_w(motion, 0.02))
    assert np.linalg.norm(e) < 0.02


def test_ramp_gain_tensor_and_plane_fit():
    """Over a 14° ramp the vertical window's flow is not v/d (the paper's ŵ, eq. 18-19), but the
    gain tensor predicts it exactly, and with the velocity known the plane fit gives d and eta'."""
    scene = ramp_scene(14.0, noise_std=1.0, flat_before_m=-100.0)
    motion = Motion(np.array([0.0, 0.0, -3.0]), np.array([0.5, 0.0, 0.0]),
                    amp_rad=(0.03, 0.03, 0.05))
    _, ms = _run(scene, motion, 20, v_known=True)
    assert len(ms) == 19
    eta = scene.normal(motion, 0.0)
    for m in ms:
        d = scene.clearance(motion, m.t_meas_s)
        w_true = motion.v_ned / d
        model = np.einsum("j,jab->ab", eta, m.main.gain_ned) @ motion.v_ned / d
        assert np.linalg.norm(m.w_ned - model) < 0.01 * np.linalg.norm(w_true)
        # the misaligned window is biased, by much more than the noise
        assert np.linalg.norm(m.w_ned - w_true) > 0.05 * np.linalg.norm(w_true)
    n = np.mean([m.n_fit_ned for m in ms], axis=0)
    assert abs(1.0 / np.linalg.norm(n) - scene.clearance(motion, 0.4)) < 0.05 * 3.0
    slope = np.degrees(np.arccos(n[2] / np.linalg.norm(n)))
    assert abs(slope - 14.0) < 1.5


def test_window_centred_on_the_normal_and_extra_windows():
    scene = ramp_scene(14.0, noise_std=1.0, flat_before_m=-100.0)
    motion = Motion(np.array([0.0, 0.0, -3.0]), np.array([0.5, 0.0, 0.0]),
                    amp_rad=(0.03, 0.03, 0.05))
    eta = scene.normal(motion, 0.0)
    params = FrontEndParams(extra_zenith_rad=(np.radians(-15.0),), estimator=FlowEstimator.EQ10)
    _, ms = _run(scene, motion, 12, params=params, window_axis_ned=eta,
                 course_ned=np.array([1.0, 0, 0]))
    for m in ms:
        assert len(m.windows) == 2
        assert np.allclose(m.main.direction_ned, eta)
        w_true = scene.truth_w(motion, m.t_meas_s)
        # centred on the true normal: eq. (10) gives v/d directly
        assert np.linalg.norm(m.w_ned - w_true) < 0.01 * np.linalg.norm(w_true)
        # the second window is tilted 15° back from it, and its gain accounts for that
        w2 = m.windows[1]
        assert np.degrees(np.arccos(w2.direction_ned @ eta)) == pytest.approx(15.0, abs=1e-6)
        model = np.einsum("j,jab->ab", eta, w2.gain_ned) @ motion.v_ned / scene.clearance(
            motion, m.t_meas_s)
        assert np.linalg.norm(w2.w_ned - model) < 0.02 * np.linalg.norm(w_true)


def test_statuses_and_bad_input():
    scene = flat_scene()
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.0, 0.0]))
    hist = motion.history(0.0, 1.0)
    fe = FlowFrontEnd(FrontEndParams(), scene.camera)
    img = scene.render(motion, 0.0)
    assert fe.process(img, 0.0, hist) is None and fe.status is FrontEndStatus.FIRST_FRAME
    assert fe.process(np.zeros((10, 10), np.uint8), 0.04, hist) is None
    assert fe.status is FrontEndStatus.BAD_IMAGE
    assert fe.process(img.astype(np.float32), 0.04, hist) is None  # type: ignore[arg-type]
    bgr = cv2.cvtColor(scene.render(motion, 0.04), cv2.COLOR_GRAY2BGR)
    assert fe.process(bgr, 0.04, hist) is not None  # colour frames are fine
    assert fe.process(scene.render(motion, 0.6), 0.6, hist) is None
    assert fe.status is FrontEndStatus.GAP
    assert fe.process(scene.render(motion, 5.0), 5.0, hist) is None  # no attitude then
    assert fe.process(scene.render(motion, 5.04), 5.04, hist) is None
    assert fe.status is FrontEndStatus.NO_ATTITUDE
    blank = np.full_like(img, 128)  # no texture: a covered lens, darkness
    fe.reset()
    assert fe.process(blank, 0.1, hist) is None and fe.status is FrontEndStatus.NO_TEXTURE
    textured = scene.render(motion, 0.14)
    fe.process(textured, 0.14, hist)
    assert fe.process(textured.copy(), 0.18, hist) is None  # the same image again
    assert fe.status is FrontEndStatus.FROZEN
    assert fe.stats.by_status["no_attitude"] == 1


def test_other_image_sizes_and_distorted_camera():
    from groundstation.config import load_config

    cam = load_config(None, ["camera.file=cameras/pinhole-distorted-320.toml"]).camera.model_at()
    for camera in (paper_camera(640, 480), cam):
        scene = flat_scene(camera, noise_std=2.0)
        motion = Motion(np.array([0.0, 0.0, -2.0]), np.array([0.3, 0.3, 0.05]),
                        amp_rad=(0.05, 0.05, 0.1))
        _, ms = _run(scene, motion, 15)
        e = _rel_errors(scene, motion, ms)
        assert np.median(np.abs(e)) < 0.01
        assert np.all(np.abs(e.mean(axis=0)) < 0.006), e.mean(axis=0)


def _frozen_run(scene, motion, n_frames, frozen, *, fresh_noise, v_known=True, d_bound_m=3.0,
                check_truth=True):
    """Frames ``frozen`` repeat the image of the frame before them (the same pixels, or the same
    view with fresh sensor noise: a stuck camera behind a live encoder)."""
    hist = motion.history(-0.5, n_frames / 25.0 + 0.5, rate_hz=15.0)
    fe = FlowFrontEnd(FrontEndParams(), scene.camera)
    rng = np.random.default_rng(3)
    statuses, t_view = [], 0.0
    for k in range(n_frames):
        t = k / 25.0
        if k not in frozen:
            t_view = t
            img = scene.render(motion, t, rng)
        elif fresh_noise:
            img = scene.render(motion, t_view, rng)
        meas = fe.process(img, t, hist, v_ned=motion.v_ned if v_known else None, seq=k,
                          d_bound_m=d_bound_m)
        statuses.append(fe.status.value)
        if meas is not None and check_truth:  # each measurement is of genuine motion: true w
            w_true = scene.truth_w(motion, meas.t_meas_s)
            assert np.linalg.norm(meas.main.w_ned - w_true) < 0.05 * np.linalg.norm(w_true)
    return statuses


@pytest.mark.parametrize("fresh_noise", [False, True])
def test_frozen_frames_are_no_flow_when_the_gyro_says_it_turns(fresh_noise):
    scene = flat_scene(noise_std=2.0)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.0, 0.0]),
                    amp_rad=(0.08, 0.06, 0.2))
    frozen = set(range(10, 14))
    st = _frozen_run(scene, motion, 22, frozen, fresh_noise=fresh_noise, v_known=False,
                     d_bound_m=None)
    assert [st[k] for k in sorted(frozen)] == ["frozen"] * len(frozen)
    # the genuine frames around the freeze are measured, but for the first after it (it pairs
    # with old content: it ends the freeze and is the next one's reference)
    assert st[1:10] == ["ok"] * 9 and st[14:] == ["frozen"] + ["ok"] * 7, st


def test_frozen_frames_in_straight_flight_are_caught_by_the_velocity():
    """No rotation at all: only the velocity (over a bounded distance) says the view must move."""
    scene = flat_scene(noise_std=2.0)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.4, 0.0, 0.0]), amp_rad=(0.0, 0.0, 0.0))
    frozen = set(range(10, 30))  # longer than the translation prediction lasts (2 max_dt_s)
    st = _frozen_run(scene, motion, 36, frozen, fresh_noise=True, d_bound_m=3.0)
    assert st[10:31] == ["frozen"] * 21 and st[31:] == ["ok"] * 5, st
    # without the velocity bound the late frozen frames would be taken for w = 0
    st = _frozen_run(scene, motion, 36, frozen, fresh_noise=True, v_known=False, d_bound_m=None,
                     check_truth=False)
    assert "ok" in [st[k] for k in range(25, 30)]


def test_hovering_still_is_not_frozen():
    scene = flat_scene(noise_std=2.0)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 0.0]), amp_rad=(0.0, 0.0, 0.0))
    hist = motion.history(-0.5, 2.0, rate_hz=15.0)
    fe = FlowFrontEnd(FrontEndParams(), scene.camera)
    rng = np.random.default_rng(4)
    for k in range(20):
        fe.process(scene.render(motion, k / 25.0, rng), k / 25.0, hist, v_ned=motion.v_ned,
                   seq=k, d_bound_m=3.0)
    assert fe.stats.by_status == {"first_frame": 1, "ok": 19}
