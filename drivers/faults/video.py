"""An MJPEG relay on loopback that breaks the video the way links and cameras do.

It reads the camera's multipart stream (``Content-Length`` parts) and serves it again
(:class:`drivers.sim.mjpeg.MjpegServer`); from :meth:`VideoFaultRelay.start_faults` + ``at_s`` for
``duration_s`` each JPEG is

- ``corrupt``: bytes of its entropy-coded data overwritten at random, or its tail cut off (the
  part keeps its length: the stream stays in sync, the JPEG itself is broken);
- ``resize``: decoded, scaled by ``scale`` and encoded again (a camera changing resolution).
"""

from __future__ import annotations

import http.client
import random
import threading
import time
import urllib.parse

import cv2
import numpy as np

from drivers.sim.mjpeg import MjpegServer

KINDS = ("corrupt", "resize")


class VideoFaultRelay:
    def __init__(self, upstream_url: str, kind: str, at_s: float = 0.0, duration_s: float = 2.0,
                 scale: float = 0.5, seed: int = 0) -> None:
        if kind not in KINDS:
            raise ValueError(f"video fault {kind!r}: one of {KINDS}")
        self.kind, self.at_s, self.duration_s, self.scale = kind, at_s, duration_s, scale
        self.rng = random.Random(seed)
        u = urllib.parse.urlsplit(upstream_url)
        self._host, self._port, self._path = u.hostname or "127.0.0.1", u.port or 80, u.path or "/"
        self.server = MjpegServer("127.0.0.1", 0)
        self.t_start: float | None = None
        self.t_onset: float | None = None
        self.parts = 0
        self.faulty = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="video-fault-relay", daemon=True)

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> VideoFaultRelay:
        self._thread.start()
        return self

    def start_faults(self) -> None:
        if self.t_start is None:
            self.t_start = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(3.0)
        self.server.stop()

    def _active(self, now: float) -> bool:
        if self.t_start is None:
            return False
        t = now - self.t_start
        return self.at_s <= t < self.at_s + self.duration_s

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn = http.client.HTTPConnection(self._host, self._port, timeout=2.0)
                conn.request("GET", self._path)
                resp = conn.getresponse()
                self._relay(resp)
            except (OSError, http.client.HTTPException, ValueError):
                self._stop.wait(0.2)

    def _relay(self, resp: http.client.HTTPResponse) -> None:
        while not self._stop.is_set():
            length = None
            while True:
                line = resp.readline(4096)
                if not line:
                    raise OSError("upstream stream ended")
                s = line.strip()
                if s.lower().startswith(b"content-length:"):
                    length = int(s.split(b":", 1)[1])
                elif not s and length is not None:
                    break
            jpg = resp.read(length)
            now = time.monotonic()
            self.parts += 1
            if self._active(now):
                if self.t_onset is None:
                    self.t_onset = now
                jpg = self._break(jpg)
                self.faulty += 1
            self.server.publish_jpeg(jpg)

    def _break(self, jpg: bytes) -> bytes:
        rng = self.rng
        if self.kind == "resize":
            img = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None:
                return jpg
            h, w = img.shape[:2]
            size = (max(8, int(w * self.scale)), max(8, int(h * self.scale)))
            ok, buf = cv2.imencode(".jpg", cv2.resize(img, size), [cv2.IMWRITE_JPEG_QUALITY, 90])
            return buf.tobytes() if ok else jpg
        b = bytearray(jpg)
        start = min(len(b) - 2, 700)  # past the headers and tables, into the scan data
        if rng.random() < 0.5:
            for _ in range(rng.randint(5, 50)):
                b[rng.randrange(start, len(b) - 2)] = rng.randrange(256)
        else:
            cut = rng.randrange(start, len(b))
            b[cut:] = bytes(len(b) - cut)  # the tail lost: no end-of-image marker
        return bytes(b)
