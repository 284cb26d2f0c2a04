"""Frames: property tests of rotations, quaternions and Euler angles (MAVLink ZYX)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from groundstation.core import frames as F

angle = st.floats(-np.pi, np.pi, allow_nan=False)
pitch = st.floats(-1.55, 1.55, allow_nan=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def quats(draw):
    q = np.array([draw(unit) for _ in range(4)])
    if np.linalg.norm(q) < 1e-3:
        q = np.array([1.0, 0.0, 0.0, 0.0])
    return F.quat_normalize(q)


@given(quats())
def test_quat_rot_round_trip(q):
    R = F.quat_to_rot(q)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    q2 = F.rot_to_quat(R)
    assert np.allclose(q2, q, atol=1e-9) or np.allclose(q2, -q, atol=1e-9)


@given(quats(), quats())
def test_quat_product_is_matrix_product(q, r):
    assert np.allclose(F.quat_to_rot(F.quat_multiply(q, r)), F.quat_to_rot(q) @ F.quat_to_rot(r),
                       atol=1e-12)


@given(quats(), st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_quat_rotate_and_conjugate(q, v):
    v = np.array(v)
    w = F.quat_rotate(q, v)
    assert np.allclose(F.quat_rotate(F.quat_conjugate(q), w), v, atol=1e-9)
    assert np.isclose(np.linalg.norm(w), np.linalg.norm(v))


@given(angle, pitch, angle)
def test_euler_round_trips(roll, pitch_, yaw):
    R = F.euler_to_rot(roll, pitch_, yaw)
    assert np.allclose(F.rot_to_euler(R), (roll, pitch_, yaw), atol=1e-9) or np.isclose(abs(roll), np.pi)
    assert np.allclose(F.quat_to_rot(F.euler_to_quat(roll, pitch_, yaw)), R, atol=1e-12)


def test_euler_convention_is_zyx_body_to_ned():
    # yaw 90°: body x (forward) points east
    assert np.allclose(F.euler_to_rot(0, 0, np.pi / 2) @ F.E1, F.E2, atol=1e-12)
    # pitch up 30°: body x points up (negative down component), body z tilts forward
    R = F.euler_to_rot(0, np.radians(30), 0)
    assert R[2, 0] < 0 and np.isclose(R[2, 0], -0.5)
    # roll right 30°: body y points down
    assert F.euler_to_rot(np.radians(30), 0, 0)[2, 1] > 0


@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_so3_exp_log(r):
    r = np.array(r)
    R = F.so3_exp(r)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(F.so3_exp(F.so3_log(R)), R, atol=1e-9)
    assert np.allclose(F.quat_to_rot(F.quat_from_rotvec(r)), R, atol=1e-12)


@given(quats(), st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.floats(0.001, 0.5))
def test_integrate_quat_matches_exponential(q, w, dt):
    q1 = F.integrate_quat(q, np.array(w), dt)
    assert np.allclose(F.quat_to_rot(q1), F.quat_to_rot(q) @ F.so3_exp(np.array(w) * dt), atol=1e-9)


@given(quats(), quats(), st.floats(0, 1))
def test_slerp_endpoints_and_geodesic(q0, q1, s):
    assert np.allclose(F.quat_to_rot(F.quat_slerp(q0, q1, 0.0)), F.quat_to_rot(q0), atol=1e-9)
    assert np.allclose(F.quat_to_rot(F.quat_slerp(q0, q1, 1.0)), F.quat_to_rot(q1), atol=1e-6)
    R0, R1 = F.quat_to_rot(q0), F.quat_to_rot(q1)
    Rs = F.quat_to_rot(F.quat_slerp(q0, q1, s))
    expected = R0 @ F.so3_exp(s * F.so3_log(R0.T @ R1))
    if np.linalg.norm(F.so3_log(R0.T @ R1)) < np.pi - 1e-3:
        assert np.allclose(Rs, expected, atol=1e-6)


@given(st.lists(unit, min_size=3, max_size=3))
def test_rot_z_to(v):
    v = np.array(v)
    if np.linalg.norm(v) < 1e-3:
        return
    R = F.rot_z_to(v)
    assert np.allclose(R[:, 2], v / np.linalg.norm(v), atol=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)


@given(st.floats(0, 1.4), st.floats(-np.pi, np.pi))
def test_appendix_frame(alpha, beta):
    R = F.rot_appendix(alpha, beta)
    assert np.allclose(R[:, 2], F.spherical_direction(alpha, beta))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_skew_and_camera_mount():
    a, b = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.7, -1.1])
    assert np.allclose(F.skew(a) @ b, np.cross(a, b))
    assert np.allclose(F.unskew(F.skew(a)), a)
    down = F.camera_mount()
    assert np.allclose(down, F.R_FRD_CAM_DOWN)
    assert np.allclose(down @ F.E3, F.E3)  # optical axis = body down
    assert np.allclose(down @ np.array([0, -1.0, 0]), F.E1)  # image up = body forward
    fwd = F.camera_mount(pitch_deg=30.0) @ F.E3
    assert fwd[0] > 0 and np.isclose(np.degrees(np.arccos(fwd[2])), 30.0)


def test_frame_from_normal_and_heading():
    n = F.spherical_direction(np.radians(14), 0.0)
    R = F.frame_from_normal_and_heading(n, F.E1)
    assert np.allclose(R[:, 2], n)
    assert R[0, 0] > 0 and abs(R[:, 0] @ n) < 1e-12
    assert np.isclose(np.linalg.det(R), 1.0)
