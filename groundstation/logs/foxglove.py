"""Foxglove's well-known message types as JSON (JSON-schema encoding) for the MCAP export.

Only what the export writes: ``foxglove.CompressedImage`` for the video frames and
``foxglove.ImageAnnotations`` (text labels and point lists) for the flow drawn over them, plus a
JSON schema inferred from the records of a plain topic so that Foxglove offers their fields for
plotting. Field names and meanings follow Foxglove's schema reference (docs.foxglove.dev,
"Message schemas"); bytes travel base64-encoded, times as ``{"sec", "nsec"}``.
"""

from __future__ import annotations

import base64
import math
from typing import Any

COMPRESSED_IMAGE = "foxglove.CompressedImage"
IMAGE_ANNOTATIONS = "foxglove.ImageAnnotations"

POINTS = 1
"""PointsAnnotationType: individual points"""
LINE_LIST = 4
"""PointsAnnotationType: segments 0-1, 2-3, ..."""

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_POINT2 = {"type": "object", "title": "foxglove.Point2",
           "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
_COLOR = {"type": "object", "title": "foxglove.Color",
          "properties": {c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    COMPRESSED_IMAGE: {
        "title": COMPRESSED_IMAGE, "type": "object",
        "description": "a compressed image",
        "properties": {
            "timestamp": {**_TIME, "description": "capture time of the image"},
            "frame_id": {"type": "string", "description": "camera frame (optical: x right, y down)"},
            "data": {"type": "string", "contentEncoding": "base64",
                     "description": "the compressed image bytes"},
            "format": {"type": "string", "description": "jpeg, png, webp or avif"},
        },
    },
    IMAGE_ANNOTATIONS: {
        "title": IMAGE_ANNOTATIONS, "type": "object",
        "description": "annotations drawn over the image with the same timestamp",
        "properties": {
            "circles": {"type": "array", "items": {"type": "object"}},
            "points": {"type": "array", "items": {
                "title": "foxglove.PointsAnnotation", "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "type": {"type": "integer", "description": "1 points, 2 line loop, 3 line "
                                                               "strip, 4 line list"},
                    "points": {"type": "array", "items": _POINT2,
                               "description": "image coordinates, pixels"},
                    "outline_color": _COLOR,
                    "outline_colors": {"type": "array", "items": _COLOR},
                    "fill_color": _COLOR,
                    "thickness": {"type": "number", "description": "pixels"},
                }}},
            "texts": {"type": "array", "items": {
                "title": "foxglove.TextAnnotation", "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "position": _POINT2,
                    "text": {"type": "string"},
                    "font_size": {"type": "number", "description": "pixels"},
                    "text_color": _COLOR,
                    "background_color": _COLOR,
                }}},
        },
    },
}


def stamp(t_ns: int) -> dict[str, int]:
    """A Foxglove time from integer nanoseconds (``t_ns >= 0``)."""
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def compressed_image(t_capture_ns: int, jpeg: bytes, frame_id: str = "camera") -> dict[str, Any]:
    return {"timestamp": stamp(t_capture_ns), "frame_id": frame_id, "format": "jpeg",
            "data": base64.b64encode(jpeg).decode("ascii")}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def flow_annotations(t_capture_ns: int, flow: dict[str, Any]) -> dict[str, Any]:
    """The flow of one frame over it: a label (status, inliers, coverage) and, when the record
    carries its tracks (``tracks_px``: rows ``[u0, v0, u1, v1]``, previous frame to this one),
    each track as a segment and its end as a point."""
    ts = stamp(t_capture_ns)
    ok = bool(flow.get("ok"))
    label = f"flow {flow.get('status', '?')}"
    if flow.get("inliers") is not None:
        label += f"  {flow['inliers']} inliers"
    if flow.get("coverage") is not None:
        label += f"  coverage {float(flow['coverage']):.2f}"
    colour = _color(0.2, 0.9, 0.3) if ok else _color(1.0, 0.4, 0.2)
    out: dict[str, Any] = {
        "circles": [],
        "points": [],
        "texts": [{"timestamp": ts, "position": {"x": 4.0, "y": 12.0}, "text": label,
                   "font_size": 10.0, "text_color": colour,
                   "background_color": _color(0.0, 0.0, 0.0, 0.5)}],
    }
    tracks = flow.get("tracks_px") or []
    if tracks:
        segs = [{"x": float(x), "y": float(y)} for u0, v0, u1, v1 in tracks
                for x, y in ((u0, v0), (u1, v1))]
        ends = [{"x": float(u1), "y": float(v1)} for _, _, u1, v1 in tracks]
        out["points"] = [
            {"timestamp": ts, "type": LINE_LIST, "points": segs, "outline_color": colour,
             "thickness": 1.0},
            {"timestamp": ts, "type": POINTS, "points": ends, "outline_color": colour,
             "thickness": 2.0},
        ]
    return out


def _json_type(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int | float):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list | tuple):
        return "array"
    if isinstance(v, dict):
        return "object"
    return "null"


def infer_schema(title: str, records: list[dict[str, Any]]) -> dict[str, Any]:
    """A shallow JSON schema for records of one topic: each top-level field with every JSON type it
    takes (a field missing from some records is simply optional)."""
    types: dict[str, set[str]] = {}
    for rec in records:
        for k, v in rec.items():
            types.setdefault(k, set()).add(_json_type(v))
    props = {k: {"type": sorted(ts)[0] if len(ts) == 1 else sorted(ts)} for k, ts in types.items()}
    return {"title": title, "type": "object", "properties": props}


def jsonable(obj: Any) -> Any:
    """Strict JSON: non-finite floats become null, bytes a list of ints, tuples lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, bytes | bytearray):
        return list(obj)
    return obj
