"""Synthetic camera: exact geometry against per-pixel ray casting, the pinhole model and eq. (7)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.sim.render import Renderer, RenderOptions
from drivers.sim.terrain import Segment, SegmentKind, Terrain
from drivers.sim.texture import Texture, TextureSpec
from groundstation.core.camera import (
    CameraKind,
    CameraModel,
    pinhole_from_fov,
    pixel_to_cam_ray,
    pixel_to_sphere,
    pixel_to_sphere_jacobian,
)
from groundstation.core.flow import derotate, fit_translational_flow, sphere_flow
from groundstation.core.frames import camera_mount, euler_to_rot, so3_exp

CAM = pinhole_from_fov(320, 240, 70.0)
DISTORTED = CameraModel(CameraKind.PINHOLE, 320, 240, 230.0, 231.0, 161.0, 118.5,
                        (-0.25, 0.07, 0.001, -0.0005), camera_mount(5.0, -3.0, 2.0))
FISHEYE = CameraModel(CameraKind.FISHEYE, 320, 240, 110.0, 110.0, 159.5, 119.5,
                      (0.03, -0.005, 0.001, 0.0))
TEXTURE = Texture(TextureSpec(seed=3))
RAMP = Terrain.from_segments([Segment(SegmentKind.FLAT, 2.0),
                              Segment(SegmentKind.RAMP, 20.0, 0.25)],
                             z0_ned=0.1)
STEP = Terrain.from_segments([Segment(SegmentKind.FLAT, 1.0), Segment(SegmentKind.STEP, rise_m=0.3),
                              Segment(SegmentKind.FLAT, 5.0)], z0_ned=0.1)
LK = dict(winSize=(21, 21), maxLevel=3,
          criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4))


def _all_pixels(cam):
    uu, vv = np.meshgrid(np.arange(cam.width_px, dtype=float),
                         np.arange(cam.height_px, dtype=float))
    return np.column_stack([uu.ravel(), vv.ravel()])


def _reference(r: Renderer, p, R):
    """Per-pixel float64 ray casting through the core camera model + bilinear texture sampling.

    Texture level: the renderer's one level for an ideal pinhole; otherwise per pixel, from the
    pixel's footprint (range x angular size / sqrt(cos incidence), the angular size from the core
    model's Jacobian)."""
    cam = r.camera
    uv = _all_pixels(cam)
    rays = pixel_to_cam_ray(uv, cam)
    X, idx, rng_m = r.cast(rays, p, R)
    u, v = r.texture_coords(X, idx)
    ref = np.full(len(X), float(r.options.sky_value))
    hit = idx >= 0
    if r.ideal_pinhole:
        level = r.last_level
    else:
        J = pixel_to_sphere_jacobian(uv[hit], cam)
        alpha = np.sqrt(np.linalg.norm(np.cross(J[:, :, 0], J[:, :, 1]), axis=1))
        normals = np.array([r.planes[i].normal_ned for i in idx[hit]])
        rays_ned = rays[hit] @ (np.asarray(R) @ cam.R_frd_cam).T
        cos_g = np.abs(np.sum(normals * rays_ned, axis=1))
        level = r.texture.level_of(1.0) + np.log2(rng_m[hit] * alpha / np.sqrt(cos_g))
    ref[hit] = r.texture.sample(u[hit], v[hit], level)
    shape = (cam.height_px, cam.width_px)
    return ref.reshape(shape), idx.reshape(shape), rng_m.reshape(shape)


CASES = [
    ("flat-pinhole", CAM, Terrain.flat(0.1), [0.3, -0.2, -2.0], (0.05, -0.1, 0.3), (0,)),
    ("ramp-edge", CAM, RAMP, [2.0, 0.3, -1.0], (0.02, 0.1, 0.1), (0, 1)),
    ("step", CAM, STEP, [0.6, 0.0, -0.9], (0.0, 0.15, 0.0), (0, 1, 2)),
    ("distorted-ramp", DISTORTED, RAMP, [1.8, 0.0, -1.2], (0.0, 0.05, 0.0), (0, 1)),
    ("fisheye-flat", FISHEYE, Terrain.flat(0.1), [0.0, 0.0, -1.5], (0.1, 0.0, 0.0), (0,)),
]


