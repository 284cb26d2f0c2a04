"""Rendered chessboard views through the core camera model (exact rays, 3x3 supersampling)."""

from __future__ import annotations

import numpy as np

from groundstation.core.calibration import BoardSpec
from groundstation.core.camera import CameraModel, cam_to_pixel, pixel_to_cam_ray
from groundstation.core.frames import euler_to_rot

_RAYS: dict[tuple[int, int], list[np.ndarray]] = {}


def _rays(cam: CameraModel, k: int) -> list[np.ndarray]:
    key = (id(cam), k)
    if key not in _RAYS:
        w, h = cam.width_px, cam.height_px
        off = (np.arange(k) + 0.5) / k - 0.5
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        _RAYS[key] = [pixel_to_cam_ray(np.column_stack([(uu + du).ravel(), (vv + dv).ravel()]), cam)
                      for du in off for dv in off]
    return _RAYS[key]


def render_board(cam: CameraModel, board: BoardSpec, R_cam_board: np.ndarray, t_cam: np.ndarray,
                 supersample: int = 3) -> np.ndarray:
    """(H, W) uint8 view of the board (inner corners at (i s, j s), one white square margin).

    The board frame maps to the camera by ``X_cam = R_cam_board X_board + t_cam``."""
    w, h = cam.width_px, cam.height_px
    acc = np.zeros(h * w)
    s = board.square_m
    c_b = -R_cam_board.T @ t_cam  # camera centre in the board frame
    rays = _rays(cam, supersample)
    for r_cam in rays:
        r = r_cam @ R_cam_board  # rows: R^T r
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -c_b[2] / r[:, 2]
        x = c_b[0] + lam * r[:, 0]
        y = c_b[1] + lam * r[:, 1]
        inside = (x >= -s) & (x < board.cols * s) & (y >= -s) & (y < board.rows * s)
        margin = (x >= -2 * s) & (x < (board.cols + 1) * s) & (y >= -2 * s) & (
            y < (board.rows + 1) * s)
        parity = (np.floor(x / s) + np.floor(y / s)) % 2 == 0
        val = np.where(inside, np.where(parity, 30.0, 225.0), np.where(margin, 225.0, 120.0))
        val[~(lam > 0)] = 120.0
        acc += val
    return np.clip(np.rint(acc.reshape(h, w) / len(rays)), 0, 255).astype(np.uint8)


def board_views(cam: CameraModel, board: BoardSpec, n: int, seed: int = 0,
                noise_std: float = 2.0) -> list[np.ndarray]:
    """n views from varied poses with the whole board (and a margin) inside the image."""
    rng = np.random.default_rng(seed)
    s = board.square_m
    wb, hb = (board.cols + 1) * s, (board.rows + 1) * s
    centre = np.array([(board.cols - 1) * s / 2, (board.rows - 1) * s / 2, 0.0])
    outline = np.array([[-2 * s, -2 * s, 0], [(board.cols + 1) * s, -2 * s, 0],
                        [(board.cols + 1) * s, (board.rows + 1) * s, 0],
                        [-2 * s, (board.rows + 1) * s, 0]])
    f = cam.fx
    views = []
    tries = 0
    while len(views) < n and tries < 50 * n:
        tries += 1
        R = euler_to_rot(*rng.uniform(-0.6, 0.6, 2), rng.uniform(-0.5, 0.5))
        # distance so that the board spans 35-75 % of the image width
        frac = rng.uniform(0.35, 0.75)
        z = f * max(wb, hb) / (frac * cam.width_px)
        # aim the board centre at a random point of the image
        ax = rng.uniform(-0.4, 0.4) * cam.width_px / f
        ay = rng.uniform(-0.4, 0.4) * cam.height_px / f
        t = np.array([ax * z, ay * z, z]) - R @ centre
        P = outline @ R.T + t
        uv, ok = cam_to_pixel(P, cam)
        if not ok.all() or np.any(uv[:, 0] < 3) or np.any(uv[:, 0] > cam.width_px - 4) or np.any(
                uv[:, 1] < 3) or np.any(uv[:, 1] > cam.height_px - 4):
            continue
        img = render_board(cam, board, R, t).astype(float)
        img += rng.normal(0.0, noise_std, img.shape)
        views.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert len(views) == n, "could not place enough board views"
    return views
