"""Deterministic replay of a recorded flight through the same pipeline (issue 6 §7).

The log's ``signals.jsonl`` holds every sample in the order the loop consumed it and one ``tick``
record per loop iteration (which frame it processed, the command mode, set-points and gains, the held
yaw); ``video.mkv`` holds the frames losslessly. Replaying them through a fresh
:class:`~groundstation.app.pipeline.Pipeline` reproduces the recorded estimates and commands exactly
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

from groundstation.app.pipeline import Pipeline
from groundstation.app.recorder import read_frames, read_signals
from groundstation.app.serialize import record_to_sample
from groundstation.app.supervisor_types import CommandMode
from groundstation.config import Config, load_config
from groundstation.ports import VideoFrame


@dataclass
class _Setpoints:
    kp: float
    kd: float
    omega_star: float
    v_star_mps: float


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
            "exact": self.exact,
        }


class _Frames:
    def __init__(self, folder: Path) -> None:
        self.rows = {seq: (idx, t_recv) for idx, seq, t_recv, _ in read_frames(folder)}
        self.cap = cv2.VideoCapture(str(folder / "video.mkv"))
        self.next_index = 0
        self.gray = True

    def get(self, seq: int) -> VideoFrame | None:
        row = self.rows.get(seq)
        if row is None:
            return None
        idx, t_recv = row
        while self.next_index <= idx:
            ok, img = self.cap.read()
            self.next_index += 1
            if not ok:
                return None
            if self.next_index - 1 == idx:
                if img.ndim == 3 and np.array_equal(img[:, :, 0], img[:, :, 1]):
                    img = np.ascontiguousarray(img[:, :, 0])
                return VideoFrame(seq=seq, t_recv_s=t_recv, image=img)
        return None

    def close(self) -> None:
        self.cap.release()


def _diff(a: Any, b: Any) -> float:
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape:
        return math.inf
    d = np.abs(x - y)
    return float(np.nanmax(d)) if d.size else 0.0


def replay(folder: str | Path, overrides: list[str] | None = None, cfg: Config | None = None) -> ReplayResult:
    folder = Path(folder)
    recorded = load_config(folder / "config.toml")
    cfg = cfg or load_config(folder / "config.toml", overrides or [])
    # set-points and gains come from the log (the operator may have changed them in flight),
    # except those the replay's configuration changes
    changed = {
        k
        for k in ("kp", "kd", "omega_star", "v_star_mps")
        if getattr(cfg.control, k) != getattr(recorded.control, k)
    }
    records = read_signals(folder)
    frames = _Frames(folder)
    pipe = Pipeline(cfg)
    res = ReplayResult()
    last_mode = CommandMode.NONE
    pending_cmd: dict[str, Any] | None = None
    try:
        for i, rec in enumerate(records):
            kind = rec["type"]
            if kind == "start":
                pipe.set_hover_throttle(rec["hover_throttle"])
            elif kind == "sample":
                pipe.on_sample(record_to_sample(rec["sample"]))
            elif kind == "tick":
                res.ticks += 1
                t = rec["t"]
                if rec.get("frame_seq") is not None:
                    fr = frames.get(rec["frame_seq"])
                    if fr is not None:
                        pipe.on_frame(fr)
                        res.frames += 1
                mode = CommandMode(rec["mode"])
                pipe.yaw_hold_rad = rec.get("yaw_hold")
                sp = _Setpoints(
                    *[
                        getattr(cfg.control, k) if k in changed else rec[k]
                        for k in ("kp", "kd", "omega_star", "v_star_mps")
                    ]
                )
                if rec.get("commanded"):
                    cmd = pipe.command(t, mode, sp)
                    pending_cmd = (
                        None
                        if cmd is None
                        else {"t": t, "q": cmd.q_ned_frd.tolist(), "thrust_n": cmd.thrust_n}
                    )
                    if pending_cmd is not None:
                        res.replayed_commands.append(pending_cmd)
                elif mode is not last_mode:
                    pipe.command(t, CommandMode.NONE, sp)
                    pending_cmd = None
                else:
                    pending_cmd = None
                last_mode = mode
                est = pipe.estimate_record()
                if est:
                    res.replayed_estimates.append({"t": t, "d_m": est.get("d_m")})
                _compare_following(records, i, pipe, pending_cmd, res)
    finally:
        frames.close()
    return res


def _compare_following(
    records: list[dict[str, Any]], i: int, pipe: Pipeline, cmd: dict[str, Any] | None, res: ReplayResult
) -> None:
    """Compare with the estimate/command records the live loop wrote right after tick ``i``."""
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
                    _diff(rec["q"], cmd["q"]),
                    abs(rec["thrust_n"] - cmd["thrust_n"]),
                )
        elif rec["type"] == "estimate" and "d_m" in rec:
            res.estimates += 1
            est = pipe.latest_estimate
            d = None if est is None else float(est.d_m)
            res.estimate_max_abs_diff = max(
                res.estimate_max_abs_diff, math.inf if d is None else abs(d - rec["d_m"])
            )
