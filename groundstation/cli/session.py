"""Building and running flights: the simulated vehicle, the flight application, the scripted plan.

- :class:`~groundstation.cli.simvehicle.SimVehicle` (simvehicle.py): the built-in simulator served
  as a real vehicle, on real sockets in its own process, or in-process for lockstep runs.
- :func:`open_app`: a FlightApp for a vehicle URL and a video source (real flights, SITL, sim).
- :class:`FlightRun`: runs a :class:`~groundstation.flight.plan.Plan` on a FlightApp and builds the
  report (with the simulator's truth when there is one).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.mavlink.ardupilot import ArduPilotLink
from drivers.mavlink.forward import Forwarder
from groundstation.cli.simvehicle import SimTruth, SimulatedVehicle, SimVehicle
from groundstation.config import Config, ConfigError
from groundstation.config.link import AutopilotFlavour
from groundstation.config.sections import SlopeMode
from groundstation.core.velocity_bias import summary as velocity_bias_summary
from groundstation.flight.fsm import FlightState
from groundstation.flight.loop import FlightApp
from groundstation.flight.plan import Plan, PlanStep
from groundstation.flight.requests import Request
from groundstation.flight.types import ExitReason
from groundstation.logs.recorder import FlightRecorder
from groundstation.logs.report import build_report, latency_summary
from groundstation.ports import Clock, TruthSource, VehicleLink, VideoSource

log = logging.getLogger(__name__)


def make_link(cfg: Config, source: Any, clock: Clock, *, threaded: bool = True) -> VehicleLink:
    """ArduPilot (pymavlink) or PX4 (mavsdk) driver, by ``cfg.link.autopilot``, with the forwards
    of ``cfg.link.forward`` (``ConfigError`` for a bad URL, or with PX4)."""
    if cfg.link.autopilot is AutopilotFlavour.PX4:
        from drivers.px4.link import Px4Link

        if cfg.link.forward:
            raise ConfigError(
                "link.forward (--forward) is not available with the PX4 driver: MAVSDK owns its "
                "link and hands messages over as decoded fields (mavlink_direct), not as the "
                "vehicle's bytes; connect the second ground station to PX4 itself, which serves "
                "GCS links of its own (SITL: UDP 14550)")
        if not isinstance(source, str):
            raise ValueError("the PX4 driver needs a connection URL (no lockstep)")
        return Px4Link(source, clock, cfg.link)
    forward = None
    if cfg.link.forward:
        try:
            forward = Forwarder(cfg.link.forward, cfg.link)
        except ValueError as exc:
            raise ConfigError(f"link.forward: {exc}") from exc
    return ArduPilotLink(source, clock, cfg.link, threaded=threaded, forward=forward)


def make_video(source: str | int, clock: Clock, cfg: Config) -> VideoSource:
    from drivers.video.source import OpenCvVideoSource

    return OpenCvVideoSource(source, clock, cfg.video)


def open_app(
    cfg: Config,
    link_source: Any,
    video_source: Any,
    clock: Clock,
    *,
    lockstep: bool = False,
    log_dir: Path | None = None,
    truth: TruthSource | None = None,
) -> FlightApp:
    """A FlightApp (not yet connected) for a link URL/transport and a video source/URL."""
    link = make_link(cfg, link_source, clock, threaded=not lockstep)
    video = video_source if not isinstance(video_source, str | int) else make_video(video_source, clock, cfg)
    recorder = None
    if log_dir is not None:
        epoch = time.time() - clock.now()  # the one wall-clock read: tlog timestamps are Unix time
        recorder = FlightRecorder(Path(log_dir), cfg, epoch)
    return FlightApp(cfg, link, video, clock, log_to=recorder, lockstep=lockstep, truth=truth)


@dataclass
class FlightRun:
    """Runs a plan (or waits for the operator) and builds the report."""

    app: FlightApp
    cfg: Config
    scenario: str
    sim: SimulatedVehicle | None = None
    plan: Plan | None = None
    normals: list[tuple[float, np.ndarray]] = field(default_factory=list)
    exit_reason: ExitReason | None = None
    on_tick: Callable[[FlightApp], None] | None = None
    _armed_at: int | None = None
    _said_not_ready: bool = False

    def _plan_step(self) -> None:
        app = self.app
        if self.plan is None:
            return
        sup = app.supervisor
        acted = [f for f in sup.failsafes if not f.alarm]  # an alarm does not end the plan
        last = acted[-1].kind.value if acted else ""
        if self._armed_at is None and app.fsm.state is FlightState.ARMED:
            self._armed_at = len(app.fsm.transitions)
        disarmed = self._armed_at is not None and any(
            tr.new is FlightState.DISARMED for tr in app.fsm.transitions[self._armed_at :]
        )
        snap = app.snapshot()
        req = self.plan.step(
            app.clock.now(),
            app.fsm.state,
            len(acted),
            app.pipeline.telemetry.distance_since_engage_m,
            last,
            disarmed,
            takeoff_ready=snap.takeoff_ready if snap is not None else (),
            engage_ready=snap.engage_ready if snap is not None else (),
            exciting=app.supervisor.excitation.active,
        )
        if self.plan.exit_reason is ExitReason.NOT_READY and not self._said_not_ready:
            self._said_not_ready = True
            log.warning("plan: %s", self.plan.detail)
        if req is not None:
            res = app.request(Request(req.kind, req.values, req.override, source="plan"))
            if not res.accepted:
                log.warning("plan request %s refused: %s", req.kind.value, res.reason)
                self.plan.on_refused(req.kind)
        est = app.current.estimate
        if est is not None and app.fsm.state is FlightState.FOLLOWING:
            self.normals.append((app.clock.now(), np.asarray(est.normal_ned, dtype=float)))

    def done(self) -> bool:
        if self.sim is not None and self.sim.collided:
            self.exit_reason = ExitReason.COLLISION
            return True
        return self.plan is not None and self.plan.step_name is PlanStep.DONE

    def run_lockstep(self, max_duration_s: float) -> ExitReason:
        app = self.app
        t_end = app.clock.now() + max_duration_s
        period = 1.0 / self.cfg.flight.command_rate_min_hz
        last_seq = -1
        while app.clock.now() < t_end and not self.done():
            frame = app.video.wait(last_seq, period)
            if frame is not None:
                last_seq = frame.seq
            app.tick(frame)
            self._plan_step()
            if self.on_tick is not None:
                self.on_tick(app)
        return self._finish(app.clock.now() >= t_end)

    def run_realtime(self, max_duration_s: float, stop: threading.Event | None = None) -> ExitReason:
        app = self.app
        t_end = app.clock.now() + max_duration_s
        while app.clock.now() < t_end and not self.done() and not (stop and stop.is_set()):
            self._plan_step()
            if self.on_tick is not None:
                self.on_tick(app)
            time.sleep(0.05)
        return self._finish(app.clock.now() >= t_end, interrupted=bool(stop and stop.is_set()))

    def _finish(self, timed_out: bool, interrupted: bool = False) -> ExitReason:
        if self.exit_reason is None:
            if interrupted:
                self.exit_reason = ExitReason.INTERRUPTED
            elif self.plan is not None and self.plan.exit_reason is not None:
                self.exit_reason = self.plan.exit_reason
            elif timed_out:
                self.exit_reason = ExitReason.TIMEOUT
            else:
                self.exit_reason = ExitReason.COMPLETED
        return self.exit_reason

    def following_spans(self) -> list[tuple[float, float]]:
        spans, start = [], None
        for tr in self.app.fsm.transitions:
            if tr.new is FlightState.FOLLOWING and start is None:
                start = tr.t_s
            elif (
                tr.old is FlightState.FOLLOWING and tr.new is not FlightState.FOLLOWING and start is not None
            ):
                spans.append((start, tr.t_s))
                start = None
        if start is not None:
            spans.append((start, self.app.clock.now()))
        return spans

    def _window_axis(self, t: float, normal: np.ndarray) -> np.ndarray:
        mode = self.cfg.control.slope_mode
        if mode is SlopeMode.IDENTITY:
            return np.array([0.0, 0.0, 1.0])
        if mode is SlopeMode.KNOWN or not self.normals:
            return normal
        times = [a for a, _ in self.normals]
        i = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
        return self.normals[i][1]

    def report(self) -> dict[str, Any]:
        app = self.app
        sup = app.supervisor
        truth = self.sim.truth_points() if self.sim is not None else []
        lat = app.pipeline.vision.latency_s
        extra = {
            "transitions": [
                {
                    "t_s": round(tr.t_s - app.t_start_s, 3),
                    "from": tr.old.value,
                    "to": tr.new.value,
                    "reason": tr.reason,
                }
                for tr in app.fsm.transitions
            ],
            "plan_detail": self.plan.detail if self.plan else "",
            "hover_throttle_final": app.pipeline.hover_throttle,
            "commands_sent": app.stats.commands_sent,
            "speed_source": self.cfg.control.speed_source.value,
            "flow_only_s": round(app.stats.flow_only_s, 3),  # followed on flow alone
            "frames_held": app.stats.frames_held,  # waited for the attitude at their capture time
            "velocity_bias": velocity_bias_summary(app.pipeline.vision.bias,
                                                   self.cfg.estimator.velocity_bias),
            "video_latency": latency_summary(app.pipeline.vision.latency_status, app.latency_at_engage,
                                             sup.excitation.runs, app.t_start_s),
        }
        if self.cfg.link.forward:  # the second ground stations: what passed, what was refused
            extra["forward"] = {k: v for k, v in app.link.health().counters.items()
                                if k.startswith("forward_") or k == "targets_held_for_pilot"}
        if self.sim is not None:
            extra["hover_throttle_true"] = self.sim.hover_throttle_true
            extra["collision"] = self.sim.collision
            extra["frames_dropped_sim"] = self.sim.frames_dropped
        return build_report(
            self.cfg,
            scenario=self.scenario,
            truth=truth,
            following=self.following_spans(),
            window_axis_at=self._window_axis,
            failsafes=[
                {
                    "t_s": round(f.t_s - app.t_start_s, 3),
                    "kind": f.kind.value,
                    "action": f.action,
                    "reason": f.reason,
                }
                for f in sup.failsafes
            ],
            exit_reason=self.exit_reason or ExitReason.COMPLETED,
            frames_processed=app.stats.frames_processed,
            frames_dropped=app.video.health().dropped + app.stats.frames_skipped,
            loop_ms=app.stats.loop_ms,
            kp=sup.setpoints.kp,
            kd=sup.setpoints.kd,
            omega_star=sup.setpoints.omega_star,
            v_star_mps=sup.setpoints.v_star_mps,
            video_latency_s=lat,
            imu_rate_hz=self.cfg.link.imu_rate_hz,
            extra=extra,
            flight_log=app.flight_log.health() if app.flight_log is not None else None,
        )


def plan_duration_s(cfg: Config) -> float:
    """A generous upper bound on a scripted flight's duration."""
    f = cfg.flight
    return (f.arm_timeout_s + f.takeoff_timeout_s + f.settle_s + 2.0 * f.ready_wait_s + f.follow_time_s
            + f.land_timeout_s + 10.0)


