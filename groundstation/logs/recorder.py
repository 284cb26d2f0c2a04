"""Flight logs, one folder per run (issue 6 §6), written by a background thread.

- ``flight.tlog``: every MAVLink message in both directions, pymavlink's tlog format (8-byte
  big-endian µs Unix timestamp, then the raw message); ``mavlogdump.py`` and MAVExplorer read it.
- ``video.mkv``: the frames as received, lossless (FFV1), plus ``frames.csv`` with each frame's
  index in its video file, sequence number, arrival time, estimated capture time (ground monotonic
  seconds) and video file. A frame of another size or colour layout than the file's starts a new
  segment, ``video-1.mkv``, ``video-2.mkv``, ... (a video file holds one size: OpenCV's writer drops
  other frames silently), so rows and frames stay in step; a ``video_segment`` record says when.
- ``signals.jsonl``: the pipeline's inputs and outputs in order (samples, loop ticks, flow,
  estimates, commands, health, transitions, failsafes, requests, simulator truth), one JSON object a
  line: enough for :mod:`groundstation.logs.replay` to re-run the pipeline exactly.
- ``config.toml``: the resolved configuration, secrets left out (``web.token``; see
  :func:`groundstation.config.spec.secret_keys`).

What it guarantees (issue 12 §6):

- The loop never waits: records go into a bounded queue; a full queue drops the record and counts it
  (:attr:`LogHealth.records_dropped`), and at most ``max_queued_frames`` images wait at once.
- A failed write (disk full, file system gone read-only, ...) costs that record only: it is counted
  (:attr:`LogHealth.write_errors`), logged once per kind of error with the file it concerns, and the
  writer goes on with the next record; :meth:`FlightRecorder.health` shows it at once.
- Each record is one unbuffered write(2) (the video aside: OpenCV's writer buffers 32 kB), so a
  ``kill -9`` loses nothing counted as written; everything is fsync'd at least every
  ``fsync_interval_s`` of writing (≤ 2 s, ``flight.log_fsync_interval_s``) and at close, so a power
  loss loses at most that.
- :meth:`FlightRecorder.close` waits at most ``timeout_s`` and says what was not written.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import queue
import struct
import threading
import time
from pathlib import Path
from typing import IO, Any, NamedTuple

import cv2
import tomli_w

from groundstation.config import Config
from groundstation.config.spec import secret_keys, to_dict
from groundstation.flight.records import LogHealth, TickRecord
from groundstation.logs.serialize import sample_to_record, tick_records, to_jsonable
from groundstation.logs.storage import LogDirError, free_bytes
from groundstation.ports import LinkSample, RawMessage, VideoFrame

log = logging.getLogger(__name__)

_VIDEO_CHECK_FRAMES = 25
"""frames after which the video file must have grown (OpenCV's FFmpeg writer buffers 32 kB)"""

VIDEO_FILE = "video.mkv"
"""the first video segment's file; the next ones are :func:`segment_file` (k)"""

_FILE_OF_KIND = {"tlog": "flight.tlog", "sig": "signals.jsonl", "samples": "signals.jsonl",
                 "tick": "signals.jsonl"}


def config_text(cfg: Config) -> str:
    """The configuration as the log keeps it: TOML with the secrets left out (a comment names them)."""
    omitted = secret_keys(cfg)
    head = ("# secrets not written: " + ", ".join(omitted) + "\n") if omitted else ""
    return head + tomli_w.dumps(to_dict(cfg, secrets=False))


class FlightRecorder:
    """Non-blocking writer of one run's log folder, a :class:`~groundstation.flight.records.FlightLog`
    (call :meth:`close` at the end). Raises :class:`LogDirError` when the folder cannot be written."""

    def __init__(self, folder: Path, cfg: Config, epoch_offset_s: float, *,
                 poll_interval_s: float = 0.5, fsync_interval_s: float | None = None,
                 max_queued: int = 20000, max_queued_frames: int = 250) -> None:
        """``epoch_offset_s``: Unix time minus ground monotonic time (for tlog timestamps).
        ``fsync_interval_s``: default ``cfg.flight.log_fsync_interval_s``."""
        self.folder = Path(folder)
        self._epoch_offset = epoch_offset_s
        self._poll_interval = poll_interval_s
        self._fsync_interval = (cfg.flight.log_fsync_interval_s if fsync_interval_s is None
                                else fsync_interval_s)
        self._q: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=max_queued)
        self._frame_slots = threading.BoundedSemaphore(max_queued_frames)
        self._lock = threading.Lock()
        self._written = 0
        self._dropped = 0
        self._errors = 0
        self._not_written = 0
        self._last_error: str | None = None
        self._error_kinds: set[tuple[str, str]] = set()
        self._free: int | None = None
        self._closing = threading.Event()
        self._abandon = threading.Event()
        self._closed = False
        self._video: cv2.VideoWriter | None = None
        self._video_shape: tuple[int, ...] | None = None
        self._video_file = VIDEO_FILE
        self._segment = 0
        self._video_index = 0
        self.frames_written = 0
        self._frames_at_check = 0
        self._video_size_at_check = 0
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            (self.folder / "config.toml").write_text(config_text(cfg), encoding="utf-8")
            # unbuffered: each record is one write(2), so a failed write is that record's, and what
            # was counted written is in the kernel (a kill -9 loses none of it)
            self._tlog: IO[bytes] = open(self.folder / "flight.tlog", "wb", buffering=0)
            self._signals: IO[bytes] = open(self.folder / "signals.jsonl", "wb", buffering=0)
            self._frames_csv: IO[bytes] = open(self.folder / "frames.csv", "wb", buffering=0)
            _write_all(self._frames_csv, b"index,seq,t_recv_s,t_capture_s,file\n")
            _fsync_dir(self.folder)
        except OSError as exc:
            raise LogDirError(f"flight log {self.folder}: {exc.strerror or exc}") from None
        self._free = free_bytes(self.folder)
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- producer side: the flight loop (never blocks; the writer thread serialises) ---------------

    def _put(self, item: tuple[Any, ...]) -> bool:
        if self._closing.is_set():
            self._count_drop()
            return False
        try:
            self._q.put_nowait(item)
            return True
        except queue.Full:
            self._count_drop()
            return False

    def _count_drop(self) -> None:
        with self._lock:
            self._dropped += 1
            first = self._dropped == 1
        if first:
            log.error("flight log: %s; records are being dropped (counted in the health)",
                      "closed" if self._closing.is_set() else "the writer is behind and its queue is full")

    def messages(self, msgs: list[RawMessage]) -> None:
        if msgs:
            self._put(("tlog", msgs))

    def samples(self, samples: list[LinkSample]) -> None:
        if samples:
            self._put(("samples", samples))

    def frame(self, frame: VideoFrame, t_capture_s: float) -> None:
        if not self._frame_slots.acquire(blocking=False):  # bound the images held in memory
            self._count_drop()
            return
        if not self._put(("frame", frame.seq, frame.t_recv_s, t_capture_s, frame.image)):
            self._frame_slots.release()

    def tick(self, rec: TickRecord) -> None:
        self._put(("tick", rec))

    def event(self, kind: str, t_s: float, /, **fields: Any) -> None:
        self._put(("sig", {"type": kind, "t": t_s, **fields}))

    def health(self) -> LogHealth:
        with self._lock:
            return LogHealth(records_written=self._written, records_dropped=self._dropped,
                             write_errors=self._errors, records_not_written=self._not_written,
                             last_error=self._last_error, free_bytes=self._free,
                             queued=self._q.qsize(), closed=self._closed)

    def close(self, timeout_s: float = 5.0) -> LogHealth:
        """Let the writer finish what is queued, waiting at most ``timeout_s``; then it says (log and
        the returned health) what was not written. Never blocks longer: a writer stuck in a system call
        is left behind (a daemon thread that closes its files if it ever returns)."""
        if self._closed:
            return self.health()
        self._closing.set()
        try:  # wake the writer now (a full queue keeps it busy anyway)
            self._q.put_nowait(("wake",))
        except queue.Full:
            pass
        self._thread.join(timeout=max(timeout_s, 0.0))
        if self._thread.is_alive():
            self._abandon.set()
            with self._lock:  # what is queued (less the wake-up) + the record it is stuck on
                self._not_written += sum(1 for it in list(self._q.queue) if it[0] != "wake") + 1
        with self._lock:
            self._closed = True
        h = self.health()
        if self._thread.is_alive():
            log.error("flight log %s: the writer did not finish within %.1f s; %d records not written",
                      self.folder, timeout_s, h.records_not_written)
        if not h.ok:
            log.error("flight log %s: %s", self.folder, h.text())
        return h

    # --- writer thread --------------------------------------------------------------------------

    def _run(self) -> None:
        last_sync = last_free = time.monotonic()
        dirty = False
        while not self._abandon.is_set():
            try:
                item: tuple[Any, ...] | None = self._q.get(timeout=self._poll_interval)
            except queue.Empty:
                item = None
                if self._closing.is_set():
                    break
            if item is not None and item[0] != "wake":
                self._write_counted(item)
                dirty = True
            if self._closing.is_set() and self._q.empty():
                break
            now = time.monotonic()
            if dirty and now - last_sync >= self._fsync_interval:
                self._guard("fsync", self._sync)
                last_sync, dirty = time.monotonic(), False
            if now - last_free >= 1.0:
                free = free_bytes(self.folder)
                with self._lock:
                    self._free = free
                last_free = now
        self._finish()

    def _write_counted(self, item: tuple[Any, ...]) -> None:
        try:
            self._write(item)
        except Exception as exc:  # a failed write costs this record, never the writer
            where = self._video_file if item[0] == "frame" else _FILE_OF_KIND.get(item[0], "?")
            self._error(where, exc)
        else:
            with self._lock:
                self._written += 1
        finally:
            if item[0] == "frame":
                self._frame_slots.release()

    def _guard(self, what: str, fn: Any) -> None:
        try:
            fn()
        except Exception as exc:
            self._error(what, exc)

    def _error(self, where: str, exc: BaseException, n: int = 1) -> None:
        code = errno.errorcode.get(exc.errno, "") if isinstance(exc, OSError) and exc.errno else ""
        text = f"{where}: {exc}"
        kind = (where, code or type(exc).__name__)
        with self._lock:
            self._errors += n
            self._last_error = text
            first = kind not in self._error_kinds
            self._error_kinds.add(kind)
        if first:  # once per kind; the count is in the health
            log.error("flight log %s: write failed (%s); the flight goes on, the record is lost",
                      self.folder, text)

    def _finish(self) -> None:
        if self._abandon.is_set():  # close() gave up on us: do not touch what it counted
            self._close_files()
            return
        self._guard("fsync", self._sync)
        self._close_files()
        self._guard("fsync", lambda: _fsync_dir(self.folder))

    def _close_files(self) -> None:
        for f in (self._tlog, self._signals, self._frames_csv):
            try:
                f.close()
            except Exception as exc:
                self._error("close", exc)
        if self._video is not None:
            self._video.release()
            self._video = None

    def _write(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "tlog":
            _write_all(self._tlog, b"".join(
                struct.pack(">Q", max(int(round((m.t_s + self._epoch_offset) * 1e6)), 0)) + m.raw
                for m in item[1]))
        elif kind == "sig":
            self._write_signal(item[1])
        elif kind == "samples":
            _write_all(self._signals, b"".join(
                _json_line({"type": "sample", "t": smp.t_recv_s, "sample": sample_to_record(smp)})
                for smp in item[1]))
        elif kind == "tick":
            _write_all(self._signals, b"".join(_json_line(r) for r in tick_records(item[1])))
        elif kind == "frame":
            _, seq, t_recv, t_cap, image = item
            if self._video is not None and image.shape != self._video_shape:
                self._new_segment(t_recv, image.shape)
            if self._video is None:
                self._open_video(image)
            assert self._video is not None
            self._video.write(image)  # OpenCV reports no error: see _sync
            _write_all(self._frames_csv,
                       f"{self._video_index},{seq},{t_recv!r},{t_cap!r},{self._video_file}\n".encode())
            self._video_index += 1
            self.frames_written += 1

    def _open_video(self, image: Any) -> None:
        h, w = image.shape[:2]
        video = cv2.VideoWriter(str(self.folder / self._video_file), cv2.VideoWriter.fourcc(*"FFV1"),
                                25.0, (w, h), isColor=image.ndim == 3)
        if not video.isOpened():
            raise OSError(f"cannot open the FFV1 video writer for {self._video_file}")
        self._video, self._video_shape = video, image.shape
        self._frames_at_check, self._video_size_at_check = self.frames_written, 0

    def _new_segment(self, t_recv: float, shape: tuple[int, ...]) -> None:
        """The frame size changed: close this file (fsync'd), the next frames go to the next one."""
        assert self._video is not None and self._video_shape is not None
        self._guard("fsync", self._sync)
        self._video.release()
        old, old_shape = self._video_file, self._video_shape
        self._video, self._video_shape = None, None
        self._segment += 1
        self._video_file, self._video_index = segment_file(self._segment), 0
        log.warning("flight log %s: video %s -> %s, new segment %s", self.folder,
                    "x".join(map(str, old_shape)), "x".join(map(str, shape)), self._video_file)
        self._write_signal({"type": "video_segment", "t": t_recv, "file": self._video_file,
                            "previous": old, "shape": list(shape), "previous_shape": list(old_shape)})

    def _write_signal(self, rec: dict[str, Any]) -> None:
        _write_all(self._signals, _json_line(rec))

    def _sync(self) -> None:
        """fsync every file of the log (the video through a descriptor of its own: OpenCV owns the
        writer's, and reports no write error: a video that stops growing while frames go in is one)."""
        for f in (self._tlog, self._signals, self._frames_csv):
            os.fsync(f.fileno())
        video = self.folder / self._video_file
        if self._video is None or not video.exists():
            return
        fd = os.open(video, os.O_RDONLY)
        try:
            os.fsync(fd)
            size = os.fstat(fd).st_size
        finally:
            os.close(fd)
        frames = self.frames_written - self._frames_at_check
        if frames >= _VIDEO_CHECK_FRAMES:  # FFV1 frames are tens of kB: the file must have grown
            if size <= self._video_size_at_check:
                self._error("video.mkv", OSError(errno.EIO, f"{frames} frames went to the video writer "
                                                 "but the file did not grow (disk full?)"), n=frames)
            self._frames_at_check, self._video_size_at_check = self.frames_written, size


def _json_line(rec: dict[str, Any]) -> bytes:
    return (json.dumps(to_jsonable(rec), separators=(",", ":")) + "\n").encode()


def _write_all(f: IO[bytes], data: bytes) -> None:
    """write(2) until all of ``data`` is written (a short write is followed by the error that caused
    it, e.g. ENOSPC or EFBIG)."""
    view = memoryview(data)
    while view:
        n = f.write(view)
        if not n:
            raise OSError(errno.EIO, "write returned 0")
        view = view[n:]


def _fsync_dir(folder: Path) -> None:
    """Make the folder's entries (the files just created) durable too."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def read_signals(folder: Path) -> list[dict[str, Any]]:
    """All complete records of a log's signals.jsonl (a torn line is skipped: the last one after a
    ``kill -9``, or one cut by a failed write, after which the log goes on)."""
    out = []
    with open(Path(folder) / "signals.jsonl", encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


class FrameRow(NamedTuple):
    """One row of a log's ``frames.csv``."""

    file_index: int
    """the frame's index in its video file"""
    seq: int
    t_recv_s: float
    t_capture_s: float
    file: str
    """its video file (a log from before segments: ``video.mkv``)"""


def segment_file(k: int) -> str:
    """The file of video segment ``k`` (0: ``video.mkv``)."""
    return VIDEO_FILE if k == 0 else f"video-{k}.mkv"


def read_frames(folder: Path) -> list[FrameRow]:
    """Every recorded frame's row (a torn last line after a ``kill -9`` is skipped)."""
    rows = []
    with open(Path(folder) / "frames.csv", encoding="utf-8") as f:
        next(f, None)
        for line in f:
            parts = line.strip().split(",")
            if len(parts) not in (4, 5):
                continue
            try:
                rows.append(FrameRow(int(parts[0]), int(parts[1]), float(parts[2]), float(parts[3]),
                                     parts[4] if len(parts) == 5 else VIDEO_FILE))
            except ValueError:
                continue
    return rows
