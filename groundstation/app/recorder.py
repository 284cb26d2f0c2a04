"""Flight logs, one folder per run (issue 6 §6), written by a background thread.

- ``flight.tlog``: every MAVLink message in both directions, pymavlink's tlog format (8-byte
  big-endian µs Unix timestamp, then the raw message); ``mavlogdump.py`` and MAVExplorer read it.
- ``video.mkv``: the frames as received, lossless (FFV1), plus ``frames.csv`` with each frame's
  sequence number, arrival time and estimated capture time (ground monotonic seconds).
- ``signals.jsonl``: the pipeline's inputs and outputs in order (samples, loop ticks, flow,
  estimates, commands, health, transitions, failsafes, requests, simulator truth), one JSON object a
  line: enough for :mod:`groundstation.app.replay` to re-run the pipeline exactly.
- ``config.toml``: the resolved configuration.

Everything is flushed at least once a second, so a ``kill -9`` leaves a readable log up to then.
"""

from __future__ import annotations

import json
import logging
import queue
import struct
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from groundstation.app.serialize import to_jsonable
from groundstation.app.tomlwrite import dumps as toml_dumps
from groundstation.config import Config, to_dict

log = logging.getLogger(__name__)

_STOP = object()


class FlightRecorder:
    """Non-blocking writer of one run's log folder (call :meth:`close` at the end)."""

    def __init__(self, folder: Path, cfg: Config, epoch_offset_s: float,
                 flush_interval_s: float = 0.5) -> None:
        """``epoch_offset_s``: Unix time minus ground monotonic time (for tlog timestamps)."""
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "config.toml").write_text(toml_dumps(to_dict(cfg)))
        self._epoch_offset = epoch_offset_s
        self._flush_interval = flush_interval_s
        self._q: queue.Queue[Any] = queue.Queue(maxsize=20000)
        self._tlog = open(self.folder / "flight.tlog", "wb")
        self._signals = open(self.folder / "signals.jsonl", "w", encoding="utf-8")
        self._frames_csv = open(self.folder / "frames.csv", "w", encoding="utf-8")
        self._frames_csv.write("index,seq,t_recv_s,t_capture_s\n")
        self._video: cv2.VideoWriter | None = None
        self._video_index = 0
        self.dropped = 0
        self.frames_written = 0
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- producer side (any thread; never blocks) ---------------------------------------------

    def _put(self, item: Any) -> None:
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def mavlink(self, outgoing: bool, t_s: float, raw: bytes) -> None:
        """One whole MAVLink message of the vehicle link (``VehicleLink.take_messages``)."""
        self._put(("tlog", t_s, bytes(raw)))

    def signal(self, kind: str, t_s: float, /, **fields: Any) -> None:
        self._put(("sig", {"type": kind, "t": t_s, **fields}))

    def frame(self, seq: int, t_recv_s: float, t_capture_s: float, image: np.ndarray) -> None:
        self._put(("frame", seq, t_recv_s, t_capture_s, image))

    def close(self) -> None:
        self._q.put(_STOP)
        self._thread.join(timeout=10.0)
        for f in (self._tlog, self._signals, self._frames_csv):
            f.close()
        if self._video is not None:
            self._video.release()
            self._video = None

    # --- writer thread --------------------------------------------------------------------------

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=self._flush_interval)
            except queue.Empty:
                item = None
            if item is _STOP:
                self._flush()
                return
            if item is not None:
                try:
                    self._write(item)
                except Exception:  # a bad record must not stop the log
                    log.exception("recorder: could not write a record")
            now = time.monotonic()
            if now - last_flush >= self._flush_interval:
                self._flush()
                last_flush = now

    def _write(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "tlog":
            _, t_s, raw = item
            usec = int(round((t_s + self._epoch_offset) * 1e6))
            self._tlog.write(struct.pack(">Q", max(usec, 0)) + raw)
        elif kind == "sig":
            self._signals.write(json.dumps(to_jsonable(item[1]), separators=(",", ":")) + "\n")
        elif kind == "frame":
            _, seq, t_recv, t_cap, image = item
            if self._video is None:
                h, w = image.shape[:2]
                self._video = cv2.VideoWriter(str(self.folder / "video.mkv"),
                                              cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (w, h),
                                              isColor=image.ndim == 3)
                if not self._video.isOpened():
                    raise RuntimeError("cannot open the FFV1 video writer")
            self._video.write(image)
            self._frames_csv.write(f"{self._video_index},{seq},{t_recv!r},{t_cap!r}\n")
            self._video_index += 1
            self.frames_written += 1

    def _flush(self) -> None:
        for f in (self._tlog, self._signals, self._frames_csv):
            f.flush()


def read_signals(folder: Path) -> list[dict[str, Any]]:
    """All complete records of a log's signals.jsonl (a torn last line is skipped)."""
    out = []
    with open(Path(folder) / "signals.jsonl", encoding="utf-8") as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return out


def read_frames(folder: Path) -> list[tuple[int, int, float, float]]:
    """(index, seq, t_recv_s, t_capture_s) of every recorded frame."""
    rows = []
    with open(Path(folder) / "frames.csv", encoding="utf-8") as f:
        next(f, None)
        for line in f:
            parts = line.strip().split(",")
            if len(parts) == 4:
                rows.append((int(parts[0]), int(parts[1]), float(parts[2]), float(parts[3])))
    return rows