def start_sim_flight(
    cfg: Config,
    *,
    lockstep: bool,
    log_dir: Path | None = None,
    scenario: str | None = None,
    on_tick: Callable[[FlightApp], None] | None = None,
    via: Callable[[Any, Any], tuple[Any, Any]] | None = None,
) -> tuple[FlightRun, SimVehicle]:
    """The simulated vehicle and a connected FlightApp with the scripted plan, not yet flying.
    ``via(link_source, video_source)`` returns what the ground station connects to instead (a
    fault-injecting proxy in front of the simulator's MAVLink endpoint or video stream)."""
    sim = SimVehicle(cfg, lockstep=lockstep, log_dir=log_dir)
    sim.start()
    try:
        link_source, video_source = (sim.link_source, sim.video_source) if via is None else via(
            sim.link_source, sim.video_source)
        app = open_app(
            cfg,
            link_source,
            video_source,
            sim.clock,
            lockstep=lockstep,
            log_dir=log_dir,
            truth=SimTruth(cfg, sim.current_truth),
        )
    except BaseException:
        sim.stop()
        raise
    run = FlightRun(app, cfg, scenario or cfg.name, sim=sim, plan=Plan(cfg.flight), on_tick=on_tick)
    try:
        app.connect(cfg.link.connect_timeout_s)
        if not lockstep:
            app.start()
    except BaseException:
        close_run(run, sim)
        raise
    return run, sim


