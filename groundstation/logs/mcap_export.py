"""A flight log folder as one MCAP file that Foxglove opens with the video, the flow, the estimates,
the commands and every MAVLink message on one timeline (``groundstation export LOGDIR --mcap``).

Topics (all JSON-encoded; Foxglove's well-known schemas where one fits, :mod:`foxglove`):

- ``/camera/image`` (``foxglove.CompressedImage``): every recorded frame, re-encoded as JPEG (the
  log's video is lossless FFV1, which no viewer decodes from an MCAP); its ``timestamp`` is the
  frame's estimated capture time, its log time the time it arrived.
- ``/camera/flow`` (``foxglove.ImageAnnotations``): one per flow record, stamped with the capture
  time of the frame it was measured on, so Foxglove's Image panel draws it over that frame: a label
  with the front-end's status, inliers and coverage, and the tracks when the log has them.
- ``/<type>`` for every record of ``signals.jsonl`` (``/estimate``, ``/command``, ``/health``,
  ``/truth``, ``/flow``, ``/tick``, ``/transition``, ``/failsafe``, ...) and ``/sample/<stype>``
  for the vehicle samples (``/sample/imu``, ``/sample/attitude``, ...): the record as written, with
  a schema inferred from its fields.
- ``/mavlink/<TYPE>``: every message of ``flight.tlog`` (both directions), pymavlink's fields
  plus ``src_system`` and ``src_component``.

Times: every log time is the log's own clock, the ground station's monotonic seconds since it
started (the ``t`` of ``signals.jsonl``, the times of ``frames.csv``), in nanoseconds. The tlog's
Unix timestamps are brought onto that clock by the constant the recorder added to them (Unix minus
monotonic), recovered from the ATTITUDE messages, whose tlog times and attitude samples'
``t_recv_s`` are the same arrival times; the metadata record ``groundstation`` says which alignment
was used. Messages are written in log-time order. ``config.toml`` goes in as an attachment.
"""

from __future__ import annotations

import heapq
import json
import logging
import statistics
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer

from groundstation.logs import foxglove
from groundstation.logs.recorder import read_frames, read_signals

log = logging.getLogger(__name__)

IMAGE_TOPIC = "/camera/image"
FLOW_TOPIC = "/camera/flow"

# one message to write: (log time ns, tie-break order, topic, schema name or None, payload dict)
_Item = tuple[int, int, str, str | None, dict[str, Any]]


class ExportError(Exception):
    """The folder is not a flight log, or the output cannot be written."""


@dataclass
class ExportResult:
    out: Path
    counts: dict[str, int] = field(default_factory=dict)
    """messages written per topic"""
    source_bytes: int = 0
    """the log folder's files (tlog, signals, frames.csv, video segments, config)"""
    mcap_bytes: int = 0
    t_first_s: float | None = None
    t_last_s: float | None = None
    clock_alignment: str = "none"
    """how the tlog was put on the log's clock: "attitude", "first-message" or "none" (no tlog)"""
    frames_unreadable: int = 0


def ns(t_s: float) -> int:
    """Log seconds to MCAP nanoseconds (never negative: MCAP times are unsigned)."""
    return max(int(round(t_s * 1e9)), 0)


def _signal_topic(rec: dict[str, Any]) -> str:
    if rec.get("type") == "sample" and isinstance(rec.get("sample"), dict):
        return "/sample/" + str(rec["sample"].get("stype", "unknown"))
    return "/" + str(rec.get("type", "unknown"))


def _signal_payload(rec: dict[str, Any]) -> dict[str, Any]:
    if rec.get("type") == "sample" and isinstance(rec.get("sample"), dict):
        return {"t": rec.get("t"), **{k: v for k, v in rec["sample"].items() if k != "stype"}}
    return {k: v for k, v in rec.items() if k != "type"}


