"""The flight loop: the one owner of time, rates and threads.

One iteration (:meth:`FlightApp.tick`), in the order a frame goes through it:

1. drain the link's samples into the pipeline (and its raw messages into the flight log);
2. the newest frame → front-end → estimator, at its capture time (:class:`FlowResult`);
3. one estimate, predicted to the command time ``t`` (:class:`TerrainEstimate`);
4. the supervisor decides the state and the command mode from the observations;
5. the controller turns the estimate into one :class:`AttitudeCommand` → the driver;
6. a :class:`TickRecord` to the flight log, a snapshot for the dashboard and the CLI.

Operator requests from the dashboard, the CLI and the plan come in through :meth:`FlightApp.request`;
readers take :meth:`FlightApp.snapshot`. Real time: one loop thread plus one worker for blocking link
commands (arming, mode changes), so the target stream never stalls; the flight log writes on its own
thread and the dashboard reads snapshots on its own. Lockstep: the caller's loop calls :meth:`tick`
on the simulated clock and link commands run on a cooperative worker.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from groundstation.config import Config
from groundstation.core.contact import ContactVerdict
from groundstation.core.estimator import TerrainEstimate
from groundstation.core.latency import LatencyStatus
from groundstation.core.types import AttitudeCommand, StatusText
from groundstation.core.velocity_bias import integrity
from groundstation.flight.actions import ActionRunner
from groundstation.flight.fsm import COMMANDING, Fsm
from groundstation.flight.pipeline import Pipeline
from groundstation.flight.preflight import (
    PreflightReport,
    flight_log_check,
    link_identity_checks,
    live_checks,
    run_parameter_checks,
    velocity_integrity_check,
    video_latency_check,
)
from groundstation.flight.readiness import flow_valid_for_s, update_flow_streak
from groundstation.flight.records import FlightLog, FlowResult, TickRecord
from groundstation.flight.requests import Request, RequestKind, RequestResult
from groundstation.flight.snapshot import AppSnapshot, build_snapshot
from groundstation.flight.supervisor import PX4_MODE_ALIASES, Supervisor
from groundstation.flight.timing import FrameLatency, LatencyLog, StageClock
from groundstation.flight.types import CommandMode, Observations
from groundstation.ports import (
    AutopilotKind,
    Clock,
    LinkError,
    LinkHealth,
    LinkSample,
    SendTiming,
    TruthSource,
    VehicleLink,
    VideoFrame,
    VideoHealth,
    VideoLost,
    VideoSource,
)

log = logging.getLogger(__name__)

HELD_POLL_S = 0.01
"""while frames wait for the attitude, the loop drains the link this often"""


POSITION_WAIT_S = 3.0
"""a link this young without a position is not yet "no position source" (pre-flight)"""


@dataclass
class LoopStats:
    loop_ms: list[float] = field(default_factory=list)
    frames_processed: int = 0
    frames_skipped: int = 0
    frames_held: int = 0
    """frames that waited for the attitude at their capture time (VisionChain.attitude_pending)"""
    commands_sent: int = 0
    flow_only_s: float = 0.0
    """time followed on flow alone (CommandMode.FOLLOW_FLOW: no velocity source, or it was lost)"""


@dataclass(frozen=True, slots=True, eq=False)
class FrameState:
    """The newest frame's outcome and the estimate of the last iteration (what readers see)."""

    frame: VideoFrame | None = None
    flow: FlowResult | None = None
    estimate: TerrainEstimate | None = None
    command: AttitudeCommand | None = None


