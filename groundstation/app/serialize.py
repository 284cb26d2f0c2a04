"""Value types to JSON-ready dicts and back (flight logs and replay).

Floats are written with ``repr`` precision by ``json`` (shortest round-trip form), so a replayed
sample is bit-identical to the recorded one.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from groundstation.core.types import (
    AttitudeSample,
    BatterySample,
    FlightMode,
    ImuSample,
    PositionSample,
    StatusText,
    VehicleStatus,
    VelocitySample,
)
from groundstation.ports import LinkEvent, LinkEventKind

SAMPLE_TYPES: dict[str, type] = {
    "imu": ImuSample,
    "attitude": AttitudeSample,
    "velocity": VelocitySample,
    "position": PositionSample,
    "battery": BatterySample,
    "status": VehicleStatus,
    "statustext": StatusText,
    "event": LinkEvent,
}
_NAME_OF = {v: k for k, v in SAMPLE_TYPES.items()}


def to_jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, np.floating | np.integer | np.bool_):
        return obj.item()
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def sample_to_record(sample: Any) -> dict[str, Any]:
    """``{"stype": name, **fields}`` (``stype``: fields of samples may be called ``kind``)."""
    return {"stype": _NAME_OF[type(sample)], **to_jsonable(sample)}


def record_to_sample(rec: dict[str, Any]) -> Any:
    cls = SAMPLE_TYPES[rec["stype"]]
    kwargs = {k: v for k, v in rec.items() if k != "stype"}
    if cls is VehicleStatus:
        kwargs["mode"] = FlightMode(kwargs["mode"])
    if cls is LinkEvent:
        kwargs["kind"] = LinkEventKind(kwargs["kind"])
        for k in ("mode", "previous_mode"):
            if kwargs.get(k) is not None:
                kwargs[k] = FlightMode(kwargs[k])
    for f in dataclasses.fields(cls):
        if f.name in kwargs and isinstance(kwargs[f.name], list):
            kwargs[f.name] = np.array(kwargs[f.name], dtype=float)
    return cls(**kwargs)