def fly_sim(
    cfg: Config,
    *,
    lockstep: bool,
    log_dir: Path | None = None,
    duration_s: float | None = None,
    scenario: str | None = None,
    on_ready: Callable[[FlightApp], None] | None = None,
    on_tick: Callable[[FlightApp], None] | None = None,
    stop: threading.Event | None = None,
    via: Callable[[Any, Any], tuple[Any, Any]] | None = None,
) -> tuple[dict[str, Any], FlightRun, SimVehicle]:
    """A whole scripted flight on the built-in simulator; returns (report, run, sim). The caller
    stops ``run.app`` and ``sim`` (see :func:`close_run`); ``via``: see :func:`start_sim_flight`."""
    run, sim = start_sim_flight(cfg, lockstep=lockstep, log_dir=log_dir, scenario=scenario, on_tick=on_tick,
                                via=via)
    if on_ready is not None:
        on_ready(run.app)
    limit = duration_s if duration_s is not None else plan_duration_s(cfg)
    if lockstep:
        run.run_lockstep(limit)
    else:
        run.run_realtime(limit, stop)
    return run.report(), run, sim


def close_run(run: FlightRun | None, sim: SimVehicle | None) -> None:
    if run is not None:
        run.app.stop()
    if sim is not None:
        sim.stop()