@pytest.mark.parametrize("name,cam,terrain,p,eul,planes", CASES, ids=[c[0] for c in CASES])
def test_render_agrees_with_per_pixel_ray_casting(name, cam, terrain, p, eul, planes):
    r = Renderer(cam, terrain, TEXTURE)
    R = euler_to_rot(*eul)
    img = r.render(p, R)
    assert img.shape == (cam.height_px, cam.width_px) and img.dtype == np.uint8
    assert set(r.last_planes) == set(planes)
    ref, idx, rng_m = _reference(r, p, R)
    assert set(np.unique(idx[idx >= 0]).tolist()) == set(planes)
    err = np.abs(img.astype(float) - ref)
    # interior pixels (away from facet boundaries, where one pixel may go either way), and not
    # grazing the horizon (beyond 8 heights the renderer caps its level span)
    edge = cv2.dilate((cv2.Laplacian(idx.astype(np.float32), cv2.CV_32F) != 0).astype(np.uint8),
                      np.ones((3, 3), np.uint8)).astype(bool)
    inner = ~edge & (rng_m < 8.0 * abs(p[2] - 0.1))
    assert inner.mean() > 0.9
    assert np.mean(err[inner]) < 0.6, name
    assert np.percentile(err[inner], 99.9) < 2.0, name
    assert np.mean(edge) < 0.05
    shift, _ = cv2.phaseCorrelate(img.astype(np.float64), ref)
    assert np.hypot(*shift) < 0.02
    assert img.std() > 20.0  # random contrast


def test_single_plane_fast_path_is_the_homography():
    r = Renderer(CAM, Terrain.flat(0.1), TEXTURE)
    r.render([0, 0, -1.0], np.eye(3))
    assert r.last_planes == (0,)
    # far from the ramp edge the ramp terrain also renders with one warp
    r2 = Renderer(CAM, RAMP, TEXTURE)
    r2.render([-3.0, 0, -1.0], np.eye(3))
    assert r2.last_planes == (0,)


def _grid_points(cam, n=12, margin=30):
    u, v = np.meshgrid(np.linspace(margin, cam.width_px - 1 - margin, n),
                       np.linspace(margin, cam.height_px - 1 - margin, n))
    return np.column_stack([u.ravel(), v.ravel()]).astype(np.float32)