def _read_tlog(path: Path) -> list[tuple[float, Any]]:
    """(Unix time s, message) of every message pymavlink decodes from a tlog, in file order."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    out = []
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            out.append((float(m._timestamp), m))
    finally:
        conn.close()
    return out


def tlog_offset(tlog: list[tuple[float, Any]], signals: list[dict[str, Any]]) -> tuple[float, str]:
    """(Unix minus log seconds, how it was found): from the ATTITUDE messages and the attitude
    samples (the same arrival times) when most pairs agree to 1 ms, else the first messages."""
    att = [t for t, m in tlog if m.get_type() == "ATTITUDE"]
    smp = [r["sample"]["t_recv_s"] for r in signals
           if r.get("type") == "sample" and r.get("sample", {}).get("stype") == "attitude"]
    diffs = [a - s for a, s in zip(att, smp, strict=False)]
    if diffs:
        med = statistics.median(diffs)
        if sum(abs(d - med) < 1e-3 for d in diffs) >= 0.5 * len(diffs):
            return med, "attitude"
    times = [float(r["t"]) for r in signals if isinstance(r.get("t"), int | float)]
    if tlog and times:
        return tlog[0][0] - min(times), "first-message"
    return 0.0, "none"


def _mav_dict(m: Any) -> dict[str, Any]:
    d: dict[str, Any] = m.to_dict()
    d.pop("mavpackettype", None)
    d["src_system"], d["src_component"] = m.get_srcSystem(), m.get_srcComponent()
    return d


def _mavlink_items(tlog: list[tuple[float, Any]], offset_s: float) -> list[_Item]:
    items: list[_Item] = [(ns(t_unix - offset_s), 1, f"/mavlink/{m.get_type()}", None, _mav_dict(m))
                          for t_unix, m in tlog]
    items.sort(key=lambda x: x[0])
    return items


def _signal_items(signals: list[dict[str, Any]]) -> list[_Item]:
    items: list[_Item] = []
    for rec in signals:
        t = rec.get("t")
        if not isinstance(t, int | float):
            continue
        items.append((ns(float(t)), 2, _signal_topic(rec), None, _signal_payload(rec)))
        if rec.get("type") == "flow" and isinstance(rec.get("t_capture"), int | float):
            items.append((ns(float(t)), 3, FLOW_TOPIC, foxglove.IMAGE_ANNOTATIONS,
                          foxglove.flow_annotations(ns(float(rec["t_capture"])), rec)))
    items.sort(key=lambda x: x[0])
    return items


def _frame_items(folder: Path, jpeg_quality: int, result: ExportResult) -> Iterator[_Item]:
    """The frames in arrival order, decoded segment by segment and re-encoded as JPEG."""
    caps: dict[str, tuple[cv2.VideoCapture, list[int]]] = {}
    try:
        for row in read_frames(folder):
            if row.file not in caps:
                caps[row.file] = (cv2.VideoCapture(str(folder / row.file)), [0])
            cap, nxt = caps[row.file]
            img = None
            while nxt[0] <= row.file_index:
                ok, got = cap.read()
                nxt[0] += 1
                if not ok:
                    break
                if nxt[0] - 1 == row.file_index:
                    img = got
            if img is None:
                result.frames_unreadable += 1
                continue
            if img.ndim == 3 and np.array_equal(img[:, :, 0], img[:, :, 1]):
                img = np.ascontiguousarray(img[:, :, 0])  # grey video stored as three planes
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            if not ok:
                result.frames_unreadable += 1
                continue
            yield (ns(row.t_recv_s), 0, IMAGE_TOPIC, foxglove.COMPRESSED_IMAGE,
                   foxglove.compressed_image(ns(row.t_capture_s), buf.tobytes()))
    finally:
        for cap, _ in caps.values():
            cap.release()


def _source_bytes(folder: Path) -> int:
    names = {"flight.tlog", "signals.jsonl", "frames.csv", "config.toml"}
    return sum(p.stat().st_size for p in folder.iterdir()
               if p.is_file() and (p.name in names or (p.name.startswith("video")
                                                        and p.suffix == ".mkv")))


def export_mcap(folder: str | Path, out: str | Path, *, jpeg_quality: int = 90) -> ExportResult:
    """Write the log ``folder`` as the MCAP file ``out`` (see the module docstring)."""
    folder, out = Path(folder), Path(out)
    if not (folder / "signals.jsonl").is_file():
        raise ExportError(f"{folder}: not a flight log (no signals.jsonl)")
    if not 1 <= jpeg_quality <= 100:
        raise ExportError(f"JPEG quality {jpeg_quality}: must be in 1..100")
    result = ExportResult(out=out)
    signals = read_signals(folder)
    tlog = _read_tlog(folder / "flight.tlog") if (folder / "flight.tlog").is_file() else []
    offset_s, result.clock_alignment = tlog_offset(tlog, signals)
    frames: Iterator[_Item] = (_frame_items(folder, jpeg_quality, result)
                               if (folder / "frames.csv").is_file() else iter(()))
    merged = heapq.merge(frames, iter(_signal_items(signals)),
                         iter(_mavlink_items(tlog, offset_s)), key=lambda x: (x[0], x[1]))
    plain = _plain_records(signals, tlog)
    try:
        with open(out, "wb") as f:
            _write(Writer(f, compression=CompressionType.ZSTD), merged, plain, folder, result,
                   offset_s)
    except OSError as exc:
        raise ExportError(f"{out}: {exc.strerror or exc}") from None
    result.source_bytes = _source_bytes(folder)
    result.mcap_bytes = out.stat().st_size
    return result


def _plain_records(signals: list[dict[str, Any]], tlog: list[tuple[float, Any]]
                   ) -> dict[str, list[dict[str, Any]]]:
    """Per plain topic, records to infer its schema from (the first 200 of each)."""
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for rec in signals:
        lst = by_topic.setdefault(_signal_topic(rec), [])
        if len(lst) < 200:
            lst.append(_signal_payload(rec))
    for _, m in tlog:
        lst = by_topic.setdefault(f"/mavlink/{m.get_type()}", [])
        if len(lst) < 200:
            lst.append(_mav_dict(m))
    return by_topic


def _write(w: Writer, merged: Iterator[_Item], plain: dict[str, list[dict[str, Any]]],
           folder: Path, result: ExportResult, offset_s: float) -> None:
    w.start(profile="", library="groundstation export")
    channels: dict[str, int] = {}
    counts: Counter[str] = Counter()

    def channel(topic: str, schema_name: str | None) -> int:
        if topic not in channels:
            if schema_name is not None:
                schema = foxglove.SCHEMAS[schema_name]
            else:
                schema_name = "groundstation" + topic.replace("/", ".")
                schema = foxglove.infer_schema(schema_name, plain.get(topic, []))
            sid = w.register_schema(name=schema_name, encoding="jsonschema",
                                    data=json.dumps(schema).encode())
            channels[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                 schema_id=sid)
        return channels[topic]

    first = last = None
    for t_ns, _, topic, schema_name, payload in merged:
        cid = channel(topic, schema_name)
        data = json.dumps(foxglove.jsonable(payload), separators=(",", ":"),
                          allow_nan=False).encode()
        w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data,
                      sequence=counts[topic])
        counts[topic] += 1
        first = t_ns if first is None else first
        last = t_ns
    w.add_metadata("groundstation", {
        "source": str(folder), "time": "ground station monotonic seconds since its start, in ns",
        "tlog_clock_alignment": result.clock_alignment,
        "tlog_unix_minus_log_s": repr(offset_s)})
    cfg = folder / "config.toml"
    if cfg.is_file():
        w.add_attachment(create_time=0, log_time=first or 0, name="config.toml",
                         media_type="application/toml", data=cfg.read_bytes())
    w.finish()
    result.counts = dict(counts)
    result.t_first_s = None if first is None else first * 1e-9
    result.t_last_s = None if last is None else last * 1e-9
