"""MJPEG over HTTP(S) read directly: the multipart stream parsed here, each JPEG decoded here.

``GET`` answers ``multipart/x-mixed-replace; boundary=B``; each part is ``--B``, headers (with a
``Content-Length`` when the camera sends one), a blank line and the JPEG. Reading the stream
ourselves rather than through FFmpeg (``cv2.VideoCapture``) lets the arrival be stamped when the
JPEG's last byte arrives, before decoding, and the decoding be timed on its own
(``VideoFrame.decode_s``); the decoder reads grey directly when the front-end wants grey. A part that
is not a whole JPEG (no end-of-image marker ``FF D9``, or one ``cv2.imdecode`` refuses) is reported
as corrupt, not returned as a frame.

:func:`open_mjpeg` returns None when the answer is not a multipart stream (the caller then lets
FFmpeg open the URL); transport failures raise :class:`MjpegError` (an ``OSError``).
"""

from __future__ import annotations

import base64
import http.client
import re
import socket
import time
import urllib.parse
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from groundstation.ports import Clock

EOI = b"\xff\xd9"
"""JPEG end-of-image marker"""
_BOUNDARY = re.compile(r"boundary=\"?([^\";]+)\"?", re.IGNORECASE)
_MAX_HEADER_LINES = 32
_MAX_PART_BYTES = 64 << 20


class MjpegError(OSError):
    """The stream broke: closed, timed out or not the multipart format it announced."""


@dataclass(frozen=True, eq=False)
class MjpegPart:
    """One part of the stream: the decoded image, or None when the JPEG was corrupt."""

    image: NDArray[np.uint8] | None
    t_recv_s: float
    """ground clock when the JPEG's last byte arrived (before decoding)"""
    decode_s: float
    """perf-counter duration of ``cv2.imdecode``"""
    n_bytes: int
    why: str = ""
    """why the image is None"""


def is_http(url: str) -> bool:
    return urllib.parse.urlsplit(url).scheme.lower() in ("http", "https")


