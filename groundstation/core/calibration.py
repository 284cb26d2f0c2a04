"""Camera calibration from chessboard views (OpenCV), as pure functions on images.

:func:`find_board` detects the inner corners of a ``cols x rows`` chessboard with sub-pixel
refinement; :class:`ViewSelector` keeps views that differ from the ones already kept (position,
scale and tilt of the board in the image), so a video of a slowly moving board gives a useful set;
:func:`calibrate` runs ``cv2.calibrateCamera`` (radial-tangential k1, k2, p1, p2, k3) or
``cv2.fisheye.calibrate`` (k1..k4) and returns the values of a camera configuration, in the
conventions of :class:`groundstation.core.camera.CameraModel`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from groundstation.core.camera import CameraKind, CameraModel

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class BoardSpec:
    cols: int
    """inner corners per row"""
    rows: int
    """inner corners per column"""
    square_m: float

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ValueError(
                f"a board needs at least 3x3 inner corners, got {self.cols}x{self.rows}")
        if not self.square_m > 0.0:
            raise ValueError("square size must be positive")

    @staticmethod
    def parse(text: str, square_m: float) -> BoardSpec:
        """``"9x6"`` (inner corners) and the square size."""
        try:
            c, r = (int(x) for x in text.lower().split("x"))
        except ValueError:
            raise ValueError(
                f"board must look like COLSxROWS (inner corners), got {text!r}") from None
        return BoardSpec(c, r, square_m)

    def object_points(self) -> NDArray[np.float32]:
        """(N, 3) corner positions on the board plane (z = 0), metres, OpenCV's order."""
        g = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2) * self.square_m
        return np.column_stack([g, np.zeros(len(g))]).astype(np.float32)


def find_board(grey: NDArray[np.uint8], board: BoardSpec) -> NDArray[np.float32] | None:
    """(N, 2) sub-pixel inner corners, or None when the whole board is not found.

    The classic detector with ``cornerSubPix`` first (milliseconds); the sector-based detector
    (``findChessboardCornersSB``, slower, more tolerant of blur and low contrast) when it fails.
    The two are not equally accurate: on the rendered views of the tests, intrinsics from the
    sector-based corners alone were up to 0.9 % off where the classic ones were within 0.2 %."""
    size = (board.cols, board.rows)
    if grey.ndim == 3:
        grey = np.asarray(cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    # the fast check first (milliseconds on a frame without a board); it also turns away about a
    # third of tilted boards, which the full classic search then finds
    ok, corners = cv2.findChessboardCorners(grey, size, flags=flags | cv2.CALIB_CB_FAST_CHECK)
    if not ok:
        ok, corners = cv2.findChessboardCorners(grey, size, flags=flags)
    if ok and corners is not None:
        # refinement window: about a third of the smallest square spacing in the image
        c = corners.reshape(board.rows, board.cols, 2)
        spacing = float(min(np.min(np.linalg.norm(np.diff(c, axis=1), axis=2)),
                            np.min(np.linalg.norm(np.diff(c, axis=0), axis=2))))
        half = int(np.clip(spacing / 3.0, 2, 11))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        refined = cv2.cornerSubPix(grey, corners.astype(np.float32), (half, half), (-1, -1), crit)
        return refined.reshape(-1, 2).astype(np.float32)
    ok, corners = cv2.findChessboardCornersSB(grey, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE
                                              | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if ok and corners is not None and len(corners) == board.cols * board.rows:
        return corners.reshape(-1, 2).astype(np.float32)
    return None


class ViewSelector:
    """Keeps views whose board pose in the image differs from every kept one.

    A view's signature: the board's centroid and its square root of area (both relative to the
    image size) and the aspect of its outline (tilt). A new view is kept when its signature is at
    least ``min_distance`` away from all kept signatures.
    """

    def __init__(self, width_px: int, height_px: int, min_distance: float = 0.06) -> None:
        self.size = np.array([width_px, height_px], dtype=float)
        self.min_distance = min_distance
        self.views: list[NDArray[np.float32]] = []
        self._sigs: list[Arr] = []

    def signature(self, corners: NDArray[np.float32], board: BoardSpec) -> Arr:
        c = corners.reshape(board.rows, board.cols, 2).astype(float) / self.size
        quad = np.array([c[0, 0], c[0, -1], c[-1, -1], c[-1, 0]])
        x, y = quad[:, 0], quad[:, 1]
        area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
        top = np.linalg.norm(quad[1] - quad[0])
        bottom = np.linalg.norm(quad[2] - quad[3])
        left = np.linalg.norm(quad[3] - quad[0])
        right = np.linalg.norm(quad[2] - quad[1])
        return np.array([*c.reshape(-1, 2).mean(axis=0), np.sqrt(area),
                         (top - bottom) / (top + bottom), (left - right) / (left + right)])

    def offer(self, corners: NDArray[np.float32], board: BoardSpec) -> bool:
        s = self.signature(corners, board)
        if self._sigs and min(float(np.linalg.norm(s - t)) for t in self._sigs) < self.min_distance:
            return False
        self._sigs.append(s)
        self.views.append(corners)
        return True


@dataclass(frozen=True)
class CalibrationResult:
    kind: CameraKind
    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...]
    rms_px: float
    """RMS reprojection error over all corners"""
    n_views: int
    per_view_rms_px: tuple[float, ...]

    def camera(self) -> CameraModel:
        return CameraModel(self.kind, self.width_px, self.height_px, self.fx, self.fy, self.cx,
                           self.cy, self.dist)

    @property
    def hfov_deg(self) -> float:
        return float(np.degrees(self.camera().hfov_rad))


def calibrate(views: list[NDArray[np.float32]], board: BoardSpec, width_px: int, height_px: int,
              kind: CameraKind = CameraKind.PINHOLE, fit_k3: bool = False) -> CalibrationResult:
    """Intrinsics and distortion from the corner sets of ``views`` (at least 3).

    ``fit_k3``: also fit the sixth-order radial term (wide lenses); by default k3 = 0, which keeps
    the model from bending where no corner was seen (the image corners)."""
    if len(views) < 3:
        raise ValueError(f"need at least 3 views of the board, got {len(views)}")
    obj = board.object_points()
    size = (width_px, height_px)
    if kind is CameraKind.PINHOLE:
        objs = [obj] * len(views)
        imgs = [v.reshape(-1, 1, 2) for v in views]
        flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
        rms, K, D, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, size, None, None, flags=flags)
        dist = tuple(float(x) for x in np.ravel(D)[:5])
        errs = []
        for v, r, t in zip(views, rvecs, tvecs, strict=True):
            proj, _ = cv2.projectPoints(obj, r, t, K, D)
            errs.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - v) ** 2, axis=1)))))
    else:
        objs = [obj.reshape(-1, 1, 3).astype(np.float64)] * len(views)
        imgs = [v.reshape(-1, 1, 2).astype(np.float64) for v in views]
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-10)
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(objs, imgs, size, np.eye(3), np.zeros(4),
                                                        flags=flags, criteria=crit)
        dist = tuple(float(x) for x in np.ravel(D)[:4])
        errs = []
        for v, r, t in zip(views, rvecs, tvecs, strict=True):
            obj3 = obj.reshape(-1, 1, 3).astype(np.float64)
            proj, _ = cv2.fisheye.projectPoints(obj3, r, t, K, D)
            errs.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - v) ** 2, axis=1)))))
    return CalibrationResult(kind=kind, width_px=width_px, height_px=height_px, fx=float(K[0, 0]),
                             fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]), dist=dist,
                             rms_px=float(rms), n_views=len(views), per_view_rms_px=tuple(errs))
