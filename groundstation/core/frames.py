"""Frames, rotations and quaternions.

Conventions (DESIGN.md): inertial NED, body FRD, camera optical frame (x right, y down, z along the
optical axis). Rotations are named ``R_to_from`` so that ``v_ned = R_ned_frd @ v_frd``. Quaternions are
``wxyz`` (MAVLink order) and, like ``R_ned_frd``, map body vectors into the inertial frame. Euler angles
follow MAVLink / aerospace ZYX: ``R_ned_frd = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

The paper's orientation matrix R (eq. 1-4, "from B to I") is ``R_ned_frd``; its attitude kinematics
``R_dot = R [Omega]x`` (eq. 3, with epsilon = 1) are integrated exactly by :func:`so3_exp`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Vec = NDArray[np.float64]
Mat = NDArray[np.float64]

E1 = np.array([1.0, 0.0, 0.0])
E2 = np.array([0.0, 1.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])
GRAVITY_MPS2 = 9.80665
"""standard gravity, m/s²; gravity is +g e3 in NED (the paper's m v̇ = −T R e3 + m g e3)"""

#: Downward camera on an FRD body: camera x (image right) = body right, camera y (image down) =
#: body backward, camera z (optical axis) = body down. Image "up" therefore looks forward.
R_FRD_CAM_DOWN: Mat = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def skew(v: ArrayLike) -> Mat:
    """Skew matrix ``[v]x`` with ``skew(v) @ x == cross(v, x)`` (the paper's Omega_x, eq. 3)."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def unskew(m: ArrayLike) -> Vec:
    """Inverse of :func:`skew` for the antisymmetric part of ``m``."""
    a = np.asarray(m, dtype=float)
    return 0.5 * np.array([a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1]])


def normalize(v: ArrayLike) -> Vec:
    """Unit vector along ``v``; raises ``ValueError`` for a zero or non-finite vector."""
    a = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"cannot normalise {a!r}")
    return a / n


# --- quaternions (w, x, y, z) ----------------------------------------------------------------------


def quat_normalize(q: ArrayLike) -> Vec:
    """Unit quaternion with a non-negative scalar part (one representative of ±q)."""
    a = normalize(q)
    return -a if a[0] < 0.0 else a


def quat_multiply(q: ArrayLike, r: ArrayLike) -> Vec:
    """Hamilton product ``q ⊗ r`` (rotation r first, then q: ``R(q⊗r) = R(q) @ R(r)``)."""
    w0, x0, y0, z0 = np.asarray(q, dtype=float)
    w1, x1, y1, z1 = np.asarray(r, dtype=float)
    return np.array(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
        ]
    )


def quat_conjugate(q: ArrayLike) -> Vec:
    """Conjugate (the inverse rotation for a unit quaternion)."""
    w, x, y, z = np.asarray(q, dtype=float)
    return np.array([w, -x, -y, -z])


def quat_to_rot(q_wxyz: ArrayLike) -> Mat:
    """Rotation matrix of a quaternion; ``quat_to_rot(q_ned_frd)`` is ``R_ned_frd``."""
    w, x, y, z = normalize(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_quat(R: ArrayLike) -> Vec:
    """Unit quaternion (w ≥ 0) of a rotation matrix (Shepperd's method, stable for all angles)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(q)


def quat_rotate(q_wxyz: ArrayLike, v: ArrayLike) -> Vec:
    """Rotate ``v`` by ``q`` (``quat_rotate(q_ned_frd, v_frd) == v_ned``)."""
    return quat_to_rot(q_wxyz) @ np.asarray(v, dtype=float)


def quat_slerp(q0: ArrayLike, q1: ArrayLike, s: float) -> Vec:
    """Spherical linear interpolation from ``q0`` (s = 0) to ``q1`` (s = 1) along the short arc."""
    a = normalize(q0)
    b = normalize(q1)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9999995:
        return quat_normalize(a + s * (b - a))
    theta = np.arccos(min(dot, 1.0))
    return quat_normalize((np.sin((1 - s) * theta) * a + np.sin(s * theta) * b) / np.sin(theta))


# --- Euler angles (MAVLink ZYX: yaw, then pitch, then roll) ---------------------------------------


def euler_to_rot(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Mat:
    """``R_ned_frd = Rz(yaw) Ry(pitch) Rx(roll)``, MAVLink's ATTITUDE convention."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rot_to_euler(R: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of ``R_ned_frd``; pitch in [-pi/2, pi/2]."""
    m = np.asarray(R, dtype=float)
    pitch = float(np.arcsin(np.clip(-m[2, 0], -1.0, 1.0)))
    if abs(m[2, 0]) < 1.0 - 1e-12:
        roll = float(np.arctan2(m[2, 1], m[2, 2]))
        yaw = float(np.arctan2(m[1, 0], m[0, 0]))
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = float(np.arctan2(-m[0, 1], m[1, 1]))
    return roll, pitch, yaw


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Vec:
    """Quaternion (wxyz) of MAVLink ZYX Euler angles."""
    cr, sr = np.cos(roll_rad / 2), np.sin(roll_rad / 2)
    cp, sp = np.cos(pitch_rad / 2), np.sin(pitch_rad / 2)
    cy, sy = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    return quat_normalize(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler(q_wxyz: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of a quaternion."""
    return rot_to_euler(quat_to_rot(q_wxyz))


def yaw_of(R: ArrayLike) -> float:
    """Heading (rad) of the body x axis projected on the horizontal plane."""
    m = np.asarray(R, dtype=float)
    return float(np.arctan2(m[1, 0], m[0, 0]))


def tilt_of(R: ArrayLike) -> float:
    """Angle (rad) between the body z axis and the inertial down axis."""
    m = np.asarray(R, dtype=float)
    return float(np.arccos(np.clip(m[2, 2], -1.0, 1.0)))


# --- exponential map ------------------------------------------------------------------------------


def so3_exp(rotvec: ArrayLike) -> Mat:
    """Rodrigues: rotation by angle |r| about r/|r|; exact solution of eq. (3) over dt with r = Omega dt.

    ``I + a K + b K²`` with ``K = [r]x``, written out on Python floats (this runs a few times per
    frame and per telemetry sample)."""
    x, y, z = np.asarray(rotvec, dtype=float).tolist()
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    xy, xz, yz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), xy - a * z, xz + a * y],
                     [xy + a * z, 1.0 - b * (x * x + z * z), yz - a * x],
                     [xz - a * y, yz + a * x, 1.0 - b * (x * x + y * y)]])


def so3_log(R: ArrayLike) -> Vec:
    """Rotation vector of ``R`` (inverse of :func:`so3_exp`), angle in [0, pi]."""
    m = np.asarray(R, dtype=float)
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    cos_t = min(max((m00 + m11 + m22 - 1.0) / 2.0, -1.0), 1.0)
    theta = math.acos(cos_t)
    if theta < 1e-8:
        return 0.5 * np.array([m21 - m12, m02 - m20, m10 - m01])
    if np.pi - theta < 1e-6:
        # near pi: axis from the symmetric part
        B = (m + np.eye(3)) / 2.0
        axis = normalize(B[:, int(np.argmax(np.diag(B)))])
        return theta * axis
    k = theta / (2.0 * math.sin(theta))
    return np.array([k * (m21 - m12), k * (m02 - m20), k * (m10 - m01)])


def quat_from_rotvec(rotvec: ArrayLike) -> Vec:
    """Quaternion (wxyz) of a rotation vector."""
    r = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return quat_normalize([1.0, *(0.5 * r)])
    axis = r / theta
    return quat_normalize([np.cos(theta / 2), *(np.sin(theta / 2) * axis)])


def integrate_quat(q_wxyz: ArrayLike, omega_frd: ArrayLike, dt_s: float) -> Vec:
    """Attitude after ``dt_s`` at constant body rate: ``q ⊗ exp(Omega dt)`` (eq. 3, exact)."""
    dq = quat_from_rotvec(np.asarray(omega_frd, dtype=float) * dt_s)
    return quat_normalize(quat_multiply(q_wxyz, dq))


# --- frames built from directions -----------------------------------------------------------------


def rot_z_to(direction: ArrayLike) -> Mat:
    """A rotation whose third column is ``direction`` (unit); the minimal rotation from e3.

    Used for the observation window frame (the window is a cap around its third axis) and for the
    appendix's R̂_t. Directions below the horizon go through a rotation of pi about e1.
    """
    z = normalize(direction)
    if z[2] < -0.5:
        flip = np.diag([1.0, -1.0, -1.0])  # pi about e1, then the minimal rotation (stable)
        return flip @ rot_z_to(flip @ z)
    K = skew(np.cross(E3, z))
    return np.eye(3) + K + K @ K / (1.0 + float(z[2]))


def frame_from_normal_and_heading(normal: ArrayLike, heading: ArrayLike) -> Mat:
    """R_t of the paper (footnote 1): third axis the unit normal eta' (into the plane), first axis the
    heading projected on the plane. Columns are the target frame's axes expressed in NED."""
    z = normalize(normal)
    h = np.asarray(heading, dtype=float)
    x = h - (h @ z) * z
    nx = float(np.linalg.norm(x))
    if nx < 1e-9:
        # heading along the normal: any perpendicular axis
        x = np.cross(z, E2 if abs(z[1]) < 0.9 else E1)
        nx = float(np.linalg.norm(x))
    x = x / nx
    (z0, z1, z2), (x0, x1, x2) = z.tolist(), x.tolist()
    # y = z × x written out (np.cross costs more than the rest of this function)
    return np.array([[x0, z1 * x2 - z2 * x1, z0],
                     [x1, z2 * x0 - z0 * x2, z1],
                     [x2, z0 * x1 - z1 * x0, z2]])


def spherical_direction(zenith_rad: float, azimuth_rad: float) -> Vec:
    """Unit vector at zenith alpha from e3 and azimuth beta about it (the appendix's (alpha, beta))."""
    sa = np.sin(zenith_rad)
    return np.array([sa * np.cos(azimuth_rad), sa * np.sin(azimuth_rad), np.cos(zenith_rad)])


def rot_appendix(zenith_rad: float, azimuth_rad: float) -> Mat:
    """The appendix's orientation matrix R̂_t for the direction with spherical coordinates
    (alpha, beta): its third column is :func:`spherical_direction`."""
    ca, sa = np.cos(zenith_rad), np.sin(zenith_rad)
    cb, sb = np.cos(azimuth_rad), np.sin(azimuth_rad)
    return np.array([[ca * cb, -sb, sa * cb], [ca * sb, cb, sa * sb], [-sa, 0.0, ca]])


def camera_mount(pitch_deg: float = 0.0, roll_deg: float = 0.0, yaw_deg: float = 0.0) -> Mat:
    """``R_frd_cam`` for a camera pointing down, then tilted by body-frame angles.

    ``pitch_deg > 0`` tilts the optical axis forward (towards body +x). Zero gives R_FRD_CAM_DOWN.
    """
    tilt = euler_to_rot(np.radians(roll_deg), np.radians(pitch_deg), np.radians(yaw_deg))
    return tilt @ R_FRD_CAM_DOWN
