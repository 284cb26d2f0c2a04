"""MJPEG over HTTP: the simulated camera as a real video stream (``cv2.VideoCapture(url)``).

``GET /video.mjpg`` answers ``multipart/x-mixed-replace; boundary=frame``: one JPEG part per
published frame, each with its ``Content-Length`` so that FFmpeg's mpjpeg demuxer (OpenCV's
backend) hands a frame over as soon as its last byte arrives instead of waiting for the next
boundary. Latest-frame policy per client: a slow client skips frames instead of queueing them, and
the socket send buffer is kept small so the kernel does not queue many either. ``GET
/snapshot.jpg`` returns the newest frame.

The server binds in the constructor (``port=0`` picks a free port, see :attr:`url`) and serves from
daemon threads; :meth:`stop` closes the listening socket and every client connection and joins the
threads, so the port is free afterwards.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

BOUNDARY = "frame"


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, addr: tuple[str, int], owner: MjpegServer) -> None:
        self.owner = owner
        super().__init__(addr, _Handler)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.0"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        log.debug("mjpeg %s: " + format, self.client_address, *args)

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        owner = self.server.owner
        path = self.path.split("?", 1)[0]
        if path in (owner.path, "/"):
            self._stream(owner)
        elif path == "/snapshot.jpg":
            seq, jpg, _ = owner.latest_jpeg()
            if jpg is None:
                self.send_error(503, "no frame yet")
                return
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpg)))
            self.end_headers()
            self.wfile.write(jpg)
        else:
            self.send_error(404)

    def _stream(self, owner: MjpegServer) -> None:
        try:
            self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, owner.sndbuf_bytes)
            self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-cache, no-store")
        self.send_header("Pragma", "no-cache")
        self.send_header("Connection", "close")
        self.end_headers()
        owner._client_added(self.connection)
        last = -1
        try:
            while not owner.stopped:
                seq, jpg = owner.wait_newer(last, timeout_s=0.5)
                if jpg is None:
                    continue
                last = seq
                length = f"Content-Length: {len(jpg)}\r\n" if owner.content_length else ""
                head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n{length}\r\n".encode()
                self.wfile.write(head + jpg + b"\r\n")
                self.wfile.flush()
                owner._sent(len(jpg))
        except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, OSError):
            pass
        finally:
            owner._client_removed(self.connection)


class MjpegServer:
    """Serves published frames as an MJPEG stream on ``http://host:port/video.mjpg``."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, quality: int = 90,
                 path: str = "/video.mjpg", sndbuf_bytes: int = 65536,
                 content_length: bool = True) -> None:
        self.quality = int(quality)
        self.content_length = content_length
        """send each part's Content-Length (some cameras do not: the reader then scans for the
        boundary)"""
        self.path = path
        self.sndbuf_bytes = sndbuf_bytes
        self.stopped = False
        self.frames_published = 0
        self.bytes_sent = 0
        self.parts_sent = 0
        self._cond = threading.Condition()
        self._seq = -1
        self._jpg: bytes | None = None
        self._t_pub = 0.0
        self._clients: set[socket.socket] = set()
        self._httpd = _Server((host, port), self)
        bound = self._httpd.socket.getsockname()  # (host, port) with port 0 resolved
        self.host: str = bound[0]
        self.port: int = bound[1]
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        kwargs={"poll_interval": 0.1},
                                        name=f"mjpeg:{self.port}", daemon=True)
        self._thread.start()
        log.info("MJPEG stream on %s", self.url)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}{self.path}"

    @property
    def clients(self) -> int:
        with self._cond:
            return len(self._clients)

    def publish(self, frame: Any) -> None:
        """Encode and send one frame: a SimFrame (its ``image``) or an (H, W[, 3]) uint8 array."""
        image: NDArray[np.uint8] = getattr(frame, "image", frame)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            log.warning("JPEG encoding failed for a frame of shape %s", np.shape(image))
            return
        self.publish_jpeg(buf.tobytes())

    def publish_jpeg(self, jpg: bytes) -> None:
        """Send these bytes as the next part, as they are (a camera's own JPEG, or a broken one
        in the tests)."""
        with self._cond:
            self._seq += 1
            self._jpg = bytes(jpg)
            self._t_pub = time.monotonic()
            self.frames_published += 1
            self._cond.notify_all()

    def latest_jpeg(self) -> tuple[int, bytes | None, float]:
        with self._cond:
            return self._seq, self._jpg, self._t_pub

    def wait_newer(self, after_seq: int, timeout_s: float) -> tuple[int, bytes | None]:
        with self._cond:
            if self._seq <= after_seq and not self.stopped:
                self._cond.wait(timeout_s)
            if self._seq <= after_seq:
                return after_seq, None
            return self._seq, self._jpg

    def stop(self) -> None:
        """Stop serving, close every connection, free the port."""
        if self.stopped:
            return
        self.stopped = True
        with self._cond:
            self._cond.notify_all()
            clients = list(self._clients)
        for c in clients:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5.0)
        deadline = time.monotonic() + 5.0
        while self.clients and time.monotonic() < deadline:
            time.sleep(0.01)

    def __enter__(self) -> MjpegServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- client bookkeeping (handler threads) ----------------------------------------------

    def _client_added(self, conn: socket.socket) -> None:
        with self._cond:
            self._clients.add(conn)

    def _client_removed(self, conn: socket.socket) -> None:
        with self._cond:
            self._clients.discard(conn)

    def _sent(self, n: int) -> None:
        with self._cond:
            self.bytes_sent += n
            self.parts_sent += 1
