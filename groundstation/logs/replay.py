"""Deterministic replay of a recorded flight through the same pipeline (issue 6 §7).

The log's ``signals.jsonl`` holds every sample in the order the loop consumed it and one ``tick``
record per loop iteration (which frame it processed, the command mode, set-points and gains, the held
yaw); ``video.mkv`` holds the frames losslessly. Replaying them through a fresh
:class:`~groundstation.flight.pipeline.Pipeline` reproduces the recorded estimates and commands exactly
with the same configuration; with a changed one (``--set``) it shows the effect, open loop (the
recorded vehicle motion does not react to the new commands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from groundstation.config import Config, load_config
from groundstation.config.root import read_toml
from groundstation.core.estimator import TerrainEstimate
from groundstation.core.types import AttitudeCommand
from groundstation.flight.pipeline import Pipeline
from groundstation.flight.records import Setpoints
from groundstation.flight.types import CommandMode
from groundstation.logs.recorder import read_frames, read_signals
from groundstation.logs.serialize import record_to_sample
from groundstation.ports import VideoFrame


@dataclass
class ReplayResult:
    ticks: int = 0
    frames: int = 0
    commands: int = 0
    estimates: int = 0
    command_max_abs_diff: float = 0.0
    """largest |replayed − recorded| over quaternion components and thrust (N)"""
    estimate_max_abs_diff: float = 0.0
    """largest |replayed − recorded| of d (m)"""
    estimates_other_instant: int = 0
    """recorded estimates predicted to another instant than the tick's (older logs)"""
    estimates_repeated: int = 0
    """recorded estimates that repeat the previous one (older logs, ticks without a frame)"""
    _last_estimate_t_s: float | None = None
    """the instant of the last estimate compared (to tell a repeat)"""
    replayed_commands: list[dict[str, Any]] = field(default_factory=list)
    replayed_estimates: list[dict[str, Any]] = field(default_factory=list)

    @property
    def exact(self) -> bool:
        return self.command_max_abs_diff == 0.0 and self.estimate_max_abs_diff == 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "frames": self.frames,
            "commands": self.commands,
            "estimates": self.estimates,
            "command_max_abs_diff": self.command_max_abs_diff,
            "estimate_max_abs_diff": self.estimate_max_abs_diff,
            "estimates_other_instant": self.estimates_other_instant,
            "estimates_repeated": self.estimates_repeated,
            "exact": self.exact,
        }


class _Frames:
    """The recorded frames by sequence number, read in order from their video segments."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.rows = {r.seq: r for r in read_frames(folder)}
        self.caps: dict[str, tuple[cv2.VideoCapture, list[int]]] = {}
        """file -> (its reader, [the index of its next frame])"""

    def get(self, seq: int) -> VideoFrame | None:
        row = self.rows.get(seq)
        if row is None:
            return None
        if row.file not in self.caps:
            self.caps[row.file] = (cv2.VideoCapture(str(self.folder / row.file)), [0])
        cap, nxt = self.caps[row.file]
        while nxt[0] <= row.file_index:
            ok, img = cap.read()
            nxt[0] += 1
            if not ok:
                return None
            if nxt[0] - 1 == row.file_index:
                if img.ndim == 3 and np.array_equal(img[:, :, 0], img[:, :, 1]):
                    img = np.ascontiguousarray(img[:, :, 0])
                return VideoFrame(seq=seq, t_recv_s=row.t_recv_s, image=np.asarray(img, dtype=np.uint8))
        return None

    def close(self) -> None:
        for cap, _ in self.caps.values():
            cap.release()


def _diff(a: Any, b: Any) -> float:
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape:
        return math.inf
    d = np.abs(x - y)
    return float(np.nanmax(d)) if d.size else 0.0


def predates(folder: Path) -> list[str]:
    """Overrides that make a log recorded before a behaviour-changing key replay as it flew: a
    missing ``estimator.velocity_bias`` (issue 13) means the flight used the velocity as
    measured, a missing ``frontend.fuse_attitude`` (issue 13 §2) the history's Hermite curve for
    the frame pair's rotation."""
    raw = read_toml(folder / "config.toml")
    out = []
    if "velocity_bias" not in raw.get("estimator", {}):
        out.append("estimator.velocity_bias=false")
    if "fuse_attitude" not in raw.get("frontend", {}):
        out.append("frontend.fuse_attitude=false")
    return out


