"""Recording of video frames to a file with a per-frame timing sidecar, and reading it back.

The video goes to a container OpenCV writes (default FFV1 in Matroska: lossless, so a replay sees
exactly the pixels the flight saw, and a file cut short by ``kill -9`` stays readable up to its last
complete frame). Next to it, ``NAME.frames.csv`` holds one row per frame: index in the file, the
source's sequence number, the arrival time and the capture time (ground monotonic clock, seconds;
capture = arrival - latency, empty when unknown). The sidecar is flushed at least once per second of
frames.
"""

from __future__ import annotations

import csv
import logging
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import cv2
import numpy as np
from numpy.typing import NDArray

from groundstation.ports import VideoFrame

log = logging.getLogger(__name__)

SIDECAR_SUFFIX = ".frames.csv"
_HEADER = ["index", "seq", "t_recv_s", "t_capture_s", "channels"]


def sidecar_path(video_path: str | Path) -> Path:
    p = Path(video_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


@dataclass(frozen=True, eq=False)
class RecordedFrame:
    index: int
    """position in the video file"""
    seq: int
    t_recv_s: float
    t_capture_s: float | None
    image: NDArray[np.uint8]


class VideoRecorder:
    """Writes frames as they come (thread-safe). The writer opens on the first frame."""

    def __init__(self, path: str | Path, fps: float = 25.0, fourcc: str = "FFV1",
                 flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.fps = float(fps) if fps > 0 else 25.0
        self.fourcc = fourcc
        self.flush_interval_s = float(flush_interval_s)
        self.frames_written = 0
        self.errors = 0
        self._writer: cv2.VideoWriter | None = None
        self._shape: tuple[int, ...] | None = None
        self._csv_file: IO[str] | None = None
        self._csv: csv.writer | None = None  # type: ignore[valid-type]
        self._t_flush = -np.inf
        self._lock = threading.Lock()
        self._closed = False

    def _open(self, image: NDArray[np.uint8]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        h, w = image.shape[:2]
        grey = image.ndim == 2
        for fourcc, path in ((self.fourcc, self.path), ("MJPG", self.path.with_suffix(".avi"))):
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc[:4].ljust(4)),
                                     self.fps, (w, h), isColor=not grey)
            if writer.isOpened():
                if path != self.path:
                    log.warning("codec %s unavailable, recording %s as MJPG", self.fourcc, path)
                    self.path = path
                self._writer = writer
                break
        else:
            raise OSError(f"cannot open a video writer for {self.path}")
        self._shape = image.shape
        self._csv_file = open(sidecar_path(self.path), "w", newline="")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(_HEADER)

    def write(self, frame: VideoFrame, t_capture_s: float | None = None) -> bool:
        """Append one frame; False (and counted in ``errors``) when it cannot be written, e.g. a
        frame of another size than the first."""
        with self._lock:
            if self._closed:
                return False
            img = np.ascontiguousarray(frame.image)
            if self._writer is None:
                self._open(img)
            if img.shape != self._shape:
                self.errors += 1
                return False
            assert self._writer is not None and self._csv is not None and self._csv_file is not None
            self._writer.write(img)
            self._csv.writerow([self.frames_written, frame.seq, repr(float(frame.t_recv_s)),
                                "" if t_capture_s is None else repr(float(t_capture_s)),
                                1 if img.ndim == 2 else img.shape[2]])
            self.frames_written += 1
            if frame.t_recv_s - self._t_flush >= self.flush_interval_s:
                self._csv_file.flush()
                self._t_flush = frame.t_recv_s
            return True

    def close(self) -> None:
        with self._lock:
            self._closed = True
            if self._writer is not None:
                self._writer.release()
                self._writer = None
            if self._csv_file is not None:
                self._csv_file.close()
                self._csv_file = None

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_recording(path: str | Path) -> Iterator[RecordedFrame]:
    """The frames of a recording with their times, in file order (stops at the shorter of the video
    and the sidecar, so a file cut short by a crash reads up to its last complete frame)."""
    p = Path(path)
    rows: list[dict[str, str]] = []
    with open(sidecar_path(p), newline="") as f:
        for row in csv.DictReader(f):
            rows.append(row)
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise OSError(f"cannot open {p}")
    try:
        for row in rows:
            ok, img = cap.read()
            if not ok:
                return
            if row.get("channels") == "1" and img.ndim == 3:
                img = img[:, :, 0].copy()
            tc = row.get("t_capture_s", "")
            yield RecordedFrame(int(row["index"]), int(row["seq"]), float(row["t_recv_s"]),
                                float(tc) if tc else None, np.asarray(img, dtype=np.uint8))
    finally:
        cap.release()
