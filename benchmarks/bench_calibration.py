"""Camera calibration accuracy on rendered chessboard views, over seeds.

    .venv/bin/python benchmarks/bench_calibration.py [--seeds 12] [--views 16]

The simulator's default camera (70°, no distortion) renders ``--views`` board poses per seed
(tests/vision/chessboard.py); each set is shown twice, collected as `groundstation calibrate-camera`
does (repeated poses skipped) and calibrated. Prints, per seed, the error of fx, fy, cx, cy (%), the
RMS reprojection error and which detector found each view's corners, then the largest errors.
Target (tests/vision/test_calibration.py): within 1 %.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from groundstation.cli.calibrate import collect_views
from groundstation.config import load_config
from groundstation.core.calibration import BoardSpec, calibrate
from tests.vision.chessboard import board_views

BOARD = BoardSpec(9, 6, 0.025)
FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE


def detector(img: np.ndarray) -> str:
    """Which stage of core.calibration.find_board finds the board in ``img``."""
    if cv2.findChessboardCorners(img, (BOARD.cols, BOARD.rows), flags=FLAGS | cv2.CALIB_CB_FAST_CHECK)[0]:
        return "fast"
    if cv2.findChessboardCorners(img, (BOARD.cols, BOARD.rows), flags=FLAGS)[0]:
        return "classic"
    return "sector"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--views", type=int, default=16)
    args = ap.parse_args()
    truth = load_config(None).camera.model_at()
    names = ("fx", "fy", "cx", "cy")
    worst = dict.fromkeys(names, 0.0)
    print("seed  kept  " + "  ".join(f"{n:>6}" for n in names) + "   rms px  detectors")
    for seed in range(args.seeds):
        views = board_views(truth, BOARD, args.views, seed=seed)
        kept, size, _ = collect_views(iter(views + views), BOARD, max_views=40, step=1)
        assert size is not None
        res = calibrate(kept, BOARD, *size)
        err = {n: 100.0 * (getattr(res, n) - getattr(truth, n)) / getattr(truth, n) for n in names}
        for n in names:
            worst[n] = max(worst[n], abs(err[n]))
        kinds = [detector(v) for v in views]
        tally = ", ".join(f"{k} {kinds.count(k)}" for k in ("fast", "classic", "sector") if k in kinds)
        print(f"{seed:4d}  {len(kept):4d}  " + "  ".join(f"{err[n]:+6.2f}" for n in names)
              + f"   {res.rms_px:6.3f}  {tally}")
    print("largest |error| %: " + ", ".join(f"{n} {worst[n]:.2f}" for n in names))


if __name__ == "__main__":
    main()