def _track(img0, img1, uv0):
    uv1, st, _ = cv2.calcOpticalFlowPyrLK(img0, img1, uv0.reshape(-1, 1, 2), None, **LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(img1, img0, uv1, None, **LK)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (
        np.linalg.norm(back.reshape(-1, 2) - uv0, axis=1) < 0.05)
    return uv1.reshape(-1, 2).astype(float), ok


@pytest.mark.parametrize("cam", [CAM, DISTORTED], ids=["pinhole", "distorted"])
def test_world_points_appear_where_the_camera_model_projects_them(cam):
    """Track features between two renders from different poses; every tracked pixel must be where
    the core camera model projects the world point seen at the first pixel (< 0.1 px)."""
    r = Renderer(cam, Terrain.flat(0.1), TEXTURE)
    pA, RA = np.array([0.0, 0.0, -1.5]), euler_to_rot(0.02, -0.03, 0.1)
    pB, RB = pA + np.array([0.04, -0.03, 0.02]), RA @ so3_exp([0.01, -0.015, 0.02])
    imgA, imgB = r.render(pA, RA), r.render(pB, RB)
    uvA = _grid_points(cam)
    X, idx, _ = r.cast(pixel_to_cam_ray(uvA, cam), pA, RA)
    assert (idx == 0).all()
    uv_pred, vis = r.project(X, pB, RB)
    uv_meas, ok = _track(imgA, imgB, uvA)
    ok &= vis
    assert ok.mean() > 0.9
    err = np.linalg.norm(uv_meas[ok] - uv_pred[ok], axis=1)
    assert np.median(err) < 0.05
    assert np.percentile(err, 90) < 0.1
    # and the projection of the cast point is the pixel itself (geometry round trip)
    uv_back, _ = r.project(X, pA, RA)
    assert np.max(np.abs(uv_back - uvA)) < 1e-6


def test_flow_between_two_renders_matches_eq7():
    """LK flow between renders 40 ms apart against the spherical flow of eq. (7)."""
    r = Renderer(CAM, RAMP, TEXTURE)
    p0 = np.array([-1.0, 0.2, -1.9])
    R0 = euler_to_rot(0.03, -0.05, 0.2)
    v_ned = np.array([0.5, 0.1, -0.1])
    omega = np.array([0.2, -0.3, 0.1])
    dt = 0.04
    p1, R1 = p0 + v_ned * dt, R0 @ so3_exp(omega * dt)
    img0, img1 = r.render(p0, R0), r.render(p1, R1)
    assert r.last_planes == (0,)
    uv0 = _grid_points(CAM, 16, 25)
    uv1, ok = _track(img0, img1, uv0)
    assert ok.mean() > 0.9
    q0 = pixel_to_sphere(uv0[ok], CAM)
    q1 = pixel_to_sphere(uv1[ok], CAM)
    pm = q0 + q1
    pm /= np.linalg.norm(pm, axis=1, keepdims=True)
    meas = (q1 - q0) / dt
    Rm = R0 @ so3_exp(omega * dt / 2)
    pmid = (p0 + p1) / 2
    plane = RAMP.planes[0]
    pred = sphere_flow(pm, omega, Rm.T @ v_ned, Rm.T @ plane.normal_ned, plane.distance(pmid))
    err = np.linalg.norm(meas - pred, axis=1)
    scale = np.median(np.linalg.norm(pred, axis=1))
    assert np.median(err) < 0.02 * scale
    assert np.percentile(err, 90) < 0.05 * scale
    # the translational flow recovered from the rendered images: V/d within 2 %
    fit = fit_translational_flow(pm, derotate(pm, meas, omega), Rm.T @ plane.normal_ned)
    w_true = (Rm.T @ v_ned) / plane.distance(pmid)
    assert np.linalg.norm(fit.x - w_true) < 0.02 * np.linalg.norm(w_true)


def test_texture_is_world_fixed_across_views_and_levels():
    """A terrain point keeps its intensity whatever the pose (up to the level blend of the finest
    octave): sample the same world points from two heights."""
    r = Renderer(CAM, Terrain.flat(0.1), TEXTURE)
    uv = _grid_points(CAM, 8, 40)
    pA, RA = np.array([0.0, 0.0, -1.0]), np.eye(3)
    XA, idx, _ = r.cast(pixel_to_cam_ray(uv, CAM), pA, RA)
    imgA = r.render(pA, RA).astype(float)
    # the same points seen from another pose at the same height: identical intensities
    pB, RB = np.array([0.05, 0.02, -1.0]), euler_to_rot(0.0, 0.0, 0.05)
    imgB = r.render(pB, RB).astype(float)
    uvB, vis = r.project(XA, pB, RB)
    vals_a, vals_b = (cv2.remap(img.astype(np.float32), q[:, 0].astype(np.float32)[None],
                                q[:, 1].astype(np.float32)[None], cv2.INTER_LINEAR).ravel()
                      for img, q in ((imgA, uv), (imgB, uvB)))
    assert np.all(vis)
    # bilinear interpolation of an 8-bit image of a band-limited texture
    assert np.median(np.abs(vals_a - vals_b)) < 2.0
    # textures sampled at two levels differ only by the finest octave's share of the contrast
    u, v = r.texture_coords(XA, idx)
    lv = r.texture.level_of(0.004)
    s0, s1 = r.texture.sample(u, v, lv), r.texture.sample(u, v, lv + 1.0)
    share = TEXTURE.spec.contrast_std / np.sqrt(TEXTURE.spec.octaves)
    assert np.std(s0 - s1) < 2.0 * share
    assert np.corrcoef(s0, s1)[0, 1] > 0.6


def test_noise_is_seeded_and_sky_is_filled():
    r1 = Renderer(CAM, Terrain.flat(0.1), TEXTURE, RenderOptions(noise_std=3.0),
                  rng=np.random.default_rng(5))
    r2 = Renderer(CAM, Terrain.flat(0.1), TEXTURE, RenderOptions(noise_std=3.0),
                  rng=np.random.default_rng(5))
    a = [r1.render([0, 0, -1.0], np.eye(3)) for _ in range(3)]
    b = [r2.render([0, 0, -1.0], np.eye(3)) for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    clean = Renderer(CAM, Terrain.flat(0.1), TEXTURE).render([0, 0, -1.0], np.eye(3))
    diff = a[0].astype(float) - clean
    assert 2.0 < diff.std() < 4.0
    # looking at the horizon: the upper part of the image is sky
    r = Renderer(CAM, Terrain.flat(0.1), TEXTURE, RenderOptions(sky_value=201))
    img = r.render([0, 0, -1.0], euler_to_rot(0.0, np.radians(80.0), 0.0))
    assert (img == 201).mean() > 0.2


def test_motion_blur_smooths_along_the_motion():
    r = Renderer(CAM, Terrain.flat(0.1), TEXTURE)
    poses = [(np.array([0.01 * k, 0.0, -1.0]), np.eye(3)) for k in range(8)]
    sharp = r.render(*poses[0]).astype(float)
    blur = r.render_exposure(poses).astype(float)
    # camera x = body right, image rows = body backward: motion north blurs along image rows (v)
    gv_s, gv_b = np.abs(np.diff(sharp, axis=0)).mean(), np.abs(np.diff(blur, axis=0)).mean()
    gu_s, gu_b = np.abs(np.diff(sharp, axis=1)).mean(), np.abs(np.diff(blur, axis=1)).mean()
    assert gv_b < 0.7 * gv_s
    assert gv_b / gv_s < gu_b / gu_s
