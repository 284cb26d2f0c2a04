"""The video source over real transports: a video file and MJPEG over HTTP on loopback."""

from __future__ import annotations

import socket
import threading
import time

import cv2
import numpy as np
import pytest

from drivers.sim.mjpeg import MjpegServer
from drivers.video import OpenCvVideoSource, SourceKind, classify_source
from drivers.video.mjpeg_http import open_mjpeg
from groundstation.config.vision import VideoConfig
from groundstation.ports import VideoFrame, VideoLost

W, H = 160, 120


class OffsetClock:
    """A ground clock that is visibly not time.monotonic (offset by 1000 s)."""

    def now(self) -> float:
        return time.monotonic() + 1000.0

    def sleep(self, dt_s: float) -> None:
        time.sleep(max(dt_s, 0.0))


def _pattern(i: int) -> np.ndarray:
    """A textured frame whose index can be read back from its mean in the top-left block."""
    rng = np.random.default_rng(i)
    img = cv2.GaussianBlur(rng.integers(0, 255, (H, W)).astype(np.uint8), (0, 0), 1.5)
    img[:16, :16] = (i * 5) % 250
    return img


def _index_of(img: np.ndarray) -> int:
    return int(round(float(img[2:14, 2:14].mean()) / 5.0))


def _write_file(path, n: int, fourcc: str = "MJPG", fps: float = 25.0) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (W, H), isColor=False)
    assert w.isOpened()
    for i in range(n):
        w.write(_pattern(i))
    w.release()


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Publisher:
    """Publishes pattern frames to an MJPEG server at a fixed rate in a thread."""

    def __init__(self, server: MjpegServer, rate_hz: float = 25.0) -> None:
        self.server = server
        self.period = 1.0 / rate_hz
        self.paused = threading.Event()
        self._stop = threading.Event()
        self.count = 0
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if not self.paused.is_set():
                self.server.publish(_pattern(self.count % 40))
                self.count += 1

    def stop(self) -> None:
        self._stop.set()
        self._t.join(timeout=5)


def test_classify_sources():
    assert classify_source(0) == (SourceKind.DEVICE, 0)
    assert classify_source("2") == (SourceKind.DEVICE, 2)
    assert classify_source("/dev/video1")[0] is SourceKind.DEVICE
    assert classify_source("rtsp://10.0.0.2:8554/cam")[0] is SourceKind.STREAM
    assert classify_source("udp://@:5600")[0] is SourceKind.STREAM
    assert classify_source("HTTP://x/video.mjpg")[0] is SourceKind.STREAM
    assert classify_source("flight/video.mkv") == (SourceKind.FILE, "flight/video.mkv")
    with pytest.raises(ValueError):
        classify_source("  ")
    with pytest.raises(FileNotFoundError):
        OpenCvVideoSource("/nonexistent/file.avi", OffsetClock())


def test_file_plays_in_real_time_with_arrival_stamps_from_the_injected_clock(tmp_path):
    path = tmp_path / "clip.avi"
    _write_file(path, 40)
    clock = OffsetClock()
    src = OpenCvVideoSource(str(path), clock, VideoConfig())
    t_start = clock.now()
    src.start()
    frames: list[VideoFrame] = []
    seq = -1
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and not src.finished:
        f = src.wait(seq, timeout_s=1.0)
        if f is not None:
            frames.append(f)
            seq = f.seq
    h = src.health()
    src.stop()
    assert src.finished and not src.running
    assert len(frames) >= 30  # a consumer this fast may still miss one or two on a loaded machine
    assert all(b.seq > a.seq for a, b in zip(frames, frames[1:], strict=False))
    assert frames[-1].seq == 39
    t = np.array([f.t_recv_s for f in frames])
    assert t[0] >= t_start - 1e-6 and t[-1] <= clock.now()  # the injected clock's time base
    span = t[-1] - t[0]
    # paced at the file's 25 fps, not decoded flat out
    assert 0.8 * 39 / 25.0 <= span <= 39 / 25.0 + 3.0
    assert frames[0].image.shape == (H, W) and frames[0].image.dtype == np.uint8
    assert [_index_of(f.image) for f in frames[:3]] == [f.seq for f in frames[:3]]
    assert h.frames == 40


def test_latest_frame_policy_a_slow_consumer_sees_the_newest_frame_not_a_queue(tmp_path):
    path = tmp_path / "clip.avi"
    _write_file(path, 60)
    clock = OffsetClock()
    src = OpenCvVideoSource(str(path), clock)
    src.start()
    seen = []
    seq = -1
    try:
        for _ in range(6):
            time.sleep(0.25)  # much slower than 25 fps
            f = src.latest(seq)
            if f is not None:
                seen.append(f)
                seq = f.seq
                # it is the newest frame: its arrival is recent, not a backlog
                assert clock.now() - f.t_recv_s < 0.2
    finally:
        src.stop()
    gaps = np.diff([f.seq for f in seen])
    assert len(seen) >= 4 and np.all(gaps >= 2)
    assert src.health().dropped >= int(np.sum(gaps - 1)) - 1


