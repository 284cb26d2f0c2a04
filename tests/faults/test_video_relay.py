"""The campaign's MJPEG fault relay (drivers/faults/video.py) between a camera stream and the
ground station's own MJPEG reader: before its window the JPEGs pass unchanged; in the window
"corrupt" parts arrive as corrupt (the reader reports them, no frame), "resize" ones as frames of
another size; after it, the stream is whole again."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from drivers.clock import MonotonicClock
from drivers.faults.video import VideoFaultRelay
from drivers.sim.mjpeg import MjpegServer
from drivers.video.mjpeg_http import open_mjpeg


@pytest.mark.parametrize("kind", ["corrupt", "resize"])
def test_relay_breaks_the_jpegs_in_its_window_only(kind):
    rng = np.random.default_rng(0)
    cam = MjpegServer("127.0.0.1", 0)
    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(0.02):
            cam.publish(rng.integers(0, 255, (120, 160), dtype=np.uint8))

    pub = threading.Thread(target=publish, daemon=True)
    pub.start()
    relay = VideoFaultRelay(cam.url, kind, at_s=0.3, duration_s=0.6, scale=0.5, seed=1).start()
    reader = None
    try:
        reader = open_mjpeg(relay.url, MonotonicClock(), grey=True, open_timeout_s=5.0, read_timeout_s=5.0)
        assert reader is not None
        before = [reader.read() for _ in range(5)]
        relay.start_faults()
        parts = [reader.read() for _ in range(80)]  # 1.6 s at 50 fps: through the window and after
        assert all(p.image is not None and p.image.shape == (120, 160) for p in before)
        if kind == "corrupt":
            bad = [p for p in parts if p.image is None]
            assert len(bad) >= 5 and all(p.why for p in bad)
        else:
            assert sum(p.image is not None and p.image.shape == (60, 80) for p in parts) >= 5
        assert relay.faulty >= 5
        tail = parts[-5:]  # after the window: whole again
        assert all(p.image is not None and p.image.shape == (120, 160) for p in tail)
    finally:
        stop.set()
        pub.join(1.0)
        if reader is not None:
            reader.close()
        relay.stop()
        cam.stop()
