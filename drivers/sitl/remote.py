"""The parent's handle on the physics process (:mod:`drivers.sitl.serve`).

    with BridgeProcess(BridgeProcessOptions("paper-experiment", overrides, udp_port=9002)) as b:
        b.mjpeg_url, b.latest_truth(), b.truth_history, b.status, b.collision

A :class:`drivers.sim.childproc.ChildProcess` running ``python -m drivers.sitl.serve``: a pipe on
its stdin (closed = the child stops, so it never outlives us), its stdout lines read in a thread.
Truth samples keep their ``t_mono_s`` stamp, which is this machine's monotonic clock, the ground
station's clock in real-time runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from drivers.sim.childproc import ChildProcess, TimedTruth
from drivers.sitl.process import SitlError

__all__ = ["BridgeProcess", "BridgeProcessOptions", "TimedTruth"]


@dataclass(frozen=True)
class BridgeProcessOptions:
    scenario: str
    overrides: Sequence[str] = ()
    udp_port: int = 9002
    parm: Path | None = None
    rangefinder: bool = False
    video: bool = True
    frame_rate_hz: float = 1200.0
    log_dir: Path | None = None
    """the child's stderr goes to ``bridge.log`` there (else it is discarded after a tail)"""
    start_timeout_s: float = 60.0
    history_max: int = 200000
    extra_args: tuple[str, ...] = field(default=())


class BridgeProcess(ChildProcess):
    def __init__(self, options: BridgeProcessOptions) -> None:
        o = options
        args = ["--scenario", o.scenario, "--udp-port", str(o.udp_port),
                "--frame-rate", f"{o.frame_rate_hz:g}"]
        for s in o.overrides:
            args += ["--set", s]
        if o.parm is not None:
            args += ["--parm", str(o.parm)]
        if o.rangefinder:
            args.append("--rangefinder")
        if not o.video:
            args.append("--no-video")
        super().__init__("drivers.sitl.serve", args + list(o.extra_args), name="sitl-bridge",
                         log_dir=o.log_dir, log_name="bridge.log",
                         start_timeout_s=o.start_timeout_s, history_max=o.history_max,
                         error_cls=SitlError)
        self.options = options

    def __enter__(self) -> BridgeProcess:
        self.start()
        return self

    @property
    def mjpeg_url(self) -> str | None:
        return None if self.ready is None else self.ready.get("mjpeg_url")

    @property
    def hover_throttle(self) -> float | None:
        return None if self.ready is None else self.ready.get("hover_throttle")
