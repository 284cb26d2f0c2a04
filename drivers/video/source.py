"""OpenCV video source: camera device, file, or network stream (RTSP/HTTP/UDP) in its own thread.

Implements :class:`groundstation.ports.VideoSource`. A reader thread reads frames continuously and
stamps each on arrival with the injected ground clock; only the newest frame is kept (latest-frame
policy: nothing queues up, a slow consumer sees sequence gaps). An ``http(s)`` URL serving MJPEG
(``multipart/x-mixed-replace``) is read by :mod:`drivers.video.mjpeg_http`: arrival is stamped when
a JPEG's last byte arrives and the decoding is timed apart (``VideoFrame.decode_s``); a corrupt
JPEG is dropped. Devices, files, RTSP and other streams go through ``cv2.VideoCapture.read``
(arrival after decoding, ``decode_s`` 0). Health: fps over the last two seconds, frames dropped
(decode failures, corrupt JPEGs and frames replaced before anyone took them), stalls (gaps longer
than ``stall_s``), reconnections. After a loss (read failures or a read
blocked longer than ``read_timeout_s``) the source reopens with a doubling back-off, up to
``reconnect_attempts`` times; then :meth:`wait` and :meth:`latest` raise
:class:`~groundstation.ports.VideoLost`. Files play at their frame rate by default, once or looped.
"""

from __future__ import annotations

import collections
import enum
import logging
import re
import threading
from pathlib import Path

import cv2
import numpy as np

from drivers.video.mjpeg_http import MjpegError, MjpegHttpReader, is_http, open_mjpeg
from groundstation.config.vision import VideoConfig
from groundstation.ports import Clock, VideoFrame, VideoHealth, VideoLost

log = logging.getLogger(__name__)


class SourceKind(enum.Enum):
    DEVICE = "device"
    FILE = "file"
    STREAM = "stream"


_URL = re.compile(r"^(rtsp|rtsps|rtmp|http|https|udp|tcp|rtp|srt)://", re.IGNORECASE)


def classify_source(source: str | int) -> tuple[SourceKind, str | int]:
    """(kind, argument for VideoCapture): an int or digits is a device index, ``/dev/video*`` a
    device path, a URL a stream, anything else a file (or an image sequence, ``img_%03d.png``)."""
    if isinstance(source, int):
        return SourceKind.DEVICE, source
    s = source.strip()
    if not s:
        raise ValueError("empty video source")
    if s.isdigit():
        return SourceKind.DEVICE, int(s)
    if s.startswith("/dev/"):
        return SourceKind.DEVICE, s
    if _URL.match(s):
        return SourceKind.STREAM, s
    return SourceKind.FILE, s


