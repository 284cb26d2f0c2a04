"""The simulated vehicle as the ground station sees it, and what a flight knows of the truth."""

from __future__ import annotations

import logging
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import tomli_w

from drivers.clock import MonotonicClock
from drivers.sim.autopilot import make_emulator
from drivers.sim.childproc import ChildProcess
from drivers.sim.runner import RunnerClock, SimRunner
from drivers.sim.state import TruthState
from drivers.sim.terrain import Terrain
from drivers.sim.video_inprocess import InProcessVideoSource
from drivers.sim.world import World
from drivers.transport import pipe_pair
from groundstation.config import Config, to_dict
from groundstation.flight.clock import CooperativeClock
from groundstation.logs.report import TruthPoint
from groundstation.ports import Clock, TerrainFacet, TruthSample

log = logging.getLogger(__name__)


class SimVehicle:
    """The simulated vehicle, seen by the ground station like a real one.

    Real time: the world, its autopilot emulator and its camera run in their own process
    (:mod:`drivers.sim.serve`), on a MAVLink UDP endpoint and an MJPEG stream; their truth comes
    back on that process's stdout. Lockstep: the same parts in this process, on a byte pipe and an
    in-process video source, stepped by the simulated clock.
    """

    def __init__(self, cfg: Config, *, lockstep: bool, log_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.lockstep = lockstep
        self._truth: list[TruthPoint] = []
        self._truth_lock = threading.Lock()
        self.child: ChildProcess | None = None
        self.world: World | None = None
        self.video: InProcessVideoSource | None = None
        if lockstep:
            self.world = World(cfg)
            emu_end, gs_end = pipe_pair("sim")
            self.emulator = make_emulator(self.world, cfg, emu_end)
            self.runner = SimRunner(self.world, self.emulator, self._on_frame)
            self.clock: Clock = CooperativeClock(RunnerClock(self.runner))
            self.video = InProcessVideoSource(self.clock.sleep, self.clock.now, stall_s=cfg.video.stall_s)
            self.link_source: Any = gs_end
            self.video_source: Any = self.video
            self.hover_throttle_true = float(self.world.hover_throttle)
        else:
            self._cfg_dir = tempfile.TemporaryDirectory(prefix="gs-sim-")
            cfg_file = Path(self._cfg_dir.name) / "scenario.toml"
            cfg_file.write_text(tomli_w.dumps(to_dict(cfg, secrets=False)))  # the child needs no secret
            self.child = ChildProcess(
                "drivers.sim.serve",
                ["--scenario", str(cfg_file)],
                name="simulator",
                log_dir=log_dir,
                log_name="simulator.log",
            )
            self.clock = MonotonicClock()

    def start(self) -> None:
        if self.child is not None:
            self.child.start()
            ready = self.child.ready or {}
            self.link_source = ready["ground_url"]
            self.video_source = ready["mjpeg_url"]
            self.hover_throttle_true = float(ready.get("hover_throttle", float("nan")))

    def stop(self) -> None:
        if self.child is not None:
            self.child.stop()
            self._cfg_dir.cleanup()
        else:
            self.runner.stop()
            if isinstance(self.clock, CooperativeClock):
                self.clock.close()

    def inject_fault(self, kind: str, duration_s: float) -> float:
        """A fault from now in the simulator: ``video`` (a cut), ``telemetry`` (the streams stop,
        the heartbeat goes on) or ``silent`` (the radio is out); returns its start on the ground
        clock (the simulator's own process answers with the monotonic time of its tick)."""
        if self.child is not None:
            n = len(self.child.replies)
            self.child.send("FAULT", {"kind": kind, "duration_s": duration_s})
            return float(self.child.wait_reply("FAULTED", n)["t_mono_s"])
        return self.runner.inject_fault(kind, duration_s)

    @property
    def mavlink_url(self) -> str:
        return self.link_source if isinstance(self.link_source, str) else "memory"

    def _on_frame(self, frame: Any) -> None:
        tr = frame.truth
        with self._truth_lock:
            self._truth.append(truth_point(float(frame.t_capture_s), tr))
        if self.video is not None:
            self.video.push(frame)

    def current_truth(self) -> TruthState | None:
        if self.child is not None:
            return self.child.latest_truth()
        with self.runner.lock:
            return self.world.truth  # type: ignore[union-attr]

    def truth_points(self) -> list[TruthPoint]:
        """Truth at every capture, on the ground clock (simulated time in lockstep)."""
        if self.child is not None:
            return [truth_point(t.t_mono_s, t.truth) for t in self.child.history()]
        with self._truth_lock:
            return list(self._truth)

    @property
    def collided(self) -> bool:
        if self.child is not None:
            return self.child.collision is not None
        return self.world is not None and self.world.collision is not None

    @property
    def collision(self) -> dict[str, Any] | None:
        if self.child is not None:
            return (self.child.status or {}).get("collision") or (
                None if self.child.collision is None else {"t_s": self.child.collision.t_mono_s}
            )
        col = self.world.collision if self.world is not None else None
        return None if col is None else {"t_s": col.t_s, "reason": col.reason, "speed_mps": col.speed_mps}

    @property
    def frames_dropped(self) -> int:
        if self.child is not None:
            return int((self.child.status or {}).get("frames_dropped", 0))
        return int(self.world.frames_dropped) if self.world is not None else 0


def _vec3(v: Any) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def truth_point(t_s: float, tr: Any) -> TruthPoint:
    return TruthPoint(
        t_s,
        float(tr.clearance_m),
        _vec3(tr.normal_ned),
        _vec3(tr.p_ned),
        bool(tr.collided),
        bool(getattr(tr, "on_ground", False)),
    )


class SimulatedVehicle(Protocol):
    """A simulated vehicle as a flight run sees it (SimVehicle, the SITL stack): truth for the report."""

    def current_truth(self) -> TruthState | None: ...

    def truth_points(self) -> list[TruthPoint]: ...

    @property
    def collided(self) -> bool: ...

    @property
    def collision(self) -> dict[str, Any] | None: ...

    @property
    def hover_throttle_true(self) -> float: ...

    @property
    def frames_dropped(self) -> int: ...


def truth_sample(tr: TruthState) -> TruthSample:
    return TruthSample(p_ned=tr.p_ned, v_ned=tr.v_ned, q_ned_frd=tr.q_ned_frd,
                       clearance_m=float(tr.clearance_m), normal_ned=tr.normal_ned, w_ned=tr.w_ned,
                       collided=bool(tr.collided))


def place_terrain(cfg: Config, truth: TruthSample) -> tuple[TerrainFacet, ...]:
    """The configured profile as facets, shifted vertically so that its clearance matches ``truth``
    (the flight's frame has its origin where the vehicle started, the simulator's may not)."""
    try:
        base = Terrain.from_config(cfg.sim.terrain, z0_ned=0.0)
        p = np.asarray(truth.p_ned, dtype=float)
        pl = base.plane_below(p)
        shift = (float(truth.clearance_m) - pl.distance(p)) / float(pl.normal_ned[2])
        terrain = Terrain.from_config(cfg.sim.terrain, z0_ned=shift)
    except (AttributeError, TypeError, ValueError, ZeroDivisionError) as exc:
        log.warning("cannot place the true terrain: %s", exc)
        return ()
    return tuple(
        TerrainFacet(normal_ned=f.normal_ned, origin_ned=f.origin_ned, axis_u_ned=f.axis_u_ned,
                     axis_v_ned=f.axis_v_ned, u_min_m=f.u_min_m, u_max_m=f.u_max_m)
        for f in terrain.planes
    )


class SimTruth:
    """A :class:`groundstation.ports.TruthSource` over the simulator's (or the SITL bridge's) truth."""

    def __init__(self, cfg: Config, latest: Callable[[], TruthState | None]) -> None:
        self._cfg = cfg
        self._latest = latest
        self._terrain: tuple[TerrainFacet, ...] = ()

    def current(self) -> TruthSample | None:
        tr = self._latest()
        return None if tr is None else truth_sample(tr)

    def terrain(self) -> tuple[TerrainFacet, ...]:
        if not self._terrain:
            tr = self.current()
            if tr is not None:
                self._terrain = place_terrain(self._cfg, tr)
        return self._terrain
