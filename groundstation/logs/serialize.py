"""Value types to JSON-ready dicts and back (flight logs and replay).

Floats are written with ``repr`` precision by ``json`` (shortest round-trip form), so a replayed
sample is bit-identical to the recorded one.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from groundstation.core.measurement import FlowMeasurement
from groundstation.core.types import (
    AttitudeSample,
    BatterySample,
    FlightMode,
    ImuSample,
    LandedState,
    LandedStateSample,
    PositionSample,
    StatusText,
    VehicleStatus,
    VelocitySample,
)
from groundstation.flight.records import TickRecord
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
    "landed": LandedStateSample,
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
    if cls is LandedStateSample:
        kwargs["state"] = LandedState(kwargs["state"])
    if cls is LinkEvent:
        kwargs["kind"] = LinkEventKind(kwargs["kind"])
        for k in ("mode", "previous_mode"):
            if kwargs.get(k) is not None:
                kwargs[k] = FlightMode(kwargs[k])
    for f in dataclasses.fields(cls):
        if f.name in kwargs and isinstance(kwargs[f.name], list):
            kwargs[f.name] = np.array(kwargs[f.name], dtype=float)
    return cls(**kwargs)


_ESTIMATE_KEYS = ("t_s", "d_m", "d_sigma_m", "d_dot_mps", "w_ned", "w_t", "normal_ned", "slope_rad", "nis",
                  "valid", "w_window_ned", "v_ned")
_TRUTH_KEYS = ("p_ned", "v_ned", "q_ned_frd", "clearance_m", "normal_ned", "w_ned", "collided")

TRACKS_LOGGED = 32
"""flow tracks a flow record keeps for viewers (the MCAP export draws them over the frame): the
fits' inliers, evenly subsampled, rounded to 0.1 px (about 0.8 kB a record, a quarter of signals.jsonl)"""


def flow_tracks(m: FlowMeasurement) -> list[list[float]]:
    """Rows ``[u0, v0, u1, v1]`` (pixels, the first frame's point then the second's) of at most
    :data:`TRACKS_LOGGED` inlier tracks."""
    idx = np.flatnonzero(m.inlier_px)
    if len(idx) > TRACKS_LOGGED:
        idx = idx[np.linspace(0, len(idx) - 1, TRACKS_LOGGED).round().astype(int)]
    rows = np.round(np.hstack([m.uv0_px[idx], m.uv1_px[idx]]), 1)
    return [[float(x) for x in r] for r in rows]


def tick_records(rec: TickRecord) -> list[dict[str, Any]]:
    """The log records of one loop iteration, in order: tick, flow, estimate, command, truth."""
    t = rec.t_s
    sp = rec.setpoints
    out: list[dict[str, Any]] = [{
        "type": "tick", "t": t,
        "frame_seq": None if rec.frame is None else rec.frame.seq,
        "frame_t_recv": None if rec.frame is None else rec.frame.t_recv_s,
        "mode": rec.mode.value, "commanded": rec.commanded, "state": rec.state,
        "kp": sp.kp, "kd": sp.kd, "omega_star": sp.omega_star, "v_star_mps": sp.v_star_mps,
        "engaged_at": rec.engaged_at_s, "yaw_hold": rec.yaw_hold_rad, "hover_throttle": rec.hover_throttle,
    }]
    if rec.excitation_rad != 0.0:  # the latency excitation's angle (mode EXCITE)
        out[0]["excite_rad"] = rec.excitation_rad
    if not rec.flow_to_estimator:  # the excitation: the flow fed the latency estimate only
        out[0]["flow_to_estimator"] = False
    f = rec.flow
    if f is not None:
        flow: dict[str, Any] = {"type": "flow", "t": t, "ok": f.usable, "t_capture": f.t_capture_s,
                                "status": f.status, "latency_s": f.latency_s}
        m = f.measurement
        if m is not None:
            flow.update({"t_meas": m.t_meas_s, "w_ned": m.w_ned, "w_cov_ned": m.w_cov_ned,
                         "inliers": m.inliers, "coverage": m.coverage, "residual": m.residual_rms,
                         "omega_img_frd": m.omega_img_frd, "windows": [w.w_ned for w in m.windows],
                         "tracks_px": flow_tracks(m)})
        out.append(flow)
    e = rec.estimate
    if e is not None:
        out.append({"type": "estimate", "t": t, **{k: getattr(e, k) for k in _ESTIMATE_KEYS},
                    "hover_throttle": rec.hover_throttle})
    c = rec.command
    if c is not None:
        out.append({"type": "command", "t": t, "q": c.q_ned_frd, "thrust_n": c.thrust_n,
                    "saturated": list(c.saturated)})
    if rec.truth is not None:
        tr = rec.truth
        truth = {k: getattr(tr, k) for k in _TRUTH_KEYS if getattr(tr, k) is not None}
        out.append({"type": "truth", "t": t, **truth})
    return out