class OpenCvVideoSource:
    """A VideoSource over ``cv2.VideoCapture``.

    ``source``: device index/path, file or URL (see :func:`classify_source`); ``clock``: the ground
    clock that stamps arrivals; ``config``: timeouts, reconnection, pacing, grey conversion.
    """

    def __init__(self, source: str | int, clock: Clock, config: VideoConfig | None = None) -> None:
        self.config = config or VideoConfig()
        self.kind, self._arg = classify_source(source)
        if self.kind is SourceKind.FILE and "%" not in str(self._arg) and not Path(
                str(self._arg)).exists():
            raise FileNotFoundError(f"video file {self._arg} does not exist")
        self.source = source
        self._clock = clock
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame: VideoFrame | None = None
        self._taken = True
        self._seq = -1
        self._arrivals: collections.deque[float] = collections.deque(maxlen=256)
        self._frames = 0
        self._dropped = 0
        self._stalls = 0
        self._in_stall = False
        self._reconnects = 0
        self._connected = False
        self._lost: str | None = None
        self._finished = False
        self._t_started: float | None = None
        self._reader: MjpegHttpReader | None = None
        self.corrupt = 0
        """corrupt JPEGs dropped (also counted in ``health().dropped``)"""
        self.last_error = ""
        self.frame_size: tuple[int, int] | None = None
        """(width, height) of the frames delivered"""
        self.nominal_fps: float = 0.0

    # --- lifecycle --------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._t_started = self._clock.now()
        self._thread = threading.Thread(target=self._run, name=f"video:{self.source}", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        reader = self._reader
        if reader is not None:
            reader.close()  # unblocks a read waiting for the network
        t = self._thread
        if t is not None:
            t.join(timeout=self.config.read_timeout_s + self.config.open_timeout_s + 2.0)
            self._thread = None
        with self._cond:
            self._connected = False
            self._cond.notify_all()

    def __enter__(self) -> OpenCvVideoSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def finished(self) -> bool:
        """A file source reached its end (and does not loop)."""
        return self._finished

    # --- consumer side
    # ------------------------------------------------------------------------------

    def _check_lost(self) -> None:
        if self._lost is not None:
            raise VideoLost(self._lost)

    def latest(self, after_seq: int = -1) -> VideoFrame | None:
        with self._cond:
            f = self._frame
            if f is not None and f.seq > after_seq:
                self._taken = True
                return f
            self._check_lost()
            return None

    def wait(self, after_seq: int, timeout_s: float) -> VideoFrame | None:
        with self._cond:
            ok = self._cond.wait_for(
                lambda: (self._frame is not None and self._frame.seq > after_seq)
                or self._lost is not None or self._finished or self._stop.is_set(),
                timeout=max(timeout_s, 0.0))
            f = self._frame
            if ok and f is not None and f.seq > after_seq:
                self._taken = True
                return f
            self._check_lost()
            return None

    def health(self) -> VideoHealth:
        now = self._clock.now()
        with self._cond:
            arr = list(self._arrivals)
            last = arr[-1] if arr else None
            age = (now - last) if last is not None else (
                now - self._t_started if self._t_started is not None else float("inf"))
            if age > self.config.stall_s and not self._in_stall and self._t_started is not None:
                self._in_stall = True
                self._stalls += 1
            recent = [t for t in arr if t >= now - 2.0]
            if len(recent) >= 2 and recent[-1] > recent[0]:
                fps = (len(recent) - 1) / (recent[-1] - recent[0])
            else:
                fps = 0.0
            return VideoHealth(t_s=now, fps=float(fps), frames=self._frames, dropped=self._dropped,
                               stalls=self._stalls, reconnects=self._reconnects,
                               last_frame_age_s=float(age), connected=self._connected)

    # --- reader thread
    # ------------------------------------------------------------------------------

    def _open(self) -> cv2.VideoCapture | MjpegHttpReader | None:
        c = self.config
        if self.kind is SourceKind.STREAM and is_http(str(self._arg)):
            try:
                reader = open_mjpeg(str(self._arg), self._clock, grey=c.grey,
                                    open_timeout_s=c.open_timeout_s,
                                    read_timeout_s=c.read_timeout_s)
            except MjpegError as exc:
                self.last_error = str(exc)
                return None
            if reader is not None:
                self.nominal_fps = 25.0  # the multipart stream does not say
                return reader
            # not a multipart stream (a video file over HTTP, say): FFmpeg opens it
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(c.open_timeout_s * 1000),
                  cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(c.read_timeout_s * 1000)]
        try:
            if self.kind is SourceKind.DEVICE:
                cap = cv2.VideoCapture(self._arg, cv2.CAP_ANY)
                if cap.isOpened():
                    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            elif self.kind is SourceKind.STREAM:
                cap = cv2.VideoCapture(str(self._arg), cv2.CAP_FFMPEG, params)
            else:
                cap = cv2.VideoCapture(str(self._arg))
        except cv2.error as exc:
            self.last_error = f"open failed: {exc}"
            return None
        if not cap.isOpened():
            self.last_error = f"cannot open {self.source}"
            cap.release()
            return None
        if c.width_px and c.height_px:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, c.width_px)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, c.height_px)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.nominal_fps = fps if 1.0 <= fps <= 1000.0 else 25.0
        return cap

    def _run(self) -> None:
        delay = self.config.reconnect_delay_s
        limit = self.config.reconnect_attempts
        attempts = 0
        ever_opened = False
        while not self._stop.is_set():
            cap = self._open()
            if cap is None:
                attempts += 1
                if self.kind is SourceKind.FILE or attempts > limit:
                    self._give_up(self.last_error or "cannot open the video source")
                    return
                self._stop.wait(delay)
                delay = min(2.0 * max(delay, 0.05), self.config.reconnect_max_delay_s)
                continue
            if ever_opened:
                with self._cond:
                    self._reconnects += 1
                log.info("video source %s reopened", self.source)
            ever_opened = True
            attempts = 0
            delay = self.config.reconnect_delay_s
            with self._cond:
                self._connected = True
            if isinstance(cap, MjpegHttpReader):
                self._reader = cap
                if self._stop.is_set():  # stop() ran before the reader was known
                    cap.close()
                ended = self._read_mjpeg(cap)
                self._reader = None
                cap.close()
            else:
                ended = self._read_loop(cap)
                cap.release()
            with self._cond:
                self._connected = False
                if ended:  # the end of a file
                    self._finished = True
                self._cond.notify_all()
            if ended or self._stop.is_set():
                return
            if limit == 0:
                self._give_up("video lost (reconnection disabled)")
                return
            log.warning("video source %s lost (%s); reconnecting", self.source, self.last_error)

    def _give_up(self, why: str) -> None:
        log.error("video source %s: %s", self.source, why)
        with self._cond:
            self._lost = why
            self._connected = False
            self._cond.notify_all()

    def _read_loop(self, cap: cv2.VideoCapture) -> bool:
        """Read until stop, loss (False) or the end of a file (True)."""
        c = self.config
        is_file = self.kind is SourceKind.FILE
        period = 1.0 / self.nominal_fps
        t0 = self._clock.now()
        n_file = 0
        failures = 0
        while not self._stop.is_set():
            ok, img = cap.read()
            if not ok or img is None:
                if is_file:
                    if c.file_loop and n_file > 0:
                        cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                        t0 = self._clock.now() - n_file * period
                        continue
                    return True
                failures += 1
                with self._cond:
                    self._dropped += 1
                self.last_error = "read failed"
                if failures >= 2:
                    return False
                continue
            failures = 0
            if is_file and c.file_realtime:
                due = t0 + n_file * period
                wait = due - self._clock.now()
                if wait > 0 and self._stop.wait(wait):
                    return False
            n_file += 1
            if c.grey and img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            self._publish(np.ascontiguousarray(img))
        return False

    def _read_mjpeg(self, reader: MjpegHttpReader) -> bool:
        """Read parts until stop or loss (False); corrupt JPEGs are dropped and counted."""
        while not self._stop.is_set():
            try:
                part = reader.read()
            except MjpegError as exc:
                self.last_error = str(exc)
                return False
            if part.image is None:
                with self._cond:
                    self._dropped += 1
                    self.corrupt += 1
                self.last_error = part.why
                log.debug("video source %s: %s (%d bytes) dropped", self.source, part.why,
                          part.n_bytes)
                continue
            img = part.image
            if self.config.grey and img.ndim == 3:
                img = np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
            self._publish(np.ascontiguousarray(img), part.t_recv_s, part.decode_s)
        return False

    def _publish(self, img: np.ndarray, t_recv_s: float | None = None,
                 decode_s: float = 0.0) -> None:
        """Make ``img`` the newest frame; arrival ``t_recv_s`` (default now)."""
        now = self._clock.now() if t_recv_s is None else t_recv_s
        with self._cond:
            gap = now - self._arrivals[-1] if self._arrivals else 0.0
            if gap > self.config.stall_s and not self._in_stall:
                self._stalls += 1
            self._in_stall = False
            if not self._taken:
                self._dropped += 1  # replaced before anyone took it
            self._seq += 1
            frame = VideoFrame(seq=self._seq, t_recv_s=now, image=img, decode_s=decode_s)
            self._frame = frame
            self._taken = False
            self._frames += 1
            self._arrivals.append(now)
            self.frame_size = (img.shape[1], img.shape[0])
            self._cond.notify_all()
