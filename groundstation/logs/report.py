"""The run report (issue 6 §5): the same JSON for `sim`, `fly --plan` and `sitl`.

Truth fields are None when there is no truth (a real flight).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.config import Config
from groundstation.config.sections import SlopeMode
from groundstation.core.latency import LatencyStatus
from groundstation.flight.excitation import ExcitationRun
from groundstation.flight.records import LogHealth
from groundstation.flight.types import ExitReason
from groundstation.flight.validation import expected_equilibrium


@dataclass(frozen=True)
class TruthPoint:
    t_s: float
    clearance_m: float
    normal_ned: tuple[float, float, float]
    p_ned: tuple[float, float, float]
    collided: bool
    on_ground: bool = False
    """resting on the terrain (before take-off, after landing): not counted in min_clearance_m"""


def signed_tilt_rad(window_axis_ned: np.ndarray, normal_ned: np.ndarray, course_ned: np.ndarray) -> float:
    """α̃: angle from the window axis to the true normal in the course plane, positive when the
    terrain rises ahead (theory.py's convention)."""
    c = np.asarray(course_ned, float)
    c = c - c @ window_axis_ned * window_axis_ned
    c /= np.linalg.norm(c)
    n = np.asarray(normal_ned, float)
    return float(np.arctan2(n @ c, n @ window_axis_ned))


def settle_and_rms(
    t: np.ndarray, d: np.ndarray, d_ref: np.ndarray, band: float = 0.1
) -> tuple[float | None, float | None]:
    """Time of the last exit from the ±band·d_ref tube (None: never inside at the end) and the RMS
    error after it."""
    if len(t) == 0:
        return None, None
    outside = np.abs(d - d_ref) > band * d_ref
    if outside[-1]:
        return None, float(np.sqrt(np.mean((d - d_ref) ** 2)))
    idx = np.nonzero(outside)[0]
    k = 0 if len(idx) == 0 else int(idx[-1]) + 1
    return float(t[k] - t[0]), float(np.sqrt(np.mean((d[k:] - d_ref[k:]) ** 2)))


def flight_log_summary(h: LogHealth) -> dict[str, Any]:
    """The recorder's health as the report gives it (``ok`` false: records were lost)."""
    return {"ok": h.ok, "records_written": h.records_written, "records_dropped": h.records_dropped,
            "write_errors": h.write_errors, "records_not_written": h.records_not_written,
            "last_error": h.last_error, "free_mb": None if h.free_bytes is None else h.free_bytes / 1e6}


def latency_summary(now: LatencyStatus, at_engage: tuple[float, LatencyStatus] | None,
                    runs: Sequence[ExcitationRun], t0_s: float) -> dict[str, Any]:
    """The report's ``video_latency``: the latency in use at the end and at the first engage,
    "measured" or "configured only" (issue 13 §6), and the latency excitation's runs. Times are
    relative to the start of the run (``t0_s``)."""

    def one(s: LatencyStatus) -> dict[str, Any]:
        e = s.estimate
        return {"status": s.source, "latency_s": s.latency_s, "configured_s": s.configured_s,
                "sigma_s": s.measured_sigma_s,
                "t_measured_s": None if s.t_measured_s is None else round(s.t_measured_s - t0_s, 3),
                "estimate_s": None if e is None or not np.isfinite(e.latency_s) else e.latency_s,
                "correlation": None if e is None else e.correlation,
                "excitation_rad_s": None if e is None else e.excitation_rad_s, "text": s.text()}

    out = one(now)
    out["at_engage"] = None if at_engage is None else {
        "t_s": round(at_engage[0] - t0_s, 3), **one(at_engage[1])}
    out["excitation_runs"] = [{"t_start_s": round(r.t_start_s - t0_s, 3),
                               "duration_s": round(r.t_end_s - r.t_start_s, 3), "ended": r.ended}
                              for r in runs]
    return out


def build_report(
    cfg: Config,
    *,
    scenario: str,
    truth: Sequence[TruthPoint],
    following: Sequence[tuple[float, float]],
    window_axis_at: Any,
    failsafes: Sequence[dict[str, Any]],
    exit_reason: ExitReason,
    frames_processed: int,
    frames_dropped: int,
    loop_ms: Sequence[float],
    kp: float,
    kd: float,
    omega_star: float,
    v_star_mps: float,
    video_latency_s: float,
    imu_rate_hz: float,
    extra: dict[str, Any] | None = None,
    flight_log: LogHealth | None = None,
) -> dict[str, Any]:
    """``following``: (t_start, t_end) intervals of FOLLOWING; ``window_axis_at(t, normal)`` gives
    the window axis (NED) the law used at time t (vertical for R̂t = I3)."""
    course = np.array(
        [np.cos(np.radians(cfg.control.course_deg)), np.sin(np.radians(cfg.control.course_deg)), 0.0]
    )
    ctrl = cfg.control
    out: dict[str, Any] = {
        "scenario": scenario,
        "exit_reason": exit_reason.value,
        "collided": None,
        "min_clearance_m": None,
        "d_star_m": None,
        "d_final_mean_m": None,
        "d_final_rel_error": None,
        "d_rms_error_m": None,
        "settle_time_s": None,
        "failsafes": list(failsafes),
        "frames_processed": int(frames_processed),
        "frames_dropped": int(frames_dropped),
        "loop_ms_p50": float(np.percentile(loop_ms, 50)) if len(loop_ms) else None,
        "loop_ms_p99": float(np.percentile(loop_ms, 99)) if len(loop_ms) else None,
        "kp": kp,
        "kd": kd,
        "omega_star": omega_star,
        "v_star_mps": v_star_mps,
        "d_star_nominal_m": v_star_mps / omega_star,
        "window_tilt_deg": None,
        "video_latency_s": video_latency_s,
        "imu_rate_hz": imu_rate_hz,
        "slope_mode": ctrl.slope_mode.value,
        "following_s": float(sum(b - a for a, b in following)),
        "flight_log": None if flight_log is None else flight_log_summary(flight_log),
    }
    if truth:
        out["collided"] = bool(any(p.collided for p in truth))
        airborne = [p.clearance_m for p in truth if not p.on_ground]
        out["min_clearance_m"] = float(min(airborne)) if airborne else None
    if extra:
        out.update(extra)
    if not truth or not following:
        return out
    t = np.array([p.t_s for p in truth])
    d = np.array([p.clearance_m for p in truth])
    in_follow = np.zeros(len(t), dtype=bool)
    for a, b in following:
        in_follow |= (t >= a) & (t <= b)
    if not in_follow.any():
        return out
    cfg_now = cfg.control.__class__(
        **{**cfg.control.__dict__, "kp": kp, "kd": kd, "omega_star": omega_star, "v_star_mps": v_star_mps}
    )
    tilts = np.array(
        [
            signed_tilt_rad(window_axis_at(p.t_s, np.array(p.normal_ned)), np.array(p.normal_ned), course)
            for p in truth
        ]
    )
    d_ref = np.array([expected_equilibrium(cfg_now, cfg.window, a) for a in tilts])
    tf, df, rf = t[in_follow], d[in_follow], d_ref[in_follow]
    t_end = tf[-1]
    last = tf >= t_end - 10.0
    d_final = float(df[last].mean())
    d_star_end = float(rf[-1])
    settle, rms = settle_and_rms(tf, df, rf)
    out.update(
        {
            "d_star_m": d_star_end,
            "d_final_mean_m": d_final,
            "d_final_rel_error": (d_final - d_star_end) / d_star_end,
            "d_rms_error_m": rms,
            "settle_time_s": settle,
            "window_tilt_deg": float(np.degrees(tilts[in_follow][-1])),
            "min_clearance_following_m": float(df.min()),
        }
    )
    if ctrl.slope_mode is SlopeMode.IDENTITY:
        out["expected_equilibrium"] = "A d* (eq. 21), window R̂t = I3 tilted by α̃ from the terrain"
    return out