def test_mjpeg_http_stream_loss_reconnection_and_stall(tmp_path):
    port = _free_port()
    server = MjpegServer(port=port, quality=95)
    pub = Publisher(server)
    cfg = VideoConfig(reconnect_delay_s=0.2, reconnect_max_delay_s=0.5, read_timeout_s=1.0,
                      open_timeout_s=2.0, stall_s=0.3)
    src = OpenCvVideoSource(server.url, OffsetClock(), cfg)
    src.start()
    try:
        f = _wait_frames(src, 10, timeout_s=20.0)
        assert f.image.shape == (H, W)
        h = src.health()
        assert h.connected and 10.0 <= h.fps <= 40.0
        # a stall: the camera stops sending for a while, then resumes
        pub.paused.set()
        time.sleep(1.0)
        assert src.health().last_frame_age_s > 0.5
        pub.paused.clear()
        f = _wait_frames(src, 5, after=f.seq, timeout_s=20.0)
        assert src.health().stalls >= 1
        # a loss: the server goes away, then comes back on the same port
        pub.stop()
        server.stop()
        deadline = time.monotonic() + 20.0
        while src.health().connected and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not src.health().connected
        server = MjpegServer(port=port, quality=95)
        pub = Publisher(server)
        f = _wait_frames(src, 5, after=f.seq, timeout_s=30.0)
        h = src.health()
        assert h.reconnects >= 1 and h.connected
    finally:
        src.stop()
        pub.stop()
        server.stop()
    assert not src.running


def _wait_frames(src, n, after=-1, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    got = 0
    f = None
    seq = after
    while got < n and time.monotonic() < deadline:
        g = src.wait(seq, timeout_s=0.5)
        if g is not None:
            f, seq, got = g, g.seq, got + 1
    assert got >= n, f"only {got} frames within {timeout_s} s"
    return f


def test_gives_up_with_videolost_after_its_reconnection_attempts():
    port = _free_port()  # nothing listens there
    cfg = VideoConfig(reconnect_attempts=2, reconnect_delay_s=0.05, reconnect_max_delay_s=0.1,
                      open_timeout_s=1.0)
    src = OpenCvVideoSource(f"http://127.0.0.1:{port}/video.mjpg", OffsetClock(), cfg)
    src.start()
    try:
        with pytest.raises(VideoLost):
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                src.wait(-1, timeout_s=0.5)
        assert not src.health().connected
    finally:
        src.stop()


# --- MJPEG over HTTP read by the source itself (drivers/video/mjpeg_http.py) -----------------------


class PerfClock:
    """The ground clock on the perf counter, to compare arrival stamps with decode durations."""

    def now(self) -> float:
        return time.perf_counter()

    def sleep(self, dt_s: float) -> None:
        time.sleep(max(dt_s, 0.0))


def _jpeg(i: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", _pattern(i), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize("content_length", [True, False])
def test_mjpeg_reader_stamps_arrival_before_decoding_and_times_the_decoding(content_length):
    server = MjpegServer(quality=95, content_length=content_length)
    try:
        reader = open_mjpeg(server.url, PerfClock(), grey=True, open_timeout_s=2.0,
                            read_timeout_s=2.0)
        assert reader is not None
        try:
            for i in range(5):
                server.publish_jpeg(_jpeg(i))
                part = reader.read()
                t_after = time.perf_counter()
                assert part.image is not None and part.image.shape == (H, W)  # grey, decoded
                assert _index_of(part.image) == i
                assert 0.0 < part.decode_s < 0.5
                # stamped when the bytes were in, before the decoding that followed
                assert part.t_recv_s <= t_after - part.decode_s + 1e-4
                assert part.n_bytes == len(_jpeg(i))
        finally:
            reader.close()
    finally:
        server.stop()


def test_mjpeg_source_fills_decode_time_and_drops_truncated_and_corrupt_jpegs():
    server = MjpegServer(quality=95)
    src = OpenCvVideoSource(server.url, OffsetClock(), VideoConfig(read_timeout_s=2.0))
    src.start()
    got: list[VideoFrame] = []

    def send(data: bytes, until) -> None:
        deadline = time.monotonic() + 10.0
        while not until() and time.monotonic() < deadline:
            server.publish_jpeg(data)  # again, in case the client connected after it was sent
            f = src.wait(got[-1].seq if got else -1, timeout_s=0.2)
            if f is not None:
                got.append(f)
        assert until(), "the source never reported the part"

    try:
        send(_jpeg(1), lambda: any(_index_of(f.image) == 1 for f in got))
        good = _jpeg(2)
        send(good[: len(good) // 2], lambda: src.corrupt >= 1)  # cut short: no FF D9 at its end
        bad = bytearray(good)
        bad[2:-2] = b"\x00" * (len(bad) - 4)  # ends in FF D9 but does not decode
        send(bytes(bad), lambda: src.corrupt >= 2)
        send(_jpeg(3), lambda: any(_index_of(f.image) == 3 for f in got))
        h = src.health()
    finally:
        src.stop()
        server.stop()
    assert src.corrupt == 2 and h.dropped >= 2 and h.reconnects == 0 and h.connected
    # nothing broken was published: every frame is a whole pattern image, decoded grey
    assert all(f.image.shape == (H, W) and _index_of(f.image) in (1, 3) for f in got)
    assert all(0.0 < f.decode_s < 0.5 for f in got)
    assert not src.running
