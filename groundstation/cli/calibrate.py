"""Calibrate a camera from chessboard views: writes a camera TOML for ``camera.file``.

    groundstation calibrate-camera --video SRC --board COLSxROWS --square-m S --out
    configs/cameras/NAME.toml

SRC is a video file, an image sequence (``views/%03d.png``), a device index or a stream URL. The
board is given by its inner corners (a classic 10x7-square board has 9x6). Views are taken from the
frames where the whole board is found and kept when they differ from the ones already kept; move the
board (or the camera) slowly over the whole image, tilted in several directions. The file has the
keys of the ``[camera]`` section (model, size, fx, fy, cx, cy, dist, mounting), so the front-end and
the simulator's camera load it with ``camera.file = ...``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from drivers.clock import MonotonicClock
from drivers.video import OpenCvVideoSource, SourceKind, classify_source
from drivers.video.files import read_frames
from groundstation.cli.exits import ExitCode
from groundstation.config.vision import VideoConfig
from groundstation.core.calibration import (
    BoardSpec,
    CalibrationResult,
    ViewSelector,
    calibrate,
    find_board,
)
from groundstation.core.camera import CameraKind
from groundstation.ports import VideoLost

log = logging.getLogger(__name__)



def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--video", required=True, help="file, image sequence (%%03d), device or URL")
    p.add_argument("--board", required=True, help="inner corners, COLSxROWS (e.g. 9x6)")
    p.add_argument("--square-m", type=float, required=True, help="side of a square, metres")
    p.add_argument("--out", required=True, help="camera TOML to write (configs/cameras/NAME.toml)")
    p.add_argument("--fisheye", action="store_true", help="equidistant fisheye model (k1..k4)")
    p.add_argument("--k3", action="store_true",
                   help="pinhole: also fit the radial k3 term (wide lenses with full coverage)")
    p.add_argument("--max-views", type=int, default=40, help="views used at most (default 40)")
    p.add_argument("--min-views", type=int, default=8, help="fewest views accepted (default 8)")
    p.add_argument("--step", type=int, default=1, help="look at every STEP-th frame (default 1)")
    p.add_argument("--duration-s", type=float, default=60.0,
                   help="live sources: collect for at most this long (default 60 s)")
    p.add_argument("--mount-pitch-deg", type=float, default=0.0,
                   help="written to the file: optical axis tilt towards body forward")
    p.add_argument("--mount-roll-deg", type=float, default=0.0)
    p.add_argument("--mount-yaw-deg", type=float, default=0.0)
    p.add_argument("--force", action="store_true", help="overwrite an existing file")


def _live_frames(source: str, duration_s: float) -> Iterator[np.ndarray]:
    src = OpenCvVideoSource(source, MonotonicClock(), VideoConfig(reconnect_attempts=3))
    src.start()
    try:
        seq = -1
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            f = src.wait(seq, timeout_s=1.0)
            if f is None:
                if src.finished:
                    return
                continue
            seq = f.seq
            yield f.image
    finally:
        src.stop()


def collect_views(frames: Iterator[np.ndarray], board: BoardSpec, max_views: int, step: int
                  ) -> tuple[list[np.ndarray], tuple[int, int] | None, int]:
    """(views, (width, height), frames looked at)."""
    selector: ViewSelector | None = None
    size: tuple[int, int] | None = None
    n = 0
    for i, img in enumerate(frames):
        if i % max(step, 1):
            continue
        n += 1
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
            selector = ViewSelector(w, h)
        elif (w, h) != size:
            log.warning("frame %d has size %dx%d, expected %dx%d: skipped", i, w, h, *size)
            continue
        corners = find_board(img, board)
        assert selector is not None
        if corners is not None and selector.offer(corners, board):
            log.info("view %d from frame %d", len(selector.views), i)
            if len(selector.views) >= max_views:
                break
    return ([] if selector is None else selector.views), size, n


def camera_toml(res: CalibrationResult, source: str, args: argparse.Namespace) -> str:
    dist = ", ".join(repr(round(d, 10)) for d in res.dist)
    lines = [
        f"# Calibrated by `groundstation calibrate-camera` from {source} ({res.n_views} views).",
        f"# RMS reprojection error {res.rms_px:.3f} px; "
        f"horizontal field of view {res.hfov_deg:.2f} deg.",
        "[camera]",
        f'model = "{res.kind.value}"',
        f"width_px = {res.width_px}",
        f"height_px = {res.height_px}",
        f"fx = {res.fx!r}",
        f"fy = {res.fy!r}",
        f"cx = {res.cx!r}",
        f"cy = {res.cy!r}",
        f"dist = [{dist}]",
        f"mount_pitch_deg = {float(args.mount_pitch_deg)!r}",
        f"mount_roll_deg = {float(args.mount_roll_deg)!r}",
        f"mount_yaw_deg = {float(args.mount_yaw_deg)!r}",
    ]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    try:
        board = BoardSpec.parse(args.board, args.square_m)
    except ValueError as exc:
        print(f"calibrate-camera: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"calibrate-camera: {out} exists (use --force to overwrite)", file=sys.stderr)
        return ExitCode.USAGE
    try:
        kind, _ = classify_source(args.video)
        if kind is SourceKind.FILE:
            frames = read_frames(args.video)
        else:
            frames = _live_frames(args.video, args.duration_s)
        views, size, n = collect_views(frames, board, args.max_views, args.step)
    except (OSError, VideoLost, ValueError) as exc:
        print(f"calibrate-camera: cannot read {args.video}: {exc}", file=sys.stderr)
        return ExitCode.NO_LINK
    if size is None:
        print(f"calibrate-camera: no frames from {args.video}", file=sys.stderr)
        return ExitCode.NO_LINK
    if len(views) < max(args.min_views, 3):
        print(f"calibrate-camera: the board was found in {len(views)} distinct views of {n} "
              f"frames; need {args.min_views}. Move the board over the whole image, tilted.",
              file=sys.stderr)
        return ExitCode.FAILED
    model = CameraKind.FISHEYE if args.fisheye else CameraKind.PINHOLE
    try:
        res = calibrate(views, board, size[0], size[1], model, fit_k3=args.k3)
    except Exception as exc:  # OpenCV raises cv2.error with a C++ message  # noqa: BLE001
        print(f"calibrate-camera: calibration failed: {exc}", file=sys.stderr)
        return ExitCode.FAILED
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(camera_toml(res, str(args.video), args))
    print(f"{res.n_views} views of {n} frames: fx={res.fx:.2f} fy={res.fy:.2f} cx={res.cx:.2f} "
          f"cy={res.cy:.2f} dist={[round(d, 5) for d in res.dist]} RMS={res.rms_px:.3f} px")
    print(f"wrote {out}")
    return ExitCode.OK
