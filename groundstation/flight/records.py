"""The typed records one loop iteration produces, in the order a frame flows through them.

frame → :class:`FlowResult` (front-end) → ``TerrainEstimate`` (estimator, one per iteration, at the
command time) → ``AttitudeCommand`` (controller) → the driver. :class:`TickRecord` bundles them with
the loop's decisions for the flight log; :class:`FlightLog` is what the loop writes them to (the
recorder in :mod:`groundstation.logs` implements it, the CLI plugs it in).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from groundstation.core.estimator import TerrainEstimate
from groundstation.core.measurement import FlowMeasurement
from groundstation.core.types import AttitudeCommand, BatterySample, VehicleStatus
from groundstation.flight.types import CommandMode
from groundstation.ports import LinkSample, RawMessage, TruthSample, VideoFrame

NEVER = -1e18
"""the receipt time of something never received"""


@dataclass(frozen=True, slots=True)
class Setpoints:
    """What the operator sets: the gains of law (11) and the reference flow and speed."""

    kp: float
    kd: float
    omega_star: float
    """ω*, 1/s"""
    v_star_mps: float
    """|v*_x|, m/s"""

    @property
    def d_star_m(self) -> float:
        return self.v_star_mps / self.omega_star


@dataclass(frozen=True, slots=True, eq=False)
class FlowResult:
    """The front-end's outcome for one frame."""

    seq: int
    t_recv_s: float
    t_capture_s: float
    """arrival − the video latency in use (ground time)"""
    latency_s: float
    status: str
    """the front-end's status (``ok``, ``no_attitude``, ...)"""
    measurement: FlowMeasurement | None
    usable: bool
    """enough inliers and coverage, and accepted by the estimator"""


@dataclass(frozen=True, slots=True, eq=False)
class TelemetryView:
    """The vehicle as the ground station last heard it (ground receipt times)."""

    attitude_q: NDArray[np.float64] | None
    velocity_ned: NDArray[np.float64] | None
    position_ned: NDArray[np.float64] | None
    battery: BatterySample | None
    status: VehicleStatus | None
    last_attitude_recv_s: float
    last_velocity_recv_s: float
    height_above_start_m: float | None
    """height above the arming point (positive up), None when not armed"""
    distance_since_engage_m: float


@dataclass(frozen=True, slots=True, eq=False)
class TickRecord:
    """Everything one loop iteration decided, for the flight log and replay."""

    t_s: float
    frame: VideoFrame | None
    """the frame processed this iteration"""
    flow: FlowResult | None
    estimate: TerrainEstimate | None
    mode: CommandMode
    commanded: bool
    state: str
    setpoints: Setpoints
    engaged_at_s: float | None
    yaw_hold_rad: float | None
    hover_throttle: float
    command: AttitudeCommand | None
    truth: TruthSample | None
    """simulator truth, with frames only"""
    excitation_rad: float = 0.0
    """the latency excitation's angle commanded (mode EXCITE), for replay"""
    flow_to_estimator: bool = True
    """False while the latency excitation runs: the frame's flow fed the latency estimate only"""


@dataclass(frozen=True, slots=True)
class LogHealth:
    """How the flight log is doing, read by the loop (snapshot, pre-flight, report).

    A *record* is one call of the :class:`FlightLog` port (a batch of messages or samples, a frame,
    a tick, an event)."""

    records_written: int = 0
    records_dropped: int = 0
    """refused because the writer's queue was full (or the log was closed)"""
    write_errors: int = 0
    """records whose write failed (the writer goes on with the next one)"""
    records_not_written: int = 0
    """still queued when :meth:`FlightLog.close` gave up waiting"""
    last_error: str | None = None
    """the newest write error, with the file it concerns"""
    free_bytes: int | None = None
    """free space of the log's file system at the writer's last look (None: unknown)"""
    queued: int = 0
    closed: bool = False

    @property
    def ok(self) -> bool:
        return self.records_dropped == 0 and self.write_errors == 0 and self.records_not_written == 0

    @property
    def records_lost(self) -> int:
        return self.records_dropped + self.write_errors + self.records_not_written

    def text(self) -> str:
        if self.ok:
            return f"{self.records_written} records written"
        parts = [f"{self.records_lost} records lost"]
        for n, what in ((self.write_errors, "write errors"), (self.records_dropped, "dropped (queue full)"),
                        (self.records_not_written, "not written at close")):
            if n:
                parts.append(f"{n} {what}")
        if self.last_error:
            parts.append(f"last error: {self.last_error}")
        return "; ".join(parts)


class FlightLog(Protocol):
    """Where the loop writes what it consumed and decided (never blocks the loop)."""

    def messages(self, msgs: list[RawMessage]) -> None: ...

    def samples(self, samples: list[LinkSample]) -> None: ...

    def frame(self, frame: VideoFrame, t_capture_s: float) -> None: ...

    def tick(self, rec: TickRecord) -> None: ...

    def event(self, kind: str, t_s: float, /, **fields: Any) -> None:
        """A discrete event (start, request, action, action_result, transition, failsafe, health)."""
        ...

    def health(self) -> LogHealth:
        """Counters of what was written, dropped or failed so far (cheap; the loop reads it often)."""
        ...

    def close(self, timeout_s: float = 5.0) -> LogHealth:
        """Write what is queued, waiting at most ``timeout_s``; returns the final health (what was
        not written)."""
        ...