class MjpegHttpReader:
    """An open multipart MJPEG response; :meth:`read` returns its parts one after the other."""

    def __init__(self, conn: http.client.HTTPConnection, resp: http.client.HTTPResponse,
                 boundary: str, clock: Clock, grey: bool) -> None:
        self._conn = conn
        self._resp = resp
        b = boundary.encode("latin-1")
        # RFC 2046 puts "--" before the boundary; some cameras announce it with the dashes
        self._delims = (b"--" + b, b) if b.startswith(b"--") else (b"--" + b,)
        self._clock = clock
        self._flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
        self._closed = False

    def read(self) -> MjpegPart:
        """The next part (blocking up to the read timeout); raises :class:`MjpegError`."""
        try:
            length = self._headers()
            if length is not None:
                if not 0 < length <= _MAX_PART_BYTES:
                    raise MjpegError(f"part of {length} bytes")
                data = self._exactly(length)
            else:
                data = self._until_boundary()
        except TimeoutError as exc:
            raise MjpegError("read timed out") from exc
        except (http.client.HTTPException, ValueError) as exc:
            raise MjpegError(f"bad multipart stream: {exc}") from exc
        except OSError as exc:
            if isinstance(exc, MjpegError):
                raise
            raise MjpegError(f"connection failed: {exc}") from exc
        t_recv = self._clock.now()
        return self._decode(data, t_recv)

    def _decode(self, data: bytes, t_recv: float) -> MjpegPart:
        if data.rstrip(b"\r\n")[-2:] != EOI:
            return MjpegPart(None, t_recv, 0.0, len(data), "truncated JPEG (no end-of-image marker)")
        t0 = time.perf_counter()
        img = cv2.imdecode(np.frombuffer(data, np.uint8), self._flag)
        dt = time.perf_counter() - t0
        if img is None:
            return MjpegPart(None, t_recv, dt, len(data), "the JPEG does not decode")
        return MjpegPart(np.asarray(img, dtype=np.uint8), t_recv, dt, len(data))

    def _is_boundary(self, line: bytes) -> bool:
        return any(line.startswith(d) for d in self._delims)

    def _line(self) -> bytes:
        line = self._resp.readline(4096)
        if not line:
            raise MjpegError("the stream ended")
        return line

    def _headers(self) -> int | None:
        """Skip to the next boundary, read the part's headers; its Content-Length or None."""
        skipped = 0
        while True:  # anything before the boundary (a preamble, a part's tail) is skipped
            line = self._line().strip()
            if self._is_boundary(line):
                if line.endswith(b"--") and len(line) > 4:
                    raise MjpegError("the stream ended (closing boundary)")
                break
            skipped += len(line)
            if skipped > _MAX_PART_BYTES:
                raise MjpegError("no boundary in the stream")
        length = None
        for _ in range(_MAX_HEADER_LINES):
            line = self._line().strip()
            if not line:
                return length
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value.strip())
        raise MjpegError("part headers do not end")

    def _exactly(self, n: int) -> bytes:
        data = self._resp.read(n)
        if len(data) < n:
            raise MjpegError(f"the stream ended inside a part ({len(data)} of {n} bytes)")
        return data

    def _until_boundary(self) -> bytes:
        """Without a Content-Length: the bytes up to the JPEG's end-of-image marker at the end of a
        line (the part's own line break follows it), else up to the next boundary line (left
        unread). Waiting for the boundary alone would hold each frame until the next one is sent;
        ``FF D9`` cannot occur inside the entropy-coded data (an ``FF`` there is stuffed)."""
        chunks: list[bytes] = []
        size = 0
        n = len(self._delims[0])
        while True:
            if chunks and self._is_boundary(self._resp.peek(n)[:n]):
                return b"".join(chunks).removesuffix(b"\n").removesuffix(b"\r")
            line = self._resp.readline(65536)
            if not line:
                raise MjpegError("the stream ended inside a part")
            chunks.append(line)
            size += len(line)
            if line.endswith(b"\n") and line.rstrip(b"\r\n").endswith(EOI):
                # the line break before the next boundary belongs to the delimiter
                return b"".join(chunks).removesuffix(b"\n").removesuffix(b"\r")
            if size > _MAX_PART_BYTES:
                raise MjpegError("part without Content-Length or boundary")

    def close(self) -> None:
        """Close the connection (also from another thread: a blocked :meth:`read` then fails)."""
        if self._closed:
            return
        self._closed = True
        sock = self._conn.sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._resp.close()
        self._conn.close()


def open_mjpeg(url: str, clock: Clock, *, grey: bool, open_timeout_s: float,
               read_timeout_s: float) -> MjpegHttpReader | None:
    """Connect and check the answer; None when it is not a multipart stream (e.g. a video file
    served over HTTP). Raises :class:`MjpegError` when the connection or the request fails."""
    u = urllib.parse.urlsplit(url)
    cls = http.client.HTTPSConnection if u.scheme.lower() == "https" else http.client.HTTPConnection
    path = (u.path or "/") + (f"?{u.query}" if u.query else "")
    conn = cls(u.hostname or "localhost", u.port, timeout=open_timeout_s)
    try:
        headers = {"Accept": "multipart/x-mixed-replace, image/jpeg"}
        if u.username is not None:
            cred = f"{urllib.parse.unquote(u.username)}:{urllib.parse.unquote(u.password or '')}"
            headers["Authorization"] = "Basic " + base64.b64encode(cred.encode()).decode()
        conn.request("GET", path, headers=headers)
        resp = conn.getresponse()
    except (OSError, http.client.HTTPException) as exc:
        conn.close()
        raise MjpegError(f"cannot open {url}: {exc}") from exc
    if resp.status != 200:
        conn.close()
        raise MjpegError(f"cannot open {url}: HTTP {resp.status} {resp.reason}")
    ctype = resp.getheader("Content-Type", "")
    m = _BOUNDARY.search(ctype)
    if not ctype.lower().startswith("multipart/") or m is None:
        conn.close()
        return None
    if conn.sock is not None:
        conn.sock.settimeout(read_timeout_s)
    return MjpegHttpReader(conn, resp, m.group(1).strip(), clock, grey)