def replay(folder: str | Path, overrides: list[str] | None = None, cfg: Config | None = None) -> ReplayResult:
    folder = Path(folder)
    old = predates(folder)
    recorded = load_config(folder / "config.toml", old)
    cfg = cfg or load_config(folder / "config.toml", [*old, *(overrides or [])])
    # set-points and gains come from the log (the operator may have changed them in flight),
    # except those the replay's configuration changes
    keys = ("kp", "kd", "omega_star", "v_star_mps")
    changed = {k for k in keys if getattr(cfg.control, k) != getattr(recorded.control, k)}
    records = read_signals(folder)
    frames = _Frames(folder)
    pipe = Pipeline(cfg)
    res = ReplayResult()
    last_mode = CommandMode.NONE
    exciting = False
    try:
        for i, rec in enumerate(records):
            kind = rec["type"]
            if kind == "start":
                pipe.commander.set_hover_throttle(rec["hover_throttle"])
            elif kind == "sample":
                pipe.on_sample(record_to_sample(rec["sample"]))
            elif kind == "tick":
                res.ticks += 1
                t = rec["t"]
                fr = None
                if not rec.get("flow_to_estimator", True) and not exciting:
                    pipe.vision.restart_latency()  # the latency excitation began (as the loop does)
                exciting = not rec.get("flow_to_estimator", True)
                if rec.get("frame_seq") is not None:
                    fr = frames.get(rec["frame_seq"])
                    if fr is not None:
                        pipe.on_frame(fr, to_estimator=rec.get("flow_to_estimator", True))
                        res.frames += 1
                est = pipe.estimate(t)
                mode = CommandMode(rec["mode"])
                pipe.commander.yaw_hold_rad = rec.get("yaw_hold")
                sp = Setpoints(*[getattr(cfg.control, k) if k in changed else rec[k] for k in keys])
                cmd = None
                pipe.contact(t, sp)
                if rec.get("commanded"):
                    cmd = pipe.command(t, mode, sp, est, excitation_rad=rec.get("excite_rad", 0.0))
                elif mode is not last_mode:
                    pipe.command(t, CommandMode.NONE, sp, est)
                last_mode = mode
                if fr is not None:
                    pipe.vision.refresh_latency(fr.t_recv_s, exciting)
                if cmd is not None:
                    res.replayed_commands.append(
                        {"t": t, "q": cmd.q_ned_frd.tolist(), "thrust_n": cmd.thrust_n}
                    )
                if est is not None:
                    res.replayed_estimates.append({"t": t, "d_m": float(est.d_m)})
                _compare(records, i, pipe, est, cmd, res)
    finally:
        frames.close()
    return res


def _compare(
    records: list[dict[str, Any]],
    i: int,
    pipe: Pipeline,
    est: TerrainEstimate | None,
    cmd: AttitudeCommand | None,
    res: ReplayResult,
) -> None:
    """Compare with the estimate/command records the live loop wrote right after tick ``i``.

    Each estimate record names the instant it was predicted to (``t_s``); the loop predicts to the
    tick time, and logs written before the loop took one estimate per iteration hold some made at
    the frame's arrival instead: those are compared with the replayed filter predicted to that
    instant (the prediction is pure), and counted in ``estimates_other_instant``."""
    t = records[i]["t"]
    for rec in records[i + 1 : i + 8]:
        if rec["type"] == "tick" or rec["t"] != t:
            break
        if rec["type"] == "command":
            res.commands += 1
            if cmd is None:
                res.command_max_abs_diff = math.inf
            else:
                res.command_max_abs_diff = max(
                    res.command_max_abs_diff,
                    _diff(rec["q"], cmd.q_ned_frd),
                    abs(rec["thrust_n"] - cmd.thrust_n),
                )
        elif rec["type"] == "estimate" and "d_m" in rec:
            if rec.get("t_s") is not None and rec["t_s"] == res._last_estimate_t_s:
                res.estimates_repeated += 1  # older logs repeat the newest on ticks without a frame
                continue
            res._last_estimate_t_s = rec.get("t_s")
            res.estimates += 1
            e = est
            if e is not None and rec.get("t_s") is not None and e.t_s != rec["t_s"]:
                e = pipe.estimate(rec["t_s"])
                res.estimates_other_instant += 1
            d = None if e is None else float(e.d_m)
            res.estimate_max_abs_diff = max(
                res.estimate_max_abs_diff, math.inf if d is None else abs(d - rec["d_m"])
            )
