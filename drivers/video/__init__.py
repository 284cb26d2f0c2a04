"""Video sources: OpenCV VideoCapture (devices, files, RTSP) and MJPEG over HTTP read directly."""

from drivers.video.source import OpenCvVideoSource, SourceKind, classify_source

__all__ = [
    "OpenCvVideoSource",
    "SourceKind",
    "classify_source",
]
