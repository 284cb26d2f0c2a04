"""Camera view: the latest frame with the tracked points and their flow vectors drawn (cv2).

Inliers of the flow fit are green, outliers red; each vector goes from the point in the previous
frame towards its position in the latest one, ``flow_scale`` times longer so slow flow is visible.
"""

from __future__ import annotations

import cv2
import numpy as np

INLIER_BGR = (60, 200, 60)
OUTLIER_BGR = (60, 60, 230)


def overlay(
    image: np.ndarray,
    uv0: np.ndarray | None,
    uv1: np.ndarray | None,
    inliers: np.ndarray | None,
    *,
    width_px: int,
    flow_scale: float,
    caption: str = "",
) -> np.ndarray:
    """RGB (h, width_px, 3) uint8 view of ``image`` (grey or BGR) with the flow drawn."""
    h0, w0 = image.shape[:2]
    scale = width_px / float(w0)
    size = (width_px, max(1, round(h0 * scale)))
    img = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR) if scale != 1.0 else image
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    if uv0 is not None and uv1 is not None and len(uv0) and len(uv0) == len(uv1):
        p0 = np.asarray(uv0, dtype=float) * scale
        p1 = np.asarray(uv1, dtype=float) * scale
        tip = p1 + (flow_scale - 1.0) * (p1 - p0)
        inl = (
            np.ones(len(p0), dtype=bool)
            if inliers is None or len(inliers) != len(p0)
            else np.asarray(inliers, dtype=bool)
        )
        ok = np.isfinite(p0).all(axis=1) & np.isfinite(tip).all(axis=1)
        for mask, colour in ((~inl & ok, OUTLIER_BGR), (inl & ok, INLIER_BGR)):
            if not mask.any():
                continue
            a = np.round(p0[mask]).astype(np.int32)
            b = np.round(tip[mask]).astype(np.int32)
            segs = np.stack([a, b], axis=1)  # (n, 2, 2): one polyline per vector
            cv2.polylines(bgr, list(segs), False, colour, 1, cv2.LINE_AA)
            _dots(bgr, a, colour)
    if caption:
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(bgr, caption, (6, 16), font, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(bgr, caption, (6, 16), font, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


_CROSS = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]])


def _dots(bgr: np.ndarray, pts: np.ndarray, colour: tuple[int, int, int]) -> None:
    """Small crosses at integer pixel positions (vectorised: no per-point Python)."""
    h, w = bgr.shape[:2]
    q = (pts[:, None, :] + _CROSS[None, :, :]).reshape(-1, 2)
    q = q[(q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)]
    bgr[q[:, 1], q[:, 0]] = colour


def placeholder(width_px: int, text: str = "no video yet") -> np.ndarray:
    h = max(1, width_px * 3 // 4)
    img = np.full((h, width_px, 3), 40, dtype=np.uint8)
    cv2.putText(
        img, text, (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (200, 200, 200), 1, cv2.LINE_AA
    )
    return img
