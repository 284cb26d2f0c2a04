"""Every frame of a video file or image sequence, in order (for offline tools such as calibration).

Unlike :class:`drivers.video.OpenCvVideoSource` (latest-frame policy, real-time pacing), this reads
each frame once, as fast as it decodes.
"""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray


def read_frames(path: str, grey: bool = True) -> Iterator[NDArray[np.uint8]]:
    """The frames of ``path`` (a file or a printf-style image sequence like ``views/%03d.png``)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise OSError(f"cannot open {path}")
    try:
        while True:
            ok, img = cap.read()
            if not ok or img is None:
                return
            if grey and img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            yield np.asarray(img, dtype=np.uint8)
    finally:
        cap.release()