class FlightApp:
    def __init__(self, cfg: Config, link: VehicleLink, video: VideoSource, clock: Clock, *,
                 log_to: FlightLog | None = None, lockstep: bool = False,
                 truth: TruthSource | None = None) -> None:
        self.cfg = cfg
        self.link = link
        self.video = video
        self.clock = clock
        self.flight_log = log_to
        self.lockstep = lockstep
        self.truth = truth
        t0 = clock.now()
        self.t_start_s = t0
        """ground time the application started (reports give times relative to it)"""
        self.fsm = Fsm(t0)
        self.supervisor = Supervisor(cfg, self.fsm)
        self.pipeline = Pipeline(cfg)
        self.stats = LoopStats()
        self.preflight = PreflightReport()
        self.current = FrameState()
        self.last_frame_recv_s = -1e18
        self.last_valid_flow_recv_s = -1e18
        self.flow_valid_since_s: float | None = None
        """when the current run of usable flow started (readiness.update_flow_streak)"""
        self._latencies = LatencyLog()
        self._lock = threading.RLock()
        self._link_actions = ActionRunner(link, clock, lockstep=lockstep)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last_seq = -1
        self._pending: deque[VideoFrame] = deque(
            maxlen=int(cfg.video.attitude_wait_s * cfg.video.frame_rate_hz) + 2)
        """frames received, not processed yet, waiting for the attitude at their capture time
        (a full queue drops its oldest)"""
        self._newest_seq = -1
        self._last_cmd_t = -1e9
        self._last_mode = CommandMode.NONE
        self._last_mode_t: float | None = None
        self._snapshot: AppSnapshot | None = None
        self._last_health_t = -1e9
        self._n_transitions_logged = 0
        self._n_failsafes_logged = 0
        self._statustexts: list[StatusText] = []
        self.connected = False
        self._exciting = False
        """the latency excitation ran when this iteration's frame was processed (its flow is
        for the latency estimate only)"""
        self.latency_at_engage: tuple[float, LatencyStatus] | None = None
        """(time, the video latency in use) at the first accepted engage (the report's)"""

    # --- lifecycle --------------------------------------------------------------------------------

    def connect(self, timeout_s: float = 15.0) -> None:
        """Connect the link, request the streams, read and set the parameters, start the video."""
        ident = self.link.connect(timeout_s)
        self.connected = True
        if ident.autopilot is AutopilotKind.PX4:
            self.supervisor.mode_aliases = dict(PX4_MODE_ALIASES)
        log.info("connected to %s", ident)
        self.link.request_rates(self.cfg.link.rates_hz())
        self.video.start()
        self.preflight = run_parameter_checks(self.link, ident, self.cfg)
        # who is on the link and whether it is signed, in the printed report too
        self.preflight = self.preflight.with_checks(link_identity_checks(self.link.health(), self.cfg))
        if self.flight_log is not None:  # in the first report already (the loop keeps it live)
            self.preflight = self.preflight.with_checks(
                [flight_log_check(self.flight_log.health(), self.cfg)])
        self.preflight = self.preflight.with_checks(
            [velocity_integrity_check(self.pipeline.vision.bias, self.cfg, waiting=True),
             video_latency_check(self.pipeline.vision.latency_status, self.cfg)])
        ht = self.preflight.hover_throttle
        self.link.set_hover_throttle(ht, self.pipeline.hover_thrust_n)
        self.pipeline.commander.set_hover_throttle(ht)
        if self.flight_log is not None:
            self.flight_log.messages(self.link.take_messages())
            self.flight_log.event("start", self.clock.now(), hover_throttle=ht, identity=ident,
                                  preflight=[(c.name, c.ok, c.detail) for c in self.preflight.checks])

    def start(self) -> None:
        """Real time: start the loop and the command worker."""
        if self.lockstep:
            raise RuntimeError("lockstep runs call tick() from the simulation loop")
        th = threading.Thread(target=self._loop, name="flight-loop", daemon=True)
        th.start()
        self._threads.append(th)
        self._link_actions.start()

    def stop(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self._threads.clear()
        self._link_actions.stop()
        for closer in (self.video.stop, self.link.close):
            try:
                closer()
            except Exception:  # stopping must always finish
                log.exception("error while stopping")
        if self.flight_log is not None:
            self.flight_log.messages(self.link.take_messages())
            self._log_new_events()
            self.flight_log.close()  # bounded wait; it logs what was not written

    # --- operator requests ------------------------------------------------------------------------

    def request(self, req: Request) -> RequestResult:
        with self._lock:
            obs = self._observe(self.clock.now(), self.current.estimate, self.link.health(),
                                self.video.health())
            res = self.supervisor.request(req, obs)
            self._run_actions()
            if self.flight_log is not None:
                self.flight_log.event("request", obs.t_s, request=req.kind.value, values=req.values,
                                      override=req.override, source=req.source,
                                      accepted=res.accepted, reason=res.reason)
            log.info("request %s from %s: %s (%s)", req.kind.value, req.source,
                     "accepted" if res.accepted else "refused", res.reason)
            if res.accepted and req.kind in (RequestKind.ENGAGE, RequestKind.EXCITE):
                self.pipeline.capture_yaw()  # the heading held (and oscillated about)
            if res.accepted and req.kind is RequestKind.ENGAGE and self.latency_at_engage is None:
                self.latency_at_engage = (obs.t_s, self.pipeline.vision.latency_status)
            return res

    def snapshot(self) -> AppSnapshot | None:
        return self._snapshot

    def latencies(self) -> tuple[FrameLatency, ...]:
        """Frame arrival → command written, per stage, for the recent frames that were commanded."""
        return self._latencies.records()

    @property
    def statustexts(self) -> list[StatusText]:
        return list(self._statustexts)

    # --- the loop -----------------------------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / self.cfg.flight.command_rate_min_hz
        video_lost = False
        while not self._stop.is_set():
            frame: VideoFrame | None
            # frames waiting for the attitude: drain the link often, the next frames queue behind
            wait = min(HELD_POLL_S, self._wait_s(period)) if self._pending else self._wait_s(period)
            try:
                frame = self.video.wait(self._newest_seq, wait)
                video_lost = False
            except VideoLost as exc:  # the loop goes on: the video failsafe acts on the stale video
                if not video_lost:
                    log.error("video lost: %s", exc)
                video_lost = True
                frame = None
                self._stop.wait(period)
            self._tick_safely(frame)

    def _tick_safely(self, frame: VideoFrame | None) -> None:
        try:
            self.tick(frame)
        except Exception:
            log.exception("flight loop iteration failed")  # never die mid-flight
            time.sleep(0.01)

    def _wait_s(self, period: float) -> float:
        """How long the loop may wait for a frame: one command period at most, and not past the
        moment the video, flow or telemetry age crosses its failsafe threshold, so that the
        failsafe acts then and not up to a period later (bench_reaction.py)."""
        fs = self.cfg.failsafe
        now = self.clock.now()
        due = (self.last_frame_recv_s + fs.video_stale_s, self.last_valid_flow_recv_s + fs.video_stale_s,
               self.pipeline.telemetry.last_attitude_recv_s + fs.telemetry_stale_s)
        return min([period, *(d - now + 1e-3 for d in due if d > now)])

    def tick(self, frame: VideoFrame | None = None) -> None:
        """One iteration; ``frame`` is the newest video frame or None."""
        stage = StageClock()
        t = self.clock.now()
        with self._lock:
            self._drain_results(t)
            self._take_samples()
            new = self._frame_to_process(frame, t)
            exciting = self.supervisor.excitation.active
            if exciting and not self._exciting:
                self.pipeline.vision.restart_latency()
            self._exciting = exciting
            flow = self._process_frame(new) if new is not None else None
            t_frontend = stage.lap()
            est = self.pipeline.estimate(t)
            contact = self.pipeline.contact(t, self.supervisor.setpoints)
            t_estimator = stage.lap()
            health, video_health = self.link.health(), self.video.health()
            obs = self._observe(t, est, health, video_health, contact)
            mode = self.supervisor.step(obs)
            self._run_actions()
            truth = self.truth.current() if self.truth is not None else None
            due = t - self._last_cmd_t >= 1.0 / self.cfg.flight.command_rate_min_hz - 1e-6
            commanded = self.fsm.state in COMMANDING and mode is not CommandMode.NONE and (
                new is not None or due or mode is not self._last_mode)
            cmd = None
            sp = self.supervisor.setpoints
            excite = self.supervisor.excitation.angle_rad(t) if mode is CommandMode.EXCITE else 0.0
            if commanded:
                cmd = self.pipeline.command(t, mode, sp, est, truth, excitation_rad=excite)
            elif mode is not self._last_mode:
                self.pipeline.command(t, CommandMode.NONE, sp, est, truth)  # leave the old mode
            t_control = stage.lap()
            sent = self._send(t, cmd)
            if new is not None:
                # after the command: off its path
                self.pipeline.vision.refresh_latency(new.t_recv_s, self._exciting)
            if mode is CommandMode.FOLLOW_FLOW and self._last_mode is mode and self._last_mode_t is not None:
                self.stats.flow_only_s += t - self._last_mode_t
            self._last_mode, self._last_mode_t = mode, t
            self.current = FrameState(new or self.current.frame, flow or self.current.flow, est,
                                      cmd or self.current.command)
            if new is not None and sent is not None:
                wait = max(t - new.t_recv_s - new.decode_s, 0.0)
                self._latencies.add(FrameLatency(
                    t_arrival_s=new.t_recv_s, decode_s=new.decode_s, wait_s=wait, frontend_s=t_frontend,
                    estimator_s=t_estimator, control_s=t_control, encode_s=sent.encode_s,
                    write_s=sent.write_s,
                    total_s=new.decode_s + wait + t_frontend + t_estimator + t_control + sent.encode_s
                    + sent.write_s))
            if self.flight_log is not None:
                self._record(TickRecord(
                    t_s=t, frame=new, flow=flow, estimate=est, mode=mode, commanded=commanded,
                    state=self.fsm.state.value, setpoints=sp, engaged_at_s=self.supervisor.engaged_at_s,
                    yaw_hold_rad=self.pipeline.commander.yaw_hold_rad,
                    hover_throttle=self.pipeline.hover_throttle, command=cmd,
                    truth=truth if new is not None else None, excitation_rad=excite if commanded else 0.0,
                    flow_to_estimator=not self._exciting))
            self._snapshot = build_snapshot(self, t, obs, mode, truth, health, video_health)
        self.stats.loop_ms.append(stage.total_ms())
        if len(self.stats.loop_ms) > 200000:
            del self.stats.loop_ms[:100000]

    def _take_samples(self) -> None:
        try:
            samples: list[LinkSample] = self.link.poll()
        except LinkError as exc:
            log.warning("poll: %s", exc)
            samples = []
        for s in samples:
            self.pipeline.on_sample(s)
            if isinstance(s, StatusText):
                self._statustexts.append(s)
                del self._statustexts[:-50]
        if self.flight_log is not None:
            self.flight_log.messages(self.link.take_messages())
            self.flight_log.samples(samples)

    def _frame_to_process(self, frame: VideoFrame | None, t: float) -> VideoFrame | None:
        """The newest frame that need not wait for the attitude at its capture time
        (:meth:`~groundstation.flight.vision.VisionChain.attitude_pending`), the older ones dropped;
        a new ``frame`` joins the queue first. In a timely flight a frame never waits: the newest
        is processed in the iteration it arrives, as before. Called after the samples are drained."""
        new = frame is not None and frame.seq > self._newest_seq
        if frame is not None and new:
            self._newest_seq = frame.seq
            self._pending.append(frame)
            self.last_frame_recv_s = frame.t_recv_s  # the video is alive, even if frames wait
        vision = self.pipeline.vision
        ready = [i for i, f in enumerate(self._pending) if not vision.attitude_pending(f, t)]
        if not ready:
            self.stats.frames_held += int(new and bool(self._pending))
            return None
        for _ in range(ready[-1]):
            self._pending.popleft()
        return self._pending.popleft()

    def _process_frame(self, frame: VideoFrame) -> FlowResult:
        if self._last_seq >= 0 and frame.seq > self._last_seq + 1:
            self.stats.frames_skipped += frame.seq - self._last_seq - 1
        self._last_seq = frame.seq
        flow = self.pipeline.on_frame(frame, to_estimator=not self._exciting)
        self.stats.frames_processed += 1
        self.last_frame_recv_s = frame.t_recv_s
        self.flow_valid_since_s = update_flow_streak(
            self.flow_valid_since_s, frame.t_recv_s, flow.usable, self.last_valid_flow_recv_s,
            self.cfg.failsafe.video_stale_s)
        if flow.usable:
            self.last_valid_flow_recv_s = frame.t_recv_s
        if self.flight_log is not None:
            self.flight_log.frame(frame, flow.t_capture_s)
        return flow

    def _send(self, t: float, cmd: AttitudeCommand | None) -> SendTiming | None:
        if cmd is None:
            return None
        try:
            # the newton-to-throttle map follows the in-flight hover estimate
            self.link.set_hover_throttle(self.pipeline.hover_throttle, self.pipeline.hover_thrust_n)
            # the driver's output gate checks against the law's own tilt and thrust limits
            self.link.set_output_limits(self.pipeline.commander.limits)
            sent = self.link.send_attitude_target(cmd)
        except LinkError as exc:
            log.warning("target not sent: %s", exc)
            return None
        self.supervisor.on_gate_violation(t, sent.gate_violations)
        self.stats.commands_sent += 1
        self._last_cmd_t = t
        return sent

    def _observe(self, t: float, est: TerrainEstimate | None, health: LinkHealth,
                 video_health: VideoHealth, contact: ContactVerdict | None = None) -> Observations:
        p = self.pipeline
        tel = p.telemetry
        self.preflight = live_checks(self.preflight, health, video_health, tel.last_velocity_recv_s,
                                     self.cfg, t)
        bias = p.vision.bias
        self.preflight = self.preflight.with_checks(
            [velocity_integrity_check(bias, self.cfg, waiting=t - self.t_start_s < POSITION_WAIT_S)])
        if self.flight_log is not None:
            self.preflight = self.preflight.with_checks(
                [flight_log_check(self.flight_log.health(), self.cfg)])
        lat = p.vision.latency_status
        self.preflight = self.preflight.with_checks([video_latency_check(lat, self.cfg)])
        flow_age = t - self.last_valid_flow_recv_s
        return Observations(
            t_s=t, status=self.link.status, heartbeat_age_s=health.heartbeat_age_s,
            message_age_s=health.message_age_s,
            telemetry_age_s=t - tel.last_attitude_recv_s, frame_age_s=t - self.last_frame_recv_s,
            valid_flow_age_s=flow_age, height_m=tel.height_above_start_m,
            clearance_m=None if est is None else est.d_m,
            lyapunov=p.lyapunov(est, self.supervisor.setpoints),
            preflight_ok=self.preflight.ok, distance_m=tel.distance_since_engage_m, contact=contact,
            velocity_integrity=integrity(bias, self.cfg.estimator.velocity_bias_limit_mps),
            flow_valid_for_s=flow_valid_for_s(self.flow_valid_since_s, t, flow_age,
                                              self.cfg.failsafe.video_stale_s),
            estimate_valid=est is not None and bool(est.valid),
            velocity_age_s=t - tel.last_velocity_recv_s,
            latency_measured_at_s=lat.t_measured_s)

    # --- link actions -------------------------------------------------------------------------

    def _run_actions(self) -> None:
        """Hand the supervisor's new link actions to the runner (never run on the loop)."""
        for action in self.supervisor.take_actions():
            if self.flight_log is not None:
                self.flight_log.event("action", self.clock.now(), action=action.kind.value,
                                      mode=action.mode.value if action.mode else None,
                                      value=action.value, reason=action.reason)
            self._link_actions.submit(action)

    def _drain_results(self, t: float) -> None:
        for action, res in self._link_actions.results():
            self.supervisor.on_result(t, action, res.accepted, res.reasons)
            self._run_actions()
            if self.flight_log is not None:
                self.flight_log.event("action_result", t, action=action.kind.value,
                                      accepted=res.accepted, result=res.result, reasons=list(res.reasons))

    # --- the flight log -------------------------------------------------------------------------

    def _record(self, rec: TickRecord) -> None:
        fl = self.flight_log
        assert fl is not None
        fl.tick(rec)
        if rec.t_s - self._last_health_t >= 1.0:
            self._last_health_t = rec.t_s
            fl.event("health", rec.t_s, link=self.link.health(), video=self.video.health(),
                     loop_ms_last=self.stats.loop_ms[-1] if self.stats.loop_ms else None,
                     flight_log=fl.health())
        self._log_new_events()

    def _log_new_events(self) -> None:
        fl = self.flight_log
        if fl is None:
            return
        for tr in self.fsm.transitions[self._n_transitions_logged:]:
            fl.event("transition", tr.t_s, old=tr.old.value, new=tr.new.value, reason=tr.reason)
        self._n_transitions_logged = len(self.fsm.transitions)
        for fs in self.supervisor.failsafes[self._n_failsafes_logged:]:
            fl.event("failsafe", fs.t_s, kind=fs.kind.value, action=fs.action, reason=fs.reason)
        self._n_failsafes_logged = len(self.supervisor.failsafes)
