"""`groundstation calibrate-camera` on rendered chessboard views: the intrinsics within 1 %."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundstation.cli.calibrate import collect_views
from groundstation.config import load_config
from groundstation.core.calibration import BoardSpec, ViewSelector, calibrate, find_board
from groundstation.core.camera import CameraKind, cam_to_pixel, pixel_to_cam_ray
from tests.vision.chessboard import board_views

ROOT = Path(__file__).resolve().parents[2]
BOARD = BoardSpec(9, 6, 0.025)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", "calibrate-camera", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=240)


def _write_video(path: Path, views: list[np.ndarray]) -> None:
    h, w = views[0].shape
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (w, h), isColor=False)
    assert wr.isOpened()
    for v in views:
        for _ in range(2):  # a camera sees each pose for a while: duplicates must be skipped
            wr.write(v)
    wr.release()


def test_cli_recovers_the_simulator_intrinsics_within_one_percent(tmp_path):
    """The distorted board camera of configs/cameras, through the real command (a subprocess)."""
    truth = load_config(None, ["camera.file=cameras/pinhole-distorted-320.toml"]).camera.model_at()
    views = board_views(truth, BOARD, 18, seed=3)
    video = tmp_path / "board.avi"
    _write_video(video, views)
    out = tmp_path / "cams" / "calibrated.toml"
    r = _cli("--video", str(video), "--board", "9x6", "--square-m", "0.025", "--out", str(out),
             "--mount-pitch-deg", "2.0")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout
    cam = load_config(None, [f"camera.file={out}"]).camera.model_at()
    for name in ("fx", "fy", "cx", "cy"):
        got, want = getattr(cam, name), getattr(truth, name)
        assert abs(got - want) <= 0.01 * want, (name, got, want)
    assert (cam.width_px, cam.height_px) == (truth.width_px, truth.height_px)
    # where the board was seen, the calibrated model (distortion included) maps the true rays to
    # within about a pixel (a principal point 0.5 px off is 0.3 % of cx)
    hull = cv2.convexHull(np.vstack([find_board(v, BOARD) for v in views]).astype(np.float32))
    uu, vv = np.meshgrid(np.arange(0, truth.width_px, 8.0), np.arange(0, truth.height_px, 8.0))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    seen = np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in uv])
    assert seen.mean() > 0.3
    uv2, _ = cam_to_pixel(pixel_to_cam_ray(uv[seen], truth), cam)
    err = np.linalg.norm(uv2 - uv[seen], axis=1)
    assert np.median(err) < 1.0 and np.max(err) < 1.5, (np.median(err), np.max(err))
    # the mounting written with it
    assert np.allclose(cam.R_frd_cam, load_config(None, ["camera.mount_pitch_deg=2.0"]).camera
                       .model_at().R_frd_cam)
    # refuses to overwrite without --force
    r2 = _cli("--video", str(video), "--board", "9x6", "--square-m", "0.025", "--out", str(out))
    assert r2.returncode == 2 and "exists" in r2.stderr


def test_calibration_of_the_paper_camera_in_process():
    """The simulator's default camera (70°, no distortion), views collected as the command does."""
    truth = load_config(None).camera.model_at()
    views = board_views(truth, BOARD, 16, seed=4)
    kept, size, n = collect_views(iter(views + views), BOARD, max_views=40, step=1)
    assert size == (truth.width_px, truth.height_px) and n == 32
    assert 12 <= len(kept) <= 16  # the repeated poses are not kept twice
    res = calibrate(kept, BOARD, *size)
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(res, name) - getattr(truth, name)) <= 0.01 * getattr(truth, name), (
            name, res, len(kept))
    assert res.rms_px < 0.3
    assert abs(res.hfov_deg - 70.0) < 0.7


def test_fisheye_calibration_in_process():
    """The 160° fisheye of configs/cameras (OpenCV fisheye model, k1..k4)."""
    truth = load_config(None, ["camera.file=cameras/fisheye-160.toml"]).camera.model_at()
    views = board_views(truth, BOARD, 16, seed=5)
    kept, size, _ = collect_views(iter(views), BOARD, max_views=40, step=1)
    assert len(kept) >= 8
    res = calibrate(kept, BOARD, *size, CameraKind.FISHEYE)
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(res, name) - getattr(truth, name)) <= 0.01 * getattr(truth, name)
    assert res.kind is CameraKind.FISHEYE and len(res.dist) == 4 and res.rms_px < 0.3


def test_cli_errors(tmp_path):
    r = _cli("--video", str(tmp_path / "none.avi"), "--board", "9x6", "--square-m", "0.02",
             "--out", str(tmp_path / "c.toml"))
    assert r.returncode == 4
    r = _cli("--video", "x.avi", "--board", "nine", "--square-m", "0.02", "--out",
             str(tmp_path / "c.toml"))
    assert r.returncode == 2 and "COLSxROWS" in r.stderr
    # a video without the board
    blank = tmp_path / "blank.avi"
    _write_video(blank, [np.full((120, 160), 128, np.uint8)] * 5)
    r = _cli("--video", str(blank), "--board", "9x6", "--square-m", "0.02", "--out",
             str(tmp_path / "c.toml"))
    assert r.returncode == 1 and "distinct views" in r.stderr
    assert not (tmp_path / "c.toml").exists()


def test_view_selector_skips_duplicates():
    cam = load_config(None).camera.model_at()
    views = board_views(cam, BOARD, 3, seed=9)
    sel = ViewSelector(cam.width_px, cam.height_px)
    corners = [find_board(v, BOARD) for v in views]
    assert all(c is not None for c in corners)
    assert sel.offer(corners[0], BOARD)
    assert not sel.offer(corners[0] + 0.3, BOARD)
    assert sel.offer(corners[1], BOARD) or sel.offer(corners[2], BOARD)
    with pytest.raises(ValueError):
        BoardSpec(2, 6, 0.02)
