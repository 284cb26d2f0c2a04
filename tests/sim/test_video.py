"""Video transport: MJPEG read by OpenCV at 25 Hz without buffering; the in-process source."""

from __future__ import annotations

import socket
import threading
import time
import urllib.request

import cv2
import numpy as np
import pytest

from drivers.sim.mjpeg import MjpegServer
from drivers.sim.video_inprocess import InProcessVideoSource
from drivers.sim.world import World
from groundstation.config import load_config
from groundstation.ports import VideoSource

N_FRAMES = 100


def _level(i: int) -> int:
    return 20 + (i * 37) % 216


def _frame(i: int) -> np.ndarray:
    img = np.full((240, 320), _level(i), np.uint8)
    img[::16, :] = 0  # some structure for the JPEG encoder
    return img


def _producer(srv: MjpegServer, published: dict[int, float], stop: threading.Event) -> None:
    t0 = time.monotonic()
    for i in range(N_FRAMES):
        while time.monotonic() < t0 + i / 25.0:
            if stop.is_set():
                return
            time.sleep(0.001)
        published[i] = time.monotonic()
        srv.publish(_frame(i))


def test_opencv_reads_the_mjpeg_stream_at_25_hz_without_buffering():
    srv = MjpegServer("127.0.0.1", 0)
    published: dict[int, float] = {}
    stop = threading.Event()
    th = threading.Thread(target=_producer, args=(srv, published, stop), daemon=True)
    th.start()  # FFmpeg probes the stream on open: frames must flow
    cap = cv2.VideoCapture(srv.url, cv2.CAP_FFMPEG)
    try:
        assert cap.isOpened(), "OpenCV's FFmpeg backend could not open the MJPEG stream"
        got: list[tuple[int, float]] = []
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            ok, img = cap.read()
            t = time.monotonic()
            assert ok
            grey = img[:, :, 0] if img.ndim == 3 else img
            val = float(np.median(grey[1:15, :]))
            matches = [i for i, ts in list(published.items()) if abs(_level(i) - val) < 4]
            assert matches, val
            i = max(matches)
            got.append((i, t))
            if i == N_FRAMES - 1:
                break
        idx = [i for i, _ in got]
        assert idx == sorted(idx) and len(set(idx)) == len(idx)  # in order, never twice
        assert len(idx) >= 0.8 * N_FRAMES  # nearly every frame at 25 Hz
        # no buffering: each frame is read before the next one or two are published
        lag_frames = [sum(1 for ts in published.values() if ts <= t) - 1 - i for i, t in got]
        assert np.median(lag_frames) <= 1
        assert srv.frames_published == N_FRAMES and srv.clients == 1
    finally:
        stop.set()
        cap.release()
        th.join(5)
        srv.stop()


def test_snapshot_and_port_freed_after_stop():
    srv = MjpegServer("127.0.0.1", 0)
    port = srv.port
    with pytest.raises(urllib.error.HTTPError):  # no frame yet
        urllib.request.urlopen(f"http://127.0.0.1:{port}/snapshot.jpg", timeout=5)
    srv.publish(_frame(3))
    data = urllib.request.urlopen(f"http://127.0.0.1:{port}/snapshot.jpg", timeout=5).read()
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (240, 320) and abs(float(np.median(img[1:15])) - _level(3)) < 4
    # a streaming client connected while stopping does not keep the port
    conn = socket.create_connection(("127.0.0.1", port), timeout=5)
    conn.sendall(b"GET /video.mjpg HTTP/1.0\r\n\r\n")
    assert b"multipart/x-mixed-replace" in conn.recv(4096)
    srv.stop()
    conn.settimeout(5.0)
    while conn.recv(65536):  # the server closed the stream: the client sees the end
        pass
    conn.close()
    with pytest.raises(ConnectionRefusedError):  # nobody listens any more
        socket.create_connection(("127.0.0.1", port), timeout=5)
    again = MjpegServer("127.0.0.1", port)  # and a new server can bind the port at once
    assert again.port == port
    again.stop()


def test_inprocess_source_advances_simulated_time():
    world = World(load_config(None, ["sim.camera.latency_s=0.08", "sim.camera.jitter_s=0"]))

    def advance(dt_s: float) -> None:
        world.step(max(1, round(dt_s / world.dt_s)))
        for f in world.pop_frames():
            src.push(f)

    src = InProcessVideoSource(advance, now=lambda: world.t_s)
    _typed: VideoSource = src  # satisfies the protocol (checked by mypy)
    src.start()
    assert src.latest() is None
    f0 = src.wait(-1, timeout_s=1.0)
    assert f0 is not None and f0.seq == 0 and abs(f0.t_recv_s - 0.08) < 1e-9
    assert abs(world.t_s - 0.08) < 0.003  # waited exactly until the delivery
    f1 = src.wait(f0.seq, timeout_s=1.0)
    assert f1 is not None and f1.seq == 1 and abs(f1.t_recv_s - f0.t_recv_s - 0.04) < 1e-9
    assert src.wait(f1.seq, timeout_s=0.01) is None  # nothing new within 10 ms
    for _ in range(50):
        src.wait(src.latest().seq, 1.0)
    h = src.health()
    assert abs(h.fps - 25.0) < 0.5 and h.dropped == 0 and h.connected and h.frames == 52
    assert h.last_frame_age_s < 0.05
