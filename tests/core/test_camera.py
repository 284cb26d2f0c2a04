"""Spherical camera: pixel <-> sphere for pinhole and fisheye, against OpenCV and finite differences."""

import cv2
import numpy as np
import pytest

from groundstation.core.camera import (
    CameraKind,
    CameraModel,
    cam_to_pixel,
    pinhole_from_fov,
    pixel_to_cam_ray,
    pixel_to_sphere,
    pixel_to_sphere_jacobian,
    sphere_to_pixel,
)
from groundstation.core.frames import camera_mount
from groundstation.core.window import visible_cap_points

PINHOLE = CameraModel(
    CameraKind.PINHOLE,
    640,
    480,
    500.0,
    505.0,
    322.0,
    238.5,
    (-0.28, 0.09, 0.001, -0.0005, -0.01),
    camera_mount(10.0, -5.0, 3.0),
)
FISHEYE = CameraModel(CameraKind.FISHEYE, 640, 480, 210.0, 211.0, 319.0, 241.0, (0.05, -0.01, 0.002, -0.0004))


def _grid(cam, n=15, margin=5):
    u, v = np.meshgrid(
        np.linspace(margin, cam.width_px - 1 - margin, n), np.linspace(margin, cam.height_px - 1 - margin, n)
    )
    return np.column_stack([u.ravel(), v.ravel()])


@pytest.mark.parametrize("cam", [PINHOLE, FISHEYE], ids=["pinhole", "fisheye"])
def test_pixel_sphere_round_trip(cam):
    uv = _grid(cam)
    p = pixel_to_sphere(uv, cam)
    assert np.allclose(np.linalg.norm(p, axis=1), 1.0)
    uv2, vis = sphere_to_pixel(p, cam)
    assert vis.all()
    assert np.max(np.abs(uv2 - uv)) < 1e-8


@pytest.mark.parametrize("cam", [PINHOLE, FISHEYE], ids=["pinhole", "fisheye"])
def test_projection_agrees_with_opencv(cam):
    rng = np.random.default_rng(3)
    rays = pixel_to_cam_ray(_grid(cam, 9, 20), cam)
    rays = rays[rays[:, 2] > 0.2]  # OpenCV's fisheye model uses atan(r/z): only in front
    rays = rays * rng.uniform(0.5, 20.0, (len(rays), 1))
    uv, _ = cam_to_pixel(rays, cam)
    rvec = np.zeros(3)
    tvec = np.zeros(3)
    if cam.kind is CameraKind.PINHOLE:
        ref, _ = cv2.projectPoints(
            np.ascontiguousarray(rays.reshape(-1, 1, 3)), rvec, tvec, cam.K, np.array(cam.dist)
        )
    else:
        ref, _ = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), rvec, tvec, cam.K, np.array(cam.dist))
    assert np.max(np.abs(ref.reshape(-1, 2) - uv)) < 1e-6
    # and the inverse against OpenCV's undistortion
    if cam.kind is CameraKind.PINHOLE:
        und = cv2.undistortPoints(
            uv.reshape(-1, 1, 2),
            cam.K,
            np.array(cam.dist),
            None,
            None,
            None,
            (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
        )
    else:
        und = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(cam.dist))
    m = np.column_stack([und.reshape(-1, 2), np.ones(len(uv))])  # rays in front only
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    assert np.max(np.abs(m - pixel_to_cam_ray(uv, cam))) < 1e-7


def test_pinhole_from_fov_and_world_point():
    cam = pinhole_from_fov(320, 240, 70.0)
    assert np.isclose(np.degrees(cam.hfov_rad), 70.0)
    # a body-frame point straight below projects to the principal point; one forward goes image-up
    uv, vis = sphere_to_pixel(np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]]), cam)
    assert vis.all() and np.allclose(uv[0], [cam.cx, cam.cy])
    assert uv[1, 1] < cam.cy and np.isclose(uv[1, 0], cam.cx)
    assert np.isclose(cam.cy - uv[1, 1], cam.fy * 0.2)


def test_behind_camera_is_invisible():
    uv, vis = sphere_to_pixel(np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]), pinhole_from_fov(320, 240, 70))
    assert not vis.any()


@pytest.mark.parametrize("cam", [PINHOLE, FISHEYE], ids=["pinhole", "fisheye"])
def test_jacobian_maps_pixel_steps_to_sphere_steps(cam):
    uv = _grid(cam, 7, 30)
    J = pixel_to_sphere_jacobian(uv, cam)
    p = pixel_to_sphere(uv, cam)
    assert np.max(np.abs(np.einsum("ij,ijk->ik", p, J))) < 1e-9  # tangent to the sphere
    step = np.array([0.3, -0.2])
    dp = pixel_to_sphere(uv + step, cam) - p
    pred = J @ step
    assert np.max(np.linalg.norm(dp - pred, axis=1)) < 1e-3 * np.max(np.linalg.norm(dp, axis=1))


def test_scaled_camera_keeps_rays():
    cam = pinhole_from_fov(320, 240, 70.0)
    big = cam.scaled(640, 480)
    p = pixel_to_sphere(np.array([[10.0, 20.0]]), cam)
    p2 = pixel_to_sphere(np.array([[2 * 10.0 + 0.5, 2 * 20.0 + 0.5]]), big)
    assert np.allclose(p, p2, atol=1e-12)


def test_window_visibility_at_tilt():
    cam = pinhole_from_fov(320, 240, 70.0)
    eta_level = np.array([0.0, 0.0, 1.0])
    _, _, vis = visible_cap_points(384, np.radians(20), eta_level, cam)
    assert vis.all()
    # rolled 25°: the vertical seen in the body frame leaves the window partly out of the image
    roll = np.radians(25)
    eta_body = np.array([0.0, np.sin(roll), np.cos(roll)])
    _, uv, vis = visible_cap_points(384, np.radians(20), eta_body, cam)
    assert 0.3 < vis.mean() < 1.0
    assert np.all(
        np.isnan(uv[~vis, 0])
        | (uv[~vis, 0] > 319)
        | (uv[~vis, 0] < 0)
        | (uv[~vis, 1] < 0)
        | (uv[~vis, 1] > 239)
    )


def test_invalid_camera_rejected():
    with pytest.raises(ValueError):
        CameraModel(CameraKind.PINHOLE, 320, 240, -1.0, 1.0, 0, 0)
    with pytest.raises(ValueError):
        CameraModel(CameraKind.PINHOLE, 320, 240, 100.0, 100.0, float("nan"), 0)
    with pytest.raises(ValueError):
        CameraModel(CameraKind.FISHEYE, 320, 240, 100.0, 100.0, 0, 0, (0, 0, 0, 0, 0))
