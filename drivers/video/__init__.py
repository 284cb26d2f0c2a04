"""Video sources (OpenCV VideoCapture) and recording."""

from drivers.video.recorder import RecordedFrame, VideoRecorder, read_recording, sidecar_path
from drivers.video.source import OpenCvVideoSource, SourceKind, classify_source

__all__ = [
    "OpenCvVideoSource",
    "RecordedFrame",
    "SourceKind",
    "VideoRecorder",
    "classify_source",
    "read_recording",
    "sidecar_path",
]
