"""Calibrated camera as a spherical retina (paper §III-A, Assumption 3.1, after [16]).

A pixel is mapped to a unit vector on the image sphere ``p = P/|P|`` (eq. 5), expressed in the body
FRD frame through the camera mounting ``R_frd_cam``. Two calibrated models, both with OpenCV's
parameter conventions so that a file from ``cv2.calibrateCamera`` / ``cv2.fisheye.calibrate`` loads
as is:

- ``PINHOLE``: radial-tangential distortion ``(k1, k2, p1, p2, k3)``.
- ``FISHEYE``: equidistant with ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 +
  k4 theta^8)``, valid beyond 90° from the axis.

Everything is vectorised over points: ``uv`` is ``(N, 2)`` pixels, sphere points are ``(N, 3)``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import R_FRD_CAM_DOWN

Arr = NDArray[np.float64]


class CameraKind(enum.Enum):
    PINHOLE = "pinhole"
    FISHEYE = "fisheye"


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics, distortion and mounting of one camera."""

    kind: CameraKind
    width_px: int
    height_px: int
    fx: float
    """focal length along image x, pixels"""
    fy: float
    cx: float
    """principal point, pixels (OpenCV convention: pixel centres at integers)"""
    cy: float
    dist: tuple[float, ...] = ()
    """pinhole: (k1, k2, p1, p2, k3) (shorter tuples are zero-padded); fisheye: (k1, k2, k3, k4)"""
    R_frd_cam: Arr = field(default_factory=lambda: R_FRD_CAM_DOWN.copy())
    """mounting: maps camera-frame vectors into the body FRD frame"""

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")
        vals = (self.fx, self.fy, self.cx, self.cy, *self.dist)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError("camera intrinsics and distortion must be finite")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        n = 5 if self.kind is CameraKind.PINHOLE else 4
        if len(self.dist) > n:
            raise ValueError(f"{self.kind.value} takes at most {n} distortion coefficients")
        object.__setattr__(self, "dist", tuple(float(d) for d in self.dist) + (0.0,) * (n - len(self.dist)))
        R = np.asarray(self.R_frd_cam, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError("R_frd_cam must be a 3x3 rotation matrix")
        object.__setattr__(self, "R_frd_cam", R)

    @property
    def K(self) -> Arr:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_rad(self) -> float:
        """Horizontal field of view of the undistorted model (pinhole) or of the fisheye mapping."""
        half = self.width_px / 2.0 / self.fx
        return 2.0 * (np.arctan(half) if self.kind is CameraKind.PINHOLE else half)

    def with_mount(self, R_frd_cam: ArrayLike) -> CameraModel:
        return CameraModel(self.kind, self.width_px, self.height_px, self.fx, self.fy, self.cx,
                           self.cy, self.dist, np.asarray(R_frd_cam, dtype=float))

    def scaled(self, width_px: int, height_px: int) -> CameraModel:
        """The same optics on a resized image (intrinsics scaled, distortion unchanged)."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        return CameraModel(self.kind, width_px, height_px, self.fx * sx, self.fy * sy,
                           (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.dist,
                           self.R_frd_cam)


def pinhole_from_fov(width_px: int, height_px: int, hfov_deg: float,
                     R_frd_cam: ArrayLike | None = None) -> CameraModel:
    """Ideal pinhole with square pixels and the principal point at the image centre."""
    if not 1.0 <= hfov_deg <= 170.0:
        raise ValueError(f"hfov_deg must be in [1, 170], got {hfov_deg}")
    f = (width_px / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
    mount = R_FRD_CAM_DOWN if R_frd_cam is None else np.asarray(R_frd_cam, dtype=float)
    return CameraModel(CameraKind.PINHOLE, width_px, height_px, f, f,
                       (width_px - 1) / 2.0, (height_px - 1) / 2.0, (), mount)


# --- distortion on normalised coordinates ----------------------------------------------------------


def _distort_pinhole(xy: Arr, d: tuple[float, ...]) -> Arr:
    k1, k2, p1, p2, k3 = d
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([xd, yd])


def _distort_pinhole_jacobian(xy: Arr, d: tuple[float, ...]) -> Arr:
    """(N, 2, 2) derivative of the distorted coordinates with respect to the undistorted ones."""
    k1, k2, p1, p2, k3 = d
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dr = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    J = np.empty((len(x), 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * dr + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * dr + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * dr + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * dr + 6 * p1 * y + 2 * p2 * x
    return J


def _undistort_pinhole(xyd: Arr, d: tuple[float, ...], iters: int = 30) -> Arr:
    """Newton inversion of :func:`_distort_pinhole` (to ~1e-14 for calibrated lenses)."""
    if not any(d):
        return xyd.copy()
    xy = xyd.copy()
    for _ in range(iters):
        r = _distort_pinhole(xy, d) - xyd
        if float(np.max(np.abs(r), initial=0.0)) < 1e-15:
            break
        J = _distort_pinhole_jacobian(xy, d)
        xy = xy - np.linalg.solve(J, r[:, :, None])[:, :, 0]
    return xy


def _fisheye_theta_d(theta: Arr, d: tuple[float, ...]) -> Arr:
    k1, k2, k3, k4 = d
    t2 = theta * theta
    return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def _fisheye_theta(theta_d: Arr, d: tuple[float, ...], iters: int = 30) -> Arr:
    """Newton inversion of the fisheye polynomial."""
    k1, k2, k3, k4 = d
    theta = theta_d.copy()
    if not any(d):
        return theta
    for _ in range(iters):
        t2 = theta * theta
        f = _fisheye_theta_d(theta, d) - theta_d
        df = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        step = f / df
        theta = theta - step
        if float(np.max(np.abs(step), initial=0.0)) < 1e-15:
            break
    return theta


# --- camera frame rays <-> pixels -------------------------------------------------------------------


def cam_to_pixel(P_cam: ArrayLike, cam: CameraModel) -> tuple[Arr, NDArray[np.bool_]]:
    """Project camera-frame points or rays (N, 3) to pixels (N, 2).

    Returns the pixels and a mask: in front of the camera (pinhole) or within the fisheye's valid
    angle, and inside the image. Pixels of invalid points are NaN.
    """
    P = np.atleast_2d(np.asarray(P_cam, dtype=float))
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    if cam.kind is CameraKind.PINHOLE:
        front = z > 1e-9 * np.linalg.norm(P, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.column_stack([x / z, y / z])
        xy[~front] = np.nan
        xyd = _distort_pinhole(xy, cam.dist)
    else:
        r = np.hypot(x, y)
        theta = np.arctan2(r, z)
        front = theta < np.radians(110.0)
        theta_d = _fisheye_theta_d(theta, cam.dist)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-15, theta_d / r, 1.0 / np.where(z > 0, z, 1.0))
        xyd = np.column_stack([x * scale, y * scale])
        xyd[~front] = np.nan
    uv = np.column_stack([cam.fx * xyd[:, 0] + cam.cx, cam.fy * xyd[:, 1] + cam.cy])
    inside = (
        front
        & (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width_px - 0.5)
        & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height_px - 0.5)
    )
    return uv, inside


def pixel_to_cam_ray(uv: ArrayLike, cam: CameraModel) -> Arr:
    """Unit rays (N, 3) in the camera frame for pixels (N, 2)."""
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    xyd = np.column_stack([(uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy])
    if cam.kind is CameraKind.PINHOLE:
        xy = _undistort_pinhole(xyd, cam.dist)
        m = np.column_stack([xy, np.ones(len(xy))])
        return m / np.linalg.norm(m, axis=1, keepdims=True)
    theta_d = np.hypot(xyd[:, 0], xyd[:, 1])
    theta = _fisheye_theta(theta_d, cam.dist)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(theta_d > 1e-15, np.sin(theta) / theta_d, 1.0)
    return np.column_stack([xyd[:, 0] * s, xyd[:, 1] * s, np.cos(theta)])


# --- body-frame sphere <-> pixels -------------------------------------------------------------------


def pixel_to_sphere(uv: ArrayLike, cam: CameraModel) -> Arr:
    """Image-sphere points p (eq. 5) in the body FRD frame, (N, 3), for pixels (N, 2)."""
    return pixel_to_cam_ray(uv, cam) @ cam.R_frd_cam.T


def sphere_to_pixel(p_frd: ArrayLike, cam: CameraModel) -> tuple[Arr, NDArray[np.bool_]]:
    """Pixels and visibility mask of body-frame directions (N, 3)."""
    p = np.atleast_2d(np.asarray(p_frd, dtype=float))
    return cam_to_pixel(p @ cam.R_frd_cam, cam)


def pixel_to_sphere_jacobian(uv: ArrayLike, cam: CameraModel, h_px: float = 1e-3) -> Arr:
    """(N, 3, 2) Jacobian dp/d(u, v): a pixel displacement to a sphere displacement (body frame).

    Central differences of the exact inverse model (truncation ~h^2, round-off ~1e-13): the columns lie
    in the tangent plane of p. Used to propagate pixel noise and to predict pixel motion.
    """
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    du = np.array([h_px, 0.0])
    dv = np.array([0.0, h_px])
    cols_u = (pixel_to_sphere(uv + du, cam) - pixel_to_sphere(uv - du, cam)) / (2 * h_px)
    cols_v = (pixel_to_sphere(uv + dv, cam) - pixel_to_sphere(uv - dv, cam)) / (2 * h_px)
    return np.stack([cols_u, cols_v], axis=2)


def sphere_to_pixel_jacobian(p_frd: ArrayLike, cam: CameraModel) -> Arr:
    """(N, 2, 3) pseudo-inverse of :func:`pixel_to_sphere_jacobian` on the tangent plane of p."""
    uv, _ = sphere_to_pixel(p_frd, cam)
    J = pixel_to_sphere_jacobian(uv, cam)
    return np.asarray(np.linalg.pinv(J), dtype=float)


# --- per-camera constants for the per-frame work ------------------------------------------------


class SphereProjector:
    """:func:`sphere_to_pixel` and :func:`pixel_to_sphere` for one camera, with its constants
    folded once (the mounting and the intrinsics into one 3x3 matrix each way) so that a frame's
    points cost a few array operations. Distortion-free pinholes take the folded path; other
    models go through the general functions (same results).

    ``border_px``: pixels closer than this to the image border count as outside.
    """

    def __init__(self, cam: CameraModel, border_px: float = 0.0) -> None:
        self.camera = cam
        self._lo = border_px - 0.5
        self._hi_u = cam.width_px - 0.5 - border_px
        self._hi_v = cam.height_px - 0.5 - border_px
        self._fast = cam.kind is CameraKind.PINHOLE and not any(cam.dist)
        # rows: h = p_frd @ M gives (fx x + cx z, fy y + cy z, z) of the camera-frame ray
        self._to_pix = cam.R_frd_cam @ cam.K.T
        K_inv = np.linalg.inv(cam.K)
        self._to_ray = (cam.R_frd_cam @ K_inv).T
        """rows: [u, v, 1] @ this = the (unnormalised) body-frame ray"""

    def project(self, p_frd: Arr) -> tuple[Arr, NDArray[np.bool_]]:
        """Pixels (N, 2) of unit body-frame directions (N, 3) and the mask of those in front of
        the camera and inside the image less the border."""
        if self._fast:
            h = p_frd @ self._to_pix
            z = h[:, 2]
            front = z > 1e-9
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = h[:, :2] / z[:, None]
            uv[~front] = np.nan
        else:
            uv, front = sphere_to_pixel(p_frd, self.camera)
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            inside = front & (u >= self._lo) & (u <= self._hi_u) & (v >= self._lo) & (
                v <= self._hi_v)
        return uv, inside

    def inside(self, uv: Arr) -> NDArray[np.bool_]:
        """Finite pixels inside the image less the border."""
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return (u >= self._lo) & (u <= self._hi_u) & (v >= self._lo) & (v <= self._hi_v)

    def unproject(self, uv: Arr) -> Arr:
        """Unit body-frame directions (N, 3) of pixels (N, 2)."""
        if not self._fast:
            return pixel_to_sphere(uv, self.camera)
        m = uv @ self._to_ray[:2] + self._to_ray[2]
        return m / np.sqrt(np.einsum("ij,ij->i", m, m))[:, None]
